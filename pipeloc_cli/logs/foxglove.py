"""Foxglove messages of a log: poses, particles and the maps as scenes, in frame ``map``.

JSON encodings of ``foxglove.PoseInFrame``, ``foxglove.PosesInFrame`` and
``foxglove.SceneUpdate`` (schemas in package data, from Foxglove's own
repository). The pose encoders give the bytes of
:func:`pipeloc_cli.logs.schema.dumps` of the dicts, by orjson where its
text is dumps' (:mod:`.jsonio`), else by a template: they are written with
every truth and estimate.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import orjson

from .. import jsonio
from ..network.mapfile import map_from_bytes, map_hash
from . import schema as S

_INF = math.inf


def _stamp(step: int, stamp_ns: int | None = None) -> dict:
    """A Foxglove time: step seconds on the step clock, or ``stamp_ns`` on a recording's clock."""
    if stamp_ns is None:
        return {"sec": int(step), "nsec": 0}
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _quat_z(theta: float) -> dict:
    """Quaternion of a rotation by theta about +z (the map is planar)."""
    h = 0.5 * float(theta)
    return {"x": 0.0, "y": 0.0, "z": math.sin(h), "w": math.cos(h)}


def pose_in_frame(step: int, gx: float, gy: float, theta: float, stamp_ns: int | None = None) -> dict:
    """A foxglove.PoseInFrame in frame "map" at step ``step`` (or at ``stamp_ns``, a recording's time)."""
    return {
        "timestamp": _stamp(step, stamp_ns),
        "frame_id": S.FRAME_ID,
        "pose": {"position": {"x": float(gx), "y": float(gy), "z": 0.0}, "orientation": _quat_z(theta)},
    }


def pose_in_frame_json(step: int, gx: float, gy: float, theta: float, stamp_ns: int | None = None) -> bytes:
    """pose_in_frame's JSON: the bytes of dumps(), several times faster (written with every truth and
    estimate, it is the hottest message of a log)."""
    x, y, h = float(gx), float(gy), 0.5 * float(theta)
    if stamp_ns is None:
        sec, nsec = int(step), 0
    else:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    # orjson where each float is jsonio.repr_like (written out: this runs twice a step).
    if (1e-4 <= abs(x) < _INF or x == 0.0) and (1e-4 <= abs(y) < _INF or y == 0.0) and abs(h) < _INF:
        w, z = math.cos(h), math.sin(h)
        if (1e-4 <= abs(w) or w == 0.0) and (1e-4 <= abs(z) or z == 0.0):
            b = jsonio.dumps_sorted({"frame_id": S.FRAME_ID, "pose": {
                "orientation": {"w": w, "x": 0.0, "y": 0.0, "z": z}, "position": {"x": x, "y": y, "z": 0.0}},
                "timestamp": {"nsec": nsec, "sec": sec}})  # the keys in sorted order, as dumps() writes them
            if b is not None:
                return b
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(h)):
        raise ValueError(f"non-finite pose ({gx}, {gy}, {theta})")
    w, z = math.cos(h), math.sin(h)
    return (
        f'{{"frame_id":"{S.FRAME_ID}","pose":{{"orientation":{{"w":{w!r},"x":0.0,"y":0.0,"z":{z!r}}},'
        f'"position":{{"x":{x!r},"y":{y!r},"z":0.0}}}},"timestamp":{{"nsec":{nsec},"sec":{sec}}}}}'
    ).encode()


# A pose of foxglove.PosesInFrame's JSON, around its floats w, z, x and y (dumps' text, keys sorted), the
# text between one pose's y and the next one's w, and the frame's name as JSON.
_POSE_TEXT = (b'{"orientation":{"w":', b',"x":0.0,"y":0.0,"z":', b'},"position":{"x":', b',"y":', b',"z":0.0}}')
_POSE_NEXT = b"," + _POSE_TEXT[0]
_POSE_CYCLE = [*_POSE_TEXT[1:4], _POSE_TEXT[4] + _POSE_NEXT]
_FRAME_JSON = jsonio.dumps(S.FRAME_ID).encode()


def poses_in_frame_json(step: int, xyt: np.ndarray, stamp_ns: int | None = None) -> bytes:
    """A foxglove.PosesInFrame of particles (M, 3) [x, y, theta]: the bytes of dumps() of its dicts.

    The one message whose size grows with the number of particles.
    """
    xyt = np.asarray(xyt, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(xyt)):
        raise ValueError("non-finite particle pose")
    h = 0.5 * xyt[:, 2]
    wzxy = np.stack([np.cos(h), np.sin(h), xyt[:, 0], xyt[:, 1]], axis=1)  # each pose's floats in the text's order
    ts = _stamp(step, stamp_ns)
    text = None
    if len(wzxy):
        # orjson writes a float64 array's floats as it writes Python's floats, and all of them in one call: their
        # text, its brackets dropped, split at the commas, is each float's; repr's where the float is
        # jsonio.repr_like, and the few that are not (a heading's sine near 0 among thousands) are written again.
        try:
            text = orjson.dumps(wzxy, option=orjson.OPT_SERIALIZE_NUMPY)
        except orjson.JSONEncodeError:  # an orjson that cannot write this numpy's arrays: the text below
            pass
    if text is not None:
        tokens = text.replace(b"[", b"").replace(b"]", b"").split(b",")
        a = np.abs(wzxy).ravel()
        for i in np.flatnonzero((a < 1e-4) & (a != 0.0)).tolist():
            tokens[i] = repr(float(wzxy.flat[i])).encode()
        pieces = [b""] * (2 * len(tokens))
        pieces[0::2] = tokens
        pieces[1::2] = _POSE_CYCLE * len(wzxy)
        poses = _POSE_TEXT[0] + b"".join(pieces)[: -len(_POSE_NEXT)]  # less the start of a pose after the last
        return b'{"frame_id":%b,"poses":[%b],"timestamp":{"nsec":%d,"sec":%d}}' % (_FRAME_JSON, poses, ts["nsec"],
                                                                                     ts["sec"])
    cols = wzxy[:, [2, 3, 0, 1]].tolist()  # x, y, w, z of each pose
    poses = ",".join(
        f'{{"orientation":{{"w":{w!r},"x":0.0,"y":0.0,"z":{z!r}}},"position":{{"x":{x!r},"y":{y!r},"z":0.0}}}}'
        for x, y, w, z in cols
    )
    return f'{{"frame_id":"{S.FRAME_ID}","poses":[{poses}],"timestamp":{{"nsec":{ts["nsec"]},"sec":{ts["sec"]}}}}}'.encode()


_MAP_COLORS = {
    "true": {"r": 0.25, "g": 0.55, "b": 0.95, "a": 1.0},
    "believed": {"r": 1.0, "g": 0.6, "b": 0.1, "a": 1.0},
}


def scene_update(hmap, entity_id: str, map_hash_str: str = "", stamp_ns: int = 0) -> dict:
    """A foxglove.SceneUpdate drawing every link polyline as one LINE_LIST primitive.

    Kept compact: vertices are rounded to the millimetre (the exact map is
    the attachment) and shared between links through ``indices``.
    """
    ptr = hmap.geom_ptr
    xy = np.round(np.asarray(hmap.geom_xy, dtype=np.float64), 3) + 0.0  # + 0.0 turns -0.0 into 0.0
    first = np.ones(len(xy), dtype=bool)
    if len(xy):
        first[ptr[1:] - 1] = False  # a segment starts at every vertex but a link's last
    starts = np.flatnonzero(first)
    uniq, inv = np.unique(xy, axis=0, return_inverse=True) if len(xy) else (np.zeros((0, 2)), np.zeros(0, int))
    inv = np.asarray(inv).reshape(-1)
    idx = np.column_stack([inv[starts], inv[starts + 1]]).reshape(-1)
    points = [{"x": x, "y": y, "z": 0.0} for x, y in uniq.tolist()]
    identity = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    line = {
        "type": 2,  # LINE_LIST
        "pose": identity,
        "thickness": 2.0,
        "scale_invariant": True,
        "points": points,
        "color": _MAP_COLORS.get(entity_id, _MAP_COLORS["true"]),
        "colors": [],
        "indices": idx.tolist(),
    }
    entity = {
        "timestamp": _stamp(0, stamp_ns),
        "frame_id": S.FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "map", "value": entity_id}, {"key": "hash", "value": map_hash_str}],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": [line],
        "triangles": [],
        "texts": [],
        "models": [],
    }
    return {"deletions": [], "entities": [entity]}


@lru_cache(maxsize=4)
def scene_bytes(map_bytes: bytes, entity_id: str, stamp_ns: int = 0) -> bytes:
    # Cached: every trajectory of a simulate run draws the same two maps.
    hmap = map_from_bytes(map_bytes, entity_id + ".map")
    return S.dumps(scene_update(hmap, entity_id, map_hash(map_bytes), stamp_ns)).encode()
