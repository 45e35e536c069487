"""The candidate grid: exact distance to the nearest node and link for every particle, every step (zeta, eq. 7).

The continuous filter weighs every particle by its distance to the nearest
node (z = N) or to the nearest link (z = L) of the map, eq. 7, at every
step: for M particles that is M nearest-element queries per step, and it is
the cost that dominates the filter. The paper searched only the elements
near k = 10 k-means centroids of the particles, an approximation; here the
query is exact and cheaper.

Candidate grid
--------------
The map's bounding box (plus a margin) is cut into square cells of side
``c``. For the centre ``q`` of a cell let ``D(q)`` be any upper bound of the
distance from ``q`` to the nearest element, and ``r = c / sqrt(2)`` the half
diagonal. For a point ``p`` in the cell, ``|p - q| <= r``, so

- the nearest element of ``p`` is at most ``D(q) + r`` from ``p``;
- an element ``e`` that is nearest to ``p`` therefore has
  ``dist(q, e) <= dist(p, e) + r <= D(q) + 2 r``.

The cell's candidate list holds every element within ``D(q) + 2 r`` of its
centre: a superset of the elements that can be nearest to any point of the
cell. A query looks up each particle's cell (integer arithmetic) and takes
the exact minimum over that cell's few candidates, in one compiled loop
over the particles (:mod:`pipeloc_cli.jit`): no tree walk, no Python loop
over particles, and the result equals brute force (``tests/test_spatial.py``
checks it on random maps).

Building: ``D(q)`` is the distance to an element passing through the cell
where one does, and elsewhere the distance to the nearest such cell plus
that cell's bound (triangle inequality; one Euclidean distance transform of
the grid). The lists come from a KD-tree of points at most ``c / 2`` apart
along every element. Cells more than ``_NEAR_CELLS`` cells from every
element keep no list: points there (far off the map, rare for particles,
which die there) and off the grid are answered exactly by the KD-tree
indexes of NodeIndex and SegmentIndex.

Elements are the polyline segments of the links (a link's distance is the
minimum over its segments) and the nodes (points, segments of length zero).

The cell side is chosen so that there are about ``CELLS_PER_ELEMENT`` cells
per element over the bounding box, and no wider than an eighth of the
typical element spacing, with at most ``MAX_CELLS`` cells: on L-Town
(1400 segments of 49 m median, 2.7 km x 1.5 km) cells are 6 m and a point
on the network scores about two segments; the grid builds in about 0.3 s.

The paper's k-means variant is not kept: it is approximate (a particle far
from every centroid may get a wrong zeta) and slower than the grid.
"""

from __future__ import annotations

import math
import threading
import weakref

import numpy as np

from ..jit import jit, pack, part
from .geometry import NodeIndex, inverse_sq_length, segment_projection

CELLS_PER_ELEMENT = 64
MAX_CELLS = 1 << 20
_BUILD_CHUNK = 1 << 16  # cells per block while building
_NEAR_CELLS = 8  # cells whose nearest element is farther than this many cells keep no list
_FIRST_K = 16  # midpoints first fetched per cell centre (doubled where more lie in the ball)
_DIRECT_MAX = 1 << 20  # candidates copied in cell order up to this many (48 bytes each), else indexed


class CandidateGrid:
    """Exact nearest-element distance over a fixed set of segments (points: a == b).

    ``a``, ``b``: (E, 2) segment end points. ``cell``: cell side in metres
    (None chooses it from the element count and the extent).
    """

    def __init__(self, a, b, cell=None):
        a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
        if len(a) == 0:
            raise ValueError("no elements to search")
        self.n_elements = n_el = len(a)
        lo = np.minimum(a.min(axis=0), b.min(axis=0))
        hi = np.maximum(a.max(axis=0), b.max(axis=0))
        span = hi - lo
        seg_len = np.hypot(*(b - a).T)
        if cell is None:
            cell = self._choose_cell(a, b, span, seg_len)
        self.cell = cell = float(cell)
        self._inv_cell = 1.0 / cell
        margin = 2.0 * cell
        self.origin = lo - margin
        self.shape = np.maximum(1, np.ceil((span + 2.0 * margin) / cell).astype(np.int64))  # (nx, ny)
        nx, ny = self._nx, self._ny = int(self.shape[0]), int(self.shape[1])
        n_cells = nx * ny
        if n_cells > 4 * MAX_CELLS:
            raise ValueError("cell too small for the extent")

        ab = b - a
        inv_den = inverse_sq_length(ab)
        self.a, self.ab, self.inv_den = a, ab, inv_den

        def elem_dist_sq(q, e):
            return segment_projection(q[..., 0], q[..., 1], a[e, 0], a[e, 1], ab[e, 0], ab[e, 1], inv_den[e])[1]

        def centre(ids):
            return self.origin + (np.stack([ids % nx, ids // nx], axis=-1) + 0.5) * cell

        # Pieces no longer than a cell, each inside the grid (the margin), midpoints in a KD-tree.
        n_pieces = np.maximum(1, np.ceil(seg_len / cell).astype(np.int64))
        owner = np.repeat(np.arange(n_el), n_pieces)
        first = np.cumsum(n_pieces) - n_pieces
        j = np.arange(len(owner)) - np.repeat(first, n_pieces)
        frac = (j + 0.5) / n_pieces[owner]
        mid = a[owner] + ab[owner] * frac[:, None]
        half = float((seg_len / n_pieces).max()) / 2.0  # every point of a piece is this close to its midpoint
        r = cell * np.sqrt(0.5)

        # D(q), an upper bound of the distance from each centre to the nearest element, without a tree
        # walk per cell: in a cell holding a piece midpoint, the distance to that piece's element; elsewhere,
        # the distance to the nearest such cell's centre plus that cell's bound (triangle inequality).
        g = np.floor((mid - self.origin) * self._inv_cell).astype(np.int64)
        pcell = np.clip(g[:, 1], 0, ny - 1) * nx + np.clip(g[:, 0], 0, nx - 1)
        d_occ = np.full(n_cells, np.inf)
        np.minimum.at(d_occ, pcell, np.sqrt(elem_dist_sq(centre(pcell), owner)))
        occupied = np.isfinite(d_occ).reshape(ny, nx)
        from scipy.ndimage import distance_transform_edt  # slow to import: only when a grid is built

        step, (iy, ix) = distance_transform_edt(~occupied, return_indices=True)
        upper = step.ravel() * cell + d_occ[(iy * nx + ix).ravel()]
        # A little slack for rounding: a superset of candidates is still exact.
        radius = (upper + 2.0 * r) * (1.0 + 1e-9) + 1e-9 * cell
        # Cells farther than a few cells from every element keep no list: their points take the KD-tree.
        near = np.flatnonzero(upper <= _NEAR_CELLS * cell)
        self._cellmap = np.full(n_cells, -1, dtype=np.int64)
        self._cellmap[near] = np.arange(len(near))
        self.n_far = n_cells - len(near)

        from scipy.spatial import cKDTree  # scipy.spatial takes 0.2 s to import: only where a grid is built

        tree = cKDTree(mid)
        parts_count, parts_elem = [], []
        for c0 in range(0, len(near), _BUILD_CHUNK):  # in chunks: memory O(chunk), not O(cells)
            ids = near[c0 : c0 + _BUILD_CHUNK]
            centres = centre(ids)
            # Every element within radius of the centre has a piece midpoint within radius + half: take
            # the k nearest midpoints, doubling k for the cells whose k-th midpoint is still inside that ball.
            bound = radius[ids] + half
            top = float(bound.max())
            todo = np.arange(len(ids))
            k = min(_FIRST_K, len(mid))
            found_cell, found_elem = [], []
            while len(todo):
                dk, ik = tree.query(centres[todo], k=k, distance_upper_bound=top)
                dk, ik = dk.reshape(len(todo), k), ik.reshape(len(todo), k)
                inside = dk <= bound[todo, None]
                more = inside[:, -1] & (k < len(mid))
                r_, c_ = np.nonzero(inside & ~more[:, None])
                found_cell.append(todo[r_])
                found_elem.append(owner[ik[r_, c_]])
                todo = todo[more]
                k = min(2 * k, len(mid))
            key = np.sort(np.concatenate(found_cell) * n_el + np.concatenate(found_elem))  # by cell, element
            key = key[np.concatenate([[True], key[1:] != key[:-1]])]  # an element once per cell
            local, e = np.divmod(key, n_el)
            keep = elem_dist_sq(centres[local], e) <= radius[ids][local] ** 2
            parts_count.append(np.bincount(local[keep], minlength=len(ids)))
            parts_elem.append(e[keep].astype(np.int32 if n_el < 2**31 else np.int64))
        self.cand = np.concatenate(parts_elem) if parts_elem else np.zeros(0, dtype=np.int64)
        counts = np.concatenate(parts_count) if parts_count else np.zeros(0, dtype=np.int64)
        self.ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

        # Each element as (a_x, a_y, ab_x, ab_y, n_x, n_y) with n = ab / |ab|^2, so (p - a) . n is the
        # projection's parameter t (0 for a point). Copied in candidate order when that fits (the query reads
        # its cell's rows in sequence), else read through cand.
        seg = np.column_stack([a, ab, ab * inv_den[:, None]])
        self._direct = len(self.cand) <= _DIRECT_MAX
        self._seg = np.ascontiguousarray(seg[self.cand] if self._direct else seg)
        self._frame = np.array([self.origin[0], self.origin[1], self._inv_cell])
        # The grid packed (pipeloc_cli.jit.pack) for a kernel that takes many arrays, each of which numba unboxes
        # at every call: the floats, the ints and ``cand`` as it is (int32 on most maps, as _nearest is compiled
        # for); :func:`unpack_grid` reads them back. The tables below are views of the packs, not copies.
        self.packed = self.packed_with()
        floats, ints, view = self.packed[0], self.packed[1], part.__wrapped__  # jit.part, run as Python
        self._frame, self._seg = view(floats, 0), view(floats, 1).reshape(-1, 6)
        self._cellmap, self.ptr = view(ints, 0), view(ints, 1)
        # _nearest's arguments that describe the grid, in order: for kernels that call it themselves
        self.tables = (self._frame, self._nx, self._ny, self._cellmap, self.ptr, self.cand, self._direct, self._seg)
        self._local = threading.local()  # nearest_point's buffers, one set per thread (the kernel drops the GIL)

    def packed_with(self, floats=(), ints=()) -> tuple:
        """(floats, ints, cand): the grid's tables packed, :func:`pipeloc_cli.jit.pack`'s tables 0 and 1 of the
        floats ``frame`` and ``seg`` (its rows in turn), of the ints ``cellmap`` and ``ptr``, the ints' table 2
        ``(nx, ny, direct)``; then the tables ``floats`` and ``ints`` given, from 2 and 3 on."""
        return (pack([self._frame, self._seg.ravel(), *floats], np.float64),
                pack([self._cellmap, self.ptr, [self._nx, self._ny, int(self._direct)], *ints], np.int64), self.cand)

    @staticmethod
    def _choose_cell(a, b, span, seg_len) -> float:
        """About CELLS_PER_ELEMENT cells per element over the box, and no wider than an eighth of the
        typical spacing of the elements (the median segment; for points, the median distance to the
        nearest other point), so that lists stay short on maps with wide empty regions; at most MAX_CELLS."""
        # Degenerate extents (all elements on a line or at a point) still get a 2-D grid.
        scale = max(float(span.max()), float(seg_len.max()), 1.0)
        side = np.maximum(span, scale / 64.0)
        area = float(side[0] * side[1])
        cell = np.sqrt(area / (CELLS_PER_ELEMENT * len(a)))
        if np.any(seg_len > 0):
            spacing = float(np.median(seg_len[seg_len > 0]))
        elif len(a) > 1:
            from scipy.spatial import cKDTree

            d, _ = cKDTree(a).query(a, k=2)
            spacing = float(np.median(d[:, 1]))
        else:
            spacing = np.inf
        if spacing > 0:
            cell = min(cell, spacing / 8.0)
        return float(max(cell, np.sqrt(area / MAX_CELLS)))

    @property
    def mean_candidates(self) -> float:
        """Mean list length over the cells that have one."""
        return float(len(self.cand) / max(len(self.ptr) - 1, 1))

    def cell_of(self, xy):
        """Row of each point's cell in the candidate lists, -1 off the grid or in a far cell."""
        return self._query(xy)[4]

    def nearest(self, xy):
        """(element, t along it, squared distance, number of points off the grid) of every point, exact.

        Points off the grid or in a far cell (cell_of < 0) get element -1 and squared distance -1.
        """
        return self._query(xy)[:4]

    def _query(self, xy):
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        n = len(xy)
        elem, t, d2, cell = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
        n_off = _nearest(xy, self._frame, self._nx, self._ny, self._cellmap, self.ptr, self.cand, self._direct,
                         self._seg, elem, t, d2, cell)
        return elem, t, d2, n_off, cell

    def distance_sq(self, xy):
        """Squared distance to the nearest element, for points in near cells of the grid (cell_of >= 0)."""
        _, _, d2, n_off = self.nearest(xy)
        if n_off:
            raise ValueError("point outside the grid")
        return d2

    def nearest_point(self, x: float, y: float):
        """(element, t, distance) of one point inside the grid, or None outside, with little overhead."""
        bufs = getattr(self._local, "bufs", None)
        if bufs is None:
            bufs = self._local.bufs = (np.empty((1, 2)), np.empty(1, dtype=np.int64), np.empty(1), np.empty(1),
                                       np.empty(1, dtype=np.int64))
        one, e, t, d2, cell = bufs
        one[0, 0], one[0, 1] = x, y
        if _nearest(one, self._frame, self._nx, self._ny, self._cellmap, self.ptr, self.cand, self._direct,
                    self._seg, e, t, d2, cell):
            return None
        return int(e[0]), float(t[0]), math.sqrt(float(d2[0]))


@jit(inline=True)
def unpack_grid(floats, ints):
    """A :meth:`CandidateGrid.packed_with`'s floats and ints as _nearest's arguments but ``cand``: (frame, nx,
    ny, cellmap, ptr, direct, seg), views."""
    sizes = part(ints, 2)
    seg = part(floats, 1)
    frame, cellmap, ptr = part(floats, 0), part(ints, 0), part(ints, 1)
    return frame, sizes[0], sizes[1], cellmap, ptr, sizes[2] != 0, seg.reshape((len(seg) // 6, 6))


@jit
def _nearest(xy, frame, nx, ny, cellmap, ptr, cand, direct, seg, elem, t, d2, cell):
    """(element, t, squared distance) of each point's nearest candidate of its cell, (-1, 0, -1) off the grid,
    and the cell's row in the lists (``frame``: origin x, y and 1 / cell; -1 off the grid or in a far cell);
    returns how many are off.

    The projection onto each segment, clipped to it (eq. 7); the first candidate reaching the minimum wins.
    Plain multiplies and adds, no fused multiply-add: the same bits on every machine. One loop with the
    lookup written in: a kernel called per point with array arguments costs more than the point's
    arithmetic (numba counts references to the arrays at every call).
    """
    ox, oy, inv_cell = frame[0], frame[1], frame[2]
    n_off = 0
    for i in range(len(xy)):
        x, y = xy[i, 0], xy[i, 1]
        gx = (x - ox) * inv_cell
        gy = (y - oy) * inv_cell
        # truncation = floor inside the grid
        c = cellmap[np.int64(gy) * nx + np.int64(gx)] if 0.0 <= gx < nx and 0.0 <= gy < ny else -1
        cell[i] = c
        j0, j1 = 0, 0
        if c >= 0:
            j0, j1 = ptr[c], ptr[c + 1]
        if j0 < j1:
            # The first candidate outside the loop: most cells have one, and a loop that usually stops
            # after one pass mispredicts its end less than one whose passes vary from one to three.
            r = j0 if direct else cand[j0]
            apx, apy = x - seg[r, 0], y - seg[r, 1]
            tj = apx * seg[r, 4] + apy * seg[r, 5]
            tj = min(max(tj, 0.0), 1.0)
            ex, ey = apx - tj * seg[r, 2], apy - tj * seg[r, 3]
            best, best_t, best_j = ex * ex + ey * ey, tj, j0
            for j in range(j0 + 1, j1):
                r = j if direct else cand[j]
                apx, apy = x - seg[r, 0], y - seg[r, 1]
                tj = apx * seg[r, 4] + apy * seg[r, 5]
                tj = min(max(tj, 0.0), 1.0)
                ex, ey = apx - tj * seg[r, 2], apy - tj * seg[r, 3]
                dj = ex * ex + ey * ey
                if dj < best or dj != dj:  # a NaN wins, as in numpy.minimum
                    best, best_t, best_j = dj, tj, j
            elem[i], t[i], d2[i] = cand[best_j], best_t, best
        else:  # off the grid, in a far cell, or a cell without candidates
            elem[i], t[i], d2[i] = -1, 0.0, -1.0
            n_off += 1
    return n_off


class MapDistance:
    """zeta of eq. 7 for a HybridMap: distance to the nearest node and to the nearest link.

    ``node(xy)`` and ``link(xy)`` take (M, 2) positions and return (M,)
    distances in metres; ``node_sq`` / ``link_sq`` the squares (what eq. 16
    needs, without a square root). Exact (module docstring).
    """

    def __init__(self, hmap, cell_nodes=None, cell_links=None):
        self.hmap = hmap
        xy = hmap.geom_xy
        seg_end = np.setdiff1d(np.arange(len(xy)), hmap.geom_ptr[:-1])  # vertex ids that end a segment
        self.seg_end = seg_end
        self.nodes = CandidateGrid(hmap.node_xy, hmap.node_xy, cell=cell_nodes) if hmap.n_nodes else None
        self.links = CandidateGrid(xy[seg_end - 1], xy[seg_end], cell=cell_links) if len(seg_end) else None
        self._node_index = None
        self._link_table = None

    # Points off the grids: exact KD-tree indexes (rare, so built on first use).
    def _far_node_sq(self, xy):
        if self._node_index is None:
            self._node_index = NodeIndex(self.hmap.node_xy)
        return np.square(self._node_index.nearest(xy)[1])

    def _far_link_sq(self, xy):
        return np.square(self.hmap.segment_index.nearest(xy)[2])

    @staticmethod
    def _query(grid, far, xy):
        if grid is None:
            raise ValueError("map has no elements of this kind")
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        _, _, d2, n_off = grid.nearest(xy)
        if n_off:
            off = d2 < 0
            d2[off] = far(xy[off])
        return d2

    def node_sq(self, xy):
        return self._query(self.nodes, self._far_node_sq, xy)

    def link_sq(self, xy):
        return self._query(self.links, self._far_link_sq, xy)

    def node(self, xy):
        """Distance to the nearest node, eq. 7 with z = N (the function f)."""
        return np.sqrt(self.node_sq(xy))

    def link(self, xy):
        """Distance to the nearest link, eq. 7 with z = L (the function g)."""
        return np.sqrt(self.link_sq(xy))

    def locate_point(self, x: float, y: float):
        """locate() of one point, without the array machinery: (link, x along it, distance, segment)."""
        if self.links is None:
            raise ValueError("map has no links")
        hit = self.links.nearest_point(x, y)
        if hit is None:
            link, xa, dist, seg = self.locate(np.array([[x, y]]))
            return int(link[0]), float(xa[0]), float(dist[0]), int(seg[0])
        e, t, dist = hit
        link, xa, _ = _on_link(self.link_table, e, t)
        return int(link), xa, dist, int(self.seg_end[e])

    @property
    def link_table(self) -> np.ndarray:
        """Each link element's row for :func:`_on_link` (a kernel's locate of a point the link grid found): its
        link, the arc length s at its segment's start and end, the link's length, its polyline's length, and
        the segment's heading."""
        if self._link_table is None:
            h, seg = self.hmap, self.seg_end
            link = h.seg_link[seg]
            self._link_table = np.column_stack([link, h.geom_s[seg - 1], h.geom_s[seg], h.link_length[link],
                                                h.poly_length[link], h.seg_heading[seg]]).astype(np.float64)
        return self._link_table

    def locate(self, xy):
        """Nearest point of the network (link, x along it, distance), as HybridMap.locate, exact.

        Also returns the segment (vertex id, as HybridMap.seg_heading indexes
        it) so a caller can read the link's heading there.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.links is None:
            raise ValueError("map has no links")
        h = self.hmap
        e, t, d2, n_off = self.links.nearest(xy)
        if len(xy) == 0 or n_off:
            seg, t, dist = h.segment_index.nearest(xy)
        else:
            seg, dist = self.seg_end[e], np.sqrt(d2)
        link, x = h.segment_position(seg, t)
        return link, x, dist, seg


@jit
def _on_link(table, e, t):
    """(link, x along it, the heading there) of the point at ``t`` along link element ``e`` of a
    :attr:`MapDistance.link_table`: the arc length at t, scaled from the polyline's length to the link's."""
    s0 = table[e, 1]
    s = s0 + t * (table[e, 2] - s0)
    poly = table[e, 4]
    x = s * table[e, 3] / poly if poly > 0 else 0.0
    return np.int64(table[e, 0]), x, table[e, 5]


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def map_distance(hmap) -> MapDistance:
    """The MapDistance of a map, built once per map object."""
    md = _CACHE.get(hmap)
    if md is None:
        md = _CACHE[hmap] = MapDistance(hmap)
    return md


def nearest_node_distance(hmap, xy) -> np.ndarray:
    """(M,) distance from each point to the nearest node of hmap (eq. 7, z = N)."""
    return map_distance(hmap).node(xy)


def nearest_link_distance(hmap, xy) -> np.ndarray:
    """(M,) distance from each point to the nearest link of hmap (eq. 7, z = L)."""
    return map_distance(hmap).link(xy)
