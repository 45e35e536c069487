r"""The median particle of the continuous filter's estimate (paper III-4), exact.

``argmin_i sum_j w_j |p_i - p_j|`` without the M x M matrix: lower bounds for
every point from K projections (a sort and prefix sums each), exact totals
only for the few points whose bound does not rule them out.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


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


def total_distance(xy, w, rows, block_entries: int = 1 << 17) -> np.ndarray:
    """sum_j w_j |xy[i] - xy[j]| for i in rows, in blocks of rows of about block_entries distances.

    Memory O(block_entries); blocks that fit in cache are also the fastest.
    """
    out = np.empty(len(rows))
    block = min(max(block_entries // max(len(xy), 1), 1), 1024)
    for s in range(0, len(rows), block):
        r = rows[s : s + block]
        out[s : s + block] = cdist(xy[r], xy) @ w
    return out


def median_particle(xy, counts=None, n_directions: int | None = None, brute_below: int = 256) -> int:
    """Index of the point with the smallest total (count-weighted) distance to all points, exact.

    The total ``f(i) = sum_j w_j |p_i - p_j|`` is bounded below for every
    point at once from K projections: with unit vectors ``u_k`` at angles
    ``k pi / K``, ``sum_k |u_k . v| <= c_max |v|`` for every vector ``v``
    (``c_max`` from :func:`_direction_bounds`), so

        f(i) >= (1 / c_max) sum_k sum_j w_j |u_k . p_i - u_k . p_j|,

    and each inner sum is a 1-D total distance, computed for all points by
    one sort and prefix sums. The bound is within a factor
    ``1 / cos(pi / 2K)`` of f (2 % for K = 8, 0.5 % for K = 16; by default
    K = 8 below 3000 points and 16 from there, where fewer survivors repay
    the extra sorts). The exact f of the point
    with the smallest bound is an upper bound of the minimum; every point
    whose lower bound is above it is discarded, and f is computed exactly
    (blocked distances) for the few that remain, the argmin among which is
    the answer. Cost: O(K M log M) for the bounds plus O(S M) for the S
    survivors (a few per cent of M), memory O(K M + block M), instead of
    O(M^2) for both. Ties are broken by the smallest index among survivors.
    """
    return _median_particle(xy, counts, n_directions, brute_below)[0]


def _median_particle(xy, counts, n_directions, brute_below):
    """median_particle, and the number of points whose total distance was computed exactly."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = len(xy)
    if n == 0:
        raise ValueError("no points")
    w = np.ones(n) if counts is None else np.asarray(counts, dtype=np.float64).reshape(-1)
    xy = xy - xy[0]  # small magnitudes: the prefix sums below lose nothing to cancellation
    if n <= brute_below:
        return int(np.argmin(total_distance(xy, w, np.arange(n)))), n
    if n_directions is None:
        n_directions = 8 if n < 3000 else 16
    if n_directions not in _DIRS:
        _DIRS[n_directions] = _direction_bounds(n_directions)
    u, c_max = _DIRS[n_directions]
    s = u @ xy.T  # (K, n) projections, one row per direction (contiguous sorts)
    order = np.argsort(s, axis=1)
    flat = (order + (np.arange(n_directions) * n)[:, None]).ravel()
    ss = np.take(s.ravel(), flat).reshape(n_directions, n)
    ws = w[order]
    cw = np.cumsum(ws, axis=1)  # prefix weights
    cs = np.cumsum(ws * ss, axis=1)  # prefix weighted projections
    # 1-D total distance at sorted position r: s_r (W_<=r) - S_<=r + (S_total - S_<=r) - s_r (W_total - W_<=r).
    f_sorted = ss * (2.0 * cw - cw[:, -1:]) - 2.0 * cs + cs[:, -1:]
    g = np.bincount(order.ravel(), weights=f_sorted.ravel(), minlength=n)  # sum over the K directions
    # Rounding: the prefix sums carry an absolute error far below this slack.
    # |S_<=r| <= W max|s|, so every term above is at most 3 W max|s| in magnitude.
    scale = 3.0 * float(cw[0, -1]) * float(max(-ss[:, 0].min(), ss[:, -1].max())) * n_directions
    lower = g / c_max - 1e-12 * scale
    first = int(np.argmin(g))
    best = total_distance(xy, w, np.array([first]))[0]
    rows = np.flatnonzero(lower <= best)
    f = total_distance(xy, w, rows)
    return int(rows[np.argmin(f)]), len(rows)
