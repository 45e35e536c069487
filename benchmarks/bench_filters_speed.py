"""Filter speed: time per particle-step at 100, 400, 1000 and 10 000 particles on L-Town.

One trajectory of the default scenario (Tables I and II) is simulated once,
in memory; each filter then runs over its measurements at each particle
count from the known start, and every ``step`` is timed on its own. The
median over steps, divided by the particle count, is the time per
particle-step; each filter runs ``--repeat`` times (3), the filters
alternating, and the least of the runs' medians counts (the machine's other
work only ever adds time), each run's kept beside it with each pair's ratio. Constructing and initialising a filter happens before the
clock starts (``construct_seconds``; per-map indexes such as the continuous
filter's candidate grid are built by the first construction on a map and
shared by the later ones). For the continuous filter the exact
median particle (its estimate, section III-4) is also timed against the
blocked brute force on snapshots of its particles, and checked equal.

    python benchmarks/bench_filters_speed.py                                 # continuous
    python benchmarks/bench_filters_speed.py --filters continuous hybrid     # and the ratio
    python benchmarks/bench_filters_speed.py --particles 1000 --steps 200    # a quick look

Any filter of the registry (pipeloc_cli.filters.REGISTRY) can be timed by name.
Writes benchmarks/results/filters_speed.json (or --out).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli.filters import NAMES  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.network.model import HybridPose  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402


def simulate(hmap, scenario, seed: int, steps: int):
    start, meas, _ = simulate_in_memory(hmap, scenario, np.random.default_rng(seed), steps)
    return start, meas


def time_median_particle(snapshots) -> dict:
    """The exact median particle (section III-4) against the blocked brute force, on the filter's own particles."""
    from pipeloc_cli.filters.median import median_particle, total_distance

    fast, brute, n_unique = [], [], []
    for xy in snapshots:
        u, counts = np.unique(xy, axis=0, return_counts=True)
        n_unique.append(len(u))
        t = time.perf_counter()
        i = median_particle(u, counts)
        fast.append(time.perf_counter() - t)
        t = time.perf_counter()
        f = total_distance(u - u[0], counts.astype(float), np.arange(len(u)))
        brute.append(time.perf_counter() - t)
        assert f[i] <= f.min() * (1 + 1e-12), "median particle differs from brute force"
    return {"median_particle_ms": 1e3 * float(np.median(fast)), "brute_force_ms": 1e3 * float(np.median(brute)),
            "distinct_particles": float(np.median(n_unique)), "snapshots": len(snapshots)}


MEDOID_KEYS = ("median_particle_ms", "brute_force_ms", "distinct_particles", "snapshots")


def time_filter(name: str, hmap, scenario, start: HybridPose, meas, n: int, seed: int, every: int = 0) -> dict:
    t0 = time.perf_counter()
    params = dataclasses.replace(filter_params(scenario, name), particles=n)
    f = filtering.start(filtering.make(name, hmap, params, np.random.default_rng(seed)), "known", start)
    construct = time.perf_counter() - t0
    clock = time.perf_counter_ns
    ns = np.empty(len(meas), dtype=np.int64)
    snapshots = []
    for i, m in enumerate(meas):
        t = clock()
        f.step(m)
        ns[i] = clock() - t
        if every and i % every == every - 1:
            snapshots.append(f.particles_xyt()[:, :2].copy())
    med = float(np.median(ns))
    extra = time_median_particle(snapshots) if snapshots else {}
    return {
        "filter": name,
        "particles": n,
        "steps": len(meas),
        "median_step_us": med / 1e3,
        "p90_step_us": float(np.quantile(ns, 0.9)) / 1e3,
        "mean_step_us": float(ns.mean()) / 1e3,
        "ns_per_particle_step": med / n,
        "construct_seconds": construct,
        "recoveries": int(f.n_recoveries),
        **extra,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--filters", nargs="+", default=["continuous"], choices=sorted(NAMES))
    ap.add_argument("--particles", nargs="+", type=int, default=[100, 400, 1000, 10000])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--map", default=None, help="map file (default: the bundled L-Town)")
    ap.add_argument("--set", dest="overrides", nargs="*", default=[])
    ap.add_argument("--medoid-every", type=int, default=100,
                    help="time the continuous filter's median particle against brute force every N steps (0: never)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each filter at each count, the filters alternating; the least median step counts")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "filters_speed.json"))
    a = ap.parse_args(argv)
    map_path = Path(a.map) if a.map else bundled_map()
    hmap = read_map(map_path)
    scenario = load_scenario(None, tuple(a.overrides))
    start, meas = simulate(hmap, scenario, a.seed, a.steps)
    rows, pairs = [], []
    # The filters at one particle count back to back, alternating: their ratio is taken within a minute or two,
    # where this machine's speed drifts by up to 2x over an hour; the least of the runs' medians is the one the
    # machine's other work disturbed least.
    for n in a.particles:
        runs = {name: [] for name in a.filters}
        for rep in range(max(1, a.repeat)):
            for name in a.filters:
                every = a.medoid_every if name == "continuous" and rep == 0 else 0
                runs[name].append(time_filter(name, hmap, scenario, start, meas, n, a.seed + 1, every))
        for name in a.filters:
            r = dict(min(runs[name], key=lambda x: x["median_step_us"]))
            r.update({k: v for k, v in runs[name][0].items() if k in MEDOID_KEYS})
            r["runs_median_step_us"] = [x["median_step_us"] for x in runs[name]]
            rows.append(r)
            medoid = (f"  (median particle {r['median_particle_ms']:.2f} ms, brute force {r['brute_force_ms']:.1f} ms)"
                      if "median_particle_ms" in r else "")
            print(f"{name:11s} M={n:6d}  median step {r['median_step_us']:9.1f} us  "
                  f"{r['ns_per_particle_step']:7.1f} ns/particle-step{medoid}  (runs: "
                  + ", ".join(f"{v:.1f}" for v in r["runs_median_step_us"]) + " us)", flush=True)
        if "hybrid" in runs and "continuous" in runs:
            pairs.append({"particles": n, "hybrid_over_continuous": [
                h["median_step_us"] / c["median_step_us"] for h, c in zip(runs["hybrid"], runs["continuous"])]})
    by = {(r["filter"], r["particles"]): r for r in rows}
    ratios = [
        {"particles": n, "hybrid_over_continuous": by[("hybrid", n)]["median_step_us"] / by[("continuous", n)]["median_step_us"]}
        for n in a.particles
        if ("hybrid", n) in by and ("continuous", n) in by
    ]
    doc = {
        "command": "python benchmarks/bench_filters_speed.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": record.machine(),
        "map": str(map_path.name), "map_links": hmap.n_links, "map_nodes": hmap.n_nodes,
        "steps": a.steps, "seed": a.seed, "overrides": a.overrides, "init": "known",
        "repeat": a.repeat, "results": rows, "ratios": ratios, "ratios_of_each_run": pairs,
    }
    out = record.write(a.out, doc)
    for r, q in zip(ratios, pairs):
        print(f"hybrid / continuous step time at M={r['particles']}: {r['hybrid_over_continuous']:.2f} (each run's: "
              + ", ".join(f"{v:.2f}" for v in q["hybrid_over_continuous"]) + ")")
    print(f"-> {out}")


if __name__ == "__main__":
    main()
