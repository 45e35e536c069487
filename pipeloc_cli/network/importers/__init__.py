"""Read the files water utilities have into a raw pipe network.

Three input forms, recognised from the files themselves:

1. a node table and a link table, ``NODES.csv LINKS.csv`` in either order
   (node id, x, y; link id, start node, end node, optional length, optional
   WKT geometry), as GIS packages export them;
2. one or more tables of pipe geometries with a WKT column (``LINESTRING`` or
   ``MULTILINESTRING``), as QGIS "save as CSV, geometry as WKT" or ``ogr2ogr``
   write them; the nodes are the pipe ends, joined later by snapping
   (:func:`pipeloc_cli.network.simplify.simplify`);
3. an EPANET ``.inp`` file, read with wntr (the ``epanet`` extra).

Column names are matched case-insensitively against the names GIS exports use
(:data:`COLUMN_ALIASES`); the delimiter (comma, semicolon or tab) is taken
from the header line. Every mistake in a file raises
:class:`~pipeloc_cli.errors.InputError` naming the file and, where there is
one, the line (the header is line 1).

The result is a :class:`RawNetwork`: flat numpy arrays in metres, links'
polylines as one vertex array with row pointers, no simplification yet.
"""

from __future__ import annotations

import os
from pathlib import Path

from ...errors import InputError
from ..simplify import DEFAULT_CORNER_ANGLE, DEFAULT_SNAP, simplify
from .epanet import read_epanet
from .raw import UNIT_SCALE, RawNetwork
from .csvtable import _classify, _columns_text, _read_table
from .nodelinks import read_node_link_tables
from .wkt import read_wkt_tables

__all__ = ["RawNetwork", "import_network", "read_network"]


def _refuse_pipeloc_file(path) -> None:
    """A map file or a log given as import input: say what it is instead of parsing it as CSV."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError:
        return  # _read_table reports it
    if head.startswith(b"\x89MCAP"):
        raise InputError("is an MCAP log, not a network to import", path)
    if head.lstrip().startswith(b'{"format":"pipeloc-map"'):
        raise InputError("is already a pipeloc map file (pipeloc info shows it); import reads CSV or EPANET", path)


def read_network(sources, units: str | None = None, snap: float = 0.5) -> RawNetwork:
    """Read one input form, recognised from the files: see the module docstring.

    ``units`` is "m", "ft" or None (metres for CSV; for EPANET inferred from
    the flow units). ``snap`` (metres) is the distance within which parts of a
    MULTILINESTRING count as touching.
    """
    paths = [Path(s) for s in sources]
    if not paths:
        raise InputError("no input files given")
    if units is not None and units not in UNIT_SCALE:
        raise InputError(f"unknown units {units!r} (use m or ft)")
    for p in paths:
        _check_readable(p)
    epanet = [p for p in paths if _is_epanet(p)]
    if epanet:
        if len(paths) != 1:
            raise InputError("an EPANET file is read on its own; give it as the only SOURCE", epanet[0])
        return read_epanet(paths[0], units)
    for p in paths:
        _refuse_pipeloc_file(p)
    tables = [_read_table(p) for p in paths]
    kinds = [_classify(t) for t in tables]
    if all(k == "pipes" for k in kinds):
        return read_wkt_tables(tables, units, snap)
    if len(tables) == 2 and set(kinds) == {"links", "nodes"}:
        nodes, links = (tables[0], tables[1]) if kinds[0] == "nodes" else (tables[1], tables[0])
        return read_node_link_tables(nodes, links, units, snap)
    for t, k in zip(tables, kinds):
        if k is None:
            raise InputError(
                "neither a node table (id, x, y), a link table (start_node, end_node) nor a pipe table "
                f"with a WKT column (columns found: {_columns_text(t.header)})",
                t.path,
            )
    if len(tables) == 1:
        what = {"nodes": "a node table", "links": "a link table"}[kinds[0]]
        raise InputError(f"is {what}; give both tables: pipeloc import-map NODES.csv LINKS.csv -o MAP", tables[0].path)
    if len(tables) == 2 and kinds[0] == kinds[1]:
        raise InputError(f"both files are {kinds[0]} tables; give one node table and one link table", tables[1].path)
    raise InputError(
        "expected one EPANET file, pipe tables with a WKT column, or one node table and one link table "
        f"(got {', '.join(f'{t.path} ({k})' for t, k in zip(tables, kinds))})"
    )


def _check_readable(p: Path) -> None:
    if not p.exists():
        raise InputError("no such file", p)
    if p.is_dir():
        raise InputError("is a directory, not a file", p)
    if not os.access(p, os.R_OK):
        raise InputError("permission denied", p)


def _is_epanet(p: Path) -> bool:
    if p.suffix.lower() == ".inp":
        return True
    with open(p, "rb") as f:
        head = f.read(4096)
    for line in head.decode("latin-1").splitlines():
        s = line.strip()
        if s and not s.startswith(";"):
            return s.upper() in ("[TITLE]", "[JUNCTIONS]")
    return False


def import_network(
    sources,
    units: str | None = None,
    snap: float = DEFAULT_SNAP,
    corner_angle_deg: float = DEFAULT_CORNER_ANGLE,
    keep_all_components: bool = False,
    progress=None,
    lengths: str = "column",
):
    """Read any input form and simplify it (paper II-A): what ``pipeloc import-map`` does before writing.

    ``lengths``: ``column`` (the source's length column where it has one) or
    ``geometry`` (every link's polyline length). Returns ``(HybridMap, ImportReport)``.
    """
    if progress:
        progress("reading " + ", ".join(str(s) for s in sources))
    raw = read_network(sources, units=units, snap=snap)
    return simplify(raw, snap=snap, corner_angle_deg=corner_angle_deg, keep_all_components=keep_all_components,
                    progress=progress, lengths=lengths)
