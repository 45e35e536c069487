"""The CSV input forms: a node table with a link table, or tables of WKT pipe geometries.

Column names are matched case-insensitively against the names GIS exports use
(:data:`COLUMN_ALIASES`); the delimiter (comma, semicolon or tab) is taken
from the header line. Every mistake names the file and the line (the header
is line 1).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputError
from .raw import COLUMN_ALIASES, DELIMITERS, GEOGRAPHIC, UNIT_SCALE, RawNetwork


@dataclass
class _Table:
    path: Path
    header: list[str]  # as written
    columns: dict  # normalised name -> column index
    rows: list  # list of field lists
    lines: list  # line number of each row (header is line 1)
    delimiter: str

    def find(self, role: str) -> int | None:
        for alias in COLUMN_ALIASES[role]:
            if alias in self.columns:
                return self.columns[alias]
        return None

    def name(self, col: int) -> str:
        return self.header[col]

    def what(self, label: str, col: int) -> str:
        """A column for messages: ``x``, or ``x (EASTING)`` when the file calls it otherwise."""
        name = self.header[col].strip()
        return label if _norm(name) == label else f"{label} ({name})"


def _norm(name: str) -> str:
    return name.strip().strip('"').strip().lower().replace(" ", "_").replace("-", "_")


def _read_table(path: Path) -> _Table:
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    if not text.strip():
        raise InputError("file is empty", path)
    first = next(line for line in text.splitlines() if line.strip())
    widths = {d: len(next(csv.reader([first], delimiter=d))) for d in DELIMITERS}
    delimiter = max(DELIMITERS, key=lambda d: widths[d])  # ties go to the comma
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    header = None
    rows, lines = [], []
    try:
        for fields in reader:
            if not any(f.strip() for f in fields):
                continue
            if header is None:
                header = fields
                continue
            rows.append(fields)
            lines.append(reader.line_num)
    except csv.Error as e:
        raise InputError(f"not a readable CSV file ({e})", path, reader.line_num) from None
    columns = {}
    for i, h in enumerate(header):
        columns.setdefault(_norm(h), i)
    if len(header) == 1 and _norm(header[0]) not in COLUMN_ALIASES["wkt"]:
        raise InputError(
            f"only one column ({header[0].strip()!r}): fields must be separated by a comma, semicolon or tab", path, 1
        )
    n = len(header)
    for fields, line in zip(rows, lines):
        if len(fields) != n:
            wkt = any(a in columns for a in COLUMN_ALIASES["wkt"])
            hint = " (is a WKT value not quoted?)" if wkt and len(fields) > n else ""
            raise InputError(f"row has {len(fields)} fields but the header has {n}{hint}", path, line)
    return _Table(path, header, columns, rows, lines, delimiter)


def _classify(t: _Table) -> str | None:
    if t.find("start") is not None and t.find("end") is not None:
        return "links"
    if t.find("x") is not None or t.find("y") is not None or any(g in t.columns for g in GEOGRAPHIC):
        return "nodes"
    cw = t.find("wkt")
    if cw is not None:
        # A point layer saved with its geometry as WKT is a node table.
        first = next((f[cw].strip() for f in t.rows if f[cw].strip()), "")
        return "nodes" if first.upper().startswith("POINT") else "pipes"
    return None


def _require(t: _Table, role: str, what: str) -> int:
    col = t.find(role)
    if col is None:
        if role in ("x", "y") and any(g in t.columns for g in GEOGRAPHIC):
            raise InputError(
                "longitude/latitude columns are degrees, not metres: project the data to a metric "
                "coordinate system (e.g. UTM) and export x, y",
                t.path,
                1,
            )
        names = ", ".join(COLUMN_ALIASES[role][:4])
        raise InputError(f"missing {what} column (one of {names}, ...)", t.path, 1)
    return col


def _number(s: str, what: str, t: _Table, line: int, allow_empty: bool = False) -> float:
    s = s.strip()
    if not s:
        if allow_empty:
            return math.nan
        raise InputError(f"{what} is empty", t.path, line)
    try:
        value = float(s)
    except ValueError:
        # Semicolon-separated files from European locales write decimal commas.
        if t.delimiter == ";" and s.count(",") == 1 and "." not in s:
            try:
                value = float(s.replace(",", "."))
            except ValueError:
                value = None
        else:
            value = None
        if value is None:
            raise InputError(f"{what} {s!r} is not a number", t.path, line) from None
    if not math.isfinite(value):
        raise InputError(f"{what} is {s!r}: it must be a finite number", t.path, line)
    return value


def _ids(t: _Table, col: int | None, what: str) -> list[str]:
    if col is None:
        return [str(i + 1) for i in range(len(t.rows))]
    ids, seen = [], {}
    for fields, line in zip(t.rows, t.lines):
        s = fields[col].strip()
        if not s:
            raise InputError(f"{what} id is empty", t.path, line)
        if s in seen:
            raise InputError(f"duplicate {what} id {s!r} (first on line {seen[s]})", t.path, line)
        seen[s] = line
        ids.append(s)
    return ids


def _numbers(t: _Table, col: int, label: str, allow_empty: bool = False) -> np.ndarray:
    """A numeric column; the row-by-row path runs only to name the first bad row (or read decimal commas)."""
    texts = [f[col] for f in t.rows]
    try:
        out = np.array(texts, dtype=np.float64)
        if np.all(np.isfinite(out)):
            return out
    except ValueError:
        pass
    what = t.what(label, col)
    return np.array([_number(s, what, t, line, allow_empty) for s, line in zip(texts, t.lines)], dtype=np.float64)


def _lengths(t: _Table, scale: float) -> np.ndarray:
    col = t.find("length")
    if col is None:
        return np.full(len(t.rows), np.nan)
    out = _numbers(t, col, "length", allow_empty=True)
    neg = np.flatnonzero(out < 0)
    if len(neg):
        i = int(neg[0])
        raise InputError(f"{t.what('length', col)} {t.rows[i][col].strip()!r} is negative", t.path, t.lines[i])
    return out * scale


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
    nonfinite[idx[~np.all(np.isfinite(coords), axis=1)]] = True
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
        raise InputError("geometry has a non-finite coordinate", t.path, line)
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


def _columns_text(header, limit: int = 120) -> str:
    """The header's column names for a message, cut short if the 'header' is not one."""
    text = ", ".join(h.strip() for h in header)
    return text if len(text) <= limit else text[:limit] + "..."
