"""The log's Foxglove messages against Foxglove's own JSON schemas."""

from __future__ import annotations

import copy
import io
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator
from mcap.reader import make_reader

from pipeloc_cli.logs import schema as S
from pipeloc_cli.logs.foxglove import pose_in_frame, pose_in_frame_json, poses_in_frame_json, scene_update
from pipeloc_cli.logs.writer import LogWriter
from pipeloc_cli.network.mapfile import map_to_bytes
from pipeloc_cli.network.model import HybridMap

SHARED = Path(__file__).resolve().parents[2] / "shared" / "foxglove-schemas"
FILES = {"foxglove.SceneUpdate": "SceneUpdate.json", "foxglove.PoseInFrame": "PoseInFrame.json",
         "foxglove.PosesInFrame": "PosesInFrame.json"}


def foxglove_schema(name: str) -> dict:
    """Foxglove's schema file: from the shared folder, else the copy shipped in the package."""
    p = SHARED / FILES[name]
    if p.exists():
        return json.loads(p.read_text())
    return json.loads(resources.files("pipeloc_cli").joinpath("data", "foxglove", FILES[name]).read_text())


def strict(schema: dict) -> dict:
    """Foxglove's schema with every object closed and every property required.

    Foxglove's schemas accept unknown and missing fields; closing them makes a
    misspelt or forgotten field fail, since pipeloc writes every field.
    """
    s = copy.deepcopy(schema)

    def close(node):
        if isinstance(node, dict):
            if node.get("type") == "object" and "properties" in node:
                node["additionalProperties"] = False
                node["required"] = sorted(node["properties"])
            for v in node.values():
                close(v)
        elif isinstance(node, list):
            for v in node:
                close(v)

    close(s)
    return s


def validator(name: str) -> Draft202012Validator:
    return Draft202012Validator(strict(foxglove_schema(name)))


def curved_map():
    curve = np.array([[100, 0], [118, 20], [121, 40], [100, 60]], float)
    return HybridMap.from_parts([[0, 0], [100, 0], [100, 60], [-3.25, 61.0004]], [0, 1, 2, 3], [1, 2, 3, 0],
                                geometries=[None, curve, None, None])


def test_packaged_schemas_are_foxglove_files():
    assert resources.files("pipeloc_cli").joinpath("data", "foxglove", "LICENSE").read_text().startswith("MIT License")
    if not all((SHARED / fname).exists() for fname in FILES.values()):
        pytest.skip(f"Foxglove's schemas are not beside the repository ({SHARED})")
    for name, fname in FILES.items():
        assert S.schema_bytes(name) == (SHARED / fname).read_bytes()


def test_scene_update_valid_and_draws_every_segment():
    m = curved_map()
    msg = json.loads(S.dumps(scene_update(m, "true", "sha256:x")))
    validator("foxglove.SceneUpdate").validate(msg)
    (entity,) = msg["entities"]
    assert entity["frame_id"] == "map" and entity["id"] == "true"
    (line,) = entity["lines"]
    assert line["type"] == 2  # LINE_LIST
    pts = np.array([[p["x"], p["y"]] for p in line["points"]])
    idx = np.array(line["indices"]).reshape(-1, 2)
    drawn = {tuple(sorted(map(tuple, pts[i]))) for i in idx}
    want = set()
    for l in range(m.n_links):
        g = m.link_geometry(l)
        for a, b in zip(g[:-1], g[1:]):
            want.add(tuple(sorted([tuple(np.round(a, 3) + 0.0), tuple(np.round(b, 3) + 0.0)])))
    assert drawn == want
    assert np.abs(pts - np.round(pts, 3)).max() == 0 and len(pts) == len(np.unique(pts, axis=0))


_small = st.sampled_from([5e-5, -2e-7, 1e-310, 0.0, -0.0])  # where orjson's text of a float is not repr's


@settings(max_examples=100, deadline=None)
@given(st.floats(-10, 10) | _small, st.floats(allow_nan=False, allow_infinity=False) | _small,
       st.floats(allow_nan=False, allow_infinity=False) | _small, st.integers(1, 10**6),
       st.none() | st.integers(0, 2**63 - 1))
def test_pose_in_frame_valid_and_rotates_by_theta(theta, x, y, step, stamp):
    text = pose_in_frame_json(step, x, y, theta, stamp)
    assert text == S.dumps(pose_in_frame(step, x, y, theta, stamp)).encode()  # the encoder's bytes
    assert pose_in_frame_json(np.int64(step), np.float64(x), np.float64(y), np.float64(theta), stamp) == text
    msg = json.loads(text)
    validator("foxglove.PoseInFrame").validate(msg)
    want = {"sec": step, "nsec": 0} if stamp is None else {"sec": stamp // 10**9, "nsec": stamp % 10**9}
    assert msg["timestamp"] == want and msg["frame_id"] == "map"
    q = msg["pose"]["orientation"]
    assert q["x"] == 0.0 and q["y"] == 0.0
    assert math.isclose(q["z"] ** 2 + q["w"] ** 2, 1.0, rel_tol=1e-12)
    # The quaternion turns +x into the heading theta (rotation about z: angle 2*atan2(z, w)).
    ex = (q["w"] ** 2 - q["z"] ** 2, 2 * q["w"] * q["z"])
    assert math.isclose(ex[0], math.cos(theta), abs_tol=1e-12) and math.isclose(ex[1], math.sin(theta), abs_tol=1e-12)


@pytest.mark.parametrize("small", [False, True])  # True: a particle where orjson's text of a float is not repr's
def test_poses_in_frame_valid(small):
    xyt = np.random.default_rng(0).normal(size=(50, 3)) * [100, 100, 3]
    if small:
        xyt[7] = [3e-5, -1e-9, 2e-6]
    data = poses_in_frame_json(9, xyt)
    msg = json.loads(data)
    validator("foxglove.PosesInFrame").validate(msg)
    assert msg["timestamp"] == {"sec": 9, "nsec": 0} and len(msg["poses"]) == 50
    # The bytes the dict encoder writes for the same message.
    poses = [pose_in_frame(9, x, y, t)["pose"] for x, y, t in xyt]
    assert S.dumps({"timestamp": {"sec": 9, "nsec": 0}, "frame_id": "map", "poses": poses}).encode() == data
    with pytest.raises(ValueError):
        poses_in_frame_json(1, np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError):
        pose_in_frame_json(1, 0.0, float("inf"), 0.0)


@settings(max_examples=80, deadline=None)
@given(n=st.integers(0, 40), seed=st.integers(0, 2**32 - 1), small=st.booleans(), step=st.integers(1, 10**6),
       stamp=st.none() | st.integers(0, 2**63 - 1))
def test_poses_in_frame_are_the_encoders_bytes(n, seed, small, step, stamp):
    """Any number of particles, any values (some whose orjson text is not repr's), either clock: the bytes
    the standard encoder writes of the message's dicts."""
    rng = np.random.default_rng(seed)
    xyt = rng.normal(size=(n, 3)) * rng.choice([1e-6, 1.0, 100.0, 1e6], size=(n, 3)) * [1, 1, 3]
    if small and n:
        xyt[rng.integers(0, n)] = [3e-5, -0.0, 2e-6]
    h = 0.5 * xyt[:, 2]
    w, z = np.cos(h), np.sin(h)  # the quaternion as poses_in_frame_json computes it, over the array
    poses = [{"position": {"x": float(x), "y": float(y), "z": 0.0},
              "orientation": {"x": 0.0, "y": 0.0, "z": float(zz), "w": float(ww)}}
             for (x, y, _), ww, zz in zip(xyt, w, z)]
    ts = {"sec": step, "nsec": 0} if stamp is None else {"sec": stamp // 10**9, "nsec": stamp % 10**9}
    want = S.dumps({"frame_id": "map", "poses": poses, "timestamp": ts}).encode()
    assert poses_in_frame_json(step, xyt, stamp) == want


def test_every_foxglove_message_of_a_log_validates():
    m = curved_map()
    b = map_to_bytes(m)
    buf = io.BytesIO()
    with LogWriter(buf, {"seed": 0}, b, b) as w:
        for t in range(1, 6):
            w.write_step({"step": t, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"},
                         {"step": t, "element": "link", "index": 0, "x": 5.0 * t, "d": 1, "gx": 5.0 * t, "gy": 0.0,
                          "theta": 0.0, "event": "none", "distance": 5.0})
            w.write_estimate("hybrid", t, {"step": t, "element": "link", "index": 0, "x": 5.0, "d": 1, "gx": 5.0 * t,
                                           "gy": 1.0, "theta": 0.3, "spread": 2.0}, np.zeros((4, 3)))
    seen = set()
    for sch, ch, msg in make_reader(io.BytesIO(buf.getvalue())).iter_messages():
        if sch.name.startswith("foxglove."):
            assert json.loads(sch.data) == foxglove_schema(sch.name)  # registered with Foxglove's own schema
            doc = json.loads(msg.data)
            validator(sch.name).validate(doc)
            stamp = doc["entities"][0]["timestamp"] if sch.name == "foxglove.SceneUpdate" else doc["timestamp"]
            assert stamp["sec"] * 10**9 + stamp["nsec"] == msg.log_time
            seen.add((ch.topic, sch.name))
    assert seen == {("/map/true", "foxglove.SceneUpdate"), ("/map/believed", "foxglove.SceneUpdate"),
                    ("/truth/pose", "foxglove.PoseInFrame"), ("/estimate/hybrid/pose", "foxglove.PoseInFrame"),
                    ("/estimate/hybrid/particles", "foxglove.PosesInFrame")}
