"""The hybrid metric-topological map (paper II-D, II-E) as immutable numpy arrays.

A map is a multigraph of nodes (junctions, corners, dead ends) and links
(pipes). Every link has a polyline geometry in metres and an along-pipe
length ``x^L_i``; a position in a link is the distance ``x`` from its start
node ``u`` (``0 <= x <= x^L_i``), measured along the pipe. Where the length
differs from the polyline's (a length column in the source), positions are
scaled uniformly along the polyline.

Hybrid pose (eq. 1): ``(i, x, d)``. In a link, ``d = +1`` moves from ``u``
towards ``v`` (increasing ``x``) and ``d = -1`` back. At a node ``n`` with
``D^n`` incidences, ``d = +k`` is leaving by incidence ``k`` and ``d = -k``
arriving by incidence ``k`` (``k = 1..D^n``), ``d = 0`` an unknown direction.
Incidences are the node's rows of the CSR adjacency below, in order; a
self-loop has two incidences at its node, one per end.

In arrays an element is a pair ``(kind, index)`` with ``kind`` 0 for a link
and 1 for a node, written ``is_node`` (bool) beside ``index``.

Headings are radians, counter-clockwise from the +x axis. ``heading_start[l]``
is the direction of travel leaving ``u`` into link ``l`` and ``heading_end[l]``
the direction of travel arriving at ``v`` (both for ``d = +1``); they are the
tangents of the polyline at its ends (docs/decisions.md, D9).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % TWO_PI - np.pi


@dataclass(frozen=True)
class HybridPose:
    """A hybrid pose (eq. 1) in a map: element kind and index, distance along a link, direction.

    In a link ``d`` is +1 or -1; at a node ``+k`` leaves by incidence ``k``,
    ``-k`` arrives by it and 0 is unknown (``x`` is 0 at a node).
    """

    is_node: bool
    index: int
    x: float
    d: int


def _build_polylines(node_xy, link_u, link_v, geometries):
    """Concatenated polylines whose ends are the links' nodes, without repeated vertices.

    A link without geometry (None, or fewer than 2 vertices) is straight. A
    polyline that collapses to one point (a zero-length self-loop) keeps its
    two end vertices as a degenerate segment.
    """
    n_links = len(link_u)
    if n_links == 0:
        return np.zeros((0, 2)), np.zeros(1, dtype=np.int64)
    a, b = node_xy[link_u], node_xy[link_v]
    if geometries is None:
        pts = np.stack([a, b], axis=1).reshape(-1, 2)
        counts = np.full(n_links, 2, dtype=np.int64)
    else:
        parts = []
        for l, g in enumerate(geometries):
            g = None if g is None else np.asarray(g, dtype=np.float64).reshape(-1, 2)
            parts.append(np.stack([a[l], b[l]]) if g is None or len(g) < 2 else g)
        counts = np.fromiter((len(p) for p in parts), dtype=np.int64, count=n_links)
        pts = np.concatenate(parts).copy()
    ptr = np.concatenate([[0], np.cumsum(counts)])
    pts[ptr[:-1]] = a  # geometry and topology always agree
    pts[ptr[1:] - 1] = b
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.any(pts[1:] != pts[:-1], axis=1)
    keep[ptr[:-1]] = True  # every link keeps its first vertex
    link_of = np.repeat(np.arange(n_links), counts)
    kept = np.bincount(link_of[keep], minlength=n_links)
    short = kept < 2
    if np.any(short):  # collapsed to a point: keep the first and last vertex
        keep[np.isin(link_of, np.flatnonzero(short))] = False
        keep[ptr[:-1][short]] = True
        keep[ptr[1:][short] - 1] = True
        kept = np.bincount(link_of[keep], minlength=n_links)
    geom_ptr = np.concatenate([[0], np.cumsum(kept)]).astype(np.int64)
    return np.ascontiguousarray(pts[keep]), geom_ptr


@dataclass(frozen=True)
class MapLists:
    """A map's arrays as Python lists (:attr:`HybridMap.lists`); names as in :class:`HybridMap`."""

    geom_ptr: list
    geom_s: list
    geom_x: list
    geom_y: list
    seg_heading: list
    link_length: list
    poly_length: list
    link_u: list
    link_v: list
    node_x: list
    node_y: list
    adj_ptr: list
    adj_link: list
    adj_end: list
    adj_heading_out: list
    link_end_slot: list


@dataclass(frozen=True, eq=False)
class HybridMap:
    """An immutable pipe network.

    Constructed from node positions, link end nodes, link lengths and link
    polylines; everything the filters need (CSR adjacency, end headings,
    cumulative arc lengths) is derived once here.
    """

    node_xy: np.ndarray  # (N, 2) float64, metres
    link_u: np.ndarray  # (L,) int64, start node (x = 0)
    link_v: np.ndarray  # (L,) int64, end node (x = length)
    link_length: np.ndarray  # (L,) float64, along-pipe length x^L_i
    geom_ptr: np.ndarray  # (L+1,) int64, link l's vertices are geom_xy[geom_ptr[l]:geom_ptr[l+1]]
    geom_xy: np.ndarray  # (V, 2) float64, polyline vertices, first/last at the end nodes
    node_id: tuple = field(default=())  # source ids, str
    link_id: tuple = field(default=())

    # ------------------------------------------------------------------ build
    @classmethod
    def from_parts(cls, node_xy, link_u, link_v, link_length=None, geometries=None, node_id=None, link_id=None):
        """Build a map, checking the arrays.

        ``geometries`` is a list of (k, 2) arrays, one per link, or None for
        straight links. The first and last vertex are replaced by the end
        nodes' positions so geometry and topology always agree; repeated
        consecutive vertices are dropped. ``link_length`` defaults to the
        polyline length.
        """
        node_xy = np.ascontiguousarray(np.asarray(node_xy, dtype=np.float64).reshape(-1, 2))
        link_u = np.ascontiguousarray(np.asarray(link_u, dtype=np.int64).reshape(-1))
        link_v = np.ascontiguousarray(np.asarray(link_v, dtype=np.int64).reshape(-1))
        n_nodes, n_links = len(node_xy), len(link_u)
        if len(link_v) != n_links:
            raise ValueError("link_u and link_v differ in length")
        if n_links and (min(link_u.min(), link_v.min()) < 0 or max(link_u.max(), link_v.max()) >= n_nodes):
            raise ValueError("link end node out of range")
        if not np.all(np.isfinite(node_xy)):
            raise ValueError("non-finite node position")
        geom_xy, geom_ptr = _build_polylines(node_xy, link_u, link_v, geometries)
        m = cls(
            node_xy=node_xy,
            link_u=link_u,
            link_v=link_v,
            link_length=np.zeros(n_links),
            geom_ptr=geom_ptr,
            geom_xy=geom_xy,
            node_id=tuple(str(i) for i in (node_id if node_id is not None else range(n_nodes))),
            link_id=tuple(str(i) for i in (link_id if link_id is not None else range(n_links))),
        )
        length = m.poly_length if link_length is None else np.asarray(link_length, dtype=np.float64).reshape(-1)
        if len(length) != n_links or not np.all(np.isfinite(length)) or np.any(length < 0):
            raise ValueError("link lengths must be finite and non-negative, one per link")
        object.__setattr__(m, "link_length", np.ascontiguousarray(length))
        if len(m.node_id) != n_nodes or len(m.link_id) != n_links:
            raise ValueError("one id per node and per link")
        m._freeze()
        return m

    def _freeze(self):
        for name in ("node_xy", "link_u", "link_v", "link_length", "geom_ptr", "geom_xy"):
            getattr(self, name).setflags(write=False)

    # ------------------------------------------------------------- basic sizes
    @property
    def n_nodes(self) -> int:
        return len(self.node_xy)

    @property
    def n_links(self) -> int:
        return len(self.link_u)

    @property
    def total_length(self) -> float:
        return float(self.link_length.sum())

    # ---------------------------------------------------------- polyline data
    @cached_property
    def seg_link(self) -> np.ndarray:
        """(V,) the link of the segment that ends at each vertex (entry at a link's first vertex unused)."""
        return np.repeat(np.arange(self.n_links), np.diff(self.geom_ptr))

    @cached_property
    def geom_s(self) -> np.ndarray:
        """(V,) arc length along its own polyline at each vertex (0 at a link's first vertex)."""
        d = np.zeros(len(self.geom_xy))
        if len(d) > 1:
            d[1:] = np.hypot(*np.diff(self.geom_xy, axis=0).T)
        d[self.geom_ptr[:-1]] = 0.0
        c = np.cumsum(d)
        return c - np.repeat(c[self.geom_ptr[:-1]], np.diff(self.geom_ptr))

    @cached_property
    def poly_length(self) -> np.ndarray:
        """(L,) polyline length of each link."""
        if self.n_links == 0:
            return np.zeros(0)
        return self.geom_s[self.geom_ptr[1:] - 1].copy()

    @cached_property
    def _cum_global(self) -> np.ndarray:
        # Non-decreasing over all vertices: link offsets plus own arc length.
        offset = np.concatenate([[0.0], np.cumsum(self.poly_length)])[:-1]
        return self.geom_s + np.repeat(offset, np.diff(self.geom_ptr))

    @cached_property
    def _link_offset(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.poly_length)])[:-1]

    @cached_property
    def seg_heading(self) -> np.ndarray:
        """(V,) heading of the segment ending at each vertex (d = +1)."""
        h = np.zeros(len(self.geom_xy))
        if len(h) > 1:
            dxy = np.diff(self.geom_xy, axis=0)
            h[1:] = np.arctan2(dxy[:, 1], dxy[:, 0])
        return h

    @cached_property
    def heading_start(self) -> np.ndarray:
        """(L,) heading leaving u into the link (tangent at x = 0, d = +1)."""
        return self.seg_heading[self.geom_ptr[:-1] + 1].copy() if self.n_links else np.zeros(0)

    @cached_property
    def heading_end(self) -> np.ndarray:
        """(L,) heading arriving at v (tangent at x = length, d = +1)."""
        return self.seg_heading[self.geom_ptr[1:] - 1].copy() if self.n_links else np.zeros(0)

    # ------------------------------------------------------- CSR adjacency
    @cached_property
    def _csr(self):
        L = self.n_links
        # Incidence e of link l: end 0 (x = 0, at u) and end 1 (x = length, at v).
        inc_node = np.concatenate([self.link_u, self.link_v])
        inc_link = np.concatenate([np.arange(L), np.arange(L)])
        inc_end = np.concatenate([np.zeros(L, np.int64), np.ones(L, np.int64)])
        # Stable sort by node, then link, then end: incidences of a node in link order.
        order = np.lexsort((inc_end, inc_link, inc_node))
        inc_node, inc_link, inc_end = inc_node[order], inc_link[order], inc_end[order]
        ptr = np.zeros(self.n_nodes + 1, dtype=np.int64)
        np.add.at(ptr, inc_node + 1, 1)
        ptr = np.cumsum(ptr)
        far = np.where(inc_end == 0, self.link_v[inc_link], self.link_u[inc_link])
        out = np.where(inc_end == 0, self.heading_start[inc_link], wrap_angle(self.heading_end[inc_link] + np.pi))
        # Position of each link end in the CSR arrays, to find the incidence k of an arrival.
        pos = np.empty((L, 2), dtype=np.int64)
        pos[inc_link, inc_end] = np.arange(2 * L)
        arrays = dict(adj_ptr=ptr, adj_link=inc_link, adj_end=inc_end, adj_far=far, adj_heading_out=out, link_end_slot=pos)
        for a in arrays.values():
            a.setflags(write=False)
        return arrays

    @property
    def adj_ptr(self) -> np.ndarray:
        """(N+1,) CSR row pointers: node n's incidences are rows adj_ptr[n]:adj_ptr[n+1]."""
        return self._csr["adj_ptr"]

    @property
    def adj_link(self) -> np.ndarray:
        """(2L,) the link of each incidence."""
        return self._csr["adj_link"]

    @property
    def adj_end(self) -> np.ndarray:
        """(2L,) which end of the link is at the node: 0 (x = 0) or 1 (x = length)."""
        return self._csr["adj_end"]

    @property
    def adj_far(self) -> np.ndarray:
        """(2L,) the node at the other end of the link."""
        return self._csr["adj_far"]

    @property
    def adj_heading_out(self) -> np.ndarray:
        """(2L,) heading when leaving the node by this incidence."""
        return self._csr["adj_heading_out"]

    @property
    def link_end_slot(self) -> np.ndarray:
        """(L, 2) CSR row of each link end: slot[l, 0] at u, slot[l, 1] at v."""
        return self._csr["link_end_slot"]

    @cached_property
    def degree(self) -> np.ndarray:
        """(N,) number of incidences (a self-loop counts twice)."""
        return np.diff(self.adj_ptr)

    # ------------------------------------------------------- conversions
    def point_on_link(self, link, x):
        """Global position and forward heading (d = +1) at along-pipe distance x in link (vectorized)."""
        link = np.asarray(link, dtype=np.int64)
        x = np.asarray(x, dtype=np.float64)
        length = self.link_length[link]
        poly = self.poly_length[link]
        ratio = np.divide(poly, length, out=np.ones_like(poly), where=length > 0)
        s = np.clip(x, 0.0, length) * ratio
        start = self.geom_ptr[link]
        stop = self.geom_ptr[link + 1]
        key = self._link_offset[link] + s
        seg_end = np.clip(np.searchsorted(self._cum_global, key, side="right"), start + 1, stop - 1)
        s0 = self.geom_s[seg_end - 1]
        s1 = self.geom_s[seg_end]
        span = s1 - s0
        f = np.divide(s - s0, span, out=np.zeros_like(s), where=span > 0)
        f = np.clip(f, 0.0, 1.0)
        p0 = self.geom_xy[seg_end - 1]
        p1 = self.geom_xy[seg_end]
        xy = p0 + (p1 - p0) * f[..., None]
        return xy, self.seg_heading[seg_end]

    def node_heading(self, node, d):
        """Heading of a robot at a node with direction index d (0 gives 0)."""
        node = np.asarray(node, dtype=np.int64)
        d = np.asarray(d, dtype=np.int64)
        k = np.abs(d)
        deg = self.degree[node]
        valid = (k >= 1) & (k <= deg)
        row = np.where(valid, self.adj_ptr[node] + k - 1, 0)
        h = self.adj_heading_out[row] if len(self.adj_heading_out) else np.zeros(np.shape(row))
        # Arriving by incidence k is travelling opposite to leaving by it.
        h = np.where(d < 0, wrap_angle(h + np.pi), h)
        return np.where(valid, h, 0.0)

    def to_global(self, is_node, index, x, d):
        """Hybrid poses (i, x, d) -> global poses (x, y, theta), eq. 2, vectorized.

        Returns an (..., 3) array. In a link, ``d = -1`` reverses the heading.
        """
        is_node = np.asarray(is_node, dtype=bool)
        index = np.asarray(index, dtype=np.int64)
        x = np.asarray(x, dtype=np.float64)
        d = np.asarray(d, dtype=np.int64)
        is_node, index, x, d = np.broadcast_arrays(is_node, index, x, d)
        out = np.empty(is_node.shape + (3,))
        lk = ~is_node
        if np.any(lk):
            xy, h = self.point_on_link(index[lk], x[lk])
            out[lk, :2] = xy
            out[lk, 2] = np.where(d[lk] < 0, wrap_angle(h + np.pi), h)
        if np.any(is_node):
            n = index[is_node]
            out[is_node, :2] = self.node_xy[n]
            out[is_node, 2] = self.node_heading(n, d[is_node])
        return out

    def pose_at(self, is_node: bool, index: int, x: float, d: int) -> tuple[float, float, float]:
        """Eq. 2 for one pose, in Python scalars: the fast path for a single estimate."""
        return pose_on(*self._scalar_tables, bool(is_node), int(index), float(x), int(d))

    @cached_property
    def _scalar_tables(self):
        L = self.lists
        return (L.geom_ptr, L.link_length, L.poly_length, L.geom_s, L.geom_x, L.geom_y, L.seg_heading, L.adj_ptr,
                L.adj_heading_out, L.node_x, L.node_y)

    def pose_tables(self) -> tuple:
        """:func:`pose_on`'s tables as arrays, for a compiled kernel."""
        return (self.geom_ptr, self.link_length, self.poly_length, self.geom_s, self.geom_xy[:, 0].copy(),
                self.geom_xy[:, 1].copy(), self.seg_heading, self.adj_ptr, self.adj_heading_out,
                self.node_xy[:, 0].copy(), self.node_xy[:, 1].copy())

    @cached_property
    def lists(self) -> "MapLists":
        """The map's arrays as Python lists: scalar code (one pose, the simulator's step) indexes
        them for a fraction of the cost of a numpy scalar access."""
        return MapLists(
            geom_ptr=self.geom_ptr.tolist(),
            geom_s=self.geom_s.tolist(),
            geom_x=self.geom_xy[:, 0].tolist(),
            geom_y=self.geom_xy[:, 1].tolist(),
            seg_heading=self.seg_heading.tolist(),
            link_length=self.link_length.tolist(),
            poly_length=self.poly_length.tolist(),
            link_u=self.link_u.tolist(),
            link_v=self.link_v.tolist(),
            node_x=self.node_xy[:, 0].tolist(),
            node_y=self.node_xy[:, 1].tolist(),
            adj_ptr=self.adj_ptr.tolist(),
            adj_link=self.adj_link.tolist(),
            adj_end=self.adj_end.tolist(),
            adj_heading_out=self.adj_heading_out.tolist(),
            link_end_slot=self.link_end_slot.tolist(),
        )

    def has_pose(self, pose: HybridPose) -> bool:
        """Whether ``pose`` names an element of this map with a valid direction (and x within the link)."""
        i = int(pose.index)
        if pose.is_node:
            return 0 <= i < self.n_nodes and abs(int(pose.d)) <= int(self.degree[i]) and pose.x == 0
        return (
            0 <= i < self.n_links
            and int(pose.d) in (1, -1)
            and np.isfinite(pose.x)
            and 0.0 <= float(pose.x) <= float(self.link_length[i]) * (1.0 + 1e-12) + 1e-9  # rounding of a rescaled x
        )

    @cached_property
    def segment_index(self):
        from .geometry import SegmentIndex

        return SegmentIndex(self)

    def locate(self, xy):
        """Global points -> nearest point on the network: (link, x, distance), the inverse of eq. 2.

        For a point on the network, ``to_global(False, link, x, d)[:2]`` returns it
        (to rounding). ``x`` is the along-pipe distance (scaled to link_length).
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        seg, t, dist = self.segment_index.nearest(xy)
        link, x = self.segment_position(seg, t)
        return link, x, dist

    def segment_position(self, seg, t):
        """A point at fraction t of segment seg (ending at vertex seg) -> (link, along-pipe distance x)."""
        link = self.seg_link[seg]
        s0 = self.geom_s[seg - 1]
        s = s0 + t * (self.geom_s[seg] - s0)
        poly = self.poly_length[link]
        x = np.divide(s * self.link_length[link], poly, out=np.zeros_like(s), where=poly > 0)
        return link, x

    # -------------------------------------------------------- graph views
    def to_networkx(self):
        """A networkx MultiGraph with node attribute ``xy`` and edge attributes ``link``, ``length``."""
        import networkx as nx

        g = nx.MultiGraph()
        for n in range(self.n_nodes):
            g.add_node(n, xy=tuple(self.node_xy[n]))
        for l in range(self.n_links):
            g.add_edge(int(self.link_u[l]), int(self.link_v[l]), key=l, link=l, length=float(self.link_length[l]))
        return g

    def component_sizes(self) -> list[int]:
        """Sizes (node counts) of the connected components, largest first."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        if self.n_nodes == 0:
            return []
        a = coo_matrix((np.ones(self.n_links), (self.link_u, self.link_v)), shape=(self.n_nodes, self.n_nodes))
        _, labels = connected_components(a, directed=False)
        return sorted(np.bincount(labels).tolist(), reverse=True)

    def link_geometry(self, l: int) -> np.ndarray:
        return self.geom_xy[self.geom_ptr[l] : self.geom_ptr[l + 1]]

    @cached_property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over nodes and link vertices."""
        pts = self.geom_xy if len(self.geom_xy) else self.node_xy
        if len(pts) == 0:
            return (0.0, 0.0, 0.0, 0.0)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def pose_on(geom_ptr, link_length, poly_length, geom_s, geom_x, geom_y, seg_heading, adj_ptr, adj_heading_out,
            node_x, node_y, is_node, index, x, d):
    """Eq. 2 for one pose ``(index, x, d)`` on a map's tables (:meth:`HybridMap.pose_at`): its (x, y, heading).

    Plain scalar code on indexable tables: :meth:`HybridMap.pose_at` runs it on Python lists, and the
    hybrid filter's estimate kernel (pipeloc_cli.filters.mode) compiles the same code on arrays.
    """
    if is_node:  # node_heading's operations, on scalars
        first, k = adj_ptr[index], abs(d)
        h = 0.0
        if 1 <= k <= adj_ptr[index + 1] - first:
            h = adj_heading_out[first + k - 1]
            if d < 0:  # arriving by incidence k is travelling opposite to leaving by it
                h = (h + np.pi + np.pi) % TWO_PI - np.pi  # wrap_angle(h + pi)
        return node_x[index], node_y[index], h
    a, b = geom_ptr[index], geom_ptr[index + 1]
    length, poly = link_length[index], poly_length[index]
    s = min(max(x, 0.0), length) * (poly / length if length > 0 else 1.0)
    lo, hi = a + 1, b - 1  # bisect_right(geom_s, s, a + 1, b - 1): the segment holding s
    while lo < hi:
        mid = (lo + hi) // 2
        if s < geom_s[mid]:
            hi = mid
        else:
            lo = mid + 1
    v = min(max(lo, a + 1), b - 1)
    s0, s1 = geom_s[v - 1], geom_s[v]
    f = (s - s0) / (s1 - s0) if s1 > s0 else 0.0
    f = min(max(f, 0.0), 1.0)
    h = seg_heading[v]
    if d < 0:
        h = (h + 2.0 * np.pi) % TWO_PI - np.pi  # wrap_angle(h + pi)
    return geom_x[v - 1] + (geom_x[v] - geom_x[v - 1]) * f, geom_y[v - 1] + (geom_y[v] - geom_y[v - 1]) * f, h
