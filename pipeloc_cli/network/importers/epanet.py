"""The EPANET input form (``.inp``): the geometry sections read directly.

pipeloc needs a network's geometry only, so it reads the sections that hold
it and nothing else: ``[JUNCTIONS]``, ``[RESERVOIRS]`` and ``[TANKS]`` (nodes),
``[PIPES]``, ``[PUMPS]`` and ``[VALVES]`` (links), ``[COORDINATES]``,
``[VERTICES]`` and the flow units of ``[OPTIONS]``. Every other section
(``[RULES]``, ``[CONTROLS]``, ``[PATTERNS]``, ``[CURVES]``, ...) is skipped
unread, so a rule such as ``IF SYSTEM CLOCKTIME >= 6 AM``, which hydraulic
readers such as wntr cannot parse, does not stop an import. A file without
``[OPTIONS]`` has EPANET's default flow units, GPM. The result is what wntr
gives for the same file (a test checks it): nodes in the order junctions,
reservoirs, tanks; links in the order pipes, pumps, valves; pipe lengths in
metres. Every mistake names the file and the line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ...errors import InputError
from .raw import FOOT, MAX_ABS, UNIT_SCALE, US_FLOW_UNITS, RawNetwork, _flatten_geometries

SI_FLOW_UNITS = ("LPS", "LPM", "MLD", "CMH", "CMD", "CMS")
DEFAULT_FLOW_UNITS = "GPM"  # EPANET's, when [OPTIONS] does not say
NODE_SECTIONS = ("[JUNCTIONS]", "[RESERVOIRS]", "[TANKS]")
LINK_SECTIONS = ("[PIPES]", "[PUMPS]", "[VALVES]")
READ = NODE_SECTIONS + LINK_SECTIONS + ("[COORDINATES]", "[VERTICES]", "[OPTIONS]")


def _sections(path: Path) -> dict:
    """{section: [(line number, fields)]} of the sections pipeloc reads; comments and blank lines dropped."""
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    out = {s: [] for s in READ}
    current = None
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.split(";", 1)[0].strip()
        if not s:
            continue
        if s.startswith("["):
            name = s.split()[0].upper()
            current = out.get(name)
            continue
        if current is not None:
            current.append((n, s.split()))
    return out


def _number(text: str, what: str, path: Path, line: int) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{what} {text!r} is not a number", path, line) from None
    if not math.isfinite(v):
        raise InputError(f"{what} is {text!r}: it must be a finite number", path, line)
    if abs(v) > MAX_ABS:
        raise InputError(f"{what} {text!r} is out of range: at most {MAX_ABS:g} in size", path, line)
    return v


def _flow_units(options: list, path: Path) -> tuple[str, int | None]:
    for n, f in options:
        if f[0].upper() == "UNITS":
            if len(f) < 2:
                raise InputError("UNITS without a value", path, n)
            return f[1].upper(), n
    return DEFAULT_FLOW_UNITS, None


def read_epanet(path, units: str | None = None) -> RawNetwork:
    """Form 3: an EPANET .inp file.

    Junctions, tanks and reservoirs are nodes; pipes, pumps and valves are
    links, their polylines from [VERTICES]. Pipe lengths are converted to
    metres from the file's units (feet for US customary flow units);
    coordinates stay in the file's units, so ``units`` ("m" or "ft") scales
    them. Without ``units``, feet are inferred when the flow units are US
    customary (CFS, GPM, MGD, IMGD, AFD). Pumps and valves have no length:
    their polyline length is used.
    """
    path = Path(path)
    sec = _sections(path)
    notes = []
    flow_units, units_line = _flow_units(sec["[OPTIONS]"], path)
    if flow_units not in US_FLOW_UNITS + SI_FLOW_UNITS:
        raise InputError(f"unknown flow units {flow_units!r} (EPANET has {', '.join(US_FLOW_UNITS + SI_FLOW_UNITS)})",
                         path, units_line)
    if units is None:
        units = "ft" if flow_units in US_FLOW_UNITS else "m"
        if units_line is None:
            notes.append(f"no UNITS in [OPTIONS]: EPANET's default flow units {DEFAULT_FLOW_UNITS}")
        if units == "ft":
            notes.append(f"flow units {flow_units} are US customary: coordinates read as feet (--units m to override)")
    scale = UNIT_SCALE[units]
    length_scale = FOOT if flow_units in US_FLOW_UNITS else 1.0  # pipe lengths are in the flow units' system

    node_names, index = [], {}
    for s in NODE_SECTIONS:
        for n, f in sec[s]:
            if f[0] in index:
                raise InputError(f"node {f[0]!r} is defined twice", path, n)
            index[f[0]] = len(node_names)
            node_names.append(f[0])
    if not node_names:
        raise InputError("no nodes in [JUNCTIONS], [RESERVOIRS] or [TANKS]", path)
    xy = np.full((len(node_names), 2), np.nan)
    for n, f in sec["[COORDINATES]"]:
        if len(f) < 3:
            raise InputError("a [COORDINATES] line needs a node and its x and y", path, n)
        k = index.get(f[0])
        if k is None:
            raise InputError(f"[COORDINATES] of node {f[0]!r}, which no node section defines", path, n)
        xy[k] = _number(f[1], "x", path, n), _number(f[2], "y", path, n)
    link_names, links, lengths = [], {}, []
    ends = []
    for s in LINK_SECTIONS:
        for n, f in sec[s]:
            if len(f) < 3:
                raise InputError(f"a {s} line needs an id and its two nodes", path, n)
            if f[0] in links:
                raise InputError(f"link {f[0]!r} is defined twice", path, n)
            for node, what in ((f[1], "start"), (f[2], "end")):
                if node not in index:
                    raise InputError(f"{what} node {node!r} of link {f[0]!r} is not a node of the file", path, n)
            length = math.nan
            if s == "[PIPES]":
                if len(f) < 4:
                    raise InputError(f"pipe {f[0]!r} has no length", path, n)
                length = _number(f[3], "length", path, n)
                if length < 0:
                    raise InputError(f"length {f[3]!r} is negative", path, n)
                length *= length_scale
            links[f[0]] = len(link_names)
            link_names.append(f[0])
            ends.append((index[f[1]], index[f[2]]))
            lengths.append(length)
    if not link_names:
        raise InputError("no links: a network needs at least one pipe", path)
    missing = np.flatnonzero(np.isnan(xy[:, 0]))
    if len(missing):
        raise InputError(f"node {node_names[missing[0]]!r} has no [COORDINATES] entry ({len(missing)} nodes without)", path)
    xy *= scale
    verts: list[list] = [[] for _ in link_names]
    for n, f in sec["[VERTICES]"]:
        if len(f) < 3:
            raise InputError("a [VERTICES] line needs a link and an x and y", path, n)
        k = links.get(f[0])
        if k is None:
            raise InputError(f"[VERTICES] of link {f[0]!r}, which no link section defines", path, n)
        verts[k].append((_number(f[1], "x", path, n), _number(f[2], "y", path, n)))
    uv = np.asarray(ends, dtype=np.int64)
    u, v = uv[:, 0].copy(), uv[:, 1].copy()
    geoms = [np.vstack([xy[u[l]], np.asarray(vs, float).reshape(-1, 2) * scale, xy[v[l]]]) if vs else None
             for l, vs in enumerate(verts)]
    ptr, gxy = _flatten_geometries(xy, u, v, geoms)
    return RawNetwork(
        form="epanet",
        sources=[str(path)],
        node_xy=xy,
        node_id=node_names,
        link_u=u,
        link_v=v,
        link_id=link_names,
        link_length=np.asarray(lengths, dtype=np.float64),
        geom_ptr=ptr,
        geom_xy=gxy,
        units=units,
        notes=notes,
    )
