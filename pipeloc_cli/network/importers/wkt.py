"""Pipe geometries written as WKT (``LINESTRING``, ``MULTILINESTRING``), parsed with shapely.

One input form on its own (tables of pipes, the nodes being the pipe ends,
joined by snapping in :mod:`pipeloc_cli.network.simplify`), and the optional
geometry column of a link table.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from .csvtable import _ids, _lengths, _require, _Table
from .raw import MAX_ABS, UNIT_SCALE, RawNetwork


def _parse_wkt(t: _Table, col: int, required: bool):
    """Parse a WKT column: (geoms, present), geoms an object array of shapely geometries (None where absent)."""
    import warnings

    import shapely

    texts = np.array([fields[col].strip() for fields in t.rows], dtype=object)
    present = texts != ""
    geoms = np.full(len(texts), None, dtype=object)
    if np.any(present):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # NaN coordinates: reported below
            geoms[present] = shapely.from_wkt(texts[present], on_invalid="ignore")
    missing = present & shapely.is_missing(geoms)
    tid = shapely.get_type_id(geoms)
    wrong = present & ~missing & (tid != 1) & (tid != 5)  # LineString, MultiLineString
    empty = present & ~missing & ~wrong & shapely.is_empty(geoms)
    coords, idx = shapely.get_coordinates(geoms, return_index=True)
    nonfinite = np.zeros(len(texts), dtype=bool)
    nonfinite[idx[~np.all(np.isfinite(coords) & (np.abs(coords) <= MAX_ABS), axis=1)]] = True
    bad = missing | wrong | empty | nonfinite | (~present if required else False)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        line = t.lines[i]
        if not present[i]:
            raise InputError(f"empty geometry ({t.name(col)})", t.path, line)
        if missing[i]:
            snippet = texts[i] if len(texts[i]) <= 40 else texts[i][:37] + "..."
            raise InputError(f"unparsable WKT {snippet!r}", t.path, line)
        if wrong[i]:
            raise InputError(f"geometry is a {geoms[i].geom_type}, not a LINESTRING or MULTILINESTRING", t.path, line)
        if empty[i]:
            raise InputError("geometry is empty", t.path, line)
        raise InputError(f"geometry has a non-finite coordinate or one larger than {MAX_ABS:g}", t.path, line)
    return geoms, present


def _linestring_parts(g, tol: float) -> list[np.ndarray]:
    """A (MULTI)LINESTRING as polylines: parts that touch end to end (within tol) are joined."""
    import shapely

    if shapely.get_type_id(g) == 1:
        return [shapely.get_coordinates(g)]
    chains = []
    cur = None
    for part in shapely.get_parts(g):
        p = shapely.get_coordinates(part)
        if len(p) < 2:
            continue
        if cur is None:
            cur = p
            continue
        if np.hypot(*(cur[-1] - p[0])) <= tol:
            cur = np.vstack([cur, p[1:]])
        elif np.hypot(*(cur[-1] - p[-1])) <= tol:
            cur = np.vstack([cur, p[::-1][1:]])
        elif np.hypot(*(cur[0] - p[-1])) <= tol:
            cur = np.vstack([p, cur[1:]])
        elif np.hypot(*(cur[0] - p[0])) <= tol:
            cur = np.vstack([p[::-1], cur[1:]])
        else:
            chains.append(cur)
            cur = p
    if cur is not None:
        chains.append(cur)
    return chains


def _polylines(t: _Table, geoms, rows: np.ndarray, tol: float, one_part: bool):
    """Polylines of the geometries in ``rows``: (row of each piece, vertex counts, vertices).

    A LINESTRING is one piece; a MULTILINESTRING as many as it has parts that
    do not touch (one_part: that must be one). Vectorized when every row is a LINESTRING.
    """
    import shapely

    g = geoms[rows]
    if np.all(shapely.get_type_id(g) == 1):
        coords, idx = shapely.get_coordinates(g, return_index=True)
        return rows, np.bincount(idx, minlength=len(g)), coords
    piece_row, pieces = [], []
    for r in rows:
        parts = _linestring_parts(geoms[r], tol)
        if one_part and len(parts) != 1:
            raise InputError("geometry has parts that do not join end to end; one pipe per row", t.path, t.lines[r])
        pieces += parts
        piece_row += [r] * len(parts)
    counts = np.array([len(p) for p in pieces], dtype=np.int64)
    return np.asarray(piece_row, dtype=np.int64), counts, np.concatenate(pieces)


def _poly_lengths(counts: np.ndarray, coords: np.ndarray) -> np.ndarray:
    ptr = np.concatenate([[0], np.cumsum(counts)])
    seg = np.zeros(len(coords))
    seg[1:] = np.hypot(*np.diff(coords, axis=0).T)
    seg[ptr[:-1]] = 0.0
    c = np.cumsum(seg)
    return c[ptr[1:] - 1] - c[ptr[:-1]]


def read_wkt_tables(tables: list[_Table], units: str | None = None, snap: float = 0.5) -> RawNetwork:
    """Form 2: pipe tables with a WKT column; nodes are the pipe ends (snapped later)."""
    units = units or "m"
    scale = UNIT_SCALE[units]
    all_counts, all_coords, lengths, ids = [], [], [], []
    seen = {}
    n_before = 0
    for t in tables:
        cw = _require(t, "wkt", "WKT geometry")
        if not t.rows:
            raise InputError("no links: the pipe table has a header but no rows", t.path)
        cid = t.find("link_id")
        row_ids = _ids(t, cid, "link") if cid is not None else [str(n_before + i + 1) for i in range(len(t.rows))]
        n_before += len(t.rows)
        for i, s in enumerate(row_ids):
            if s in seen:
                raise InputError(f"duplicate link id {s!r} (first in {seen[s]})", t.path, t.lines[i])
            seen[s] = f"{t.path}:{t.lines[i]}"
        row_len = _lengths(t, scale)
        geoms, _ = _parse_wkt(t, cw, required=True)
        rows, counts, coords = _polylines(t, geoms, np.arange(len(t.rows)), tol=snap / scale, one_part=False)
        coords = coords * scale
        n_pieces = np.bincount(rows, minlength=len(t.rows))
        if np.all(n_pieces == 1):
            lengths.append(row_len)
            ids += row_ids
        else:
            # Parts that do not touch become links of their own, sharing the row's length pro rata.
            pl = _poly_lengths(counts, coords)
            total = np.bincount(rows, weights=pl, minlength=len(t.rows))
            share = np.where(total[rows] > 0, pl / np.where(total[rows] > 0, total[rows], 1), 1.0 / n_pieces[rows])
            lengths.append(row_len[rows] * share)
            k = np.arange(len(rows)) - np.concatenate([[0], np.cumsum(n_pieces)[:-1]])[rows]
            ids += [row_ids[r] if n_pieces[r] == 1 else f"{row_ids[r]}#{j + 1}" for r, j in zip(rows.tolist(), k.tolist())]
        all_counts.append(counts)
        all_coords.append(coords)
    counts = np.concatenate(all_counts)
    gxy = np.concatenate(all_coords)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    n = len(counts)
    ends = np.empty((2 * n, 2))
    ends[0::2], ends[1::2] = gxy[ptr[:-1]], gxy[ptr[1:] - 1]
    u = np.arange(0, 2 * n, 2, dtype=np.int64)
    return RawNetwork(
        form="wkt",
        sources=[str(t.path) for t in tables],
        node_xy=ends,
        node_id=None,
        link_u=u,
        link_v=u + 1,
        link_id=ids,
        link_length=np.concatenate(lengths).astype(np.float64),
        geom_ptr=ptr,
        geom_xy=gxy,
        units=units,
    )
