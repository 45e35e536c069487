"""The node table + link table input form: node id, x, y; link id, start node, end node, [length], [WKT]."""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from .csvtable import _ids, _lengths, _numbers, _require, _Table
from .raw import GEOGRAPHIC, MAX_ABS, UNIT_SCALE, RawNetwork
from .wkt import _parse_wkt, _polylines


def _node_positions(t: _Table) -> np.ndarray:
    """x, y columns, or else POINT geometries in a WKT column."""
    cw = t.find("wkt")
    if cw is not None and t.find("x") is None and t.find("y") is None and not any(g in t.columns for g in GEOGRAPHIC):
        import shapely

        xy = np.empty((len(t.rows), 2))
        for i, (fields, line) in enumerate(zip(t.rows, t.lines)):
            s = fields[cw].strip()
            g = shapely.from_wkt(s, on_invalid="ignore") if s else None
            if g is None or shapely.get_type_id(g) != 0 or g.is_empty:
                raise InputError(f"node geometry {s[:40]!r} is not a POINT", t.path, line)
            xy[i] = (g.x, g.y)
            if not np.all(np.isfinite(xy[i])):
                raise InputError("node geometry has a non-finite coordinate", t.path, line)
            if np.any(np.abs(xy[i]) > MAX_ABS):
                raise InputError(f"node geometry has a coordinate out of range (at most {MAX_ABS:g} in size)", t.path, line)
        return xy
    cx, cy = _require(t, "x", "x coordinate"), _require(t, "y", "y coordinate")
    return np.column_stack([_numbers(t, cx, "x"), _numbers(t, cy, "y")])


def _node_refs(t: _Table, col: int, index: dict, what: str, nodes_path) -> np.ndarray:
    out = np.empty(len(t.rows), dtype=np.int64)
    for i, fields in enumerate(t.rows):
        k = index.get(fields[col].strip())
        if k is None:
            s = fields[col].strip()
            if not s:
                raise InputError(f"{what} node ({t.name(col)}) is empty", t.path, t.lines[i])
            raise InputError(f"{what} node {s!r} is not in {nodes_path}", t.path, t.lines[i])
        out[i] = k
    return out


def _place(ptr: np.ndarray, gxy: np.ndarray, rows: np.ndarray, counts: np.ndarray, coords: np.ndarray, rev=None):
    """Copy pieces of ``coords`` (``counts`` vertices each) into links ``rows`` of the flat arrays, reversed where rev."""
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    k = np.arange(len(coords)) - np.repeat(start, counts)
    src = np.repeat(start, counts) + k
    if rev is not None:
        src = np.where(np.repeat(rev, counts), np.repeat(start + counts - 1, counts) - k, src)
    gxy[np.repeat(ptr[rows], counts) + k] = coords[src]


def read_node_link_tables(nodes: _Table, links: _Table, units: str | None = None, snap: float = 0.5) -> RawNetwork:
    """Form 1: a node table and a link table (optionally with lengths and WKT geometries)."""
    units = units or "m"
    notes = []
    scale = UNIT_SCALE[units]
    cid = _require(nodes, "node_id", "node id")
    if not nodes.rows:
        raise InputError("no nodes: the node table has a header but no rows", nodes.path)
    node_id = _ids(nodes, cid, "node")
    xy = _node_positions(nodes) * scale

    cs, ce = _require(links, "start", "start node"), _require(links, "end", "end node")
    if not links.rows:
        raise InputError("no links: a network needs at least one pipe", links.path)
    link_id = _ids(links, links.find("link_id"), "link")
    index = {s: i for i, s in enumerate(node_id)}
    u = _node_refs(links, cs, index, "start", nodes.path)
    v = _node_refs(links, ce, index, "end", nodes.path)
    length = _lengths(links, scale)

    n = len(u)
    counts = np.full(n, 2, dtype=np.int64)
    cw = links.find("wkt")
    if cw is not None:
        geoms, present = _parse_wkt(links, cw, required=False)
        rows, pcounts, coords = _polylines(links, geoms, np.flatnonzero(present), tol=0.0, one_part=True)
        coords = coords * scale
        counts[rows] = pcounts
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    gxy = np.empty((ptr[-1], 2))
    gxy[ptr[:-1]], gxy[ptr[1:] - 1] = xy[u], xy[v]
    if cw is not None and len(rows):
        first = coords[np.concatenate([[0], np.cumsum(pcounts)[:-1]])]
        last = coords[np.cumsum(pcounts) - 1]
        a, b = xy[u[rows]], xy[v[rows]]
        d = lambda p, q: np.hypot(*(p - q).T)  # noqa: E731
        # Digitised against the start/end columns? Then turn it round.
        rev = d(first, a) + d(last, b) > d(last, a) + d(first, b)
        _place(ptr, gxy, rows, pcounts, coords, rev)
        gxy[ptr[:-1]], gxy[ptr[1:] - 1] = xy[u], xy[v]
        # Ends far from their nodes hint at tables in different coordinate systems or units.
        off = np.maximum(np.where(rev, d(last, a), d(first, a)), np.where(rev, d(first, b), d(last, b)))
        tol = max(1.0, snap)
        if np.any(off > tol):
            i = int(np.argmax(off > tol))
            notes.append(
                f"{int(np.sum(off > tol))} link geometries end more than {tol:g} m from their nodes and were moved "
                f"onto them (worst {off.max():.1f} m; first: {links.path.name}:{links.lines[rows[i]]})"
            )
    return RawNetwork(
        form="csv-pair",
        sources=[str(nodes.path), str(links.path)],
        node_xy=xy,
        node_id=node_id,
        link_u=u,
        link_v=v,
        link_id=link_id,
        link_length=length,
        geom_ptr=ptr,
        geom_xy=gxy,
        units=units,
        notes=notes,
    )
