"""The shell pipeline through real OS pipes, and pipeloc score on hand-made logs with known answers.

Hand-made logs: the robot drives along a straight pipe from (0, 0) at dx
per step, the truth at (dx t, 0); each estimate is the truth shifted by an
offset chosen in the test, so the error of every step (D8 in docs/decisions.md, the
Euclidean distance) is known exactly, and with it the error rate (steps
with error strictly over 25 m), RMSE, median, maximum and first step over.
"""

import csv
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import mcap.writer
import pytest

from pipeloc_cli.logs.reader import open_log
from pipeloc_cli.logs.writer import LogWriter
from pipeloc_cli.network.mapfile import map_to_bytes
from pipeloc_cli.network.model import HybridMap
from pipeloc_cli.scenario import load_scenario

from conftest import cli, one_line_error

ROOT = Path(__file__).resolve().parent.parent
LTOWN = ROOT / "maps" / "l-town.map"
PIPELOC = os.path.join(os.path.dirname(sys.executable), "pipeloc")




# ================================================================ hand-made logs
STRAIGHT = HybridMap.from_parts([[0.0, 0.0], [10_000.0, 0.0]], [0], [1])
STRAIGHT_BYTES = map_to_bytes(STRAIGHT)
START = {"element": "link", "index": 0, "link_id": "0", "x": 0.0, "d": 1}


def estimate(step, gx, gy):
    return {"step": step, "element": "link", "index": 0, "x": max(gx, 0.0), "d": 1, "gx": gx, "gy": gy,
            "theta": 0.0, "spread": 1.0}


def write_straight_log(path, offsets: dict, n: int, dx_true=5.0, dx_measured=5.0, truth=True, metadata=None):
    """A log of n steps; offsets maps a filter name to n (ox, oy) shifts of its estimate from the truth."""
    meta = {"steps": n, "seed": 0, "start_pose": START, **(metadata or {})}
    with open(path, "wb") as f, LogWriter(f, meta, STRAIGHT_BYTES, STRAIGHT_BYTES) as w:
        for t in range(1, n + 1):
            x = dx_true * t
            m = {"step": t, "dx": dx_measured, "bend": 0.0, "turn": None, "z": "link"}
            tr = {"step": t, "element": "link", "index": 0, "x": x, "d": 1, "gx": x, "gy": 0.0, "theta": 0.0,
                  "event": "none", "distance": dx_true}
            w.write_step(m, tr if truth else None)
            for name, off in offsets.items():
                ox, oy = off[t - 1]
                w.write_estimate(name, t, estimate(t, x + ox, oy))
    return path


# Errors chosen so every summary is known by hand: two exactly at the threshold (not over: "over" is strict),
# one just above it, a 3-4-5 diagonal (Euclidean, not per axis).
ERRORS = [3.0, 4.0, 25.0, 25.0, 12.0, math.nextafter(25.0, math.inf), 0.0, 50.0]
OFFSETS = [(0.0, 3.0), (0.0, -4.0), (15.0, 20.0), (0.0, 25.0), (0.0, 12.0), (0.0, ERRORS[5]), (0.0, 0.0), (-30.0, 40.0)]


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    return write_straight_log(tmp_path_factory.mktemp("known") / "known.mcap", {"hybrid": OFFSETS}, len(OFFSETS))


def score_json(*args):
    r = cli("score", *args, "--json")
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_known_errors_give_known_scores(known):
    s = score_json(known)["per_log"][0]["filters"]["hybrid"]
    assert s["steps"] == 8
    assert s["error_rate"] == 2 / 8  # 25.0 twice is not over; nextafter(25) and 50 are
    assert s["first_over_step"] == 6
    assert s["max_m"] == 50.0
    assert s["median_m"] == (12.0 + 25.0) / 2  # sorted: 0 3 4 12 | 25 25 25+ 50
    assert s["rmse_m"] == pytest.approx(math.sqrt(sum(e * e for e in ERRORS) / 8), rel=1e-12)
    assert s["mean_m"] == pytest.approx(sum(ERRORS) / 8, rel=1e-12)


def test_threshold_is_strict_and_settable(known):
    assert score_json(known, "--threshold", 50)["per_log"][0]["filters"]["hybrid"]["error_rate"] == 0.0
    s = score_json(known, "--threshold", 12)["per_log"][0]["filters"]["hybrid"]
    assert s["error_rate"] == 4 / 8 and s["first_over_step"] == 3


def test_no_error_over_threshold_has_no_first_step(tmp_path):
    p = write_straight_log(tmp_path / "good.mcap", {"hybrid": [(0.0, 25.0)] * 5}, 5)
    s = score_json(p)["per_log"][0]["filters"]["hybrid"]
    assert s["error_rate"] == 0.0 and s["first_over_step"] is None and s["max_m"] == 25.0


def test_summary_over_logs(known, tmp_path):
    """Two logs with rates 2/8 and 6/8: mean, median; the bootstrap interval lies between them."""
    other = write_straight_log(tmp_path / "other.mcap", {"hybrid": [(0.0, 30.0)] * 6 + [(0.0, 1.0)] * 2}, 8)
    doc = score_json(known, other)
    f = doc["filters"]["hybrid"]
    assert f["logs"] == 2
    assert f["error_rate_mean"] == 0.5 and f["error_rate_median"] == 0.5
    lo, hi = f["error_rate_ci95"]
    assert 0.25 <= lo <= 0.5 <= hi <= 0.75
    assert [r["path"] for r in doc["per_log"]] == [str(known), str(other)]
    # One log: the interval of one value is that value.
    assert score_json(known)["filters"]["hybrid"]["error_rate_ci95"] == [0.25, 0.25]


def test_dead_reckoning_baseline(tmp_path):
    """Odometry reads 6 m per step where the robot moves 5 m: dead reckoning is t metres off at step t."""
    n = 40
    p = write_straight_log(tmp_path / "dr.mcap", {"hybrid": [(0.0, 0.0)] * n}, n, dx_true=5.0, dx_measured=6.0)
    doc = score_json(p, "--baseline")
    dr = doc["per_log"][0]["filters"]["dead-reckoning"]
    assert dr["error_rate"] == (n - 25) / n and dr["first_over_step"] == 26 and dr["max_m"] == n
    assert doc["filters"]["hybrid"]["error_rate_mean"] == 0.0
    # The CI gate judges the filters, not the baseline.
    assert cli("score", p, "--baseline", "--fail-above", 0.1).exit_code == 0


def test_fail_above_exit_codes(known):
    assert cli("score", known, "--fail-above", 0.3).exit_code == 0
    assert cli("score", known, "--fail-above", 0.25).exit_code == 0  # equal is not above
    r = cli("score", known, "--fail-above", 0.2)
    assert r.exit_code == 1 and "hybrid" in r.stderr


def test_csv_rows(known):
    r = cli("score", known, "--csv")
    assert r.exit_code == 0, r.output
    rows = list(csv.reader(io.StringIO(r.stdout)))
    assert rows[0] == ["path", "filter", "steps", "error_rate", "rmse_m", "median_m", "mean_m", "max_m", "first_over_step",
                       "brier", "auroc", "confident_steps", "flagged_steps", "error_rate_confident"]
    assert len(rows) == 2
    row = dict(zip(rows[0], rows[1]))
    assert row["brier"] == row["auroc"] == ""  # these estimates carry no confidence
    assert row["path"] == str(known) and row["filter"] == "hybrid" and int(row["steps"]) == 8
    assert float(row["error_rate"]) == 0.25 and float(row["max_m"]) == 50.0 and int(row["first_over_step"]) == 6
    assert float(row["median_m"]) == 18.5


def test_logs_that_cannot_be_scored(tmp_path):
    no_est = write_straight_log(tmp_path / "noest.mcap", {}, 5)
    no_truth = write_straight_log(tmp_path / "notruth.mcap", {"hybrid": [(0.0, 1.0)] * 5}, 5, truth=False)
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    foreign = tmp_path / "foreign.mcap"  # an MCAP file, but not a pipeloc log
    with open(foreign, "wb") as f:
        w = mcap.writer.Writer(f)
        w.start()
        w.finish()
    future = tmp_path / "future.mcap"  # a pipeloc log of another format version
    with open(future, "wb") as f:
        w = mcap.writer.Writer(f)
        w.start()
        w.add_metadata("pipeloc", {"json": json.dumps({"format": "pipeloc-log", "format_version": 99})})
        w.finish()
    cases = {
        no_est: "no estimates",
        no_truth: "no ground truth",
        text: "not an MCAP file",
        foreign: "not a pipeloc log",
        future: "version 99",
        tmp_path / "missing.mcap": "no such file",
    }
    for path, what in cases.items():
        line = one_line_error(cli("score", path))
        assert what in line and str(path) in line, line


# ============================================================= real OS pipes
needs_script = pytest.mark.skipif(not os.path.exists(PIPELOC), reason="the pipeloc console script is not installed")


def run_shell(cmd, cwd):
    p = subprocess.run(cmd, shell=True, cwd=cwd, capture_output=True, timeout=120)
    assert p.returncode == 0, p.stderr.decode()
    return p.stdout


def run_pipes(commands, cwd):
    """cmd1 | cmd2 | ... through OS pipes; every stage must succeed. Returns the last one's stdout."""
    procs, prev = [], None
    for i, cmd in enumerate(commands):
        p = subprocess.Popen(cmd, cwd=cwd, stdin=prev, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        if prev is not None:
            prev.close()  # the next stage alone holds the read end
        procs.append(p)
        prev = p.stdout
    out, err = procs[-1].communicate(timeout=120)
    for cmd, p in zip(commands, procs):
        rc = p.wait(timeout=120)
        msg = p.stderr.read().decode() if p is not procs[-1] else err.decode()
        assert rc == 0, (cmd[1], msg)
    return out


@needs_script
def test_pipeline_streams_equal_files(tmp_path):
    sim = [PIPELOC, "simulate", "--map", str(LTOWN), "--seed", "1", "--steps", "300"]
    piped = json.loads(run_pipes([sim + ["-o", "-"], [PIPELOC, "localize", "-", "--filter", "hybrid", "-o", "-"],
                                  [PIPELOC, "score", "-", "--json"]], tmp_path))
    pl = f'"{PIPELOC}"'
    run_shell(" ".join(f'"{a}"' for a in sim) + f" -o run.mcap && {pl} localize run.mcap --filter hybrid -o est.mcap", tmp_path)
    filed = json.loads(run_shell(f"{pl} score est.mcap --json", tmp_path))

    # The document CI scripts rely on (docs/scoring.md).
    assert isinstance(piped["threshold_m"], float) and piped["threshold_m"] == 25.0
    h = piped["filters"]["hybrid"]
    assert h["logs"] == 1 and isinstance(h["logs"], int)
    for key in ("error_rate_mean", "error_rate_median"):
        assert isinstance(h[key], float) and 0.0 <= h[key] <= 1.0
    assert isinstance(h["error_rate_ci95"], list) and len(h["error_rate_ci95"]) == 2
    assert all(isinstance(v, float) for v in h["error_rate_ci95"])
    log0 = piped["per_log"][0]
    assert log0["path"] == "-" and log0["steps"] == 300
    assert isinstance(log0["filters"]["hybrid"]["error_rate"], float)
    assert log0["filters"]["hybrid"]["error_rate"] == h["error_rate_mean"]

    # Streams == files: the same seed gives the same score, whichever way the log travelled.
    assert filed["per_log"][0]["path"] == "est.mcap"
    filed["per_log"][0]["path"] = "-"
    assert piped == filed


# A square loop of 100 m pipes, driven anticlockwise at 5 m a step: a log of any length made fast,
# written by this file run as a script so the test can pipe it into pipeloc localize.
LOOP = HybridMap.from_parts([[0, 0], [100, 0], [100, 100], [0, 100]], [0, 1, 2, 3], [1, 2, 3, 0])


def write_loop_log(stream, steps: int) -> None:
    b = map_to_bytes(LOOP)
    scenario = load_scenario(None)
    scenario["steps"] = steps
    meta = {"scenario": scenario, "seed": 0, "steps": steps, "start_pose": START}
    with LogWriter(stream, meta, b, b) as w:
        for t in range(1, steps + 1):
            s = (5.0 * t) % 400.0
            link, x = int(s // 100.0), s % 100.0
            at_node = x == 0.0
            if at_node:
                node = int(LOOP.link_u[link])
                k = int(LOOP.link_end_slot[link, 0] - LOOP.adj_ptr[node]) + 1  # leaving by this link (1-based)
                gx, gy, th = LOOP.pose_at(True, node, 0.0, k)
                tr = {"element": "node", "index": node, "x": 0.0, "d": k, "event": "node"}
            else:
                gx, gy, th = LOOP.pose_at(False, link, x, 1)
                tr = {"element": "link", "index": link, "x": x, "d": 1, "event": "none"}
            tr.update(step=t, gx=gx, gy=gy, theta=th, distance=5.0)
            m = {"step": t, "dx": 5.0, "bend": 0.0, "turn": math.pi / 2 if at_node else None, "z": "node" if at_node else "link"}
            w.write_step(m, tr)


# Runs a command and reports the peak resident memory of it alone (its own getrusage of children).
RSS_WRAPPER = (
    "import resource, subprocess, sys;"
    "rc = subprocess.call(sys.argv[1:]);"
    "sys.stderr.write('peak-rss-kb %d\\n' % resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss);"
    "sys.exit(rc)"
)


def localize_peak_rss(steps: int) -> tuple[int, bytes]:
    """Peak RSS (kB) of pipeloc localize reading `steps` steps from a pipe and writing a pipe, and what it wrote."""
    gen = subprocess.Popen([sys.executable, __file__, str(steps)], stdout=subprocess.PIPE)
    loc = subprocess.Popen(
        [sys.executable, "-c", RSS_WRAPPER, PIPELOC, "localize", "-", "--filter", "hybrid", "-n", "5", "-o", "-"],
        stdin=gen.stdout, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    gen.stdout.close()  # localize alone holds the read end
    out, err = loc.communicate(timeout=120)
    assert loc.returncode == 0 and gen.wait(timeout=120) == 0, err.decode()
    kb = [int(line.split()[1]) for line in err.decode().splitlines() if line.startswith("peak-rss-kb")]
    return kb[0], out


def decoded_bytes_per_step(log: bytes) -> tuple[int, float]:
    """Steps of a log and the mean bytes of its decoded messages per step (what a reader holding them would keep)."""
    n = total = 0
    for s in open_log(io.BytesIO(log)).steps():
        n += 1
        total += len(json.dumps(s.measurement)) + len(json.dumps(s.truth)) + sum(len(r.data) for r in s.raw)
        assert set(s.estimates) == {"hybrid"}
    return n, total / n


@needs_script
@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss is in kB on Linux")
def test_pipeline_memory_does_not_grow_with_the_log():
    small, big = 2_000, 20_000
    small_kb, small_out = localize_peak_rss(small)
    big_kb, big_out = localize_peak_rss(big)
    n, per_step = decoded_bytes_per_step(small_out)
    assert n == small and len(big_out) > 5 * len(small_out)
    # Holding the 18 000 extra steps would take at least their decoded messages (many times more as Python
    # objects); streaming keeps the peak flat, up to the allocator's noise.
    held = (big - small) * per_step
    assert held > 5 * 2**20
    assert (big_kb - small_kb) * 1024 < held / 4, (small_kb, big_kb, held)


if __name__ == "__main__":  # used by the memory test: write a loop log of argv[1] steps to stdout
    write_loop_log(sys.stdout.buffer, int(sys.argv[1]))
