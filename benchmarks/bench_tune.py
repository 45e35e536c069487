"""pipeloc tune on simulated logs: how close each estimate comes to the robot's true noise, and what it costs.

K logs are simulated with a robot whose noise is known (``--truth``), and
``tune`` starts from other values (``--start``) as a user without truth
would. Reported per round: the estimates and the path log-likelihood; at
the end the CPU time, the estimates against the truth, and against what the
simulation realized (the share of link steps with a false detection and of
node passages missed, counted from the logs' ground truth: what an ideal
estimator of beta_p and beta_n would find on these logs).

    python benchmarks/bench_tune.py                         # 20 logs of 300 steps, L-Town
    python benchmarks/bench_tune.py --logs 8 --steps 1000 --map maps/grid.map

Writes benchmarks/results/tune.json (or --out).
"""

from __future__ import annotations

import argparse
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

from pipeloc_cli.flows.tune import tune  # noqa: E402
from pipeloc_cli.logs.reader import open_log  # noqa: E402
from pipeloc_cli.scenario import load_scenario  # noqa: E402

TRUTH = {"sigma_x": 0.1, "sigma_theta": 0.2, "beta_p": 0.02, "beta_n": 0.05}
START = {"sigma_x": 0.3, "sigma_theta": 0.05, "beta_p": 0.1, "beta_n": 0.0}


def realized(paths) -> dict:
    """Detection errors the simulation made, from the truth: false positives per link step, misses per node."""
    fp = link_steps = missed = passages = 0
    for p in paths:
        for st in open_log(p).steps():
            t = st.truth
            n_missed = int(t.get("missed", 0))
            missed += n_missed
            passages += n_missed + (t["event"] == "node")
            if t["event"] == "false_positive":
                fp += 1
            if t["event"] != "node":
                link_steps += 1
    return {"beta_p": fp / max(link_steps, 1), "beta_n": missed / max(passages, 1)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default=str(ROOT / "maps" / "l-town.map"))
    ap.add_argument("--logs", type=int, default=20)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "tune.json"))
    a = ap.parse_args()
    exe = str(Path(sys.executable).parent / "pipeloc")
    with tempfile.TemporaryDirectory() as d:
        sets = [x for k, v in TRUTH.items() for x in ("--set", f"robot.{k}={v}")]
        subprocess.run([exe, "simulate", "--map", a.map, "--seed", str(a.seed), "--steps", str(a.steps),
                        "--trajectories", str(a.logs), *sets, "-o", os.path.join(d, "runs")], check=True,
                       capture_output=True)
        paths = sorted(str(p) for p in Path(d, "runs").glob("*.mcap"))
        base = load_scenario(None, tuple(f"robot.{k}={v}" for k, v in START.items()))
        names = tuple(TRUTH)
        w0 = time.perf_counter()
        tuned, history = tune(paths, base, names, iterations=a.iterations, workers=a.workers)
        wall = time.perf_counter() - w0
        real = realized(paths)
    est = {k: float(tuned["robot"][k]) for k in names}
    for row in history:
        print("round", row["round"], {k: round(float(row[k]), 4) for k in names},
              f"path log-likelihood {row['path_log_likelihood']:.1f}", flush=True)
    print("tuned", {k: round(v, 4) for k, v in est.items()}, "truth", TRUTH, "realized", real)
    doc = {"command": "python benchmarks/bench_tune.py " + " ".join(sys.argv[1:]),
           "machine": record.machine(),
           "map": a.map, "logs": a.logs, "steps": a.steps, "truth": TRUTH, "start": START,
           "realized": real, "tuned": est, "rounds": len(history), "wall_seconds": wall,
           "history": [{k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in r.items()}
                       for r in history]}
    print(f"wall {wall:.0f} s")
    record.write(a.out, doc, indent=1)


if __name__ == "__main__":
    main()
