"""The continuous filter's step as compiled loops (:mod:`pipeloc_cli.jit`): eq. 14's move with the bend
mid-step, eq. 7's distances and eq. 16's weights in one call, eq. 17's multinomial draws with the
gather of the survivors and their runs of copies, the estimate's spread, and all of it with the estimate in one call
without drift (:func:`_step_estimate`).

:mod:`.continuous` calls these; its module docstring says what each equation is. The distances are the
candidate grid's own kernel (:func:`pipeloc_cli.network.candidates._nearest`), the ancestors multinomial
resampling's (:func:`pipeloc_cli.filters.resampling._multinomial_runs`): one implementation of each.
"""

from __future__ import annotations

import math

import numpy as np

from ..draws import fill_normal, fill_uniform
from ..elementary import exp_shifted, reduced, sincos
from ..exact import pairwise_sum, select_pair_counted
from ..jit import jit, part
from ..network.candidates import _nearest, _on_link, unpack_grid
from ..network.model import TWO_PI
from .median import median_in_kernel
from .resampling import _multinomial_runs

# Below this log-likelihood exp() underflows to zero in double precision.
LOG_TINY = float(np.log(np.finfo(np.float64).tiny))


@jit
def _move(u, scale, dx, cos_half_bend, half_bend, heading_change, omega, sd_omega, xy, theta, theta_out):
    """Eq. 13-14 with the bend mid-step (module docstring): the move ``dx + scale u`` along the heading
    half-way through the bend, then the heading ``theta + bend + turn + sd_omega omega`` wrapped to
    [-pi, pi] (``theta - 2 pi rint(theta / 2 pi)``, cheaper than a modulo). The heading's sine and cosine
    are :func:`~pipeloc_cli.elementary.sincos` (vectorised, the same bits on every host; D26), libm's for a cloud
    whose headings it does not reduce (a bend of more than half a million radians, a NaN)."""
    m = len(u)
    cos_sin = np.empty(2 * m)  # in a loop of their own: the move's loop, with xy's rows, is not vectorised
    c, s = cos_sin[:m], cos_sin[m:]
    if reduced(theta, half_bend):
        for i in range(m):
            s[i], c[i] = sincos(theta[i] + half_bend)
    else:
        for i in range(m):
            heading = theta[i] + half_bend
            c[i], s[i] = math.cos(heading), math.sin(heading)
    for i in range(m):
        advance = (dx + u[i] * scale) * cos_half_bend
        xy[i, 0] += advance * c[i]
        xy[i, 1] += advance * s[i]
    for i in range(m):
        t = theta[i] + heading_change
        t += sd_omega * omega[i]
        theta_out[i] = t - TWO_PI * np.rint(t * (1.0 / TWO_PI))


@jit(inline=True)
def _move_weigh(normals, scale, dx, cos_half_bend, half_bend, heading_change, sd_omega, xy, theta, theta_out,
                frame, nx, ny, cellmap, ptr, cand, direct, seg, elem, t, d2, cell, sigma, logw, w):
    """predict() and the weighting of :meth:`ContinuousFilter._eq16` in one call: ``normals`` as predict()
    draws them (psi, then omega; the caller draws them, :func:`pipeloc_cli.draws.fill_normal`), :func:`_move`,
    the squared distances (``_nearest`` on the grid ``frame ... seg``) and :func:`_eq16`. Returns (top, sum,
    0), or (0, 0, the number of particles off the grid), their ``d2`` -1 and eq. 16 not yet taken."""
    m = len(theta)
    _move(normals[:m], scale, dx, cos_half_bend, half_bend, heading_change, normals[m:], sd_omega, xy, theta,
          theta_out)
    n_off = _nearest(xy, frame, nx, ny, cellmap, ptr, cand, direct, seg, elem, t, d2, cell)
    if n_off:
        return 0.0, 0.0, n_off
    top, total = _eq16(d2, sigma, logw, w)
    return top, total, 0


@jit
def _eq16(d2, sigma, logw, w):
    """Eq. 16 on the log scale, ``logw = -zeta^2 / sigma^2`` (sigma = 0: 0 on the element, -inf off it), and
    ``w = exp(logw - top)``; returns ``top`` (NaN if a log-weight is NaN) and the sum of ``w`` (numpy's
    pairwise order), 0 when no particle is possible."""
    n = len(d2)
    scale = -1.0 / (sigma * sigma) if sigma > 0 else 0.0
    top = -np.inf
    for i in range(n):
        if sigma > 0:
            v = d2[i] * scale
        else:
            v = 0.0 if d2[i] == 0.0 else -np.inf
        logw[i] = v
        if v > top or v != v:
            top = v
    if not top > -np.inf:  # every particle impossible, or a NaN
        return top, 0.0
    exp_shifted(logw, top, w)  # fdlibm's exp, vectorised: the same bits on every host (D26)
    return top, pairwise_sum(w)


@jit
def _gather_runs(u, W, xy, theta, b, count, su, a, xy_out, theta_out, b_out, first, counts, parent, distinct):
    """Eq. 17 by the uniforms ``u`` (multinomial's, :func:`~pipeloc_cli.filters.resampling._multinomial_runs`:
    the ancestors into ``a``, the runs of copies into ``first``, ``counts`` and ``parent``, with its scratch
    ``count`` and ``su``), the survivors' rows gathered (``b`` too unless ``b_out`` is empty), and each run's
    particle into ``distinct``. Returns the number of runs."""
    k = _multinomial_runs(u, W, count, su, a, first, counts, parent)
    with_b = len(b_out) > 0
    for i in range(len(a)):
        j = a[i]
        xy_out[i, 0], xy_out[i, 1], theta_out[i] = xy[j, 0], xy[j, 1], theta[j]
        if with_b:
            b_out[i] = b[j]
    for r in range(k):
        j = parent[r]
        distinct[r, 0], distinct[r, 1] = xy[j, 0], xy[j, 1]
    return k


@jit
def _runs(a, first, counts):
    """The runs of equal values of ``a``: the first index and length of each; -1 if ``a`` is not sorted."""
    n = 0
    for i in range(len(a)):
        if i > 0 and a[i] < a[i - 1]:
            return -1
        if i == 0 or a[i] != a[i - 1]:
            first[n] = i
            counts[n] = 0.0
            n += 1
        counts[n - 1] += 1.0
    return n


def scratch_views(floats, ints, m):
    """The step's scratch for ``m`` particles (:func:`_step_estimate`'s), views of one array of ``10 m + 3`` floats
    and one of ``5 m + 2`` ints: (the normals of predict(), 2 m; the moved particles' t along their element, their
    squared distances and headings; the uniforms of eq. 17, and their buckets' sums, m + 3; the runs' counts;
    the distinct particles, (m, 2)), then (the nearest element and the cell of each particle; the buckets'
    counts, m + 2; the runs' first copy and ancestor). Python takes the same views (:mod:`.continuous`)."""
    f, i = floats, ints
    return ((f[: 2 * m], f[2 * m : 3 * m], f[3 * m : 4 * m], f[4 * m : 5 * m], f[5 * m : 6 * m], f[6 * m : 7 * m + 3],
             f[7 * m + 3 : 8 * m + 3], f[8 * m + 3 : 10 * m + 3].reshape((m, 2))),
            (i[:m], i[m : 2 * m], i[2 * m : 3 * m + 2], i[3 * m + 2 : 4 * m + 2], i[4 * m + 2 : 5 * m + 2]))


_scratch_views = jit(scratch_views, inline=True)


@jit
def _step_estimate(gen, scale, dx, cos_half_bend, half_bend, heading_change, sd_omega, xy, theta, grid_f, grid_i,
                   cand, sigma, scratch_f, scratch_i, logw, w, a, xy_out, theta_next, est_f, est_i, lcand, radius):
    """A step without drift in one call: predict()'s normals drawn into the scratch (:func:`scratch_views`), then
    :func:`_move_weigh` on the measured element's grid (``grid_f``, ``grid_i``, ``cand``:
    :meth:`~pipeloc_cli.network.candidates.CandidateGrid.packed_with`); the weights normalised (uniform where none is
    above :data:`LOG_TINY`: the collapse); multinomial resampling's uniforms (``rng.random(n)``) and
    :func:`_gather_runs` into ``xy_out``, ``theta_next``; then section III-4's estimate of the resampled
    particles: the median particle of the distinct ones with their copy counts
    (:func:`~pipeloc_cli.filters.median.median_in_kernel`, every total computed below the ints' table 3 of
    ``est_i``), its spread and the particles within ``radius`` of it (:func:`_spread_near`), and its nearest point
    of the links (the link grid packed with its ``link_table`` as the floats' table 2, ``est_f``, ``est_i``,
    ``lcand``; :func:`~pipeloc_cli.network.candidates._on_link`). Its arguments are few, and packed: numba
    unboxes each array argument at every call, 0.06-0.13 microseconds each (``benchmarks/bench_dispatch.py``).

    Returns (top, sum, particles off the grid, runs, the median particle's index in ``xy_out``, spread, near,
    link, x along it, the heading there). Where particles are off the grid, it returns right after the move
    and distances, as _move_weigh, with index -1; the index is -1 too where the median particle is the
    caller's to find (median_in_kernel), and the link -1 where the median particle is off the link grid."""
    m = len(theta)
    (normals, t, d2, theta_out, u, su, counts, distinct), (elem, cell, count, first, parent) = _scratch_views(
        scratch_f, scratch_i, m)
    fill_normal(gen, normals)  # predict()'s: rng.standard_normal((2, m))
    frame, nx, ny, cellmap, ptr, direct, seg = unpack_grid(grid_f, grid_i)
    top, total, n_off = _move_weigh(normals, scale, dx, cos_half_bend, half_bend, heading_change, sd_omega, xy,
                                    theta, theta_out, frame, nx, ny, cellmap, ptr, cand, direct, seg, elem, t, d2,
                                    cell, sigma, logw, w)
    if n_off:
        return top, total, n_off, 0, -1, 0.0, 0, -1, 0.0, 0.0
    n = len(w)
    if not top >= LOG_TINY:  # also NaN and -inf: ContinuousFilter._normalise
        for q in range(n):
            w[q] = 1.0 / n
    else:
        for q in range(n):
            w[q] = w[q] / total
    fill_uniform(gen, u)
    none = theta_next[:0]  # no drift to gather; 1-D 'C' as the Python caller's, so _gather_runs compiles once
    k = _gather_runs(u, w, xy, theta_out, none, count, su, a, xy_out, theta_next, none, first, counts, parent,
                     distinct)
    i = median_in_kernel(distinct[:k], counts[:k], part(est_i, 3)[0])
    if i < 0:
        return top, total, 0, k, -1, 0.0, 0, -1, 0.0, 0.0
    j = first[i]
    spread, near = _spread_near(distinct[:k], counts[:k], i, radius)
    lframe, lnx, lny, lcellmap, lptr, ldirect, lseg = unpack_grid(est_f, est_i)
    if _nearest(xy_out[j : j + 1], lframe, lnx, lny, lcellmap, lptr, lcand, ldirect, lseg, elem[:1], t[:1], d2[:1],
                cell[:1]):
        return top, total, 0, k, j, spread, near, -1, 0.0, 0.0
    link_table = part(est_f, 2)
    link, x, heading = _on_link(link_table.reshape((len(link_table) // 6, 6)), elem[0], t[0])
    return top, total, 0, k, j, spread, near, link, x, heading


@jit
def _spread_near(xy, copies, k, radius):
    """The median distance of the particles to the distinct particle ``xy[k]`` (numpy.median: the mean of the
    middle two of an even count), and how many are within ``radius`` of it, the particles the distinct ones
    ``xy`` each taken ``copies`` times (:func:`~pipeloc_cli.exact.select_pair_counted`): each distance computed once.
    ``sqrt(dx^2 + dy^2)``: a quarter of the cost of libm's hypot, which it matches within an ulp."""
    n = len(xy)
    dist = np.empty(n)
    near = 0.0
    top = 0.0
    nan = False
    total = 0.0
    x, y = xy[k, 0], xy[k, 1]
    for i in range(n):
        dx, dy = xy[i, 0] - x, xy[i, 1] - y
        dist[i] = math.sqrt(dx * dx + dy * dy)
    for i in range(n):
        d = dist[i]
        near += copies[i] if d <= radius else 0.0
        top = max(top, d)
        nan = nan or d != d
        total += copies[i]
    if nan:
        top = np.nan
    m = np.int64(total)
    half = m // 2
    below, mid = select_pair_counted(dist, copies, half, top)
    if m % 2:
        return mid, np.int64(near)
    return 0.5 * (below + mid), np.int64(near)
