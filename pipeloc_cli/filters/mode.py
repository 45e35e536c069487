"""The mode of a belief on the network (D13): the estimate of the hybrid and grid filters.

The belief is a weighted set of hybrid poses (particles with unit weights, or
grid cells with their posterior mass). They are counted in cells: each node
is a cell, each link is cut into cells of about ``cell_length`` metres. A
cell's score is its weight plus half its neighbours' in the same link; the
best cell wins (ties: the lowest cell), and the estimate is the weighted mean
distance along the link of the poses in it and its neighbours, in the
direction most of the weight shares. Far-apart modes are never averaged.
Every per-step table spans the cells the belief occupies, not the map
(:mod:`.groups`).
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from ..exact import pairwise_sum, select_pair, stable_order, weighted_median
from ..jit import jit, pack, part
from ..network.model import HybridMap, pose_on
from .groups import _DENSE_FACTOR, _DENSE_MIN

_NO_WEIGHTS = np.empty(0)
_FEW = 64  # distinct cells counted by insertion into a sorted list, before a sort takes over


class ModeCells:
    """The cells of the mode estimate on one map (built once per map and cell length)."""

    def __init__(self, hmap: HybridMap, cell_length: float = 10.0):
        self.map = hmap
        L = hmap.link_length
        n_cells = np.maximum(1, np.ceil(L / cell_length).astype(np.int64))
        self.off = np.concatenate([[0], np.cumsum(n_cells)])
        self.h = np.where(L > 0, L / n_cells, 1.0)
        self.inv_h = 1.0 / self.h
        self.n_link_cells = int(self.off[-1])
        self.link = np.repeat(np.arange(hmap.n_links), n_cells)
        self.last = self.off[1:] - 1
        self.has_next = np.zeros(self.n_link_cells + hmap.n_nodes, dtype=bool)  # cell c+1 is in the same link
        self.has_next[: self.n_link_cells] = True
        self.has_next[self.last] = False
        # Cell centres in global coordinates (nodes after the link cells), for spreads.
        ci = np.arange(self.n_link_cells) - self.off[self.link]
        cxy, _ = hmap.point_on_link(self.link, (ci + 0.5) * self.h[self.link])
        cell_xy = np.concatenate([cxy.reshape(-1, 2), hmap.node_xy])
        self.cx, self.cy = cell_xy[:, 0].copy(), cell_xy[:, 1].copy()
        self._maxdeg = int(hmap.degree.max()) if hmap.n_nodes else 0

    def cells(self, is_node, idx, x, any_node: bool = True) -> np.ndarray:
        """The cell of each pose: its link cell, or ``n_link_cells + node`` at a node."""
        out = np.empty(len(idx), dtype=np.int64)
        _cells(is_node, idx, x, bool(any_node), self.off, self.inv_h, self.last, self.n_link_cells, out)
        return out

    def pose_mode(self, is_node, idx, x, d, weights, any_node: bool) -> tuple:
        """mode(cells(is_node, idx, x, any_node), x, d, weights): the estimate's definition, for checking it
        (the filters' estimates are :class:`PoseSpread`'s, whose kernels each compile the mode in)."""
        return self.mode(self.cells(is_node, idx, x, any_node), x, d, weights)

    def mode(self, cell, x, d, weights=None) -> tuple:
        """(is_node, index, x, d) of the mode of poses in ``cell`` with distances ``x``, directions ``d``."""
        return cell_mode(cell, x, d, weights, self.has_next, self.link, self.off, self.last, self.n_link_cells,
                         self._maxdeg)


def cell_mode(cell, x, d, weights, has_next, cell_link, off, last, n_link_cells: int, max_degree: int) -> tuple:
    """ModeCells.mode on explicit tables: ``cell_link``, ``off``, ``last`` per cell id / link, ``has_next``
    per cell id (cell id + 1 is in the same link), node cells from ``n_link_cells``, directions in
    [-max_degree, max_degree]."""
    w = _NO_WEIGHTS if weights is None else np.asarray(weights, dtype=np.float64)
    return _mode(cell, x, d, w, weights is not None, has_next, cell_link, off, last, n_link_cells, max_degree)


@jit(inline=True)
def link_cell(l, x, off, inv_h, last):
    """The cell of distance ``x`` along link ``l``: its offset in the link, truncated (the last cell holds the end)."""
    return min(off[l] + np.int64(x * inv_h[l]), last[l])


@jit
def _cells(is_node, idx, x, any_node, off, inv_h, last, n_link_cells, out):
    for i in range(len(idx)):
        if any_node and is_node[i]:
            out[i] = n_link_cells + idx[i]
        else:
            out[i] = link_cell(idx[i], x[i], off, inv_h, last)


@jit(inline=True)
def _spread(is_node, idx, x, any_node, off, inv_h, last, n_link_cells, cx, cy, ex, ey, radius):
    n = len(idx)
    cell = np.empty(n, dtype=np.int64)
    _cells(is_node, idx, x, any_node, off, inv_h, last, n_link_cells, cell)
    dist = np.empty(n)
    near = 0
    top = 0.0
    nan = False
    for i in range(n):
        dx, dy = cx[cell[i]] - ex, cy[cell[i]] - ey
        dist[i] = math.sqrt(dx * dx + dy * dy)  # not libm's hypot, 20 times the cost, within an ulp of it (D24)
        near += dist[i] <= radius
        top = max(top, dist[i])
        nan = nan or dist[i] != dist[i]
    return _median_value(dist, n // 2, np.nan if nan else top), near / n


@jit
def _median_value(dist, k, top):
    """The k-th smallest distance (numpy.partition's value), by buckets of the distances first
    (:func:`~pipeloc_cli.exact.select_pair`): quickselect's branches on all of them mispredict about once a
    value. A kernel of its own: compiled into _pose_spread it made that kernel's compiling 2 s longer."""
    return select_pair(dist, k, top)[1]


@jit(inline=True)
def _few_keys(cell):
    """The distinct cells, sorted, and their counts, while there are at most _FEW of them (else empty arrays):
    a particle cloud on a few links has cells far apart in id but few of them, and a sort costs more."""
    keys = np.empty(_FEW, dtype=np.int64)
    count = np.zeros(_FEW)
    m = 0
    for i in range(len(cell)):
        c = cell[i]
        lo, hi = 0, m
        while lo < hi:
            mid = (lo + hi) // 2
            if keys[mid] < c:
                lo = mid + 1
            else:
                hi = mid
        if lo < m and keys[lo] == c:
            count[lo] += 1.0
            continue
        if m == _FEW:
            return keys[:0], count[:0]
        for j in range(m, lo, -1):
            keys[j] = keys[j - 1]
            count[j] = count[j - 1]
        keys[lo], count[lo] = c, 1.0
        m += 1
    return keys[:m], count[:m]


@jit(inline=True)
def _sorted_runs(cell, w, weighted):
    """The distinct cells, sorted, and the sum of weights (or the count) of each, via a stable sort:
    each run's sum as numpy's add.reduceat takes it (the first, plus the pairwise sum of the rest)."""
    n = len(cell)
    order = stable_order(cell)
    m = 1
    for i in range(1, n):
        m += cell[order[i]] != cell[order[i - 1]]
    keys = np.empty(m, dtype=np.int64)
    mass = np.empty(m)
    run = np.empty(n)
    r = 0
    start = 0
    for i in range(1, n + 1):
        if i == n or cell[order[i]] != cell[order[start]]:
            keys[r] = cell[order[start]]
            if weighted:
                for q in range(start, i):
                    run[q - start] = w[order[q]]
                mass[r] = run[0] + pairwise_sum(run[1 : i - start])
            else:
                mass[r] = i - start
            r += 1
            start = i
    return keys, mass


@jit(inline=True)
def _count4(cell, lo, table, present):
    """``table[c - lo]`` = the number of particles in cell c, ``present`` where any: in four interleaved
    counters per cell, so that particles in one cell one after another do not each wait on the add before
    (counts are exact: the order of the adds does not matter)."""
    width = len(table)
    t = np.zeros((width, 4), dtype=np.int64)
    n = len(cell)
    m = n - n % 4
    for i in range(0, m, 4):
        t[cell[i] - lo, 0] += 1
        t[cell[i + 1] - lo, 1] += 1
        t[cell[i + 2] - lo, 2] += 1
        t[cell[i + 3] - lo, 3] += 1
    for i in range(m, n):
        t[cell[i] - lo, 0] += 1
    for k in range(width):
        c = (t[k, 0] + t[k, 1]) + (t[k, 2] + t[k, 3])
        table[k] = c
        present[k] = c > 0


@jit(inline=True)
def _mode(cell, x, d, w, weighted, has_next, cell_link, off, last, n_link_cells, K):
    n = len(cell)
    # Mass per occupied cell, in cell order: a table over the cells' span where it is narrow (the sums in
    # particle order, as numpy's bincount), else runs of the sorted cells (each run's sum as numpy's add.reduceat).
    lo, hi = cell[0], cell[0]
    for i in range(1, n):
        lo, hi = min(lo, cell[i]), max(hi, cell[i])
    if hi - lo < _DENSE_FACTOR * n + _DENSE_MIN:
        width = hi - lo + 1
        table = np.zeros(width)
        present = np.zeros(width, dtype=np.bool_)
        if weighted or 4 * width > n:
            for i in range(n):
                k = cell[i] - lo
                table[k] += w[i] if weighted else 1.0
                present[k] = True
        else:
            _count4(cell, lo, table, present)
        m = 0
        for k in range(width):
            m += present[k]
        keys = np.empty(m, dtype=np.int64)
        mass = np.empty(m)
        r = 0
        for k in range(width):
            if present[k]:
                keys[r] = k + lo
                mass[r] = table[k]
                r += 1
    else:
        keys, mass = _few_keys(cell) if not weighted else (np.empty(0, dtype=np.int64), np.empty(0))
        if len(keys) == 0:
            keys, mass = _sorted_runs(cell, w, weighted)
    # Score: a cell's mass plus half its neighbours' in the same link (consecutive ids, not across a link's
    # last cell); the first best wins.
    m = len(keys)
    best, best_score = 0, -np.inf
    for i in range(m):
        sc = mass[i]
        if i > 0:
            sc += (0.5 if (keys[i] == keys[i - 1] + 1 and has_next[keys[i - 1]]) else 0.0) * mass[i - 1]
        if i < m - 1:
            sc += (0.5 if (keys[i + 1] == keys[i] + 1 and has_next[keys[i]]) else 0.0) * mass[i + 1]
        if sc > best_score:
            best, best_score = i, sc
    b = keys[best]
    if b >= n_link_cells:
        # A node: the direction with the most weight (the lowest of equals).
        votes = np.zeros(2 * K + 1)
        for i in range(n):
            if cell[i] == b:
                votes[d[i] + K] += w[i] if weighted else 1.0
        top = 0
        for k in range(1, 2 * K + 1):
            if votes[k] > votes[top]:
                top = k
        return True, b - n_link_cells, 0.0, np.int64(top - K)
    # A link: the mean distance and the prevailing direction of the poses in the cell and its neighbours.
    link = cell_link[b]
    c0, c1 = max(b - 1, off[link]), min(b + 1, last[link])
    xs = np.empty(n)
    ws = np.empty(n)
    k = 0
    dsum = 0
    dw = 0.0
    if weighted:
        for i in range(n):
            if c0 <= cell[i] <= c1:
                xs[k] = x[i] * w[i]
                ws[k] = w[i]
                dw += d[i] * w[i]
                k += 1
    else:
        for i in range(n):  # without a branch: half the particles may be in it, in no order
            inside = (cell[i] >= c0) & (cell[i] <= c1)
            xs[k] = x[i]
            dsum += d[i] if inside else 0
            k += 1 if inside else 0
    if weighted:
        xm = pairwise_sum(xs[:k]) / pairwise_sum(ws[:k])
        dd = 1 if dw >= 0 else -1
    else:
        xm = pairwise_sum(xs[:k]) / k
        dd = 1 if dsum >= 0 else -1
    return False, link, xm, np.int64(dd)


class PoseSpread:
    """The hybrid filter's whole estimate of equally weighted particles in one kernel call: the mode (cells of
    ``mode``), its global pose (eq. 2, :func:`pose_on`) and the particles' spread and share within a radius
    about it, each particle at the centre of its ``fine`` cell. The per-link and per-vertex tables go packed
    (:func:`pipeloc_cli.jit.pack`), the fine cells' centres as they are (a metre's cells outnumber the links
    a hundred times: not copied): one call of the separate kernels and ``pose_at`` costs three."""

    def __init__(self, hmap: HybridMap, mode: ModeCells, fine: ModeCells):
        self.ints = pack([mode.off, mode.last, mode.link, fine.off, fine.last, hmap.geom_ptr, hmap.adj_ptr], np.int64)
        self.has_next = mode.has_next  # its own bool argument: _mode compiles once, for every caller
        pt = hmap.pose_tables()
        self.floats = pack([mode.inv_h, fine.inv_h, pt[1], pt[2], pt[3], pt[4], pt[5], pt[6], pt[8], pt[9], pt[10]],
                           np.float64)
        self.cx, self.cy = fine.cx, fine.cy
        self.sizes = np.array([mode.n_link_cells, fine.n_link_cells, mode._maxdeg], dtype=np.int64)

    def __call__(self, is_node, idx, x, d, any_node: bool, sub, radius: float) -> tuple:
        """(is_node, index, x, d, gx, gy, theta, spread, share within ``radius``); the spread of the particles
        ``sub`` (empty: all)."""
        return _pose_spread(is_node, idx, x, d, any_node, sub, self.ints, self.floats, self.has_next, self.cx, self.cy,
                            self.sizes, radius)

    def weighted(self, is_node, idx, x, d, w, any_node: bool, radius: float, drop_zeros: bool = False,
                 limit: int = 1024) -> tuple:
        """The same of weighted particles (float64 weights ``w``; ``drop_zeros``: those of weight 0 left out):
        the weighted mode, and the weighted median distance and the share of the weight within ``radius`` of
        at most ``limit`` of them, evenly strided."""
        return _pose_spread_weighted(is_node, idx, x, d, w, bool(drop_zeros), bool(any_node), self.ints, self.floats,
                                     self.has_next, self.cx, self.cy, self.sizes, float(radius), int(limit))


_pose_on = jit(pose_on, inline=True)  # the map's own eq. 2, compiled


@jit
def _pose_spread(is_node, idx, x, d, any_node, sub, ints, floats, m_next, f_cx, f_cy, sizes, radius):
    m_off, m_last, m_link = part(ints, 0), part(ints, 1), part(ints, 2)
    f_off, f_last, geom_ptr, adj_ptr = part(ints, 3), part(ints, 4), part(ints, 5), part(ints, 6)
    m_inv_h, f_inv_h = part(floats, 0), part(floats, 1)
    # No weights: an empty array, and ``weighted`` False at run time.
    none = np.empty(0)
    cell = np.empty(len(idx), dtype=np.int64)
    _cells(is_node, idx, x, any_node, m_off, m_inv_h, m_last, sizes[0], cell)
    est = _mode(cell, x, d, none, len(none) > 0, m_next, m_link, m_off, m_last, sizes[0], sizes[2])
    gx, gy, h = _pose_on(geom_ptr, part(floats, 2), part(floats, 3), part(floats, 4), part(floats, 5),
                         part(floats, 6), part(floats, 7), adj_ptr, part(floats, 8), part(floats, 9),
                         part(floats, 10), est[0], est[1], est[2], est[3])
    if len(sub):
        is_node, idx, x = is_node[sub], idx[sub], x[sub]
    spread, share = _spread(is_node, idx, x, any_node, f_off, f_inv_h, f_last, sizes[1], f_cx, f_cy, gx, gy, radius)
    return est[0], est[1], est[2], est[3], gx, gy, h, spread, share


@jit
def _pose_spread_weighted(is_node, idx, x, d, w, drop_zeros, any_node, ints, floats, m_next, f_cx, f_cy, sizes,
                          radius, limit):
    m_off, m_last, m_link = part(ints, 0), part(ints, 1), part(ints, 2)
    f_off, f_last, geom_ptr, adj_ptr = part(ints, 3), part(ints, 4), part(ints, 5), part(ints, 6)
    m_inv_h, f_inv_h = part(floats, 0), part(floats, 1)
    # The particles: all, or those of non-zero weight (a smoother's copy counts over a whole population)
    n = 0
    for i in range(len(w)):
        n += (w[i] > 0) or not drop_zeros
    rows = np.empty(n, dtype=np.int64)
    n = 0
    for i in range(len(w)):
        if (w[i] > 0) or not drop_zeros:
            rows[n] = i
            n += 1
    is_node, idx, x, d, w = is_node[rows], idx[rows], x[rows], d[rows], w[rows]
    cell = np.empty(n, dtype=np.int64)
    _cells(is_node, idx, x, any_node, m_off, m_inv_h, m_last, sizes[0], cell)
    est = _mode(cell, x, d, w, n > 0, m_next, m_link, m_off, m_last, sizes[0], sizes[2])  # n > 0: True, not a literal
    gx, gy, h = _pose_on(geom_ptr, part(floats, 2), part(floats, 3), part(floats, 4), part(floats, 5),
                         part(floats, 6), part(floats, 7), adj_ptr, part(floats, 8), part(floats, 9),
                         part(floats, 10), est[0], est[1], est[2], est[3])
    # The spread of at most ``limit`` of them, evenly strided (numpy.linspace(0, n - 1, limit) truncated), each at
    # the centre of its fine cell as in _spread: the weighted median distance and the weight within the radius.
    k = min(n, limit)
    step = (n - 1) / (limit - 1) if n > limit else 1.0
    dist, ws = np.empty(k), np.empty(k)
    for r in range(k):
        i = r if n <= limit else (n - 1 if r == k - 1 else np.int64(r * step))
        if any_node and is_node[i]:  # the fine cell of particle i, _cells' rule
            c = sizes[1] + idx[i]
        else:
            c = link_cell(idx[i], x[i], f_off, f_inv_h, f_last)
        dx, dy = f_cx[c] - gx, f_cy[c] - gy
        dist[r] = math.sqrt(dx * dx + dy * dy)  # D24, as _spread
        ws[r] = w[i]
    spread = weighted_median(dist, ws)
    # share_within's: the weight within the radius over the total, each summed in numpy's pairwise order
    near = np.empty(k)
    m = 0
    for r in range(k):
        if dist[r] <= radius:
            near[m] = ws[r]
            m += 1
    total = pairwise_sum(ws)
    share = pairwise_sum(near[:m]) / total if total > 0 else 0.0
    return est[0], est[1], est[2], est[3], gx, gy, h, spread, share


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def mode_cells(hmap: HybridMap, cell_length: float = 10.0) -> ModeCells:
    """The ModeCells of a map, built once per map object."""
    per_map = _CACHE.setdefault(hmap, {})
    if cell_length not in per_map:
        per_map[cell_length] = ModeCells(hmap, cell_length)
    return per_map[cell_length]
