"""The EPANET input form (``.inp``), read through wntr (the ``epanet`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import InputError
from .raw import UNIT_SCALE, US_FLOW_UNITS, RawNetwork, _flatten_geometries


def read_epanet(path, units: str | None = None) -> RawNetwork:
    """Form 3: an EPANET .inp file through wntr.

    Junctions, tanks and reservoirs are nodes; pipes, pumps and valves are
    links, their polylines from [VERTICES]. wntr gives pipe lengths in metres
    whatever the file's units; coordinates stay in the file's units, so
    ``units`` ("m" or "ft") scales them. Without ``units``, feet are inferred
    when the flow units are US customary (CFS, GPM, MGD, IMGD, AFD).
    Pumps and valves have no length: their polyline length is used.
    """
    path = Path(path)
    try:
        import wntr
    except ImportError:
        raise InputError("reading EPANET files needs the epanet extra: pip install 'pipeloc[epanet]'", path) from None
    import logging
    import warnings

    logger = logging.getLogger("wntr")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            wn = wntr.network.WaterNetworkModel(str(path))
    except Exception as e:  # wntr reports a bad file with many exception types
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"not a readable EPANET file ({msg})", path) from None
    finally:
        logger.setLevel(level)

    notes = []
    flow_units = str(getattr(wn.options.hydraulic, "inpfile_units", "") or "").upper()
    if units is None:
        units = "ft" if flow_units in US_FLOW_UNITS else "m"
        if units == "ft":
            notes.append(f"flow units {flow_units} are US customary: coordinates read as feet (--units m to override)")
    scale = UNIT_SCALE[units]

    node_names = list(wn.node_name_list)
    if not node_names:
        raise InputError("no nodes in [JUNCTIONS], [TANKS] or [RESERVOIRS]", path)
    index = {s: i for i, s in enumerate(node_names)}
    # wntr puts a node without coordinates at (0, 0): find them in the file itself.
    located = _coordinate_ids(path)
    missing = [s for s in node_names if s not in located]
    if missing:
        raise InputError(f"node {missing[0]!r} has no [COORDINATES] entry ({len(missing)} nodes without)", path)
    xy = np.array([tuple(wn.get_node(s).coordinates) for s in node_names], dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(xy)):
        bad = node_names[int(np.flatnonzero(~np.all(np.isfinite(xy), axis=1))[0])]
        raise InputError(f"node {bad!r} has a non-finite coordinate", path)
    xy *= scale

    link_names = list(wn.link_name_list)
    if not link_names:
        raise InputError("no links: a network needs at least one pipe", path)
    u = np.empty(len(link_names), dtype=np.int64)
    v = np.empty(len(link_names), dtype=np.int64)
    length = np.full(len(link_names), np.nan)
    geoms = []
    for l, s in enumerate(link_names):
        link = wn.get_link(s)
        u[l], v[l] = index[link.start_node_name], index[link.end_node_name]
        if link.link_type == "Pipe":
            length[l] = float(link.length)  # metres: wntr converts
        verts = list(getattr(link, "vertices", None) or [])
        geoms.append(np.vstack([xy[u[l]], np.asarray(verts, float).reshape(-1, 2) * scale, xy[v[l]]]) if verts else None)
    ptr, gxy = _flatten_geometries(xy, u, v, geoms)
    return RawNetwork(
        form="epanet",
        sources=[str(path)],
        node_xy=xy,
        node_id=node_names,
        link_u=u,
        link_v=v,
        link_id=link_names,
        link_length=length,
        geom_ptr=ptr,
        geom_xy=gxy,
        units=units,
        notes=notes,
    )


def _coordinate_ids(path: Path) -> set[str]:
    """Node ids listed in the [COORDINATES] section of an .inp file."""
    ids, inside = set(), False
    with open(path, encoding="latin-1") as f:
        for line in f:
            s = line.split(";", 1)[0].strip()
            if not s:
                continue
            if s.startswith("["):
                inside = s.upper().startswith("[COORDINATES]")
                continue
            if inside:
                ids.add(s.split()[0])
    return ids
