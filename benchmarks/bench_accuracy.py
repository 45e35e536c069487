"""Accuracy on L-Town, default scenario (Tables I and II): error rate per filter and particle count.

For each of K trajectories of S steps (simulated once, in memory), runs each
filter at each particle count with a known start and with global
initialisation, and dead reckoning; reports the error rate (share of steps
with error over 25 m), its mean and median over trajectories, and the mean
and median error.

    python benchmarks/bench_accuracy.py                       # 100 x 1000, hybrid
    python benchmarks/bench_accuracy.py --filters hybrid continuous --particles 100 200 400 1000
    python benchmarks/bench_accuracy.py --trajectories 10 --steps 300   # a quick look

Writes benchmarks/results/accuracy.json (or --out).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeloc_cli import seeds  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.filters.base import Measurement  # noqa: E402
from pipeloc_cli.flows.parallel import run_parallel  # noqa: E402
from pipeloc_cli.flows.simulate import believed_map_of, believed_start_pose  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.mapfile import map_from_bytes  # noqa: E402
from pipeloc_cli.network.model import HybridPose  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402
from pipeloc_cli.scoring import DeadReckoning  # noqa: E402
from pipeloc_cli.sim import robot  # noqa: E402

THRESHOLD = 25.0


def _context(map_bytes, scenario, seed, steps, filters, particles, inits):
    true_map = map_from_bytes(map_bytes)
    believed, _ = believed_map_of(true_map, map_bytes, scenario)
    return dict(true_map=true_map, believed=believed, scenario=scenario, seed=seed, steps=steps,
                filters=filters, particles=particles, inits=inits)


def _trajectory(c, j: int) -> list[dict]:
    rng = seeds.rng(seeds.simulated_trajectory(c["seed"], j))
    start = robot.draw_start(c["true_map"], c["scenario"], rng)
    data = list(robot.run(c["true_map"], c["scenario"], rng, c["steps"], start))
    truth = np.array([[t["gx"], t["gy"]] for _, t in data])
    sp = believed_start_pose(start, c["true_map"], c["believed"])
    known = HybridPose(sp["element"] == "node", sp["index"], sp["x"], sp["d"])
    rows = []

    def record(name, n, init, xy, secs):
        err = np.hypot(xy[:, 0] - truth[:, 0], xy[:, 1] - truth[:, 1])
        rows.append({"trajectory": j, "filter": name, "particles": n, "init": init,
                     "error_rate": float(np.mean(err > THRESHOLD)), "mean_m": float(err.mean()),
                     "median_m": float(np.median(err)), "seconds": secs})

    gx, gy, th = c["believed"].pose_at(known.is_node, known.index, known.x, known.d)
    dr = DeadReckoning(gx, gy, th)
    record("dead-reckoning", 0, "known",
           np.array([dr.step(m["dx"], m["bend"], m["turn"]) for m, _ in data]), 0.0)
    for name in c["filters"]:
        for n in c["particles"]:
            for init in c["inits"]:
                params = dataclasses.replace(filter_params(c["scenario"], name), particles=n)
                rng = seeds.rng(seeds.localize_filter(c["seed"] * 1000 + j, f"{name}/{n}/{init}"))
                f = filtering.start(filtering.make(name, c["believed"], params, rng), init, known)
                t0 = time.perf_counter()
                est = [f.step(Measurement(m["dx"], m["bend"], m["turn"], m["z"] == "node")) for m, _ in data]
                secs = time.perf_counter() - t0
                record(name, n, init, np.array([[e.gx, e.gy] for e in est]), secs)
    return rows


def summarize(rows):
    out = {}
    for r in rows:
        out.setdefault((r["filter"], r["particles"], r["init"]), []).append(r)
    table = []
    for (name, n, init), rs in sorted(out.items(), key=lambda kv: (kv[0][0], kv[0][2], kv[0][1])):
        rate = np.array([r["error_rate"] for r in rs])
        table.append({
            "filter": name, "particles": n, "init": init, "trajectories": len(rs),
            "error_rate_mean": float(rate.mean()), "error_rate_median": float(np.median(rate)),
            "error_rate_q1": float(np.quantile(rate, 0.25)), "error_rate_q3": float(np.quantile(rate, 0.75)),
            "mean_error_m": float(np.mean([r["mean_m"] for r in rs])),
            "median_error_m": float(np.median([r["median_m"] for r in rs])),
            "seconds_per_run": float(np.mean([r["seconds"] for r in rs])),
        })
    return table


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trajectories", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--filters", nargs="+", default=["hybrid"])
    ap.add_argument("--particles", nargs="+", type=int, default=[100, 200, 400])
    ap.add_argument("--inits", nargs="+", default=["known", "global"])
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--set", dest="overrides", nargs="*", default=[])
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "accuracy.json"))
    a = ap.parse_args(argv)
    scenario = load_scenario(None, tuple(a.overrides))
    map_path = bundled_map()
    t0 = time.perf_counter()
    ctx = _context(map_path.read_bytes(), scenario, a.seed, a.steps, a.filters, a.particles, a.inits)
    results = run_parallel(_trajectory, range(a.trajectories), a.workers, context=ctx)
    rows = [r for rs in results for r in rs]
    table = summarize(rows)
    doc = {
        "command": "python benchmarks/bench_accuracy.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "map": "L-Town (bundled)", "trajectories": a.trajectories, "steps": a.steps, "seed": a.seed,
        "overrides": a.overrides, "wall_seconds": time.perf_counter() - t0, "summary": table,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"{'filter':16s} {'init':7s} {'M':>5s} {'rate mean':>10s} {'median':>8s} {'mean err':>9s} {'s/run':>7s}")
    for r in table:
        print(f"{r['filter']:16s} {r['init']:7s} {r['particles']:5d} {100 * r['error_rate_mean']:9.2f}% "
              f"{100 * r['error_rate_median']:7.2f}% {r['mean_error_m']:8.1f}m {r['seconds_per_run']:7.2f}")
    print(f"wall {doc['wall_seconds']:.0f} s -> {a.out}")


if __name__ == "__main__":
    main()
