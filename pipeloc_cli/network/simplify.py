"""From a raw pipe network to the map a robot sees (paper II-A).

Utility networks describe pipes the way they were laid and surveyed: pipes
broken at every joint and valve, curved pipes as chains of short straight
pieces, the odd zero-length stub, islands that are not connected to the
rest. A robot in the pipe detects junctions and corners, not joints. The
steps, each counted in the :class:`ImportReport`:

1. **snapping** (pipe tables with WKT geometry only): pipe ends within
   ``snap`` metres of each other become one node (single linkage through a
   KD-tree; a node sits at the first end of its cluster in file order);
2. **zero-length links collapse**: their two end nodes become one (the first
   in file order keeps its position and id);
3. **components**: nodes without links are dropped; of several connected
   components the one with the most links is kept, unless
   ``keep_all_components``;
4. **joints**: a node of degree 2 whose pipes turn by less than the corner
   angle is a joint, a valve or a vertex of a curved pipe: its two links are
   merged into one, keeping the along-pipe length (the sum of the parts) and
   the concatenated polyline (docs/decisions.md, D9). The turn is measured
   between the tangents of the two pipes' ends at the node. Larger turns are
   corners and stay nodes. A node whose two incidences are the ends of one
   self-loop stays (it is the loop's only anchor). Self-loops, parallel pipes
   and dead ends are kept.

Nodes keep the order of the source, links the order of their first member,
so the same input gives a byte-identical map file.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .lengths import length_agreement
from .model import HybridMap, wrap_angle

DEFAULT_SNAP = 0.5  # metres
DEFAULT_CORNER_ANGLE = 20.0  # degrees
LENGTH_SOURCES = ("column", "geometry")  # --lengths


@dataclass
class ImportReport:
    """What each simplification step did; ``to_dict`` goes into the map file's provenance."""

    form: str
    sources: list[str]
    units: str
    snap_m: float | None
    corner_angle_deg: float
    nodes_before: int  # for WKT pipe tables: the pipe ends
    links_before: int
    ends_snapped: int = 0  # pipe ends merged into another end's node
    ends_on_pipe_middle: int = 0  # dead ends within snap of another pipe's interior (not joined)
    zero_length_collapsed: int = 0
    isolated_nodes_dropped: int = 0
    components: int = 0  # connected components with at least one link
    components_dropped: list = field(default_factory=list)  # [{"nodes", "links", "length_m"}], largest first
    joints_merged: int = 0  # degree-2 nodes merged into their pipes
    corners_kept: int = 0  # degree-2 nodes kept because the pipes turn there
    nodes_after: int = 0
    links_after: int = 0
    total_length_m: float = 0.0
    notes: list[str] = field(default_factory=list)
    lengths: str = "column"  # where link lengths come from: "column" (the source's, where given) or "geometry"
    length_agreement: dict = field(default_factory=dict)  # the source's lengths against its polylines (network/lengths.py)

    def to_dict(self) -> dict:
        """The provenance record. The length report is the map's own (``pipeloc info`` recomputes it), and the
        default ``lengths: column`` is left out, so a map imported as before keeps its bytes."""
        d = asdict(self)
        d["sources"] = [os.path.basename(s) for s in self.sources]
        del d["length_agreement"]
        if d["lengths"] == "column":
            del d["lengths"]
        return d


# ------------------------------------------------------------ array helpers
def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected-component label of each of n nodes given edges a-b."""
    from scipy.sparse import coo_matrix  # scipy imports only where a map is simplified, not with every command
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _merge_groups(labels: np.ndarray):
    """Relabel groups in order of first appearance: (new index of each item, first item of each group)."""
    uniq, first = np.unique(labels, return_index=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[order] = np.arange(len(uniq))
    return rank[np.searchsorted(uniq, labels)], first[order]


def _set_ends(ptr, gxy, xy, u, v):
    gxy[ptr[:-1]] = xy[u]
    gxy[ptr[1:] - 1] = xy[v]


def _dedupe(ptr, gxy):
    """Drop repeated consecutive vertices; every link keeps at least two."""
    first = np.zeros(len(gxy), dtype=bool)
    first[ptr[:-1]] = True
    keep = np.ones(len(gxy), dtype=bool)
    keep[1:] = np.any(gxy[1:] != gxy[:-1], axis=1)
    keep |= first
    counts = np.add.reduceat(keep.astype(np.int64), ptr[:-1])
    keep[ptr[1:] - 1] |= counts == 1  # a zero-length polyline: keep both ends
    counts = np.add.reduceat(keep.astype(np.int64), ptr[:-1])
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), gxy[keep]


def _poly_length(ptr, gxy):
    seg = np.zeros(len(gxy))
    seg[1:] = np.hypot(*np.diff(gxy, axis=0).T)
    seg[ptr[:-1]] = 0.0
    c = np.cumsum(seg)
    return c[ptr[1:] - 1] - c[ptr[:-1]]


def _end_headings(ptr, gxy):
    """Tangent headings (d = +1) leaving the start node and arriving at the end node."""
    s = gxy[ptr[:-1] + 1] - gxy[ptr[:-1]]
    e = gxy[ptr[1:] - 1] - gxy[ptr[1:] - 2]
    return np.arctan2(s[:, 1], s[:, 0]), np.arctan2(e[:, 1], e[:, 0])


def _select_links(keep, u, v, ptr, gxy, *arrays):
    """Subset links by mask (keeping order); returns u, v, ptr, gxy and the subset arrays."""
    idx = np.flatnonzero(keep)
    counts = np.diff(ptr)[idx]
    new_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    rows = np.repeat(ptr[idx] - new_ptr[:-1], counts) + np.arange(new_ptr[-1])
    out = [u[idx], v[idx], new_ptr, gxy[rows]]
    for a in arrays:
        out.append(a[idx] if isinstance(a, np.ndarray) else [a[i] for i in idx])
    return out


def _ends_on_pipe_middle(xy, u, v, ptr, gxy, snap) -> int:
    """Dead ends within ``snap`` of a pipe they do not belong to: T junctions the source did not split."""
    import shapely

    deg = np.bincount(u, minlength=len(xy)) + np.bincount(v, minlength=len(xy))
    dead = np.flatnonzero(deg == 1)
    if len(dead) == 0:
        return 0
    lines = shapely.linestrings(gxy, indices=np.repeat(np.arange(len(u)), np.diff(ptr)))
    pt, line = shapely.STRtree(lines).query(shapely.points(xy[dead]), predicate="dwithin", distance=snap)
    node = dead[pt]
    other = (u[line] != node) & (v[line] != node)
    return len(np.unique(pt[other]))


# ----------------------------------------------------------------- pipeline
def simplify(
    raw,
    snap: float = DEFAULT_SNAP,
    corner_angle_deg: float = DEFAULT_CORNER_ANGLE,
    keep_all_components: bool = False,
    progress=None,
    lengths: str = "column",
) -> tuple[HybridMap, ImportReport]:
    """Simplify a :class:`~pipeloc_cli.network.importers.RawNetwork` into a HybridMap (paper II-A).

    ``lengths``: ``column`` keeps the source's length column where it has one;
    ``geometry`` uses every link's polyline length instead (docs/maps.md).
    """
    say = progress or (lambda msg: None)
    if lengths not in LENGTH_SOURCES:
        raise InputError(f"--lengths must be one of {', '.join(LENGTH_SOURCES)}, got {lengths!r}")
    if snap < 0:
        raise InputError(f"--snap must be >= 0, got {snap}")
    if not 0 <= corner_angle_deg <= 180:
        raise InputError(f"--corner-angle must be in [0, 180] degrees, got {corner_angle_deg}")
    where = ", ".join(raw.sources)
    rep = ImportReport(
        form=raw.form,
        sources=list(raw.sources),
        units=raw.units,
        snap_m=float(snap) if raw.needs_snapping else None,
        corner_angle_deg=float(corner_angle_deg),
        nodes_before=raw.n_nodes,
        links_before=raw.n_links,
        notes=list(raw.notes),
        lengths=lengths,
    )
    xy = raw.node_xy.copy()
    node_id = list(raw.node_id) if raw.node_id is not None else None
    u, v = raw.link_u.copy(), raw.link_v.copy()
    link_id = list(raw.link_id)
    length = raw.link_length.copy()
    ptr, gxy = raw.geom_ptr.copy(), raw.geom_xy.copy()

    # 1. Snapping: pipe ends within `snap` metres are one node.
    if raw.needs_snapping:
        say("snapping pipe ends")
        from scipy.spatial import cKDTree

        pairs = cKDTree(xy).query_pairs(snap, output_type="ndarray")
        new, first = _merge_groups(_components(len(xy), pairs[:, 0], pairs[:, 1]))
        rep.ends_snapped = len(xy) - len(first)
        xy = xy[first]
        node_id = [f"N{k + 1}" for k in range(len(first))]
        u, v = new[u], new[v]
        _set_ends(ptr, gxy, xy, u, v)
        rep.ends_on_pipe_middle = _ends_on_pipe_middle(xy, u, v, ptr, gxy, snap)
        if rep.ends_on_pipe_middle:
            rep.notes.append(
                f"{rep.ends_on_pipe_middle} pipe ends stop within {snap:g} m of the middle of another pipe and are "
                "not joined to it: split those pipes at the junctions in the GIS"
            )

    # 2. Zero-length links collapse onto one node.
    say("collapsing zero-length links")
    ptr, gxy = _dedupe(ptr, gxy)
    poly = _poly_length(ptr, gxy)
    rep.length_agreement = length_agreement(length, poly)
    if lengths == "geometry":
        length = np.full(len(length), np.nan)
    eff = np.where(np.isnan(length), poly, length)
    zero = eff <= 0.0
    if raw.needs_snapping:
        zero |= (u == v) & (poly <= snap)  # a stub whose ends snapped together
    if np.any(zero):
        rep.zero_length_collapsed = int(zero.sum())
        new, first = _merge_groups(_components(len(xy), u[zero], v[zero]))
        xy = xy[first]
        node_id = [node_id[i] for i in first]
        u, v = new[u], new[v]
        u, v, ptr, gxy, eff, link_id = _select_links(~zero, u, v, ptr, gxy, eff, link_id)
        _set_ends(ptr, gxy, xy, u, v)
        ptr, gxy = _dedupe(ptr, gxy)
    if len(u) == 0:
        raise InputError("no links left: every link has zero length", where)

    # 3. Components: keep the largest (most links, then most nodes, then longest, then first).
    say("finding connected components")
    n = len(xy)
    deg = np.bincount(u, minlength=n) + np.bincount(v, minlength=n)
    labels = _components(n, u, v)
    nlab = labels.max() + 1
    has_link = np.bincount(labels[u], minlength=nlab) > 0
    comp_nodes = np.bincount(labels, minlength=nlab)
    comp_links = np.bincount(labels[u], minlength=nlab)
    comp_len = np.bincount(labels[u], weights=eff, minlength=nlab)
    comp_first = np.full(nlab, n)
    np.minimum.at(comp_first, labels, np.arange(n))
    real = np.flatnonzero(has_link)
    rep.components = len(real)
    rep.isolated_nodes_dropped = int(np.sum(deg == 0))
    ranked = sorted(real, key=lambda c: (-comp_links[c], -comp_nodes[c], -comp_len[c], comp_first[c]))
    kept_labels = ranked if keep_all_components else ranked[:1]
    rep.components_dropped = [
        {"nodes": int(comp_nodes[c]), "links": int(comp_links[c]), "length_m": float(comp_len[c])}
        for c in ranked[len(kept_labels) :]
    ]
    keep_node = np.isin(labels, kept_labels) & (deg > 0)
    if not np.all(keep_node):
        new = np.cumsum(keep_node) - 1
        u, v, ptr, gxy, eff, link_id = _select_links(keep_node[u], u, v, ptr, gxy, eff, link_id)
        u, v = new[u], new[v]
        xy = xy[keep_node]
        node_id = [node_id[i] for i in np.flatnonzero(keep_node)]

    # 4. Joints: merge degree-2 nodes where the pipes turn less than the corner angle.
    say("merging joints")
    hmap, merged, corners = _merge_joints(xy, node_id, u, v, eff, ptr, gxy, link_id, np.radians(corner_angle_deg))
    rep.joints_merged, rep.corners_kept = merged, corners
    rep.nodes_after, rep.links_after = hmap.n_nodes, hmap.n_links
    rep.total_length_m = hmap.total_length
    return hmap, rep


def _merge_joints(xy, node_id, u, v, length, ptr, gxy, link_id, corner):
    n, L = len(xy), len(u)
    head_start, head_end = _end_headings(ptr, gxy)
    # Incidence i < L is link i's start (end 0), i >= L link i-L's end (end 1).
    inc_node = np.concatenate([u, v])
    order = np.argsort(inc_node, kind="stable")
    deg = np.bincount(inc_node, minlength=n)
    row = np.concatenate([[0], np.cumsum(deg)])
    two = np.flatnonzero(deg == 2)
    a, b = order[row[two]], order[row[two] + 1]
    la, lb = a % L, b % L
    # Heading arriving at the node through a, and leaving it through b.
    h_in = np.where(a >= L, head_end[la], head_start[la] + np.pi)
    h_out = np.where(b < L, head_start[lb], head_end[lb] + np.pi)
    turn = np.abs(wrap_angle(h_out - h_in))
    loop = la == lb
    joint = ~loop & (turn < corner)
    corners = int(np.sum(~loop & ~joint))
    mergeable = np.zeros(n, dtype=bool)
    mergeable[two[joint]] = True
    other = np.full(2 * L, -1, dtype=np.int64)
    other[a[joint]], other[b[joint]] = b[joint], a[joint]

    # Walk chains through joints from each link not yet visited, in link order:
    # the chain keeps the orientation of its first (lowest-index) link.
    visited = np.zeros(L, dtype=bool)
    u_l, v_l, other_l, merge_l = u.tolist(), v.tolist(), other.tolist(), mergeable.tolist()
    chains = []
    for seed in range(L):
        if visited[seed]:
            continue
        visited[seed] = True
        fwd = [(seed, False)]
        node, inc = v_l[seed], seed + L
        while merge_l[node]:
            nxt = other_l[inc]
            nl = nxt % L
            if visited[nl]:
                break  # a closed ring of joints: its start node stays
            visited[nl] = True
            rev = nxt >= L
            fwd.append((nl, rev))
            inc, node = (nl, u_l[nl]) if rev else (nl + L, v_l[nl])
        end = node
        back = []
        node, inc = u_l[seed], seed
        while merge_l[node]:
            nxt = other_l[inc]
            nl = nxt % L
            if visited[nl]:
                break
            visited[nl] = True
            at_v = nxt >= L
            back.append((nl, not at_v))
            inc, node = (nl, u_l[nl]) if at_v else (nl + L, v_l[nl])
        chains.append((node, end, back[::-1] + fwd))

    start = np.array([c[0] for c in chains], dtype=np.int64)
    stop = np.array([c[1] for c in chains], dtype=np.int64)
    keep = np.zeros(n, dtype=bool)
    keep[start] = True
    keep[stop] = True
    new = np.cumsum(keep) - 1
    geoms, lengths, ids = [], [], []
    for _, _, members in chains:
        if len(members) == 1:
            l = members[0][0]
            geoms.append(gxy[ptr[l] : ptr[l + 1]])
            lengths.append(length[l])
            ids.append(link_id[l])
            continue
        parts = []
        for k, (l, rev) in enumerate(members):
            g = gxy[ptr[l] : ptr[l + 1]]
            g = g[::-1] if rev else g
            parts.append(g if k == 0 else g[1:])
        geoms.append(np.concatenate(parts))
        lengths.append(float(sum(length[l] for l, _ in members)))
        ids.append("+".join(link_id[l] for l, _ in members))
    hmap = HybridMap.from_parts(
        xy[keep],
        new[start],
        new[stop],
        np.asarray(lengths, dtype=np.float64),
        geoms,
        node_id=[node_id[i] for i in np.flatnonzero(keep)],
        link_id=ids,
    )
    return hmap, int(n - keep.sum()), corners


def provenance(report: ImportReport) -> dict:
    """The map file's provenance: sources by name and content hash, options, the report (no paths, no clock)."""
    d = report.to_dict()
    d["sources"] = [
        {"name": os.path.basename(s), "sha256": hashlib.sha256(Path(s).read_bytes()).hexdigest()} for s in report.sources
    ]
    return {"importer": "pipeloc import-map", **d}
