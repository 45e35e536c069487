r"""The median particle of the continuous filter's estimate (paper III-4), exact.

``argmin_i sum_j w_j |p_i - p_j|`` without the M x M matrix, by branch and
bound: exact totals only for the few points that lower bounds do not rule
out. The bounds are first the total's tangent planes (it is convex) at the
points evaluated, best first; where that search would take many totals
(ties everywhere, as points evenly spaced on a circle), K projections (bins
and prefix sums each, or a sort where the bins crowd). Compiled kernels,
:mod:`pipeloc_cli.jit`.
"""

from __future__ import annotations

import math

import numpy as np

from ..exact import _block
from ..jit import jit


def _direction_bounds(k: int) -> tuple[np.ndarray, float]:
    """Unit vectors at angles j pi / k and c_max with sum_j |u_j . v| <= c_max |v| for every v.

    g(beta) = sum_j |cos(beta - j pi / k)| has period pi / k and slope at most k: its maximum over a
    fine sampling of one period plus the Lipschitz slack is a rigorous bound.
    """
    phi = np.arange(k) * (np.pi / k)
    n = 1 << 14
    beta = np.arange(n + 1) * (np.pi / k / n)
    g = np.abs(np.cos(beta[:, None] - phi[None, :])).sum(axis=1)
    c_max = float(g.max()) + k * (np.pi / k / n) / 2.0
    return np.stack([np.cos(phi), np.sin(phi)], axis=1), c_max


_DIRS: dict[int, tuple[np.ndarray, float]] = {}
# K, the number of directions: _KS[q] for the first of _K_BELOW a count of points is below. The point found does
# not depend on K, only the time does (docs/benchmarks.md, "The continuous step with its estimate in one call").
_KS = (6, 8, 16, 32)
_K_BELOW = (1000, 3000, 30000)
assert len(_KS) == len(_K_BELOW) + 1
BRUTE_BELOW = 40  # up to this many points every total is computed: sooner than the bounds (docs/benchmarks.md)
_TIE = 1e-12  # relative: totals this close are equal, and the smallest index wins
_PER_BIN = 4  # points per bin of a projection, on average
_CROWD = 32 * _PER_BIN  # more points than this in one bin, and the bound sorts the projections instead
# The tangent-plane search (_bound_tangent): Weiszfeld steps from the weighted mean, the _ANCHORS points nearest the
# point reached evaluated first, and at most CUTS exact totals before it gives way to the projections' bounds. The
# filter's clouds took 4 to 22 (docs/benchmarks.md, "The median particle by tangent planes").
_WEISZFELD = 2
_ANCHORS = 4
CUTS = 32
_EPS = 2.220446049250313e-16
# Points closer than _COINCIDENT count as one in a plane's gradient (their term's subgradient 0, which errs by at most
# w_j times their distance), and the planes decline points whose width plus height is under _TINY: beyond it a
# distance's square underflows, and its rounding is no longer relative.
_COINCIDENT = 1e-150
_TINY = 1e-100


def total_distance(xy, w, rows) -> np.ndarray:
    """sum_j w_j |xy[i] - xy[j]| for i in rows (exact, O(len(rows) M) time, no M x M matrix)."""
    xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    rows = np.asarray(rows, dtype=np.int64)
    xs, ys = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    w = np.ascontiguousarray(w, dtype=np.float64)
    buf = np.empty(_BLOCK)
    out = np.empty(len(rows))
    for k in range(len(rows)):
        out[k] = _total(xs, ys, w, rows[k], buf)
    return out


_BLOCK = 256  # distances per block of an exact total


@jit
def _total(xs, ys, w, i, buf):
    """sum_j w_j |p_i - p_j|, a block of ``len(buf)`` distances at a time: their square roots go four to an
    instruction where one loop of sums would take them one at a time, and the block's sum runs in eight
    partial sums (numpy's, :func:`pipeloc_cli.exact._block`). Which point is least does not depend on this
    order of summation (D22)."""
    x, y = xs[i], ys[i]
    n = len(xs)
    size = len(buf)
    f = 0.0
    for start in range(0, n, size):
        m = min(size, n - start)
        # Each block's points as views indexed from 0: an index LLVM can prove is not negative, so numba's
        # wraparound of negative indices drops out and the loads are whole vectors (xs[start + j] loaded each
        # point on its own, at 2.4 times the cost).
        xb, yb, wb = xs[start : start + m], ys[start : start + m], w[start : start + m]
        for j in range(m):
            dx = xb[j] - x
            dy = yb[j] - y
            buf[j] = wb[j] * math.sqrt(dx * dx + dy * dy)
        f += _block(buf, np.int64(0), m)  # not a literal 0: _block compiles once, for _pairwise's int64 too
    return f


@jit
def _total_grad(xs, ys, w, i, buf, bx, by):
    """(f, gx, gy) at point ``i``: its total as :func:`_total` sums it (the same operations in the same order:
    the same value) and the total's gradient there, the terms of points at p_i itself (within _COINCIDENT) left
    out: a subgradient. The gradient's sums a block at a time too, so that they vectorize."""
    x, y = xs[i], ys[i]
    n = len(xs)
    size = len(buf)
    f, gx, gy = 0.0, 0.0, 0.0
    for start in range(0, n, size):
        m = min(size, n - start)
        xb, yb, wb = xs[start : start + m], ys[start : start + m], w[start : start + m]
        for j in range(m):
            dx = xb[j] - x
            dy = yb[j] - y
            d = math.sqrt(dx * dx + dy * dy)
            buf[j] = wb[j] * d
            r = wb[j] / d if d > _COINCIDENT else 0.0
            bx[j] = r * dx
            by[j] = r * dy
        f += _block(buf, np.int64(0), m)
        gx -= _block(bx, np.int64(0), m)
        gy -= _block(by, np.int64(0), m)
    return f, gx, gy


@jit
def _weiszfeld(xs, ys, w, x, y, bx, by, bs):
    """Weiszfeld's step from (x, y) towards the total's minimum: sum_j r_j p_j / sum_j r_j, r_j = w_j / |p_j - (x, y)|
    (points at (x, y) left out); (x, y) itself where every point is there or the step is not finite (distances
    so small that r_j overflows)."""
    n = len(xs)
    size = len(bx)
    sx, sy, s = 0.0, 0.0, 0.0
    for start in range(0, n, size):
        m = min(size, n - start)
        xb, yb, wb = xs[start : start + m], ys[start : start + m], w[start : start + m]
        for j in range(m):
            dx = xb[j] - x
            dy = yb[j] - y
            d = math.sqrt(dx * dx + dy * dy)
            r = wb[j] / d if d > 0.0 else 0.0
            bx[j] = r * xb[j]
            by[j] = r * yb[j]
            bs[j] = r
        sx += _block(bx, np.int64(0), m)
        sy += _block(by, np.int64(0), m)
        s += _block(bs, np.int64(0), m)
    if not s > 0.0:
        return x, y
    nx, ny = sx / s, sy / s
    return (nx, ny) if abs(nx) < np.inf and abs(ny) < np.inf else (x, y)


@jit
def _bound_tangent(xy, w, cuts):
    """The search by tangent planes (median_particle): (the median particle, the number of exact totals), or
    (-1, that number) where it would take more than max(``cuts``, 4) totals, or where the points' rounding is not
    the one reasoned on here: a coordinate or weight that is not finite, squared distances beyond the floats'
    range, or points spread over less than _TINY but not all at one place.

    A point p is ruled out where a computed plane less the slack is above ``cap``, (1 + _TIE) times the least
    computed total so far; then p's computed total is above ``cap`` too. The computed plane at q, f(q) +
    g . (p - q), is within (n + 10) eps (f(q) + W (|dx| + |dy|)) of the exact plane (f(q), a sum of n positive
    terms, within (n + 4) eps of its own; each gradient component, a sum of n terms each at most w_j, within
    (n + 6) eps W, and points within _COINCIDENT of q err by w_j _COINCIDENT more, far less where the points
    spread over _TINY; the plane's own products and sums), which is below f(p) (convexity); and p's computed
    total is at least (1 - (n + 4) eps) f(p). With f(q) at most ``fmax``, |dx| + |dy| at most the points'
    width plus height, and a plane at most fmax + W (width + height), the two errors together are at most
    (2 n + 14) eps (fmax + span): the slack, 4 (n + 16) eps (fmax + span), covers them twice over."""
    n = len(xy)
    xs, ys = _columns(xy)
    buf, bx, by, bs = np.empty(_BLOCK), np.empty(_BLOCK), np.empty(_BLOCK), np.empty(_BLOCK)
    wtot, cx, cy = 0.0, 0.0, 0.0
    lo_x, hi_x, lo_y, hi_y = np.inf, -np.inf, np.inf, -np.inf
    for j in range(n):
        wtot += w[j]
        cx += w[j] * xs[j]
        cy += w[j] * ys[j]
        lo_x, hi_x = min(lo_x, xs[j]), max(hi_x, xs[j])
        lo_y, hi_y = min(lo_y, ys[j]), max(hi_y, ys[j])
    width = (hi_x - lo_x) + (hi_y - lo_y)
    span = wtot * width
    # A NaN or an infinity (the sums carry it; min and max skip a NaN), squared distances beyond the floats' range,
    # or an extent where they underflow: the projections' bounds decide.
    if not (abs(cx) < np.inf and abs(cy) < np.inf and span < np.inf and wtot > 0.0 and width * width < np.inf
            and (width >= _TINY or width == 0.0)):
        return np.int64(-1), np.int64(0)
    if width == 0.0:  # one point, or copies of one: every total is 0, and the first point is the answer
        return np.int64(0), np.int64(0)
    cx, cy = cx / wtot, cy / wtot
    for _ in range(_WEISZFELD):
        cx, cy = _weiszfeld(xs, ys, w, cx, cy, bx, by, bs)
    # The points not yet ruled out nor evaluated, their bounds and squared distances to c: the first _ANCHORS
    # evaluated are the nearest c, then the least bound, each adding its plane to every bound.
    rows, b, near = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n)
    for j in range(n):
        rows[j], b[j], near[j] = j, -np.inf, (xs[j] - cx) ** 2 + (ys[j] - cy) ** 2
    limit = max(cuts, min(_ANCHORS, n))
    rows_f, f_of = np.empty(limit, dtype=np.int64), np.empty(limit)  # the points evaluated and their totals
    m, ne = n, 0
    cap, fmax, slack = np.inf, 0.0, 0.0
    while m > 0:
        best = 0
        if ne < _ANCHORS:
            for q in range(1, m):
                if near[q] < near[best]:
                    best = q
        else:
            for q in range(1, m):
                if b[q] < b[best]:
                    best = q
            if b[best] - slack > cap:
                break
        if ne == limit:
            return np.int64(-1), ne
        j = rows[best]
        f, gx, gy = _total_grad(xs, ys, w, j, buf, bx, by)
        if not f < np.inf:  # a total beyond the floats' range (weights beyond it): the projections' bounds decide
            return np.int64(-1), ne + 1
        rows_f[ne], f_of[ne] = j, f
        ne += 1
        cap, fmax = min(cap, f * (1.0 + _TIE)), max(fmax, f)
        slack = 4.0 * (n + 16) * _EPS * (fmax + span)
        k = 0
        for q in range(m):  # the new plane: the points it rules out leave (each written, kept by k: no branch)
            r = rows[q]
            bq = max(b[q], f + gx * (xs[r] - xs[j]) + gy * (ys[r] - ys[j]))
            rows[k], b[k], near[k] = r, bq, near[q]
            k += (q != best) & (bq - slack <= cap)
        m = k
    least = np.inf
    for q in range(ne):
        least = min(least, f_of[q])
    i = np.int64(n)
    for q in range(ne):  # D22: the smallest index within _TIE of the least
        if f_of[q] <= least * (1.0 + _TIE) and rows_f[q] < i:
            i = rows_f[q]
    if i == n:
        return np.int64(-1), ne
    return i, ne


def median_particle(xy, counts=None, n_directions: int | None = None, brute_below: int = BRUTE_BELOW,
                    cuts: int = CUTS) -> int:
    """Index of the point with the smallest total (count-weighted) distance to all points, exact.

    Branch and bound on the total ``f(p) = sum_j w_j |p - p_j|``, two ways.

    First by its tangent planes (:func:`_bound_tangent`): ``f`` is convex,
    so ``f(p) >= f(q) + grad f(q) . (p - q)`` for every p and q, the
    gradient's terms at ``p_j = q`` left out (a subgradient). Two Weiszfeld
    steps from the weighted mean come near the minimum of ``f``; the first
    points evaluated are the four nearest that point, then the point of least
    bound, each its total and plane in one pass, each plane raising every
    bound and ruling out the points it lifts above the least total found,
    until none is left. Near the
    minimum ``f`` grows as the square of the distance and a plane only
    linearly, so planes at a few points close to it rule out all points
    farther away: the filter's clouds take 4 to 22 totals whatever their
    size, O(M) each, around one mode or several. Where the search would take
    more than ``cuts`` totals (at least the four first points'; 0: no planes),
    as where every point ties, the projections' bounds take over (the step
    kernel's :func:`median_in_kernel` then returns -1, for its caller to call
    this).

    Then, from K projections: with unit vectors ``u_k`` at angles
    ``k pi / K``, ``sum_k |u_k . v| <= c_max |v|`` for every vector ``v``
    (``c_max`` from :func:`_direction_bounds`), so

        f(i) >= (1 / c_max) sum_k sum_j w_j |u_k . p_i - u_k . p_j|,

    and each inner sum, a 1-D total distance, is bounded below for all
    points at once by binning the projections: a point's distances to the
    points in other bins are exact through the bins' prefix sums of weight
    and weighted projection (every point of a bin to the left projects below
    it), and those in its own bin, at most a bin's width away, count as 0.
    With a bin for every four points (_PER_BIN) a bin holds a few points
    even where the particles crowd, a bin's width is a small fraction of a
    point's typical distance, so the bound loses next to nothing to them,
    and no sort is needed; fewer bins than points keep their tables in cache
    at 100 000 particles. Where more than _CROWD points share a bin (a far mode or
    an outlier stretches a projection's range), the projections are sorted
    instead, and each 1-D total is exact but for rounding (the sort of
    integer keys that carry each point's index: values within a few hundred
    ulp may swap, and a slack in the bound covers it). The bound is within a factor ``1 / cos(pi / 2K)`` of f
    (2 % for K = 8, 0.5 % for K = 16, 0.12 % for K = 32). The points it
    cannot rule out are those whose total is within that factor of the
    least, a share of the M points that falls as 1 / K^2, so the best K
    grows as M^(1/3): by default K = 6 below 1000 points, 8 below 3000, 16
    below 30 000 and 32 from there (_KS, _K_BELOW).
    Branch and bound: the point of the least bound is evaluated first, then
    every point in index order whose bound is not above the least total
    found so far; every minimiser's bound is at most the minimum, so all of
    them are reached, and ties go to the smallest index (totals within a
    relative 1e-12 are ties: collinear particles tie exactly, and rounding
    would otherwise choose among them). Cost: O(K M) for the bounds plus
    O(S M) for the S points evaluated (a few per cent of M), memory O(M),
    instead of O(M^2) for both. Up to ``brute_below`` points, every total
    is computed (the same answer, sooner).

    The answer does not depend on the bounds, only on the totals: both
    searches evaluate every point whose bound is not above (1 + 1e-12) times
    the least total found so far, so every point tied with the least is
    evaluated, and the smallest index among them wins. The bounds' rounding
    is reasoned on for points spread over at least 1e-100 (the planes
    decline below it): where squared distances underflow no bound is
    rigorous, and the answer is a point of the set, perhaps not the least.
    """
    return _median_particle(xy, counts, n_directions, brute_below, cuts)[0]


def _median_particle(xy, counts, n_directions, brute_below=None, cuts=CUTS):
    """median_particle, and the number of points whose total distance was computed exactly."""
    xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    if n == 0:
        raise ValueError("no points")
    w = np.ones(n) if counts is None else np.ascontiguousarray(counts, dtype=np.float64).reshape(-1)
    if n_directions is None:
        n_directions = _KS[sum(n >= b for b in _K_BELOW)]
    if n_directions not in _DIRS:
        _DIRS[n_directions] = _direction_bounds(n_directions)
    if n <= (BRUTE_BELOW if brute_below is None else brute_below):
        return int(_least_total(xy, w)), n
    n_planes = 0
    if cuts > 0:
        i, n_planes = _bound_tangent(xy, w, np.int64(cuts))
        if i >= 0:
            return int(i), int(n_planes)
    u, c_max = _DIRS[n_directions]
    i, n_exact = _bound_binned(xy, w, u, c_max)
    if i < 0:
        # Each projection's order, by sorting keys: the projection's bits, made to sort as integers, with the
        # point's index in place of the lowest ones (numpy sorts integers three times faster than it
        # argsorts floats). The bounds take each projection as its key holds it, within 2^b ulp (b index
        # bits): the slack covers that.
        b = max(int(n - 1).bit_length(), 1)
        keys = np.empty((len(u), n), dtype=np.uint64)
        _project(xy, u, np.uint64(b), keys)
        keys.sort(axis=1)
        i, n_exact = _bound_sorted(xy, w, keys, np.uint64((1 << b) - 1), 2.0 ** (b - 52), c_max)
    return int(i), int(n_planes + n_exact)


@jit(inline=True)
def median_in_kernel(xy, w, brute_below):
    """median_particle for a kernel's caller, by the tangent planes; -1 where median_particle would compute every
    total (up to ``brute_below`` points) or the planes give way, for the caller to call it: neither is common
    (the planes gave way in none of the sets of docs/benchmarks.md's "The median particle by tangent
    planes"), and compiling the projections' bounds into every caller costs more than the call."""
    n = len(xy)
    if n == 1:
        return 0
    if n <= brute_below:
        return -1
    i, _ = _bound_tangent(xy, w, np.int64(CUTS))
    return i


@jit
def _columns(xy):
    """The x and the y of the points, each contiguous (the exact totals' loads)."""
    n = len(xy)
    xs, ys = np.empty(n), np.empty(n)
    for j in range(n):
        xs[j], ys[j] = xy[j, 0], xy[j, 1]
    return xs, ys


@jit
def _least_total(xy, w):
    """The argmin of every point's exact total, ties as in _search."""
    n = len(xy)
    xs, ys = _columns(xy)
    buf = np.empty(_BLOCK)
    f = np.empty(n)
    for i in range(n):
        f[i] = _total(xs, ys, w, i, buf)
    return _first_least(f, np.arange(n), n)


@jit
def _first_least(f, rows, m):
    """D22: of the first ``m`` totals ``f`` of points ``rows`` (in increasing order), the first within _TIE of
    the least. Collinear particles (along a pipe) tie exactly where the weight splits evenly, and which of
    them rounding makes smallest depends on the order of summation."""
    least = np.inf
    for q in range(m):
        least = min(least, f[q])
    for q in range(m):
        if f[q] <= least * (1.0 + _TIE):
            return rows[q]
    return rows[0]  # all NaN


@jit
def _bound_binned(xy, w, u, c_max):
    """The bounds by bins of the projections and the search (:func:`_search`); (-1, -1) where more than
    _CROWD points share a bin (a far mode or an outlier stretches the projections' range), which the bins
    would not resolve: :func:`_bound_sorted` then."""
    n = len(xy)
    K = len(u)
    g = np.zeros(n)  # sum over the K directions of the lower bounds of the 1-D total distances
    s = np.empty(n)
    bins = np.empty(n, dtype=np.int64)
    B = max(n // _PER_BIN, 1)  # bins per direction
    wb, sb = np.empty(B), np.empty(B)  # each bin's weight and weighted projection
    cb = np.empty(B, dtype=np.int64)  # each bin's number of points
    wl, sl = np.empty(B), np.empty(B)  # the same of the bins to the left
    wtot = 0.0
    for j in range(n):
        wtot += w[j]
    x0, y0 = xy[0, 0], xy[0, 1]
    big = 0.0
    for k in range(K):
        # The projections, from the first point: small magnitudes, so the prefix sums lose nothing to
        # cancellation.
        lo, hi = np.inf, -np.inf
        ux, uy = u[k, 0], u[k, 1]
        for j in range(n):
            v = ux * (xy[j, 0] - x0) + uy * (xy[j, 1] - y0)
            s[j] = v
            lo, hi = min(lo, v), max(hi, v)
        big = max(big, max(abs(lo), abs(hi)))
        scale = B / (hi - lo) if hi > lo else 0.0
        for b in range(B):
            wb[b], sb[b], cb[b] = 0.0, 0.0, 0
        for j in range(n):
            # Monotone in s[j], so a lower bin holds only lower projections; a NaN's bin is 0.
            b = np.int64((s[j] - lo) * scale)
            b = min(b, B - 1) if b >= 0 else 0
            bins[j] = b
            wb[b] += w[j]
            sb[b] += w[j] * s[j]
            cb[b] += 1
        crowd = 0
        cw, cs = 0.0, 0.0
        for b in range(B):
            crowd = max(crowd, cb[b])
            wl[b], sl[b] = cw, cs
            cw += wb[b]
            cs += sb[b]
        if crowd > _CROWD:
            return -1, -1
        for j in range(n):
            # The exact 1-D distances to the points of the other bins, s_j W_left - S_left + S_right - s_j W_right,
            # with the right's sums the totals (cw, cs) less the left's and the bin's.
            b = bins[j]
            g[j] += s[j] * (2.0 * wl[b] + wb[b] - cw) - 2.0 * sl[b] - sb[b] + cs
    # Slack for rounding. Every term above is at most 3 W max|s|, and the sums of n terms carry at most n ulp
    # of that each (the projections' own rounding, a few ulp of max|s| each, moves a total by less).
    slack = (4.0 * n + 8.0) * 2.220446049250313e-16 * 3.0 * wtot * big * K
    return _search(xy, w, g, c_max, slack)


@jit
def _project(xy, u, b, keys):
    """Keys that sort as the projections on the directions ``u`` (from the first point: small magnitudes, so
    the prefix sums lose nothing to cancellation): each float's bits made to sort as an integer, the low
    ``b`` bits replaced by the point's index (:func:`_key_value` reads the projection back)."""
    sign = np.uint64(1) << np.uint64(63)
    low = (np.uint64(1) << b) - np.uint64(1)
    x0, y0 = xy[0, 0], xy[0, 1]
    for k in range(len(u)):
        for j in range(len(xy)):
            s = u[k, 0] * (xy[j, 0] - x0) + u[k, 1] * (xy[j, 1] - y0)
            v = np.float64(s).view(np.uint64)
            v = ~v if v & sign else v | sign  # negative floats in reverse, below the positive ones
            keys[k, j] = (v & ~low) | np.uint64(j)


@jit(inline=True)
def _key_value(key, low):
    """The projection a key holds, its low bits (the index) read as zeros (a positive value) or ones (a
    negative one): within 2^b ulp of the value projected, and in the keys' order."""
    sign = np.uint64(1) << np.uint64(63)
    v = key & ~low
    # _project's mapping undone without a branch: the sign bit flipped (set: a positive value), or every bit
    return np.uint64(v ^ (((v >> np.uint64(63)) - np.uint64(1)) | sign)).view(np.float64)


@jit
def _bound_sorted(xy, w, keys, low, disorder, c_max):
    """The bounds by the sorted projections' keys (:func:`_project`), exact but for rounding and the keys'
    low bits, and the search (:func:`_search`)."""
    n = len(xy)
    K = len(keys)
    g = np.zeros(n)  # sum over the K directions of the 1-D total distances
    o = np.empty(n, dtype=np.int64)
    sv = np.empty(n)  # the projections in sorted order, and their weights
    sw = np.empty(n)
    wtot = 0.0
    for j in range(n):
        wtot += w[j]
    big = 0.0
    for k in range(K):
        stot = 0.0
        for r in range(n):
            j = np.int64(keys[k, r] & low)
            s = _key_value(keys[k, r], low)
            o[r], sv[r], sw[r] = j, s, w[j]
            stot += sw[r] * s
            big = max(big, abs(s))
        cw, cs = 0.0, 0.0  # prefix weights and weighted projections
        for r in range(n):
            cw += sw[r]
            cs += sw[r] * sv[r]
            # 1-D total distance at sorted position r: s_r W_<=r - S_<=r + (S_total - S_<=r) - s_r (W_total - W_<=r).
            g[o[r]] += sv[r] * (2.0 * cw - wtot) - 2.0 * cs + stot
    # Slack for rounding and the keys' values. Every term above is at most 3 W max|s|, and the sums of n terms
    # carry at most n ulp of that each. A key's value is within ``disorder`` |s| of the projection (twice
    # that for the largest read back), which moves each 1-D total by at most 2 W disorder max|s|.
    slack = ((4.0 * n + 8.0) * 2.220446049250313e-16 * 3.0 + 4.0 * disorder) * wtot * big * K
    return _search(xy, w, g, c_max, slack)


@jit(inline=True)
def _search(xy, w, g, c_max, slack):
    """Branch and bound on the bounds ``g / c_max - slack``: the point of the least bound first, then every
    point in index order whose bound is not above the least total found so far (times 1 + _TIE). Returns
    (the median particle, the number of exact totals)."""
    n = len(xy)
    # np.int64, not literal 0s: numba would compile _total and _first_least for Literal[int](0) as well
    first = np.int64(0)
    for i in range(n):
        if g[i] < g[first]:
            first = i
    xs, ys = _columns(xy)
    buf = np.empty(_BLOCK)
    # A point whose bound is above (1 + _TIE) times a total found is neither the least nor tied with it.
    cap = _total(xs, ys, w, first, buf) * (1.0 + _TIE)
    rows = np.empty(n, dtype=np.int64)
    f = np.empty(n)
    m = np.int64(0)
    for i in range(n):
        if g[i] / c_max - slack > cap:
            continue
        rows[m] = i
        f[m] = _total(xs, ys, w, i, buf)
        cap = min(cap, f[m] * (1.0 + _TIE))
        m += 1
    if m == 0:  # every bound above the first point's own total (rounding beyond the slack, as under underflow): it
        return first, m
    return _first_least(f, rows, m), m
