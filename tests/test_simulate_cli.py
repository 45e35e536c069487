"""`pipeloc simulate` end to end: determinism, pipes, many trajectories, kills, errors, `info`."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from jsonschema import Draft202012Validator
from mcap.reader import make_reader

from pipeloc_cli.seeds import simulated_trajectory as trajectory_seed
from pipeloc_cli.errors import TruncatedLogError
from pipeloc_cli.logs import schema as S
from pipeloc_cli.logs.reader import open_log
from pipeloc_cli.network.distortion import distort
from pipeloc_cli.network.mapfile import map_hash, read_map
from pipeloc_cli.sim import robot
from pipeloc_cli.scenario import load_scenario

from conftest import cli

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "maps" / "tiny.map"
PIPELOC = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()"]


def run(*args):
    return cli(*args, catch=False)


def sim(out, *extra):
    r = run("simulate", "--map", TINY, "--steps", 200, "-o", out, *extra)
    assert r.exit_code == 0, r.stderr
    return Path(out) if out != "-" else r.stdout_bytes


def measurements(path_or_stream):
    return [(s.measurement, s.truth) for s in open_log(path_or_stream).steps()]


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path):
    a = sim(tmp_path / "a.mcap", "--seed", 3).read_bytes()
    b = sim(tmp_path / "b.mcap", "--seed", 3).read_bytes()
    c = sim(tmp_path / "c.mcap", "--seed", 4).read_bytes()
    assert a == b
    assert a != c
    r = open_log(tmp_path / "a.mcap")
    assert r.metadata["seed"] == 3 and r.metadata["steps"] == 200 and r.metadata["trajectory"] == 0
    assert r.metadata["scenario"]["seed"] == 3 and r.metadata["scenario"]["steps"] == 200
    assert r.true_map_bytes == TINY.read_bytes()
    assert r.metadata["maps"]["true"]["hash"] == r.metadata["maps"]["believed"]["hash"] == map_hash(TINY.read_bytes())
    assert len(list(r.steps())) == 200


def test_stdout_through_a_real_pipe_reads_the_same_steps(tmp_path):
    sim(tmp_path / "f.mcap", "--seed", 5)
    code = ("import sys, json; from pipeloc_cli.logs.reader import open_log; r = open_log(sys.stdin.buffer); "
            "print(json.dumps([[s.step, s.measurement, s.truth] for s in r.steps()] + [r.metadata['seed']]))")
    p1 = subprocess.Popen(PIPELOC + ["simulate", "--map", str(TINY), "--steps", "200", "--seed", "5", "-o", "-"],
                          stdout=subprocess.PIPE)
    p2 = subprocess.Popen([sys.executable, "-c", code], stdin=p1.stdout, stdout=subprocess.PIPE)
    p1.stdout.close()
    out, _ = p2.communicate(timeout=120)
    assert p1.wait(timeout=60) == 0 and p2.returncode == 0
    got = json.loads(out)
    assert got[-1] == 5
    want = [[s.step, s.measurement, s.truth] for s in open_log(tmp_path / "f.mcap").steps()]
    assert got[:-1] == want
    # stdout carries the same bytes as the file
    assert sim("-", "--seed", 5) == (tmp_path / "f.mcap").read_bytes()


def test_robot_messages_follow_the_schemas(tmp_path):
    p = sim(tmp_path / "s.mcap", "--set", "robot.beta_p=0.3", "--set", "robot.beta_n=0.3")
    val = {name: Draft202012Validator(S.schema(name)) for name in S.PIPELOC_SCHEMAS}
    n = 0
    for sch, ch, msg in make_reader(open(p, "rb")).iter_messages():
        if sch.name in val:
            val[sch.name].validate(json.loads(msg.data))
            n += 1
    assert n == 400


def test_trajectories_distinct_files_and_seeds(tmp_path):
    single = sim(tmp_path / "one.mcap", "--seed", 11).read_bytes()
    out = tmp_path / "runs"
    r = run("simulate", "--map", TINY, "--steps", 200, "--seed", 11, "--trajectories", 3, "--workers", 2, "-o", out)
    assert r.exit_code == 0, r.stderr
    files = sorted(out.iterdir())
    assert [f.name for f in files] == ["traj-0000.mcap", "traj-0001.mcap", "traj-0002.mcap"]
    blobs = [f.read_bytes() for f in files]
    assert len(set(blobs)) == 3
    assert blobs[0] == single  # trajectory 0's seed does not depend on K
    firsts = set()
    for j, f in enumerate(files):
        rd = open_log(f)
        assert rd.metadata["trajectory"] == j and rd.metadata["seed"] == 11 and rd.metadata["seed_spawn_key"] == [j]
        firsts.add(json.dumps([rd.metadata["start_pose"], next(iter(rd.steps())).truth]))
    assert len(firsts) == 3
    for k in (3, 7):
        for j in range(3):
            assert np.array_equal(trajectory_seed(11, j).generate_state(4), np.random.SeedSequence(11).spawn(k)[j].generate_state(4))

    again = run("simulate", "--map", TINY, "--steps", 200, "--trajectories", 3, "-o", out)
    assert again.exit_code == 2 and "exists; use --force" in again.stderr
    assert [f.read_bytes() for f in sorted(out.iterdir())] == blobs
    forced = run("simulate", "--map", TINY, "--steps", 50, "--trajectories", 2, "--workers", 1, "-o", out, "--force")
    assert forced.exit_code == 0, forced.stderr
    assert len(list(open_log(out / "traj-0001.mcap").steps())) == 50


def test_start_pose_is_recorded_in_the_believed_map(tmp_path):
    p = sim(tmp_path / "d.mcap", "--seed", 2, "--set", "map.dx_M=4")
    rd = open_log(p)
    true_map = read_map(TINY)
    scenario = load_scenario(None, ["map.dx_M=4"])
    believed = distort(true_map, 4.0, scenario["map"]["k_M"])
    assert map_hash(rd.believed_map_bytes) == rd.metadata["maps"]["believed"]["hash"] != map_hash(TINY.read_bytes())
    assert np.array_equal(rd.believed_map.node_xy, believed.node_xy)
    start = robot.draw_start(true_map, scenario, np.random.default_rng(trajectory_seed(2, 0)))
    sp = rd.metadata["start_pose"]
    assert (sp["element"], sp["index"], sp["d"], sp["link_id"]) == ("link", start.index, start.d, true_map.link_id[start.index])
    ratio = believed.link_length[start.index] / true_map.link_length[start.index]
    assert sp["x"] == pytest.approx(start.x * ratio, rel=1e-12)
    assert 0 <= sp["x"] <= believed.link_length[start.index]


def test_info_json_keys_and_counts(tmp_path):
    p = sim(tmp_path / "i.mcap", "--set", "robot.beta_p=0.2", "--set", "robot.beta_n=0.2")
    r = run("info", p, "--json")
    assert r.exit_code == 0, r.stderr
    d = json.loads(r.stdout)
    steps = measurements(p)
    assert d["steps"] == 200 and d["format_version"] == 1
    assert d["distance_m"] == pytest.approx(sum(t["distance"] for _, t in steps), rel=1e-12)
    assert d["detections"] == sum(m["z"] == "node" for m, _ in steps)
    # a false positive is z = node while the robot is inside a link
    assert d["false_positives"] == sum(m["z"] == "node" and t["element"] == "link" for m, t in steps)
    # every missed node counts, also in a step that then stops at a detected one
    assert d["false_negatives"] == sum(t["missed"] for _, t in steps)
    assert d["false_negatives"] >= sum(t["event"] == "missed_node" for _, t in steps)
    assert d["nodes_passed"] == d["detections"] - d["false_positives"] + d["false_negatives"]
    for key in ("seed", "maps", "filters"):
        assert key in d
    assert d["maps"]["true"]["nodes"] == read_map(TINY).n_nodes and d["maps"]["true"]["links"] == read_map(TINY).n_links

    half = tmp_path / "half.mcap"
    data = p.read_bytes()
    half.write_bytes(data[: len(data) // 2])
    r = run("info", half)
    assert r.exit_code == 2 and "truncated after" in r.stderr and "complete steps" in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_inputs_exit_2_without_output(tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("not a map\n")
    out = tmp_path / "o.mcap"
    r = run("simulate", "--map", bad, "-o", out)
    assert r.exit_code == 2 and r.stderr.startswith("error: ") and str(bad) in r.stderr
    r = run("simulate", "--map", TINY, "--set", "robot.beta_p=1.5", "-o", out)
    assert r.exit_code == 2 and "robot.beta_p" in r.stderr
    r = run("simulate", "--map", tmp_path / "missing.map", "-o", out)
    assert r.exit_code == 2 and "no such file" in r.stderr
    r = run("simulate", "--map", TINY, "--trajectories", 2, "-o", "-")
    assert r.exit_code == 2
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]
    sim(out)
    r = run("simulate", "--map", TINY, "-o", out)
    assert r.exit_code == 2 and "exists; use --force" in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_simulate_leaves_no_file(tmp_path, sig):
    out = tmp_path / "long.mcap"
    p = subprocess.Popen(PIPELOC + ["simulate", "--map", str(TINY), "--steps", "100000000", "-o", str(out)],
                         stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".long.mcap.*.part")):  # writing has begun
        assert p.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.3)
    p.send_signal(sig)
    p.wait(timeout=30)
    assert not out.exists()
    if sig == signal.SIGTERM:  # unwound like Ctrl-C: the temporary file is gone too
        assert list(tmp_path.iterdir()) == []
        assert b"Traceback" not in p.stderr.read()
    else:  # what was written is a log cut short, reported as such
        (part,) = tmp_path.glob(".long.mcap.*.part")
        with pytest.raises(TruncatedLogError):
            list(open_log(part).steps())
    p.stderr.close()


def test_map_defaults_to_the_bundled_l_town(tmp_path):
    from pipeloc_cli.network.bundled import bundled_map

    r = run("simulate", "--steps", 5, "-o", tmp_path / "b.mcap")
    assert r.exit_code == 0, r.stderr
    assert open_log(tmp_path / "b.mcap").true_map_bytes == bundled_map().read_bytes()


def test_start_link_missing_from_the_map_names_scenario_and_map(tmp_path):
    sc = tmp_path / "sc.yaml"
    sc.write_text('start: {link: "no-such-link", x: 1, d: 1}\n')
    out = tmp_path / "x.mcap"
    r = run("simulate", "--map", "maps/tiny.map", "--scenario", sc, "-o", out)
    assert r.exit_code == 2 and not out.exists()
    line = r.stderr.strip()
    assert line.count("\n") == 0 and line.startswith(f"error: {sc}: start.link:") and "maps/tiny.map" in line
