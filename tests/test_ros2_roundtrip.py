"""The ROS 2 path end to end: simulate --ros2 -> import-log -> localize -> score, against the native path.

The bag holds the robot of ``pipeloc simulate`` as raw streams (sim/sensors.py):
the same trajectory, the same measurements. Rebuilt from the streams, the steps
must be the robot's own: same end time (within one odometry period), dx within
1 mm (distances are interpolated exactly), turn and bend within 1 mrad (the
gyro integrates to the measured headings), same z. docs/ros2.md names the steps that
differ by design, and how: a node step whose odometry overshoots dx is cut at
dx first (split), a node step without odometry joins the step before
(merged), and a polyline vertex within the turn window moves its bend into
the turn. Those are counted, the rest must match.

The filters are run on both paths with the same seed; the hybrid filter's
error rate may differ by no more than 0.05 (3 or 4 of 70 steps: a transient
divergence after one of the steps above). benchmarks/bench_ros2_roundtrip.py
measures the difference over many trajectories, for both filters.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeloc_cli.flows.simulate import BAG_TOPICS, bag_streams, load_world, start_argument
from pipeloc_cli.logs.reader import open_log

from conftest import ok

ROOT = Path(__file__).resolve().parents[1]
LTOWN = ROOT / "maps" / "l-town.map"
SEEDS = (1, 2)
STEPS = 70
SPEED = 10.0  # m/s: few messages per step keeps the test fast; the streams' rules do not depend on it
ODOM_PERIOD_NS = 50_000_000


@pytest.fixture(scope="module")
def trips(tmp_path_factory):
    d = tmp_path_factory.mktemp("ros2")
    out = {}
    for seed in SEEDS:
        native, bag, imported = d / f"native-{seed}.mcap", d / f"bag-{seed}.mcap", d / f"imported-{seed}.mcap"
        ok("simulate", "--seed", seed, "--steps", STEPS, "-o", native)
        r = ok("simulate", "--ros2", "--seed", seed, "--steps", STEPS, "--speed", SPEED, "-o", bag)
        start = start_argument(open_log(native).metadata["start_pose"])
        assert f"--start {start}" in r.stderr  # the command tells the user how to import it
        ok("import-log", bag, "--map", LTOWN, "--odom", "/odom", "--imu", "/imu", "--detections", "/node_detector",
           "--truth", "/ground_truth/pose", "--start", start, "-o", imported)
        world = load_world(LTOWN, None, (), seed, STEPS)
        _, run, streams = bag_streams(world, 0, SPEED)
        out[seed] = {"native": native, "bag": bag, "imported": imported, "run": run, "streams": streams, "dir": d}
    return out


def classify(run, step_t, imported):
    """For each of the robot's steps: "same", "split", "merged", "turn window" or "different"."""
    times = np.array([s.time_ns for s in imported])
    kinds = []
    for k, (m, _, trace) in enumerate(run):
        j = int(np.argmin(np.abs(times - step_t[k])))
        got = imported[j].measurement
        same_time = abs(int(times[j]) - int(step_t[k])) <= ODOM_PERIOD_NS
        turn_ok = (got["turn"] is None) == (m["turn"] is None) and (m["turn"] is None or abs(got["turn"] - m["turn"]) <= 1e-3)
        if same_time and abs(got["dx"] - m["dx"]) <= 1e-3 and got["z"] == m["z"]:
            bend_ok = abs(got["bend"] - m["bend"]) <= 1e-3
            kinds.append(("same" if bend_ok else "bend") if turn_ok else "turn window")
        elif m["z"] == "node" and m["dx"] > 5.0 and abs(got["dx"] - (m["dx"] - 5.0)) <= 1e-3 and same_time:
            kinds.append("split")
        elif (m["z"] == "node" and m["dx"] == 0.0) or (
            k + 1 < len(run) and run[k + 1][0]["z"] == "node" and run[k + 1][0]["dx"] == 0.0
        ):
            kinds.append("merged")  # the node step without odometry and the step before it are one
        else:
            kinds.append("different")
    return kinds


def test_rebuilt_steps_are_the_robots_own(trips):
    for seed, t in trips.items():
        imported = list(open_log(t["imported"]).steps())
        kinds = classify(t["run"], t["streams"].step_t, imported)
        assert "different" not in kinds, (seed, [(k, x) for k, x in enumerate(kinds) if x == "different"])
        # "bend": a vertex within 0.1 m (the simulated gyro's ramp) of a step's end shares its bend with the next.
        assert kinds.count("same") >= 0.95 * len(kinds), (seed, {x: kinds.count(x) for x in set(kinds)})
        # A split adds a step, a merge of two removes one.
        assert len(imported) == len(kinds) + kinds.count("split") - kinds.count("merged") // 2


def test_rebuilt_truth_is_the_robots_own(trips):
    """The truth rebuilt from the 20 Hz true pose: positions within one sample's travel, the same events."""
    for t in trips.values():
        native = {s.time_ns: s.truth for s in open_log(t["native"]).steps()}
        by_time = dict(zip(t["streams"].step_t.tolist(), native.values()))
        got = {s.time_ns: s.truth for s in open_log(t["imported"]).steps()}
        near = 0
        for ts, tr in got.items():
            k = min(by_time, key=lambda u: abs(u - ts))
            if abs(k - ts) <= ODOM_PERIOD_NS:
                assert np.hypot(tr["gx"] - by_time[k]["gx"], tr["gy"] - by_time[k]["gy"]) <= SPEED / 20.0
                near += 1
        assert near >= 0.95 * len(got)
        ni = json.loads(ok("info", t["native"], "--json").stdout)
        ii = json.loads(ok("info", t["imported"], "--json").stdout)
        assert ii["time_base"] == "recording" and ni["time_base"] == "steps"
        for key in ("detections", "false_positives", "false_negatives", "nodes_passed"):
            assert ii[key] == ni[key], key
        # The true path sampled at 20 Hz, measured to the last step's time (within one odometry period).
        assert ii["distance_m"] == pytest.approx(ni["distance_m"], abs=SPEED / 20.0)


def test_error_rates_are_those_of_the_native_path(trips):
    for seed, t in trips.items():
        rates = {}
        for kind in ("native", "imported"):
            est = t["dir"] / f"{kind}-{seed}.est.mcap"
            ok("localize", t[kind], "--filter", "hybrid", "--seed", 7, "-o", est)
            doc = json.loads(ok("score", est, "--json").stdout)
            rates[kind] = doc["per_log"][0]["filters"]["hybrid"]["error_rate"]
        assert abs(rates["imported"] - rates["native"]) <= 0.05, (seed, rates)


# ------------------------------------------------------- an independent reader
# rosbags has its own MCAP reader, its own CDR decoder and its own copies of the ROS 2 message
# definitions (Humble and Jazzy): what it decodes is what a ROS 2 tool would.
def rosbags_messages(path, check_first: int = 50):
    """{topic: type} and {topic: [(log time, message)]}, decoded with Humble's definitions; the first
    ``check_first`` messages of each topic also with Jazzy's, which must read the same."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    humble, jazzy = get_typestore(Stores.ROS2_HUMBLE), get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with AnyReader([Path(path)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for con, t, raw in reader.messages():
            msgs = out.setdefault(con.topic, [])
            msg = humble.deserialize_cdr(raw, con.msgtype)
            if len(msgs) < check_first:
                assert plain(jazzy.deserialize_cdr(raw, con.msgtype)) == plain(msg)
            msgs.append((t, msg))
    return types, out


def plain(msg):
    """A decoded message's fields as plain data (constants, which distributions add to, left out)."""
    import dataclasses

    if dataclasses.is_dataclass(msg):
        names = [f.name for f in dataclasses.fields(msg) if not f.name.isupper() and not f.name.startswith("__")]
        return {n: plain(getattr(msg, n)) for n in names}
    if isinstance(msg, (list, tuple)):
        return [plain(v) for v in msg]
    return msg.tolist() if hasattr(msg, "tolist") else msg


def yaw(q):
    return np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def test_an_independent_reader_decodes_the_simulated_bag(trips):
    t = trips[SEEDS[0]]
    st = t["streams"]
    types, msgs = rosbags_messages(t["bag"])
    assert types == BAG_TOPICS
    odom, imu, det, truth = (msgs[k] for k in BAG_TOPICS)
    assert [len(odom), len(imu), len(det), len(truth)] == [len(st.odom_t), len(st.imu_t), len(st.det_t), len(st.truth_t)]
    assert [ts for ts, _ in odom] == [stamp_ns(m.header) for _, m in odom] == st.odom_t.tolist()
    assert np.array_equal([[m.pose.pose.position.x, m.pose.pose.position.y] for _, m in odom], st.odom_xy)
    np.testing.assert_allclose(np.unwrap([yaw(m.pose.pose.orientation) for _, m in odom]), st.odom_yaw, atol=1e-9)
    assert np.array_equal([m.twist.twist.linear.x for _, m in odom], st.odom_speed)
    assert {m.header.frame_id for _, m in odom} == {"odom"} and {m.child_frame_id for _, m in odom} == {"base_link"}
    assert [ts for ts, _ in imu] == st.imu_t.tolist()
    assert np.array_equal([m.angular_velocity.z for _, m in imu], st.imu_wz)
    assert {m.orientation_covariance[0] for _, m in imu} == {-1.0}  # ROS: no orientation estimate
    assert [ts for ts, _ in det] == st.det_t.tolist() and [m.data for _, m in det] == st.det_on.tolist()
    assert np.array_equal([[m.pose.position.x, m.pose.position.y] for _, m in truth], st.truth_xy)
    assert {m.header.frame_id for _, m in truth} == {"map"}


def test_an_independent_reader_decodes_the_export(trips, tmp_path):
    t = trips[SEEDS[0]]
    est, out = tmp_path / "est.mcap", tmp_path / "ros2.mcap"
    ok("localize", t["imported"], "--filter", "hybrid", "--particles-topic", 7, "-o", est)
    ok("export", est, "--ros2", "-o", out)
    steps = list(open_log(est).steps())
    types, msgs = rosbags_messages(out)
    assert types == {
        "/pipeloc/map": "visualization_msgs/msg/MarkerArray",
        "/pipeloc/truth/pose": "geometry_msgs/msg/PoseStamped", "/pipeloc/truth/path": "nav_msgs/msg/Path",
        "/pipeloc/hybrid/pose": "geometry_msgs/msg/PoseStamped", "/pipeloc/hybrid/path": "nav_msgs/msg/Path",
        "/pipeloc/hybrid/particles": "geometry_msgs/msg/PoseArray",
    }  # fmt: skip
    for track, get in (("truth", lambda s: s.truth), ("hybrid", lambda s: s.estimates["hybrid"])):
        poses = msgs[f"/pipeloc/{track}/pose"]
        assert [ts for ts, _ in poses] == [stamp_ns(m.header) for _, m in poses] == [s.time_ns for s in steps]
        want = np.array([[get(s)["gx"], get(s)["gy"], get(s)["theta"]] for s in steps])
        got = np.array([[m.pose.position.x, m.pose.position.y, yaw(m.pose.orientation)] for _, m in poses])
        assert np.array_equal(got[:, :2], want[:, :2])
        np.testing.assert_allclose(np.angle(np.exp(1j * (got[:, 2] - want[:, 2]))), 0.0, atol=1e-9)
        [(_, path)] = msgs[f"/pipeloc/{track}/path"]
        assert [[p.pose.position.x, p.pose.position.y] for p in path.poses] == want[:, :2].tolist()
        assert {m.header.frame_id for _, m in poses} == {path.header.frame_id} == {"map"}
    assert [len(m.poses) for _, m in msgs["/pipeloc/hybrid/particles"]] == [7] * len(steps)
    [(t0, markers)] = msgs["/pipeloc/map"]
    [line] = markers.markers  # the believed map is the true map: one marker
    hmap = open_log(est).believed_map
    assert line.type == 5 and line.header.frame_id == "map" and t0 == open_log(est).time_origin
    assert len(line.points) == 2 * (len(hmap.geom_xy) - hmap.n_links)  # two points per polyline segment


def test_a_bags_chunks_are_compressed_at_the_logs_zstd_level(trips):
    """simulate --ros2 writes its bag's chunks as a log's: zstd by writer.zstd_compressor() (the reader above
    decodes them)."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from pipeloc_cli.logs.writer import zstd_compressor

    with open(trips[SEEDS[0]]["bag"], "rb") as f:
        chunks = [c for c in StreamReader(f, skip_magic=False, emit_chunks=True).records if isinstance(c, Chunk)]
    assert chunks and {c.compression for c in chunks} == {"zstd"}
    level = zstd_compressor()
    for c in chunks:
        assert c.data == level.compress(zstandard.ZstdDecompressor().decompress(c.data))
