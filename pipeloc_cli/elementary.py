"""sin, cos and exp in IEEE operations alone, for the kernels' loops: within an ulp, the same bits on every host.

libm's ``sin``, ``cos`` and ``exp`` are calls a compiled loop cannot vectorise (numba's LLVM replaces them only
with Intel's SVML, which :mod:`pipeloc_cli.jit` keeps off, D25), and their last bits are the C library's, which
differ between libraries and between versions of one. These are fdlibm's algorithms (FreeBSD's
``e_rem_pio2.c``, ``k_sin.c``, ``k_cos.c``, ``e_exp.c``) with their branches made selects, so that a loop over
particles computes four at once with AVX2 (docs/benchmarks.md, "The continuous step's sin, cos and exp"):

- :func:`sincos`: the argument reduced by pi / 2 in three parts of 33 bits and a tail (Cody and Waite), every
  part always taken with two-sums, so that the reduced argument is good to far more than the 53 bits of its
  result for every ``|x| <= REDUCED_BELOW``; then the two minimax polynomials on [-pi / 4, pi / 4] and the
  quadrant's signs. :func:`reduced` tells whether a whole array of angles is within that range (NaN and
  infinities are not); a caller takes libm's functions for an array that is not, rather than a branch in
  the loop, which would keep it from being vectorised.
- :func:`exp_shifted`: ``exp(x - shift)`` of an array, for ``x - shift <= 0`` (eq. 16's weights): the
  argument reduced by ln 2 in two parts, fdlibm's rational approximation on [-ln 2 / 2, ln 2 / 2], and the
  power of two put into the exponent's bits in a pass over the array's bits (numba has no bit cast of a
  float), with one rounding where the result is subnormal.

Each result is within an ulp of the true value (tests/test_elementary.py checks against mpmath, near the
multiples of pi / 2 and across the subnormals too). Being only additions, multiplications, divisions,
``rint`` and integer operations, compiled without ``fastmath``, they give the same bits wherever they run: the
compiled, vectorised code equals the plain Python's bit for bit. (A division is ``np.true_divide``: ``/``
under numba's Python error model tests for a zero divisor first, which keeps its loop from being vectorised.)
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit

# fdlibm's constants (e_rem_pio2.c): 2 / pi, and pi / 2 as three parts of 33 bits and a tail of 53.
INV_PIO2 = 6.36619772367581382433e-01
PIO2_1 = 1.57079632673412561417e00
PIO2_2 = 6.07710050630396597660e-11
PIO2_3 = 2.02226624871116645580e-21
PIO2_3T = 8.47842766036889956997e-32
# k_sin.c: sin(r) = r + r^3 (S1 + r^2 S2 + ...) on |r| <= pi / 4; k_cos.c: cos(r) = 1 - r^2 / 2 + r^4 (C1 + ...).
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

# e_exp.c: ln 2 as 32 bits and a tail, 1 / ln 2, and the rational approximation's coefficients on |r| <= ln 2 / 2.
LN2_HI, LN2_LO, INV_LN2 = 6.93147180369123816490e-01, 1.90821492927058770002e-10, 1.44269504088896338700e00
P1, P2, P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
P4, P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08
EXP_BELOW = -746.0  # exp of anything below is under half the least subnormal: 0 (its k stays in range)
_TWO52 = 2.0**52  # 2^52 + n, n < 2^52 a whole number, has the bits _TWO52_BITS + n
_TWO52_BITS = 0x4330000000000000
_TWO_M1000 = 2.0**-1000

# fn * PIO2_1 is exact while fn, the multiple of pi / 2 taken off, has at most 20 bits (PIO2_1 has 33).
REDUCED_BELOW = 2.0**19 * (math.pi / 2)


@jit(inline=True)
def sincos(x):
    """(sin x, cos x) for ``|x| <= REDUCED_BELOW``, each within an ulp (module docstring); meaningless above."""
    fn = np.rint(x * INV_PIO2) + 0.0  # + 0: fn = -0 would turn x = -0 into +0 below
    # R = x - fn pi / 2 as y0 + y1: three steps of Cody and Waite. fdlibm takes the second and third only where
    # the step before cancelled, where its subtraction was exact; taken always, each subtraction's rounding
    # error is kept by a two-sum (Knuth's, exact whatever the magnitudes) and carried in the tail w.
    t = x - fn * PIO2_1  # exact: fn PIO2_1 is, and it lies within a factor 2 of x (Sterbenz)
    p = fn * PIO2_2  # exact, as the next: 20 bits of fn by 33
    r = t - p
    b = r - t
    d = (t - (r - b)) + (-p - b)  # r + d = t - p exactly
    t = r
    p = fn * PIO2_3
    r = t - p
    b = r - t
    d += (t - (r - b)) + (-p - b)
    w = fn * PIO2_3T - d  # R = r - w
    y0 = r - w
    y1 = (r - y0) - w
    # k_sin.c with its tail y1, k_cos.c
    z = y0 * y0
    v = z * y0
    rs = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))
    ks = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1)
    rc = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))))
    hz = 0.5 * z
    wc = 1.0 - hz
    kc = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1))
    # the quadrant fn mod 4, as a float (no conversion to integers in the loop)
    q = fn - 4.0 * np.floor(fn * 0.25)
    s = ks if q == 0.0 else (kc if q == 1.0 else (-ks if q == 2.0 else -kc))
    c = kc if q == 0.0 else (-ks if q == 1.0 else (-kc if q == 2.0 else ks))
    return s, c


@jit
def reduced(x, shift):
    """Whether :func:`sincos` is good for every ``x[i] + shift``: all of them finite and at most REDUCED_BELOW
    in magnitude (a pass with no branch, cheaper than a bound checked in the loop that needs it)."""
    bound = REDUCED_BELOW - abs(shift)
    out = 0
    for i in range(len(x)):
        out += not abs(x[i]) <= bound  # NaN too
    return out == 0 and bound >= 0.0


@jit
def exp_shifted(x, shift, out):
    """``out[i] = exp(x[i] - shift)`` for every ``x[i] - shift <= 0`` (-inf gives 0), each within an ulp."""
    n = len(x)
    scale = np.empty(n)  # 2^k of each, built as its bits
    for i in range(n):
        v = x[i] - shift
        v = v if v > EXP_BELOW else EXP_BELOW
        k = np.rint(v * INV_LN2)
        hi = v - k * LN2_HI  # exact: k has at most 11 bits, LN2_HI 32
        lo = k * LN2_LO
        r = hi - lo
        t = r * r
        c = r - t * (P1 + t * (P2 + t * (P3 + t * (P4 + t * P5))))
        y = 1.0 - ((lo - np.true_divide(r * c, 2.0 - c)) - hi)  # exp(r), in [0.7, 1.42]
        # below 2^-1021 a subnormal: y 2^-1000 (exact, normal) then 2^(k + 1000), one rounding (e_exp.c's twom1000)
        sub = k < -1021.0
        out[i] = y * (_TWO_M1000 if sub else 1.0)
        scale[i] = _TWO52 + (k + (1000.0 if sub else 0.0) + 1023.0)  # 2^52 + the biased exponent
    bits = scale.view(np.int64)
    for i in range(n):
        bits[i] = (bits[i] - _TWO52_BITS) << 52
    for i in range(n):
        out[i] *= scale[i]
