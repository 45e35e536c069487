"""The map file: one versioned JSON document that every command takes with ``--map``.

Layout (format version 1)::

    {"format": "pipeloc-map", "version": 1, "units": "m",
     "nodes": {"id": [...], "x": [...], "y": [...]},
     "links": {"id": [...], "u": [...], "v": [...], "length": [...],
               "geometry": [[x0, y0, x1, y1, ...], ...]},
     "provenance": {...}}

``u``/``v`` are node indices (positions in the node arrays), ``length`` the
along-pipe length, ``geometry`` the flattened polyline whose first and last
vertex are the end nodes. JSON keeps the file readable, diffable and exact:
floats are written with ``repr`` precision, so a round trip is bit-exact.
"""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from ..errors import InputError
from ..io import atomic_write_bytes, open_input
from .model import HybridMap

MAP_FORMAT = "pipeloc-map"
MAP_VERSION = 1


def map_to_dict(hmap: HybridMap, provenance: dict | None = None) -> dict:
    geoms = [hmap.link_geometry(l).reshape(-1).tolist() for l in range(hmap.n_links)]
    return {
        "format": MAP_FORMAT,
        "version": MAP_VERSION,
        "units": "m",
        "nodes": {
            "id": list(hmap.node_id),
            "x": hmap.node_xy[:, 0].tolist(),
            "y": hmap.node_xy[:, 1].tolist(),
        },
        "links": {
            "id": list(hmap.link_id),
            "u": hmap.link_u.tolist(),
            "v": hmap.link_v.tolist(),
            "length": hmap.link_length.tolist(),
            "geometry": geoms,
        },
        "provenance": provenance or {},
    }


def map_to_bytes(hmap: HybridMap, provenance: dict | None = None) -> bytes:
    return (json.dumps(map_to_dict(hmap, provenance), separators=(",", ":"), allow_nan=False) + "\n").encode()


def map_from_dict(doc, where: str = "map") -> HybridMap:
    if not isinstance(doc, dict) or doc.get("format") != MAP_FORMAT:
        raise InputError("not a pipeloc map file", where)
    if doc.get("version") != MAP_VERSION:
        raise InputError(f"map format version {doc.get('version')!r} is not supported (this pipeloc reads version {MAP_VERSION})", where)
    try:
        nodes, links = doc["nodes"], doc["links"]
        node_xy = np.column_stack([np.asarray(nodes["x"], float), np.asarray(nodes["y"], float)])
        geoms = [np.asarray(g, float).reshape(-1, 2) for g in links["geometry"]]
        return HybridMap.from_parts(
            node_xy,
            links["u"],
            links["v"],
            links["length"],
            geoms,
            node_id=nodes["id"],
            link_id=links["id"],
        )
    except (KeyError, TypeError, ValueError, IndexError, OverflowError) as e:
        raise InputError(f"map file is corrupt ({type(e).__name__}: {str(e)[:200]})", where) from None


def map_from_bytes(data: bytes, where: str = "map") -> HybridMap:
    if not data.strip():
        raise InputError("map file is empty", where)
    if data.startswith(b"\x89MCAP"):
        raise InputError("is an MCAP log, not a map file", where)
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):  # JSONDecodeError, UnicodeDecodeError; nesting too deep
        raise InputError("map file is truncated or corrupt (not valid JSON)", where) from None
    return map_from_dict(doc, where)


def write_map(hmap: HybridMap, path, provenance: dict | None = None, force: bool = False) -> None:
    atomic_write_bytes(path, map_to_bytes(hmap, provenance), force=force)


def read_map(path) -> HybridMap:
    with open_input(path, "map file") as f:
        data = f.read()
    return map_from_bytes(data, os.fspath(path))


def map_hash(data: bytes) -> str:
    return "sha256:" + hashlib.sha256(data).hexdigest()
