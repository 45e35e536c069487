"""Exact nearest node and nearest link segment queries (the zeta of eq. 7).

Nodes: a cKDTree, exact by construction.

Segments: every polyline segment is cut into pieces no longer than ``h``
and the pieces' midpoints go into a cKDTree. A segment at distance D from a
point has a piece whose midpoint is within ``D + h/2`` of it, so after the
``k`` nearest midpoints are scored exactly, the best distance found is exact
whenever the k-th midpoint is farther than ``best + h/2``. Points for which
that bound does not hold are re-queried with a ball of radius
``best + h/2`` (rare: dense map regions). The result equals brute force;
tests check it on random maps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def point_segment_distance(p, a, b):
    """Distance from points p to segments ab, and the parameter t in [0, 1] of the nearest point."""
    ab = b - a
    ap = p - a
    den = np.einsum("...i,...i->...", ab, ab)
    t = np.divide(np.einsum("...i,...i->...", ap, ab), den, out=np.zeros(np.shape(den)), where=den > 0)
    t = np.clip(t, 0.0, 1.0)
    q = a + ab * t[..., None]
    d = np.hypot(p[..., 0] - q[..., 0], p[..., 1] - q[..., 1])
    return d, t


class NodeIndex:
    def __init__(self, node_xy: np.ndarray):
        self.tree = cKDTree(node_xy)

    def nearest(self, xy):
        d, i = self.tree.query(np.asarray(xy, dtype=np.float64))
        return i, d


class SegmentIndex:
    """Exact nearest polyline segment of a HybridMap.

    Segment ids are vertex indices ``v`` (the segment from ``geom_xy[v-1]`` to
    ``geom_xy[v]``), so ``hmap.seg_link[v]`` is its link.
    """

    def __init__(self, hmap, k: int = 8):
        xy = hmap.geom_xy
        seg_end = np.setdiff1d(np.arange(len(xy)), hmap.geom_ptr[:-1])  # vertices that end a segment
        self.seg_end = seg_end
        self.a = xy[seg_end - 1]
        self.b = xy[seg_end]
        seg_len = np.hypot(*(self.b - self.a).T) if len(seg_end) else np.zeros(0)
        # Piece length: the median segment, so long pipes get a few pieces and most get one.
        h = float(np.median(seg_len)) if len(seg_len) else 1.0
        self.h = max(h, 1e-6)
        n_pieces = np.maximum(1, np.ceil(seg_len / self.h).astype(np.int64))
        owner = np.repeat(np.arange(len(seg_end)), n_pieces)
        first = np.concatenate([[0], np.cumsum(n_pieces)])[:-1]
        j = np.arange(len(owner)) - np.repeat(first, n_pieces)
        frac = (j + 0.5) / n_pieces[owner]
        mid = self.a[owner] + (self.b[owner] - self.a[owner]) * frac[:, None]
        # Half a piece of each owner: the exact radius that covers it.
        self.half = float((seg_len / n_pieces).max() / 2.0) if len(seg_len) else 0.0
        self.owner = owner
        self.tree = cKDTree(mid) if len(mid) else None
        self.k = int(min(k, len(mid))) if len(mid) else 0

    def nearest(self, xy):
        """For points (M, 2): (segment id, t along it, distance), exact."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        m = len(p)
        if self.tree is None:
            raise ValueError("map has no links")
        dk, ik = self.tree.query(p, k=self.k)
        dk = dk.reshape(m, -1)
        ik = ik.reshape(m, -1)
        cand = self.owner[ik]  # (M, k)
        d, t = point_segment_distance(p[:, None, :], self.a[cand], self.b[cand])
        j = np.argmin(d, axis=1)
        rows = np.arange(m)
        best_d = d[rows, j]
        best_s = cand[rows, j]
        best_t = t[rows, j]
        # Exact unless a closer segment's piece could lie beyond the k-th midpoint.
        unsure = (dk[:, -1] <= best_d + self.half) & (self.k < len(self.owner))
        for r in np.flatnonzero(unsure):
            ids = self.tree.query_ball_point(p[r], best_d[r] + self.half)
            c = np.unique(self.owner[ids])
            dd, tt = point_segment_distance(p[r][None, :], self.a[c], self.b[c])
            q = int(np.argmin(dd))
            best_d[r], best_s[r], best_t[r] = dd[q], c[q], tt[q]
        return self.seg_end[best_s], best_t, best_d
