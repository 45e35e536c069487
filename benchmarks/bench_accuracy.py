"""Accuracy, paired and per map: every filter, particle count, start and parameter variant on the same trajectories.

For each map, K trajectories of S steps are simulated once, in memory, each
exactly as ``pipeloc simulate --seed SEED --trajectories K`` writes them
(seeds.simulated_trajectory). Every run then filters the same measurements,
seeded as ``pipeloc localize`` seeds it (seeds.localize_filter), so a row is
what ``simulate | localize | score`` gives for that trajectory. A *variant*
is a named set of filter-parameter overrides applied to the filters only
(the robot stays the same): an ablation is paired by construction.

    python benchmarks/bench_accuracy.py --maps l-town --runs hybrid:100 hybrid:400 continuous:400
    python benchmarks/bench_accuracy.py --maps l-town grid rural --runs hybrid:100 --trajectories 40 \\
        --variant paper filters.hybrid.turn_weight=fixed filters.hybrid.sigma_rho=10*sigma_theta
    python benchmarks/bench_accuracy.py --set robot.motion_noise=uniform robot.u_x=4 --runs hybrid:100 hybrid:400

``--set`` changes the scenario of the robot and the filters (as ``pipeloc
simulate --set``); ``--variant NAME KEY=VALUE ...`` adds a variant (the first,
``base``, has no overrides unless given). Writes JSON (``--out``): the
command, the machine, every row and the summary per map, variant, filter,
particle count and start: trajectories, mean, median and quartiles of the
error rate (share of steps with error over 25 m), and how many trajectories
each variant beats the first on.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli import seeds  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.parallel import run_parallel  # noqa: E402
from pipeloc_cli.flows.simulate import believed_map_of, believed_start_pose, simulate_in_memory  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.network.model import HybridPose  # noqa: E402
from pipeloc_cli.scenario import apply_overrides, filter_params, load_scenario  # noqa: E402
from pipeloc_cli.scoring import DEFAULT_THRESHOLD, DeadReckoning, calibration, step_errors  # noqa: E402


def map_path(name: str) -> Path:
    """A map by name (maps/NAME.map) or by path."""
    p = ROOT / "maps" / f"{name}.map"
    return p if p.is_file() else Path(name)


def _context(maps, scenario, variants, runs, inits, seed, steps, baseline, smooth=False):
    worlds = {}
    for name in maps:
        true = read_map(map_path(name))
        worlds[name] = (true, believed_map_of(true, b"", scenario)[0] if scenario["map"]["dx_M"] > 0 else true)
    vparams = {}
    for v, over in variants:
        sc = apply_overrides(scenario, over) if over else scenario
        vparams[v] = {f: filter_params(sc, f) for f in {r[0] for r in runs}}
    return dict(worlds=worlds, scenario=scenario, vparams=vparams, runs=runs, inits=inits, seed=seed, steps=steps,
                baseline=baseline, smooth=smooth)


def _fields(params) -> set:
    return {f.name for f in dataclasses.fields(params)}


def run_filter(f, meas):
    """(estimates (x, y, confidence), seconds, mean particle count)."""
    t0 = time.perf_counter()
    est, n = [], 0
    for m in meas:
        e = f.step(m)
        est.append([e.gx, e.gy, np.nan if e.confidence is None else e.confidence])
        n += int(getattr(f, "n_particles", 0))
    return np.array(est), time.perf_counter() - t0, n / max(len(meas), 1)


def run_smoothed(f, meas):
    """The filter's estimates and its smoother's (``pipeloc localize --smooth``): (filtered, smoothed, seconds)."""
    t0 = time.perf_counter()
    sm = f.smoother(None, viterbi=False)
    est, smoothed = [], {}

    def conf(e):
        return np.nan if e.confidence is None else e.confidence

    for t, m in enumerate(meas):
        e = f.step(m)
        est.append([e.gx, e.gy, conf(e)])
        for kind, ts, se in sm.record(t, m):
            smoothed[ts] = (se.gx, se.gy, conf(se))
    for kind, ts, se in sm.finish():
        smoothed[ts] = (se.gx, se.gy, conf(se))
    return np.array(est), np.array([smoothed[t] for t in range(len(meas))]), time.perf_counter() - t0


def _trajectory(c, job) -> list[dict]:
    map_name, j = job
    true, believed = c["worlds"][map_name]
    sc = c["scenario"]
    start, meas, truth = simulate_in_memory(true, sc, seeds.rng(seeds.simulated_trajectory(c["seed"], j)), c["steps"])
    sp = believed_start_pose(start, true, believed)
    pose = HybridPose(sp["element"] == "node", sp["index"], sp["x"], sp["d"])
    rows = []

    def record(variant, name, n, init, est, secs, mean_particles=None):
        err = step_errors(est[:, 0], est[:, 1], truth[:, 0], truth[:, 1])
        rows.append({"map": map_name, "trajectory": j, "variant": variant, "filter": name, "particles": n, "init": init,
                     "error_rate": float(np.mean(err > DEFAULT_THRESHOLD)), "mean_m": float(err.mean()),
                     "median_m": float(np.median(err)), "seconds": secs, "mean_particles": mean_particles,
                     "_conf": est[:, 2] if est.shape[1] > 2 else None, "_err": err})

    if c["baseline"]:
        dr = DeadReckoning(*believed.pose_at(pose.is_node, pose.index, pose.x, pose.d))
        record("-", "dead-reckoning", 0, "known", np.array([dr.step(m.dx, m.bend, m.turn) for m in meas]), 0.0)
    for variant, by_filter in c["vparams"].items():
        for name, n in c["runs"]:
            base = by_filter[name]
            params = dataclasses.replace(base, particles=n) if "particles" in _fields(base) else base
            for init in c["inits"]:
                f = filtering.make(name, believed, params, seeds.rng(seeds.localize_filter(c["seed"], name, j)))
                filtering.start(f, init, pose)
                if c["smooth"]:
                    est, smoothed, secs = run_smoothed(f, meas)
                    record(variant, name + ".smoothed", n, init, smoothed, secs)
                    record(variant, name, n, init, est, secs)
                else:
                    est, secs, mean_n = run_filter(f, meas)
                    record(variant, name, n, init, est, secs, mean_n)
    return rows


def summarize(rows, variants):
    groups = {}
    for r in rows:
        groups.setdefault((r["map"], r["variant"], r["filter"], r["particles"], r["init"]), []).append(r)
    first = variants[0][0] if variants else None
    table = []
    for key, rs in groups.items():
        m, v, f, n, init = key
        rs = sorted(rs, key=lambda r: r["trajectory"])
        rate = np.array([r["error_rate"] for r in rs])
        entry = {"map": m, "variant": v, "filter": f, "particles": n, "init": init, "trajectories": len(rs),
                 "error_rate_mean": float(rate.mean()), "error_rate_median": float(np.median(rate)),
                 "error_rate_q1": float(np.quantile(rate, 0.25)), "error_rate_q3": float(np.quantile(rate, 0.75)),
                 "mean_error_m": float(np.mean([r["mean_m"] for r in rs])),
                 "seconds_per_run": float(np.mean([r["seconds"] for r in rs]))}
        if all(r["mean_particles"] is not None for r in rs):
            entry["mean_particles"] = float(np.mean([r["mean_particles"] for r in rs]))
        if all(r["_conf"] is not None for r in rs):
            cal = calibration(np.concatenate([r["_conf"] for r in rs]), np.concatenate([r["_err"] for r in rs]),
                              DEFAULT_THRESHOLD)
            if cal is not None:  # the confidence as a detector of error over 25 m, pooled over the trajectories
                entry["calibration"] = {k: cal[k] for k in ("brier", "auroc", "error_rate_confident", "flagged_steps",
                                                            "steps")}
        ref = groups.get((m, first, f, n, init))
        if ref is not None and v != first:
            ref = sorted(ref, key=lambda r: r["trajectory"])
            a = rate
            b = np.array([r["error_rate"] for r in ref])
            entry["vs_first"] = {"better": int(np.sum(a < b)), "worse": int(np.sum(a > b)), "equal": int(np.sum(a == b))}
        table.append(entry)
    order = {v: i for i, (v, _) in enumerate(variants)}
    table.sort(key=lambda e: (e["map"], e["filter"], e["init"], order.get(e["variant"], -1), e["particles"]))
    return table


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--maps", nargs="+", default=["l-town"], help="map names (maps/NAME.map) or paths")
    ap.add_argument("--runs", nargs="+", default=["hybrid:100"], help="FILTER:PARTICLES, e.g. hybrid:400")
    ap.add_argument("--inits", nargs="+", default=["known"], choices=filtering.INITS)
    ap.add_argument("--trajectories", type=int, default=100)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--set", dest="overrides", nargs="*", default=[], help="scenario overrides (robot and filters)")
    ap.add_argument("--variant", nargs="+", action="append", default=[], metavar=("NAME", "KEY=VALUE"),
                    help="a named set of filter overrides; repeat for several")
    ap.add_argument("--baseline", action="store_true", help="also dead reckoning")
    ap.add_argument("--smooth", action="store_true", help="also each filter's smoothed estimates (FILTER.smoothed)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "accuracy.json"))
    a = ap.parse_args(argv)
    scenario = load_scenario(None, tuple(a.overrides))
    runs = []
    for r in a.runs:
        name, _, n = r.partition(":")
        runs.append((name, int(n or 100)))
    variants = [(v[0], tuple(v[1:])) for v in a.variant]
    if not variants or variants[0][0] != "base" and not any(v[0] == "base" for v in variants):
        variants.insert(0, ("base", ()))
    t0 = time.perf_counter()
    ctx = _context(a.maps, scenario, variants, runs, a.inits, a.seed, a.steps, a.baseline, a.smooth)
    jobs = [(m, j) for m in a.maps for j in range(a.trajectories)]
    rows = [r for rs in run_parallel(_trajectory, jobs, a.workers, context=ctx) for r in rs]
    table = summarize(rows, variants)
    for r in rows:  # the per-step series stay out of the JSON
        del r["_conf"], r["_err"]
    doc = {
        "command": "python benchmarks/bench_accuracy.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": record.machine(),
        "maps": a.maps, "trajectories": a.trajectories, "steps": a.steps, "seed": a.seed, "overrides": a.overrides,
        "variants": {v: list(o) for v, o in variants}, "wall_seconds": time.perf_counter() - t0,
        "summary": table, "rows": rows,
    }
    record.write(a.out, doc, indent=1)
    print(f"{'map':8s} {'variant':12s} {'filter':15s} {'init':6s} {'M':>5s} {'n':>4s} {'mean':>7s} {'median':>7s}"
          f" {'q1..q3':>14s} {'vs first':>12s} {'s/run':>6s}")
    for r in table:
        vs = r.get("vs_first")
        vs_text = f"+{vs['better']}/-{vs['worse']}" if vs else ""
        print(f"{r['map']:8s} {r['variant']:12s} {r['filter']:15s} {r['init']:6s} {r['particles']:5d} {r['trajectories']:4d}"
              f" {100 * r['error_rate_mean']:6.2f}% {100 * r['error_rate_median']:6.2f}%"
              f" {100 * r['error_rate_q1']:5.1f}..{100 * r['error_rate_q3']:5.1f}% {vs_text:>12s} {r['seconds_per_run']:6.2f}"
              + (f"  Brier {cal['brier']:.3f} AUROC {'-' if cal['auroc'] is None else format(cal['auroc'], '.3f')}"
                 if (cal := r.get("calibration")) else "")
              + (f"  M~{r['mean_particles']:.0f}" if r.get("mean_particles") else ""))
    print(f"wall {doc['wall_seconds']:.0f} s -> {a.out}")


if __name__ == "__main__":
    main()
