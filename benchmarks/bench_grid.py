"""The grid filter and the smoothers: time per step, the cost of smoothing, and the memory of --smooth and --lag.

Speed (CPU time, so other load on the machine does not count): one
trajectory of the default scenario is simulated in memory per map; the grid
filter runs over it from the known start and from a global start, every
step timed on its own (median, and the mean of the steps after the belief
has localized, i.e. after the first detection-rich tenth of the log); then
the grid filter and the hybrid filter run again with their smoother riding
along (``localize --smooth``), and the ratio of the whole run's CPU time to
the filter's alone is the cost of smoothing.

Memory: ``pipeloc localize --smooth`` (and ``--lag N``) run as commands on
logs of growing length written by ``pipeloc simulate``; the peak resident
memory of each command is read from the operating system (``ru_maxrss`` of
the child). Constant memory under ``--lag`` shows as the same peak at every
length.

    python benchmarks/bench_grid.py                                # speed on L-Town, memory up to 10 000 steps
    python benchmarks/bench_grid.py --maps l-town rural --steps 1000 --memory-steps 2000 10000
    python benchmarks/bench_grid.py --skip-memory --maps rural --global-steps 300

Writes benchmarks/results/grid.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli import seeds  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import believed_start_pose, simulate_in_memory  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.network.model import HybridPose  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402


def map_path(name: str) -> Path:
    p = ROOT / "maps" / f"{name}.map"
    return p if p.is_file() else Path(name)


def timed_steps(f, meas) -> np.ndarray:
    out = np.empty(len(meas))
    for t, m in enumerate(meas):
        c = time.process_time()
        f.step(m)
        out[t] = time.process_time() - c
    return out


def whole_run(f, meas, smooth: bool) -> float:
    c = time.process_time()
    if smooth:
        sm = f.smoother(None, viterbi=False)
        for t, m in enumerate(meas):
            f.step(m)
            sm.record(t, m)
        sm.finish()
    else:
        for m in meas:
            f.step(m)
    return time.process_time() - c


def speed(name: str, steps: int, global_steps: int, seed: int) -> dict:
    hmap = read_map(map_path(name))
    sc = load_scenario(None, (f"steps={steps}",))
    start, meas, _ = simulate_in_memory(hmap, sc, seeds.rng(seeds.simulated_trajectory(seed, 0)), steps)
    sp = believed_start_pose(start, hmap, hmap)
    pose = HybridPose(sp["element"] == "node", int(sp["index"]), float(sp["x"]), int(sp["d"]))

    def make(fname, init):
        f = filtering.make(fname, hmap, filter_params(sc, fname), seeds.rng(seeds.localize_filter(seed, fname, 0)))
        return filtering.start(f, init, pose)

    out = {"map": name, "total_length_km": float(hmap.link_length.sum()) / 1000.0, "steps": steps}
    for init, n in (("known", steps), ("global", min(global_steps, steps))):
        f = make("grid", init)
        c = time.process_time()
        ts = timed_steps(f, meas[:n])
        total = time.process_time() - c
        late = ts[n // 10:]
        out[f"grid_{init}"] = {"steps": n, "median_ms": 1e3 * float(np.median(ts)), "mean_ms": 1e3 * float(ts.mean()),
                               "mean_ms_after_first_tenth": 1e3 * float(late.mean()), "total_s": total,
                               "support_last": int(len(f.belief.cells) + len(f.belief.rows))}
        print(f"{name} grid {init}: median {1e3 * np.median(ts):.2f} ms/step, mean {1e3 * ts.mean():.2f}, "
              f"{n} steps in {total:.1f} s", flush=True)
    for fname in ("grid", "hybrid"):
        whole_run(make(fname, "known"), meas[:100], True)  # untimed: kernels loaded, per-map tables built
        plain = whole_run(make(fname, "known"), meas, False)
        smoothed = whole_run(make(fname, "known"), meas, True)
        out[f"smooth_{fname}"] = {"filter_s": plain, "with_smoother_s": smoothed, "ratio": smoothed / plain}
        print(f"{name} {fname} --smooth: {smoothed:.2f} s against {plain:.2f} s, x{smoothed / plain:.2f}", flush=True)
    return out


def peak_rss_mb(cmd: list[str]) -> tuple[float, float]:
    """(peak resident MB, CPU seconds) of a command run as a child of a fresh process."""
    code = ("import resource, subprocess, sys, json; c = subprocess.run(sys.argv[1:]); "
            "u = resource.getrusage(resource.RUSAGE_CHILDREN); "
            "print(json.dumps([c.returncode, u.ru_maxrss, u.ru_utime + u.ru_stime]))")
    r = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True, check=True)
    rc, kb, cpu = json.loads(r.stdout.strip().splitlines()[-1])
    if rc != 0:
        raise SystemExit(f"{' '.join(cmd)} failed with {rc}")
    return kb / 1024.0, cpu


def memory(lengths, lag: int, seed: int) -> list[dict]:
    rows = []
    exe = str(Path(sys.executable).parent / "pipeloc")
    with tempfile.TemporaryDirectory() as d:
        for n in lengths:
            log = os.path.join(d, f"run{n}.mcap")
            subprocess.run([exe, "simulate", "--seed", str(seed), "--steps", str(n), "-o", log], check=True,
                           capture_output=True)
            for fname, extra in (("grid", ["--smooth"]), ("grid", ["--lag", str(lag)]), ("hybrid", ["--smooth"]),
                                 ("hybrid", ["--lag", str(lag)])):
                out = os.path.join(d, "est.mcap")
                mb, cpu = peak_rss_mb([exe, "localize", log, "--filter", fname, *extra, "-o", out, "--force"])
                rows.append({"steps": n, "filter": fname, "mode": " ".join(extra), "peak_rss_mb": mb, "cpu_s": cpu})
                print(f"{n} steps, {fname} {' '.join(extra)}: peak {mb:.0f} MB, {cpu:.1f} s CPU", flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["l-town"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--global-steps", type=int, default=1000, help="steps of the global-start run")
    ap.add_argument("--memory-steps", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--lag", type=int, default=50)
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "grid.json"))
    a = ap.parse_args()
    t0 = time.perf_counter()
    doc = {"command": "python benchmarks/bench_grid.py " + " ".join(sys.argv[1:]),
           "machine": record.machine(),
           "speed": [speed(m, a.steps, a.global_steps, a.seed) for m in a.maps]}
    if not a.skip_memory:
        doc["memory"] = memory(a.memory_steps, a.lag, a.seed)
    doc["wall_seconds"] = time.perf_counter() - t0
    record.write(a.out, doc, indent=1)


if __name__ == "__main__":
    main()
