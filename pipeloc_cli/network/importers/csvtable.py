"""CSV tables as GIS packages export them: read, their columns recognised, their cells parsed.

Column names are matched case-insensitively against the names GIS exports use
(:data:`~.raw.COLUMN_ALIASES`); the delimiter (comma, semicolon or tab) is
taken from the header line; UTF-8 (with or without a BOM) or latin-1. Every
mistake names the file and the line (the header is line 1).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputError
from .raw import COLUMN_ALIASES, DELIMITERS, GEOGRAPHIC, MAX_ABS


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
    if header is None:
        raise InputError("no header line: every line is blank or holds empty fields only", path)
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
    if abs(value) > MAX_ABS:
        raise InputError(f"{what} {s!r} is out of range: at most {MAX_ABS:g} in size", t.path, line)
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
        if np.all(np.isfinite(out)) and np.all(np.abs(out) <= MAX_ABS):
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


def _columns_text(header, limit: int = 120) -> str:
    """The header's column names for a message, cut short if the 'header' is not one."""
    text = ", ".join(h.strip() for h in header)
    return text if len(text) <= limit else text[:limit] + "..."
