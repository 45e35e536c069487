"""SIGKILL a sweep or a many-log localize at random moments: no process of theirs is left, the resume
succeeds at once, and the final results equal an uninterrupted run's (issue 16, docs/errors.md).

The moments are drawn from a seeded generator, so a failure can be replayed: each is a fraction of the
time an uninterrupted run of the same command takes after its workers are up, measured on the machine
running the test (moments fixed in seconds outlasted the whole run once the filters got faster).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeloc_cli.flows.sweep import load_sweep, run_sweep
from pipeloc_cli.flows.sweep.results import TIMING_COLUMNS, read_results

from conftest import ok

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

REPO = Path(__file__).resolve().parents[1]
PIPELOC = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()"]
FRACTIONS = np.random.default_rng(16).uniform(0.3, 0.6, size=2).round(2).tolist()


def session_processes(sid: int) -> list[int]:
    """Live (not zombie) processes of session ``sid``."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        state, session = fields[0], int(fields[3])
        if session == sid and state not in ("Z", "X"):
            out.append(int(d))
    return out


def start(args, workers: int = 2, stderr=None) -> subprocess.Popen:
    """Start ``pipeloc ARGS`` in a session of its own; return once its workers are up. ``stderr``: a file for
    what the run and its workers print there (a termination Python reports as ignored, say)."""
    err = subprocess.DEVNULL if stderr is None else open(stderr, "wb")  # the child holds its own copy
    proc = subprocess.Popen(PIPELOC + args, start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    if stderr is not None:
        err.close()
    deadline = time.monotonic() + 90
    while len(session_processes(proc.pid)) < 1 + workers and proc.poll() is None:
        assert time.monotonic() < deadline, "the workers never started"
        time.sleep(0.02)
    return proc


def seconds_after_workers(args_of, runs: int = 2) -> float:
    """How long ``pipeloc ARGS`` runs, uninterrupted, after its workers are up: the shortest of ``runs``, run k
    with the arguments ``args_of(k)`` (each into an output of its own)."""
    best = math.inf
    for k in range(runs):
        proc = start(args_of(k))
        t = time.monotonic()
        assert proc.wait(300) == 0
        best = min(best, time.monotonic() - t)
    return best


def start_and_kill(args, moment: float, stderr=None) -> int:
    """Start ``pipeloc ARGS`` in a session of its own, SIGKILL it ``moment`` s after its workers are up."""
    proc = start(args, stderr=stderr)
    try:
        time.sleep(moment)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    return proc.pid


class OrphansReaped:
    """This process as the reaper of the orphans its children leave (Linux's PR_SET_CHILD_SUBREAPER), for the
    killed run's workers: once they end, how each ended (``exits``: pid -> exit status, negative for the signal
    that killed it), for a failure's diagnosis (a worker cut short without unwinding shows as a signal)."""

    def __init__(self):
        import ctypes

        self._prctl = ctypes.CDLL(None, use_errno=True).prctl
        self.exits: dict[int, int] = {}

    def __enter__(self):
        self._prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
        return self

    def reap(self, pids) -> None:
        for pid in pids:
            try:
                _, status = os.waitpid(pid, 0)
            except ChildProcessError:  # not ours (it ended before its parent did, or was never reparented)
                continue
            self.exits[pid] = os.waitstatus_to_exitcode(status)

    def __exit__(self, *exc):
        self._prctl(36, 0, 0, 0, 0)
        return False


def assert_all_gone(sid: int, within: float = 15.0) -> None:
    deadline = time.monotonic() + within
    while session_processes(sid):
        assert time.monotonic() < deadline, f"processes of the killed run are left: {session_processes(sid)}"
        time.sleep(0.05)


def stable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


SWEEP = {
    "format": "pipeloc-sweep/1",
    "name": "kill",
    "map": str(REPO / "maps" / "tiny.map"),
    "seed": 5,
    "trajectories": 16,  # enough runs that a kill lands between those done and those under way
    "steps": 600,
    "filters": ["hybrid"],
    "particles": [30, 60],
    "panels": [{"name": "(a)", "conditions": [{"robot.sigma_x": 0.2}, {"robot.sigma_x": 0.6}]}],
}


@pytest.fixture(scope="module")
def sweep_reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill-sweep")
    path = d / "kill.yaml"
    path.write_text(yaml.safe_dump(SWEEP, sort_keys=False))
    rows = run_sweep(load_sweep(path), d / "reference", workers=1).rows
    return path, rows, seconds_after_workers(lambda k: ["sweep", str(path), "-o", str(d / f"timed-{k}"), "-j", "2"])


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_a_killed_sweep_leaves_nothing_running_and_resumes_at_once(sweep_reference, tmp_path, fraction):
    path, reference, seconds = sweep_reference
    out = tmp_path / "out"
    sid = start_and_kill(["sweep", str(path), "-o", str(out), "-j", "2"], fraction * seconds)
    assert_all_gone(sid)
    t0 = time.monotonic()
    r = ok("sweep", path, "-o", out, "-j", "2")
    assert "another pipeloc sweep" not in r.stderr
    assert time.monotonic() - t0 < 120
    assert stable(read_results(out)) == stable(reference)
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) - 1 == len(reference)  # nothing lost, nothing twice


@pytest.fixture(scope="module")
def many_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill-logs")
    # 16 logs: a kill lands between those written and those under way
    ok("simulate", "--seed", 8, "--steps", 1000, "--trajectories", 16, "-j", 2, "-o", d / "logs")
    logs = sorted((d / "logs").glob("*.mcap"))
    ok("localize", *logs, "-n", 60, "-j", 1, "-o", f"{d / 'reference'}/")
    seconds = seconds_after_workers(
        lambda k: ["localize", *map(str, logs), "-n", "60", "-j", "2", "-o", f"{d / f'timed-{k}'}/"])
    return logs, d / "reference", seconds


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_a_killed_localize_of_many_logs_leaves_nothing_running_nor_half_written(many_logs, tmp_path, fraction):
    logs, reference, seconds = many_logs
    out, err = tmp_path / "est", tmp_path / "stderr.txt"
    with OrphansReaped() as orphans:
        args = ["localize", *map(str, logs), "-n", "60", "-j", "2", "-o", f"{out}/"]
        proc = start(args, stderr=err)
        workers = [p for p in session_processes(proc.pid) if p != proc.pid]
        time.sleep(fraction * seconds)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
        assert_all_gone(proc.pid)
        orphans.reap(workers)
    written = sorted(p.name for p in out.iterdir()) if out.exists() else []
    time.sleep(1.0)
    assert (sorted(p.name for p in out.iterdir()) if out.exists() else []) == written  # nobody writes any more
    # the workers removed their temporary files (for a failure's diagnosis: the parent's pid and each worker's
    # exit, 143 for a termination that unwound, negative for a signal that cut it short; what they printed)
    assert not [n for n in written if n.endswith(".part")], (
        written, {"parent": proc.pid, "workers' exits": orphans.exits}, err.read_text(errors="replace")[-3000:])
    assert all(code >= 0 for code in orphans.exits.values()), orphans.exits  # each unwound: no signal cut it short
    for name in written:  # what is there is complete
        assert (out / name).read_bytes() == (reference / name).read_bytes()
    ok("localize", *logs, "-n", 60, "-j", 2, "--force", "-o", f"{out}/")
    for log in logs:
        assert (out / log.name).read_bytes() == (reference / log.name).read_bytes()
