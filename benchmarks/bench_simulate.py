"""Simulate speed and log memory: 100 trajectories on L-Town, and a million-step log.

Usage (from the repository root)::

    python benchmarks/bench_simulate.py [--repeat 3] [--long-steps 1000000]

1. ``pipeloc simulate --map maps/l-town.map --steps 1000 --trajectories 100``
   in a child process, timed by wall clock (Python start-up included), best
   and median of ``--repeat`` runs. Target: at most 3 s (issue "Speed").
2. Where one trajectory's time goes, in-process: the robot's steps alone
   versus the whole trajectory written as a log.
3. A ``--long-steps`` log written by ``pipeloc simulate --steps N -o FILE``
   and read back (every step, through a pipe into ``open_log(sys.stdin.buffer)``),
   each in a child process whose own peak resident memory is measured
   (``record.child``: not the benchmark's, which a child forked from it
   would count). Target: under 200 MB each.

Results go to ``benchmarks/results/simulate.json``.
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # benchmarks/record.py

ROOT = Path(__file__).resolve().parent.parent
MAP = ROOT / "maps" / "l-town.map"
PIPELOC = [sys.executable, "-c", "from pipeloc_cli.cli import main; main()"]
TARGET_100_S = 3.0
TARGET_RSS_MB = 200.0

READ_ALL = """
import sys, time
from pipeloc_cli.logs.reader import open_log
t0 = time.perf_counter()
r = open_log(sys.stdin.buffer)
n = 0
dist = 0.0
for s in r.steps():
    n += 1
    dist += s.truth["distance"]
print(n, dist, time.perf_counter() - t0)
"""


def run_child(cmd, stdin=None, stdout=subprocess.DEVNULL):
    """Run a child; return (wall s, its own peak RSS MB, stdout bytes) (record.child)."""
    return record.child(cmd, stdin=stdin, stdout=stdout, cwd=ROOT)


def bench_trajectories(repeat: int, k: int, steps: int) -> dict:
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            out = Path(tmp) / f"runs{i}"
            wall, rss, _ = run_child(PIPELOC + ["simulate", "--map", str(MAP), "--steps", str(steps), "--seed", "0",
                                                "--trajectories", str(k), "-o", str(out)])
            walls.append(wall)
            size = sum(f.stat().st_size for f in out.iterdir())
            print(f"{k} x {steps} steps: {wall:.2f} s (peak RSS {rss:.0f} MB, its largest process), {size / 2**20:.1f} MiB written", flush=True)
    return {"trajectories": k, "steps": steps, "walls_s": walls, "best_s": min(walls), "median_s": statistics.median(walls),
            "bytes_per_log": size / k, "workers": os.cpu_count(), "target_s": TARGET_100_S, "ok": min(walls) <= TARGET_100_S}


def bench_split(steps: int, n: int = 10) -> dict:
    import numpy as np

    from pipeloc_cli.flows.simulate import load_world, write_trajectory
    from pipeloc_cli.seeds import simulated_trajectory
    from pipeloc_cli.sim import robot

    world = load_world(MAP, None, (), 0, steps)
    tm, sc = world.true_map, world.scenario
    write_trajectory(io.BytesIO(), world, 0)  # warm caches (map scenes)
    t0 = time.perf_counter()
    for j in range(n):
        rng = np.random.default_rng(simulated_trajectory(0, j))
        start = robot.draw_start(tm, sc, rng)
        for _ in robot.run(tm, sc, rng, steps, start):
            pass
    t1 = time.perf_counter()
    for j in range(n):
        write_trajectory(io.BytesIO(), world, j)
    t2 = time.perf_counter()
    robot_s, total_s = (t1 - t0) / n, (t2 - t1) / n
    print(f"one trajectory of {steps} steps: {total_s * 1e3:.1f} ms, of which the robot {robot_s * 1e3:.1f} ms", flush=True)
    return {"steps": steps, "trajectory_ms": total_s * 1e3, "robot_ms": robot_s * 1e3,
            "log_writing_ms": (total_s - robot_s) * 1e3, "per_step_us": total_s / steps * 1e6}


def bench_long(steps: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.mcap"
        w_wall, w_rss, _ = run_child(PIPELOC + ["simulate", "--map", str(MAP), "--steps", str(steps), "-o", str(path)])
        size = path.stat().st_size
        print(f"write {steps} steps: {w_wall:.1f} s, peak RSS {w_rss:.0f} MB, {size / 2**20:.0f} MiB", flush=True)
        cat = subprocess.Popen(["cat", str(path)], stdout=subprocess.PIPE)
        r_wall, r_rss, out = run_child([sys.executable, "-c", READ_ALL], stdin=cat.stdout, stdout=subprocess.PIPE)
        cat.stdout.close()
        cat.wait()
        n = int(out.split()[0])
        assert n == steps, (n, steps)
        print(f"read {n} steps through a pipe: {r_wall:.1f} s, peak RSS {r_rss:.0f} MB", flush=True)
    return {"steps": steps, "file_bytes": size, "write_s": w_wall, "write_peak_rss_mb": w_rss, "read_s": r_wall,
            "read_peak_rss_mb": r_rss, "target_rss_mb": TARGET_RSS_MB,
            "ok": max(w_rss, r_rss) < TARGET_RSS_MB}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trajectories", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--long-steps", type=int, default=1_000_000)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/simulate.json")
    a = ap.parse_args()
    results = {
        "benchmark": "simulate",
        "machine": record.machine(),
        "map": str(MAP.relative_to(ROOT)),
    }
    results["trajectories"] = bench_trajectories(a.repeat, a.trajectories, a.steps)
    results["split"] = bench_split(a.steps)
    results["long_log"] = bench_long(a.long_steps)
    results["machine"]["load_average_end"] = os.getloadavg()
    record.write(a.out, results)


if __name__ == "__main__":
    main()
