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

import weakref

import numpy as np

from ..network.model import HybridMap
from .groups import group_sum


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
        self.cxy = np.ascontiguousarray(cell_xy, dtype=np.float64)  # both coordinates in one gather
        self._maxdeg = int(hmap.degree.max()) if hmap.n_nodes else 0

    def cells(self, is_node, idx, x, any_node: bool = True) -> np.ndarray:
        """The cell of each pose: its link cell, or ``n_link_cells + node`` at a node."""
        if not any_node:
            return np.minimum(self.off[idx] + (x * self.inv_h[idx]).astype(np.int64), self.last[idx])
        li = np.where(is_node, 0, idx)
        c = np.minimum(self.off[li] + (x * self.inv_h[li]).astype(np.int64), self.last[li])
        return np.where(is_node, self.n_link_cells + idx, c)

    def mode(self, cell, x, d, weights=None) -> tuple:
        """(is_node, index, x, d) of the mode of poses in ``cell`` with distances ``x``, directions ``d``."""
        keys, mass = group_sum(cell, weights)
        score = mass.astype(np.float64)
        if len(keys) > 1:
            # Neighbouring cells of one link: consecutive ids, not across a link's last cell.
            half = 0.5 * ((keys[1:] == keys[:-1] + 1) & self.has_next[keys[:-1]])
            score[1:] += half * mass[:-1]
            score[:-1] += half * mass[1:]
        best = int(keys[int(score.argmax())])
        if best >= self.n_link_cells:
            sel = cell == best
            K = self._maxdeg
            w = np.ones(len(cell)) if weights is None else weights
            dd = int(np.argmax(np.bincount(d[sel] + K, weights=w[sel], minlength=2 * K + 1))) - K
            return True, best - self.n_link_cells, 0.0, dd
        link = int(self.link[best])
        lo = max(best - 1, int(self.off[link]))
        # lo <= cell <= hi as one unsigned comparison (cells below lo wrap round to huge): two passes, not three.
        u = (cell - lo).astype(np.int64, copy=False)
        sel = u.view(np.uint64) <= np.uint64(min(best + 1, int(self.last[link])) - lo)
        if weights is None:
            xs = x[sel]
            xm = float(xs.sum()) / len(xs)
            dd = 1 if d[sel].sum() >= 0 else -1
        else:
            ws = weights[sel]
            xm = float(np.dot(x[sel], ws) / ws.sum())
            dd = 1 if np.dot(d[sel], ws) >= 0 else -1
        return False, link, xm, dd


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def mode_cells(hmap: HybridMap, cell_length: float = 10.0) -> ModeCells:
    """The ModeCells of a map, built once per map object."""
    per_map = _CACHE.setdefault(hmap, {})
    if cell_length not in per_map:
        per_map[cell_length] = ModeCells(hmap, cell_length)
    return per_map[cell_length]
