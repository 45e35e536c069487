"""pipeloc_cli.elementary: sin and cos within an ulp of the true values, the same bits compiled and interpreted."""

from __future__ import annotations

import math

import mpmath
import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli import elementary as el
from pipeloc_cli.filters import continuousstep as CS
from pipeloc_cli.network.model import TWO_PI

mpmath.mp.prec = 300  # the true values, far past any cancellation a double's reduction by pi / 2 meets

def _kernel(k):
    """A pipeloc kernel's numba dispatcher, and its plain Python function (whether compiled yet or not)."""
    dispatcher = k.compiled() if hasattr(k, "compiled") else k
    return dispatcher, dispatcher.py_func


_sincos, plain_sincos = _kernel(el.sincos)


@numba.njit
def _many(x, s, c):
    for i in range(len(x)):
        s[i], c[i] = _sincos(x[i])


def compiled(x):
    x = np.ascontiguousarray(x, dtype=np.float64)
    s, c = np.empty_like(x), np.empty_like(x)
    _many(x, s, c)
    return s, c


def ulps_off(got, exact):
    """|got - exact| in ulps of the double nearest ``exact`` (mpf), exact arithmetic."""
    nearest = float(exact)
    ulp = math.ulp(nearest) if nearest != 0.0 else math.ulp(0.0)
    return float(abs(mpmath.mpf(got) - exact) / mpmath.mpf(ulp))


def assert_within_an_ulp(x):
    s, c = compiled(x)
    worst = 0.0
    for xi, si, ci in zip(np.asarray(x, dtype=np.float64).tolist(), s.tolist(), c.tolist()):
        xm = mpmath.mpf(xi)
        for got, exact in ((si, mpmath.sin(xm)), (ci, mpmath.cos(xm))):
            off = ulps_off(got, exact)
            assert off < 1.0, (xi, got, exact, off)
            worst = max(worst, off)
    return worst


def near_multiples_of_half_pi(ks):
    """The doubles nearest k pi / 2 and their two neighbours each side: where the reduction cancels most."""
    out = []
    for k in ks:
        v = float(mpmath.mpf(k) * mpmath.pi / 2)
        up, down = np.nextafter(v, np.inf), np.nextafter(v, -np.inf)
        out += [v, up, down, np.nextafter(up, np.inf), np.nextafter(down, -np.inf)]
    return np.array(out, dtype=np.float64)


def test_the_constants_are_pi_over_two_in_parts_of_33_bits():
    half_pi = mpmath.pi / 2
    parts = (el.PIO2_1, el.PIO2_2, el.PIO2_3)
    for p in parts:  # at most 33 significant bits: a product by a multiple of up to 20 bits is exact
        mant, _ = math.frexp(p)
        assert (mant * 2.0**33).is_integer(), p
    rest = half_pi - sum(mpmath.mpf(p) for p in parts)
    assert el.PIO2_3T == float(rest)
    assert abs(rest - mpmath.mpf(el.PIO2_3T)) < mpmath.mpf(2) ** -150
    assert el.INV_PIO2 == float(2 / mpmath.pi)
    assert el.REDUCED_BELOW / (math.pi / 2) <= 2.0**20  # fn of at most 20 bits


def test_within_an_ulp_over_a_heading_s_range_and_near_every_quadrant_s_edge():
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.uniform(-4.0, 4.0, 4000), near_multiples_of_half_pi(range(-12, 13)),
                        [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-8, math.pi / 4, -math.pi / 4]])
    assert assert_within_an_ulp(x) < 1.0


def test_within_an_ulp_up_to_where_it_reduces():
    rng = np.random.default_rng(6)
    big = np.exp(rng.uniform(math.log(4.0), math.log(el.REDUCED_BELOW), 1500)) * rng.choice([-1.0, 1.0], 1500)
    ks = rng.integers(-(2**19), 2**19, 60).tolist() + [2**19 - 1, -(2**19 - 1)]
    assert_within_an_ulp(np.concatenate([big, near_multiples_of_half_pi(ks), [el.REDUCED_BELOW]]))


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-el.REDUCED_BELOW, max_value=el.REDUCED_BELOW, allow_nan=False))
def test_within_an_ulp_for_any_angle_it_reduces(x):
    assert_within_an_ulp([x])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(min_value=-el.REDUCED_BELOW, max_value=el.REDUCED_BELOW, allow_nan=False),
                min_size=1, max_size=40))
def test_sine_is_odd_and_cosine_even_bit_for_bit(xs):
    x = np.array(xs)
    s, c = compiled(x)
    s_neg, c_neg = compiled(-x)
    assert np.array_equal(s_neg.view(np.int64), (-s).view(np.int64))  # -0 for -0 too
    assert np.array_equal(c_neg, c)


def test_compiled_code_equals_the_plain_python_bit_for_bit():
    """Only additions, multiplications, rint and floor, each rounded once: no fused multiply-add or reordering
    in the compiled, vectorised loop (numba without fastmath), so the bits are the same on every host."""
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-4.0, 4.0, 3000), rng.uniform(-1e5, 1e5, 500), near_multiples_of_half_pi(range(-8, 9))])
    s, c = compiled(x)
    plain = [plain_sincos(v) for v in x.tolist()]
    assert np.array_equal(s.view(np.int64), np.array([float(p[0]) for p in plain]).view(np.int64))
    assert np.array_equal(c.view(np.int64), np.array([float(p[1]) for p in plain]).view(np.int64))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, el.REDUCED_BELOW * 1.0000001, 1e300])
def test_reduced_refuses_what_it_cannot_reduce(bad):
    reduced = _kernel(el.reduced)[0]
    x = np.linspace(-math.pi, math.pi, 101)
    assert reduced(x, 0.0)
    assert reduced(x[:0], 0.0)
    y = x.copy()
    y[37] = bad
    assert not reduced(y, 0.0)
    assert not reduced(x, bad)
    assert reduced(np.array([el.REDUCED_BELOW - 1.0]), 1.0)
    assert not reduced(np.array([el.REDUCED_BELOW - 1.0]), 2.0)


def move(half_bend, theta):
    """continuousstep._move on three particles: their moved (x, y) and headings."""
    m = len(theta)
    u, omega = np.array([0.5, -1.0, 2.0])[:m], np.array([0.1, 0.0, -0.3])[:m]
    xy = np.array([[10.0, 20.0], [-5.0, 3.0], [0.0, 0.0]])[:m].copy()
    out = np.empty(m)
    CS._move(u, 0.2, 5.0, math.cos(half_bend), half_bend, 2 * half_bend, omega, 0.05, xy, np.array(theta), out)
    return xy, out, u, omega


@pytest.mark.parametrize("half_bend", [0.0, 0.4, -1.3])
def test_the_continuous_move_turns_by_sincos(half_bend):
    """Eq. 14's move along the heading by el.sincos, bit for bit, where the headings are reduced."""
    theta = [0.3, -3.1, math.pi]
    xy, out, u, omega = move(half_bend, theta)
    for i, th in enumerate(theta):
        s, c = plain_sincos(th + half_bend)
        advance = (5.0 + u[i] * 0.2) * math.cos(half_bend)
        start = [[10.0, 20.0], [-5.0, 3.0], [0.0, 0.0]][i]
        assert xy[i, 0] == start[0] + advance * float(c)
        assert xy[i, 1] == start[1] + advance * float(s)
        t = th + 2 * half_bend + 0.05 * omega[i]
        assert out[i] == t - TWO_PI * np.rint(t * (1.0 / TWO_PI))


def test_the_continuous_move_takes_libm_for_a_bend_it_cannot_reduce():
    half_bend = 3e6  # a hostile log's bend: past REDUCED_BELOW, so every heading is libm's
    theta = [0.3, -3.1, 1.0]
    xy, _, u, _ = move(half_bend, theta)
    for i, th in enumerate(theta):
        advance = (5.0 + u[i] * 0.2) * math.cos(half_bend)
        start = [[10.0, 20.0], [-5.0, 3.0], [0.0, 0.0]][i]
        assert xy[i, 0] == start[0] + advance * math.cos(th + half_bend)
        assert xy[i, 1] == start[1] + advance * math.sin(th + half_bend)


# ------------------------------------------------------------------ exp
_exp, plain_exp = _kernel(el.exp_shifted)


def exp_of(x, shift=0.0):
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    _exp(x, shift, out)
    return out


def assert_exp_within_an_ulp(x, shift=0.0):
    """exp(v) within an ulp, v the double x - shift (what the kernel takes the exp of)."""
    got = exp_of(x, shift)
    for xi, gi in zip(np.asarray(x, dtype=np.float64).tolist(), got.tolist()):
        v = xi - shift
        exact = mpmath.exp(mpmath.mpf(v)) if v != -math.inf else mpmath.mpf(0)
        assert ulps_off(gi, exact) < 1.0, (xi, shift, gi, exact)


def test_exp_within_an_ulp_from_one_down_to_zero():
    rng = np.random.default_rng(8)
    x = np.concatenate([-rng.exponential(3.0, 3000), rng.uniform(-746.0, 0.0, 1500),
                        rng.uniform(-745.2, -708.0, 1500),  # the subnormals, and the edge of the normals
                        [0.0, -0.0, -1e-300, -5e-324, -math.log(2) / 2, -708.3964185322641, -708.39641853226,
                         -745.1332191019411, -745.1332191019412, -745.2, -746.0, -800.0, -1e300]])
    assert_exp_within_an_ulp(x)
    assert exp_of([0.0, -0.0])[0] == 1.0 and exp_of([-math.inf, -1e308])[0] == 0.0


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-800.0, max_value=0.0), st.floats(min_value=-50.0, max_value=50.0))
def test_exp_within_an_ulp_for_any_non_positive_argument(x, top):
    if (x + top) - top <= 0.0:  # the kernel's domain, as eq. 16's logw - top
        assert_exp_within_an_ulp([x + top], top)


def test_exp_compiled_code_equals_the_plain_python_bit_for_bit():
    rng = np.random.default_rng(9)
    x = np.concatenate([-rng.exponential(5.0, 2000), rng.uniform(-750.0, 0.0, 1000), [-math.inf, 0.0]])
    plain = np.empty_like(x)
    plain_exp(x, 1.5, plain)
    assert np.array_equal(exp_of(x, 1.5).view(np.int64), plain.view(np.int64))


def test_eq16_weighs_by_exp_shifted():
    """The continuous filter's eq. 16: ``w = exp(logw - top)`` by exp_shifted, bit for bit."""
    d2 = np.random.default_rng(10).exponential(40.0, 777)
    logw, w = np.empty_like(d2), np.empty_like(d2)
    top, total = CS._eq16(d2, 5.0, logw, w)
    assert top == logw.max() and np.array_equal(logw, d2 * (-1.0 / 25.0))
    assert np.array_equal(w, exp_of(logw, top)) and total == w.sum()
