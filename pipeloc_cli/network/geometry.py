"""Exact nearest node and nearest link queries on a map (zeta of eq. 7, and eq. 2 inverted).

Indexes, all exact (``tests/test_spatial.py`` checks each against brute force):

- :class:`NodeIndex`: a KD-tree of the nodes.
- :class:`SegmentIndex`: every polyline segment cut into pieces no longer than
  ``h``, the pieces' midpoints in a KD-tree. A segment at distance D from a
  point has a piece whose midpoint is within ``D + h/2`` of it, so once the
  ``k`` nearest midpoints are scored the best distance found is exact whenever
  the k-th midpoint is farther than ``best + h/2``; the rest are re-queried
  with twice the ``k``. ``h`` is the median segment length, but never below a
  quarter of the mean, so a map of many tiny segments does not cut its long
  pipes into millions of pieces.
- :class:`~pipeloc_cli.network.candidates.MapDistance`: the exact candidate grid
  the continuous filter queries for every particle at every step.
"""

from __future__ import annotations

import numpy as np


def segment_projection(px, py, ax, ay, abx, aby, inv_den):
    """Nearest points of segments a -> a + ab to points p: (t in [0, 1], squared distance).

    ``inv_den`` is ``1 / |ab|^2``, 0 for a degenerate segment (a point). Broadcasts.
    """
    apx = px - ax
    apy = py - ay
    t = np.clip((apx * abx + apy * aby) * inv_den, 0.0, 1.0)
    ex = apx - t * abx
    ey = apy - t * aby
    return t, ex * ex + ey * ey


def inverse_sq_length(ab):
    """1 / |ab|^2 per segment (rows of ab), 0 where the segment is a point."""
    den = np.einsum("...i,...i->...", ab, ab)
    return np.divide(1.0, den, out=np.zeros_like(den), where=den > 0)


class NodeIndex:
    def __init__(self, node_xy: np.ndarray):
        from scipy.spatial import cKDTree  # slow to import (0.2 s): only where an index is built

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
        self.ab = self.b - self.a
        self.inv_den = inverse_sq_length(self.ab)
        seg_len = np.hypot(*self.ab.T) if len(seg_end) else np.zeros(0)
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
        from scipy.spatial import cKDTree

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
            a, ab = self.a[cand], self.ab[cand]
            t, d2 = segment_projection(q[:, None, 0], q[:, None, 1], a[..., 0], a[..., 1], ab[..., 0], ab[..., 1],
                                       self.inv_den[cand])
            d = np.sqrt(d2)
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
