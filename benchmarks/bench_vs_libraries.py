"""Per-step CPU time of pipeloc's filters against general-purpose bootstrap filters, side by side in one run.

One 1000-step trajectory of the default scenario (Tables I and II) on L-Town
(maps/l-town.map) is simulated in memory. Then, at each particle count, every
step of each of these is timed on its own in CPU time (``time.process_time_ns``,
so other jobs on the machine do not count) and the median over the steps taken:

- ``hybrid``: pipeloc's hybrid filter (section IV), from the known start;
- ``continuous``: pipeloc's continuous filter (section III), from the known start;
- ``particles``: the `particles` library's bootstrap filter (``particles.SMC`` on
  ``ssm.Bootstrap``) for a 1-D Gaussian random walk observed with Gaussian
  noise, resampling every step (``ESSrmin=1``, systematic) as pipeloc does;
- ``numpy``: a bare numpy bootstrap filter on the same model: predict, weight,
  systematic resampling and the weighted mean, every step.

The last two carry one float per particle and know nothing of a network: they
are the floor a general bootstrap filter costs in Python. Figures: median us
per step, ns per particle-step, and each pipeloc filter's ratio to the two
bootstrap filters at the same count (below 1: pipeloc is faster).

    pip install -e '.[bench]'          # the particles library (skipped with a note when absent)
    python benchmarks/bench_vs_libraries.py
    python benchmarks/bench_vs_libraries.py --only hybrid numpy --hybrid 100 1000 100000 --steps 300

Writes benchmarks/results/vs_libraries.json (or --out).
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

from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402

KINDS = ("hybrid", "continuous", "particles", "numpy")
SIGMA_X, SIGMA_Y = 1.0, 0.5  # the random walk's step and observation std
clock = time.process_time_ns


def _median(ns: np.ndarray, n: int, kind: str) -> dict:
    med = float(np.median(ns))
    return {"kind": kind, "particles": n, "steps": len(ns), "median_step_us": med / 1e3,
            "p90_step_us": float(np.quantile(ns, 0.9)) / 1e3, "mean_step_us": float(ns.mean()) / 1e3,
            "ns_per_particle_step": med / n}


def time_pipeloc(name: str, hmap, scenario, start, meas, n: int, seed: int) -> dict:
    params = dataclasses.replace(filter_params(scenario, name), particles=n)
    f = filtering.start(filtering.make(name, hmap, params, np.random.default_rng(seed)), "known", start)
    ns = np.empty(len(meas), dtype=np.int64)
    step = f.step
    for i, m in enumerate(meas):
        t = clock()
        step(m)
        ns[i] = clock() - t
    return _median(ns, n, name)


def random_walk(steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.standard_normal(steps) * SIGMA_X)
    return x + rng.standard_normal(steps) * SIGMA_Y


def time_particles(y: np.ndarray, n: int, seed: int) -> dict:
    import particles
    from particles import distributions as dists
    from particles import state_space_models as ssm

    class RandomWalk(ssm.StateSpaceModel):
        def PX0(self):
            return dists.Normal(loc=0.0, scale=SIGMA_X)

        def PX(self, t, xp):
            return dists.Normal(loc=xp, scale=SIGMA_X)

        def PY(self, t, xp, x):
            return dists.Normal(loc=x, scale=SIGMA_Y)

    np.random.seed(seed)  # particles draws from numpy's global generator
    fk = ssm.Bootstrap(ssm=RandomWalk(), data=list(y))
    alg = particles.SMC(fk=fk, N=n, resampling="systematic", ESSrmin=1.0, store_history=False)
    ns = np.empty(len(y), dtype=np.int64)
    for i in range(len(y)):
        t = clock()
        next(alg)
        ns[i] = clock() - t
    return _median(ns[1:], n, "particles")  # step 0 only draws from PX0


def time_numpy(y: np.ndarray, n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n) * SIGMA_X
    grid = np.arange(n, dtype=np.float64)
    ns = np.empty(len(y) - 1, dtype=np.int64)
    for i in range(1, len(y)):
        t = clock()
        x += rng.standard_normal(n) * SIGMA_X  # predict
        logw = np.square(x - y[i])  # weight: log N(y; x, SIGMA_Y) up to a constant
        logw *= -0.5 / SIGMA_Y**2
        w = np.exp(logw - logw.max())
        c = np.cumsum(w)
        c /= c[-1]
        c[-1] = 1.0
        _mean = float(np.dot(w, x)) / float(w.sum())  # the estimate
        a = np.searchsorted(c, (grid + rng.random()) / n)  # systematic resampling
        x = x[a]
        ns[i - 1] = clock() - t
    return _median(ns, n, "numpy")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hybrid", nargs="+", type=int, default=[100, 1000, 100000], help="hybrid particle counts")
    ap.add_argument("--continuous", nargs="+", type=int, default=[400, 1000, 100000], help="continuous counts")
    ap.add_argument("--only", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--map", default=str(Path(__file__).resolve().parents[1] / "maps" / "l-town.map"))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "vs_libraries.json"))
    a = ap.parse_args(argv)
    hmap = read_map(Path(a.map))
    scenario = load_scenario(None, ())
    start, meas, _ = simulate_in_memory(hmap, scenario, np.random.default_rng(a.seed), a.steps)
    y = random_walk(a.steps + 1, a.seed)
    counts = sorted(set(a.hybrid) | set(a.continuous))
    kinds = list(a.only)
    notes = []
    if "particles" in kinds:
        try:
            import particles  # noqa: F401
        except ImportError:
            kinds.remove("particles")
            notes.append("the particles library is not installed (pip install -e '.[bench]'): its column is skipped")
            print("note:", notes[-1], flush=True)
    rows = []
    for n in counts:
        for kind in kinds:
            if (kind == "hybrid" and n not in a.hybrid) or (kind == "continuous" and n not in a.continuous):
                continue
            if kind in ("hybrid", "continuous"):
                r = time_pipeloc(kind, hmap, scenario, start, meas, n, a.seed + 1)
            elif kind == "particles":
                r = time_particles(y, n, a.seed + 2)
            else:
                r = time_numpy(y, n, a.seed + 3)
            rows.append(r)
            print(f"{kind:10s} M={n:6d}  median step {r['median_step_us']:9.1f} us  "
                  f"{r['ns_per_particle_step']:7.1f} ns/particle-step", flush=True)
    by = {(r["kind"], r["particles"]): r for r in rows}
    ratios = []
    for r in rows:
        if r["kind"] in ("hybrid", "continuous"):
            n = r["particles"]
            q = {"filter": r["kind"], "particles": n}
            for ref in ("particles", "numpy", "hybrid"):
                if ref != r["kind"] and (ref, n) in by:
                    q[f"over_{ref}"] = r["median_step_us"] / by[(ref, n)]["median_step_us"]
            ratios.append(q)
            print(f"{r['kind']:10s} M={n:6d}  " + "  ".join(f"{k} {v:.2f}" for k, v in q.items() if k.startswith("over")))
    from importlib.metadata import PackageNotFoundError, version

    try:
        pver = version("particles")
    except PackageNotFoundError:
        pver = None
    doc = {
        "command": "python benchmarks/bench_vs_libraries.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "clock": "CPU time of the process (time.process_time_ns), median over steps",
        "machine": record.machine(particles=pver),
        "map": Path(a.map).name, "steps": a.steps, "seed": a.seed, "notes": notes,
        "results": rows, "ratios": ratios,
    }
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
