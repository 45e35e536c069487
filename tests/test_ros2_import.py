"""import-log on hand-made recordings: each option reaches where it acts, the CSV form, and every bad input.

The recording: on an L-shaped map (link "a" east 100 m, link "b" north 100 m,
node "corner" between), a robot starts 70 m along "a", drives east at 5 m/s,
stops at the corner, turns left a quarter in place while its detector reads
true, and drives 15 m up "b". Every step is known: five 5 m steps to 25 m,
the node step from there to the corner (5 m, the quarter turn), three 5 m
steps up "b".
"""

from __future__ import annotations

import builtins
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeloc_cli.logs import ros2
from pipeloc_cli.logs.reader import open_log
from pipeloc_cli.network.mapfile import map_to_bytes
from pipeloc_cli.network.model import HybridMap

from conftest import cli, ok, one_line_error

NS = 1_000_000_000
T0 = 1_600_000_000 * NS
START_X = 70.0
V = 5.0  # m/s
CORNER_S = 100.0 - START_X  # odometry at the corner
TURN_S = (1.0, 2.0)  # seconds after arrival: turning
STOP_S = 3.0  # seconds stopped at the corner
DETECT_S = (0.3, 2.7)  # detector true over this part of the stop
UP_B = 15.0


def l_map(tmp_path) -> Path:
    m = HybridMap.from_parts([[0, 0], [100, 0], [100, 100]], [0, 1], [1, 2], node_id=["w", "corner", "n"],
                             link_id=["a", "b"])
    p = tmp_path / "l.map"
    p.write_bytes(map_to_bytes(m))
    return p


def motion(t):
    """(odometry m, heading rad, detector, true x, true y) at t seconds after the start."""
    arrive = CORNER_S / V
    leave = arrive + STOP_S
    s = np.where(t < arrive, V * t, np.where(t < leave, CORNER_S, CORNER_S + V * (t - leave)))
    turn = np.clip((t - arrive - TURN_S[0]) / (TURN_S[1] - TURN_S[0]), 0.0, 1.0) * (math.pi / 2)
    on = (t >= arrive + DETECT_S[0]) & (t <= arrive + DETECT_S[1])
    east = np.minimum(s, CORNER_S)
    north = np.maximum(s - CORNER_S, 0.0)
    return s, turn, on, START_X + east, north


def duration():
    return (CORNER_S + UP_B) / V + STOP_S


def messages(odom_yaw_from_imu=True, detector="std_msgs/msg/Bool", field="data", shuffle_odom=False):
    """(topic, type, message dict, log time ns) of the whole recording, in time order."""
    out = []
    for topic, hz in (("/odom", 20), ("/imu", 100), ("/det", 10), ("/truth", 20)):
        n = int(duration() * hz) + 1
        t = np.arange(n) / hz
        ns = T0 + np.arange(n, dtype=np.int64) * (NS // hz)
        s, h, on, x, y = motion(t)
        for i in range(n):
            if topic == "/odom":
                yaw = h[i] if odom_yaw_from_imu else 0.0
                px, py = (s[i], 0.0) if s[i] <= CORNER_S else (CORNER_S, s[i] - CORNER_S)
                msg = ros2.odometry(int(ns[i]), px, py, yaw, V, 0.0)
                out.append((topic, "nav_msgs/msg/Odometry", msg, int(ns[i])))
            elif topic == "/imu":
                rate = (h[i] - h[i - 1]) * hz if i else 0.0  # the mean rate since the last sample
                out.append((topic, "sensor_msgs/msg/Imu", ros2.imu(int(ns[i]), rate), int(ns[i])))
            elif topic == "/det":
                out.append((topic, detector, {field: bool(on[i]), "confidence": 0.9}, int(ns[i])))
            else:
                out.append((topic, "geometry_msgs/msg/PoseStamped", ros2.pose_stamped(int(ns[i]), x[i], y[i], h[i]),
                            int(ns[i])))
    out.sort(key=lambda m: m[3])
    if shuffle_odom:  # the recording's clock jumps back: two odometry messages swap times
        idx = [k for k, m in enumerate(out) if m[0] == "/odom"][40:42]
        a, b = out[idx[0]], out[idx[1]]
        out[idx[0]], out[idx[1]] = (a[0], a[1], a[2], b[3]), (b[0], b[1], b[2], a[3])
    return out


DETECTION_MSG = "bool present\nfloat32 confidence\n"


def write_bag(path, msgs, schemas=None):
    """A bag written with mcap-ros2-support's own writer, custom message types allowed."""
    from mcap_ros2.writer import Writer

    schemas = schemas or {}
    with open(path, "wb") as f:
        w = Writer(f)
        registered = {}
        for topic, type_name, msg, t in msgs:
            if type_name not in registered:
                registered[type_name] = w.register_msgdef(type_name, schemas.get(type_name) or ros2.msgdef(type_name))
            w.write_message(topic, registered[type_name], msg, log_time=t, publish_time=t)
        w.finish()
    return path


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    return {"dir": d, "map": l_map(d), "bag": write_bag(d / "run.mcap", messages())}


def run_import(rec, out, *args, bag=None):
    base = [bag or rec["bag"], "--map", rec["map"], "--odom", "/odom", "--detections", "/det", "-o", out, "--force"]
    return cli("import-log", *base, *args)


def steps_of(path):
    return [s.measurement for s in open_log(path).steps()]


# ------------------------------------------------------------------ options
def test_the_recording_becomes_its_steps(rec, tmp_path):
    out = tmp_path / "log.mcap"
    r = run_import(rec, out, "--imu", "/imu", "--truth", "/truth", "--start", "a:70:1")
    assert r.exit_code == 0, r.output
    st = steps_of(out)
    assert [(round(m["dx"], 6), m["z"]) for m in st] == [(5.0, "link")] * 5 + [(5.0, "node")] + [(5.0, "link")] * 3
    assert st[5]["turn"] == pytest.approx(math.pi / 2, abs=1e-9)
    assert all(m["bend"] == pytest.approx(0.0, abs=1e-9) for m in st)
    log = open_log(out)
    assert log.metadata["start_pose"] == {"element": "link", "index": 0, "link_id": "a", "x": 70.0, "d": 1}
    assert log.metadata["source"]["heading"] == "imu"
    truths = [s.truth for s in log.steps()]
    assert truths[5]["event"] == "node" and truths[5]["index"] == 1 and truths[5]["d"] == 2  # leaves up "b"
    assert [t["gx"] for t in truths[:5]] == pytest.approx([75.0 + 5 * k for k in range(5)], abs=1e-9)
    assert [t["gy"] for t in truths[6:]] == pytest.approx([5.0, 10.0, 15.0], abs=1e-9)
    assert [t["element"] for t in truths].count("link") == len(truths) - 1


def test_dx_reaches_the_steps(rec, tmp_path):
    out = tmp_path / "log.mcap"
    assert run_import(rec, out, "--dx", "2.5").exit_code == 0
    st = steps_of(out)
    assert {round(m["dx"], 6) for m in st if m["z"] == "link"} == {2.5}
    assert open_log(out).metadata["scenario"]["robot"]["dx"] == 2.5  # the filters' dx-based parameters follow


def test_imu_or_odometry_heading(rec, tmp_path):
    """Without --imu the odometry's orientation gives the turn; a bag whose odometry never turns shows it."""
    flat = write_bag(tmp_path / "flat.mcap", messages(odom_yaw_from_imu=False))
    out = tmp_path / "log.mcap"
    assert run_import(rec, out, bag=flat).exit_code == 0
    assert [m["turn"] for m in steps_of(out) if m["z"] == "node"] == [pytest.approx(0.0, abs=1e-12)]
    assert open_log(out).metadata["source"]["heading"] == "odometry"
    assert run_import(rec, out, "--imu", "/imu", bag=flat).exit_code == 0
    assert [m["turn"] for m in steps_of(out) if m["z"] == "node"] == [pytest.approx(math.pi / 2, abs=1e-9)]


def test_debounce_reaches_the_detections(rec, tmp_path):
    """A detector that bumps 0.5 m after the corner: one node under the default debounce, two under 0.4 m."""
    msgs = messages()
    bump = T0 + int((CORNER_S / V + STOP_S + 0.5 / V) * NS)  # a detector sample: 10 Hz
    msgs = [(t, ty, {"data": True} if t == "/det" and abs(ns - bump) < NS // 20 else m, ns) for t, ty, m, ns in msgs]
    bag = write_bag(tmp_path / "bump.mcap", msgs)
    out = tmp_path / "log.mcap"
    assert run_import(rec, out, bag=bag).exit_code == 0
    assert sum(m["z"] == "node" for m in steps_of(out)) == 1
    assert run_import(rec, out, "--debounce", "0.4", bag=bag).exit_code == 0
    assert sum(m["z"] == "node" for m in steps_of(out)) == 2


def test_detection_field_of_a_custom_message(rec, tmp_path):
    bag = write_bag(tmp_path / "custom.mcap", messages(detector="my_msgs/msg/Detection", field="present"),
                    {"my_msgs/msg/Detection": DETECTION_MSG})
    out = tmp_path / "log.mcap"
    line = one_line_error(run_import(rec, out, bag=bag))
    assert "--detection-field data" in line and "present, confidence" in line
    assert run_import(rec, out, "--detection-field", "present", bag=bag).exit_code == 0
    assert sum(m["z"] == "node" for m in steps_of(out)) == 1


def test_truth_and_start_reach_the_log(rec, tmp_path):
    out = tmp_path / "log.mcap"
    assert run_import(rec, out).exit_code == 0
    log = open_log(out)
    assert "start_pose" not in log.metadata and all(s.truth is None for s in log.steps())
    assert run_import(rec, out, "--truth", "/truth", "--start", "72.0,0.7,0.1").exit_code == 0
    log = open_log(out)
    sp = log.metadata["start_pose"]
    assert (sp["link_id"], sp["index"], sp["d"]) == ("a", 0, 1) and sp["x"] == pytest.approx(72.0, abs=1e-9)
    assert all(s.truth is not None for s in log.steps())
    assert run_import(rec, out, "--start", "72.0,0.7,3.0").exit_code == 0  # heading west: against the link
    assert open_log(out).metadata["start_pose"]["d"] == -1


def test_keep_topics_carries_the_recording(rec, tmp_path):
    out, est = tmp_path / "log.mcap", tmp_path / "est.mcap"
    assert run_import(rec, out).exit_code == 0
    assert sum(len(s.leading) for s in open_log(out).steps()) == 0
    assert run_import(rec, out, "--keep-topics").exit_code == 0
    ok("localize", out, "--init", "global", "-o", est)
    log = open_log(est)
    steps = list(log.steps())
    kept = [m for s in steps for m in s.leading] + log.preamble + log.trailer
    assert len(kept) == len(messages())  # every message of the bag, once
    assert {m.topic for m in kept} == {"/odom", "/imu", "/det", "/truth"}
    assert all(m.message_encoding == "cdr" and m.schema_encoding == "ros2msg" for m in kept)
    for s in steps:
        assert all(m.log_time <= s.time_ns for m in s.leading)


def test_csv_run_gives_the_same_steps(rec, tmp_path):
    """The same recording as a CSV (the odometry's rows) gives the steps of the bag."""
    t = np.arange(int(duration() * 20) + 1) / 20
    s, h, on, x, y = motion(t)
    rows = ["time,odometry,yaw,node,true_x,true_y,true_yaw"]
    cols = (1.6e9 + t).tolist(), s.tolist(), h.tolist(), on.tolist(), x.tolist(), y.tolist()
    rows += [f"{a!r},{b!r},{c!r},{int(d)},{e!r},{f!r},{c!r}" for a, b, c, d, e, f in zip(*cols)]
    csv = tmp_path / "run.csv"
    csv.write_text("\n".join(rows) + "\n")
    from_bag, from_csv = tmp_path / "bag.mcap", tmp_path / "csv.mcap"
    assert run_import(rec, from_bag, "--imu", "/imu").exit_code == 0
    r = cli("import-log", csv, "--map", rec["map"], "--start", "a:70:1", "-o", from_csv)
    assert r.exit_code == 0, r.output
    a, b = steps_of(from_bag), steps_of(from_csv)
    assert [(m["z"], round(m["dx"], 6)) for m in a] == [(m["z"], round(m["dx"], 6)) for m in b]
    assert [m["turn"] for m in b if m["z"] == "node"] == [pytest.approx(math.pi / 2, abs=1e-9)]
    assert all(s.truth is not None for s in open_log(from_csv).steps())


def test_simulate_speed_reaches_the_bag(tmp_path):
    """A step of odometry o takes max(o, RAMP) / speed seconds; stops at nodes and the lead do not depend on it."""
    from mcap.reader import make_reader

    from pipeloc_cli.sim.sensors import RAMP

    def seconds(speed):
        out = tmp_path / f"bag-{speed}.mcap"
        ok("simulate", "--ros2", "--steps", 5, "--seed", 3, "--speed", speed, "-o", out)
        with open(out, "rb") as f:
            stats = make_reader(f).get_summary().statistics
        return (stats.message_end_time - stats.message_start_time) / NS

    ok("simulate", "--steps", 5, "--seed", 3, "-o", tmp_path / "native.mcap")
    odo = [s.measurement["dx"] for s in open_log(tmp_path / "native.mcap").steps()]
    moving = sum(max(o, RAMP) / 2.0 - max(o, RAMP) / 8.0 for o in odo)
    assert seconds(2.0) - seconds(8.0) == pytest.approx(moving, abs=0.02)  # the last samples' grids: 10 ms
    line = one_line_error(cli("simulate", "--ros2", "--steps", 5, "--speed", "0", "-o", tmp_path / "x.mcap"))
    assert "--speed" in line and "> 0" in line


def test_export_needs_its_format(rec, tmp_path):
    out = tmp_path / "log.mcap"
    assert run_import(rec, out).exit_code == 0
    r = cli("export", out, "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2 and "--ros2" in r.output and not (tmp_path / "x.mcap").exists()


# ---------------------------------------------------------------- bad input
def test_a_missing_topic_lists_what_the_bag_has(rec, tmp_path):
    line = one_line_error(cli("import-log", rec["bag"], "--map", rec["map"], "--odom", "/wheel_odom",
                              "--detections", "/det", "-o", tmp_path / "x.mcap"))
    assert "--odom /wheel_odom: no such topic" in line
    assert "/imu (sensor_msgs/msg/Imu)" in line and "/odom (nav_msgs/msg/Odometry)" in line
    assert not (tmp_path / "x.mcap").exists()


def test_a_wrong_message_type(rec, tmp_path):
    line = one_line_error(cli("import-log", rec["bag"], "--map", rec["map"], "--odom", "/imu", "--detections", "/det",
                              "-o", tmp_path / "x.mcap"))
    assert "--odom /imu: the topic is sensor_msgs/msg/Imu, not nav_msgs/msg/Odometry" in line
    assert "/det (std_msgs/msg/Bool)" in line
    line = one_line_error(run_import(rec, tmp_path / "x.mcap", "--imu", "/odom"))
    assert "--imu /odom" in line and "sensor_msgs/msg/Imu" in line


def test_out_of_order_times(rec, tmp_path):
    bag = write_bag(tmp_path / "back.mcap", messages(shuffle_odom=True))
    line = one_line_error(run_import(rec, tmp_path / "x.mcap", bag=bag))
    assert "/odom: message 42 is logged at" in line and "times go backwards" in line  # 41 and 42 swapped


def test_a_truncated_bag(rec, tmp_path):
    data = rec["bag"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    line = one_line_error(run_import(rec, tmp_path / "x.mcap", bag=cut))
    assert "truncated bag" in line and "mcap recover" in line
    assert not (tmp_path / "x.mcap").exists()


def test_a_start_off_the_map(rec, tmp_path):
    out = tmp_path / "x.mcap"
    assert "no link 'p9'" in one_line_error(run_import(rec, out, "--start", "p9:1:1"))
    assert "did you mean 'a'" in one_line_error(run_import(rec, out, "--start", "aa:1:1"))
    assert "off link 'a', which is 100 m long" in one_line_error(run_import(rec, out, "--start", "a:150:1"))
    assert "D must be 1 or -1" in one_line_error(run_import(rec, out, "--start", "a:5:2"))
    assert "off the map" in one_line_error(run_import(rec, out, "--start", "500,-300"))
    assert "not a finite number" in one_line_error(run_import(rec, out, "--start", "nan,3"))
    assert not out.exists()


@pytest.mark.parametrize("args, words", [
    (("--dx", "0"), "--dx: must be > 0"), (("--dx", "inf"), "--dx: must be a number, got 'inf'"),
    (("--debounce", "-1"), "--debounce: must be >= 0"),
])  # fmt: skip
def test_numbers_are_checked(rec, tmp_path, args, words):
    assert words in one_line_error(run_import(rec, tmp_path / "x.mcap", *args))


def test_other_files(rec, tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a bag\n")
    assert "neither an MCAP file" in one_line_error(run_import(rec, tmp_path / "x.mcap", bag=text))
    assert "a ROS 2 bag needs --detections" in one_line_error(
        cli("import-log", rec["bag"], "--map", rec["map"], "--odom", "/odom", "-o", tmp_path / "x.mcap"))
    short = write_bag(tmp_path / "short.mcap", [m for m in messages() if m[3] < T0 + NS // 2])
    assert "no steps: the odometry covers" in one_line_error(run_import(rec, tmp_path / "x.mcap", bag=short))


@pytest.mark.parametrize("body, words", [
    ("time,odometry,yaw\n0,0,0\n", "no column 'node'"),
    ("time,odometry,yaw,node\n0,0,0,0\n1,x,0,0\n", ":3: odometry: 'x' is not a number"),
    ("time,odometry,yaw,node\n0,0,0,0\n2,1,0,0\n1,2,0,0\n", ":4: time 1 s is before the row above"),
    ("time,odometry,yaw,node\n0,0,0,0\n1,1,0,maybe\n", ":3: node: 'maybe' is not 1, 0, true or false"),
    ("time,odometry,yaw,node,true_x\n0,0,0,0,1\n1,1,0,0,1\n", "the true pose needs all of"),
])  # fmt: skip
def test_csv_mistakes_are_one_line(rec, tmp_path, body, words):
    p = tmp_path / "run.csv"
    p.write_text(body)
    assert words in one_line_error(cli("import-log", p, "--map", rec["map"], "-o", tmp_path / "x.mcap"))
    line = one_line_error(cli("import-log", p, "--map", rec["map"], "--odom", "/odom", "-o", tmp_path / "x.mcap"))
    assert "--odom is for ROS 2 bags" in line or words in line


def test_the_ros2_extra_named_when_missing(rec, tmp_path, monkeypatch):
    real = builtins.__import__

    def no_mcap_ros2(name, *a, **k):
        if name.startswith("mcap_ros2"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_mcap_ros2)
    for args in (("import-log", rec["bag"], "--map", rec["map"], "--odom", "/odom", "--detections", "/det",
                  "-o", tmp_path / "x.mcap"),
                 ("simulate", "--ros2", "--steps", 3, "-o", tmp_path / "y.mcap")):
        assert "pip install 'pipeloc[ros2]'" in one_line_error(cli(*args))
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "y.mcap").exists()


def test_a_bag_given_where_a_log_is_expected(rec):
    for cmd in ("info", "score"):
        line = one_line_error(cli(cmd, rec["bag"]))
        assert "it is a ROS 2 bag: pipeloc import-log makes a log of it" in line


def test_same_input_same_bytes(rec, tmp_path):
    """simulate --ros2, import-log and export --ros2 are deterministic: the same bytes every time."""
    def twice(make):
        a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
        make(a)
        make(b)
        return a.read_bytes() == b.read_bytes()

    assert twice(lambda p: ok("simulate", "--ros2", "--steps", 2, "--seed", 5, "--speed", 10, "-o", p, "--force"))
    assert twice(lambda p: run_import(rec, p, "--imu", "/imu", "--truth", "/truth", "--keep-topics"))
    log = tmp_path / "log.mcap"
    run_import(rec, log, "--truth", "/truth", "--start", "a:70:1")
    est = tmp_path / "est.mcap"
    ok("localize", log, "-o", est)
    assert twice(lambda p: ok("export", est, "--ros2", "-o", p, "--force"))


def test_speed_is_for_bags(tmp_path):
    r = cli("simulate", "--steps", 3, "--speed", 2, "-o", tmp_path / "x.mcap")
    assert r.exit_code == 2 and "--speed is the speed of the robot of a --ros2 bag" in r.output


def test_plot_and_score_read_an_imported_log(rec, tmp_path):
    log, est = tmp_path / "log.mcap", tmp_path / "est.mcap"
    assert run_import(rec, log, "--truth", "/truth", "--start", "a:70:1").exit_code == 0
    ok("localize", log, "-o", est)
    ok("plot", est, "-o", tmp_path / "run.png")
    assert (tmp_path / "run.png").stat().st_size > 0
    doc = json.loads(ok("score", est, "--json").stdout)
    assert doc["per_log"][0]["filters"]["hybrid"]["steps"] == 9
