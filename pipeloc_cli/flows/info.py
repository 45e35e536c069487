"""Info: what is in a map file or a log, as a plain dict (``pipeloc info --json``).

A log is streamed, never read whole: only its first bytes tell it from a map.
"""

from __future__ import annotations

import contextlib
import io
import sys

import numpy as np

from ..errors import InputError
from ..io import open_input
from ..logs.reader import open_log
from ..logs.summary import summarize_log
from ..network.lengths import length_agreement
from ..network.mapfile import map_from_bytes, map_hash

MCAP_MAGIC = b"\x89MCAP0\r\n"


def map_summary(hmap) -> dict:
    """What ``pipeloc info --json`` prints for a map."""
    deg = np.bincount(hmap.degree) if hmap.n_nodes else np.zeros(0, int)
    xmin, ymin, xmax, ymax = hmap.extent
    sizes = hmap.component_sizes()
    return {
        "kind": "map",
        "nodes": hmap.n_nodes,
        "links": hmap.n_links,
        "total_length_m": hmap.total_length,
        "components": len(sizes),
        "component_sizes": sizes,
        "degree_histogram": {str(d): int(c) for d, c in enumerate(deg) if c},
        "extent": {"xmin": xmin, "ymin": ymin, "xmax": xmax, "ymax": ymax, "width_m": xmax - xmin, "height_m": ymax - ymin},
        "self_loops": int(np.sum(hmap.link_u == hmap.link_v)),
        "length_agreement": length_agreement(hmap.link_length, hmap.poly_length),
    }


class _Prefixed(io.RawIOBase):
    """A stream that gives back bytes already read from it, then the rest."""

    def __init__(self, head: bytes, rest):
        self._head, self._rest = head, rest

    def readable(self):
        return True

    def readinto(self, b):
        if self._head:
            n = min(len(b), len(self._head))
            b[:n] = self._head[:n]
            self._head = self._head[n:]
            return n
        data = self._rest.read(len(b))
        b[: len(data)] = data
        return len(data)


def describe(file) -> tuple[str, dict]:
    """("log", summarize_log dict) or ("map", map_summary dict with its hash) of a path or ``-``."""
    name = "-" if str(file) == "-" else str(file)
    stream = sys.stdin.buffer if name == "-" else open_input(file)
    with contextlib.nullcontext(stream) if name == "-" else stream:
        head = stream.read(len(MCAP_MAGIC))
        if not head:
            raise InputError("is empty: neither a map file nor a log", name)
        if head == MCAP_MAGIC:
            return "log", summarize_log(open_log(_Prefixed(head, stream), "-") if name == "-" else file)
        data = head + stream.read()
    d = map_summary(map_from_bytes(data, name))
    d["hash"] = map_hash(data)
    return "map", d
