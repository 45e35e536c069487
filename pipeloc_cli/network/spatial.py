"""Exact nearest node and nearest link segment queries (the zeta of eq. 7).

Nodes: a cKDTree, exact by construction.

Segments: every polyline segment is cut into pieces no longer than ``h``
and the pieces' midpoints go into a cKDTree. A segment at distance D from a
point has a piece whose midpoint is within ``D + h/2`` of it, so after the
``k`` nearest midpoints are scored exactly, the best distance found is exact
whenever the k-th midpoint is farther than ``best + h/2``. Points for which
that bound does not hold are re-queried with twice the ``k`` (rare: dense map
regions), all such points at once. The result equals brute force; tests
check it on random maps.

``h`` is the median segment length, but never below a quarter of the mean,
so that a map with many tiny segments (short joints, near-duplicate
vertices) does not cut its long pipes into millions of pieces: there are at
most about five times as many pieces as segments.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def point_segment_distance(p, a, b):
    """Distance from points p to segments ab, and the parameter t in [0, 1] of the nearest point."""
    ab = b - a
    ap = p - a
    den = np.einsum("...i,...i->...", ab, ab)
    num = np.einsum("...i,...i->...", ap, ab)
    den = np.broadcast_to(den, num.shape)
    t = np.divide(num, den, out=np.zeros(num.shape), where=den > 0)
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
        # Piece length: the median segment, so long pipes get a few pieces and most get one (module docstring).
        h = max(float(np.median(seg_len)), float(np.mean(seg_len)) / 4.0) if len(seg_len) else 1.0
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
        best_d = np.empty(m)
        best_s = np.empty(m, dtype=np.int64)
        best_t = np.empty(m)
        todo = np.arange(m)
        k = self.k
        n_pieces = len(self.owner)
        while len(todo):
            q = p[todo]
            dk, ik = self.tree.query(q, k=k)
            dk = dk.reshape(len(q), -1)
            ik = ik.reshape(len(q), -1)
            cand = self.owner[ik]  # (M, k)
            d, t = point_segment_distance(q[:, None, :], self.a[cand], self.b[cand])
            j = np.argmin(d, axis=1)
            rows = np.arange(len(q))
            bd = d[rows, j]
            # Exact unless a closer segment's piece could lie beyond the k-th midpoint: then twice the k.
            sure = (dk[:, -1] > bd + self.half) | (k >= n_pieces)
            r = todo[sure]
            best_d[r], best_s[r], best_t[r] = bd[sure], cand[rows, j][sure], t[rows, j][sure]
            todo = todo[~sure]
            k = min(2 * k, n_pieces)
        return self.seg_end[best_s], best_t, best_d
