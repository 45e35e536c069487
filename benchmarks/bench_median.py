"""The median particle (section III-4) by tangent planes against the projections' bounds, on real clouds.

The continuous filter runs over a simulated trajectory of each map (``--maps``)
at each particle count (``--particles``) from a known or a global start
(``--inits``); every ``--every`` steps its distinct resampled particles and
their copy counts, the set the step's kernel takes the median particle of,
are kept. On those sets, in this process, each search finds the median
particle of every set as the filter does: the step's kernel in a compiled
loop over the sets (no Python between two), then, for the sets the kernel
declines, ``median_particle`` from Python without the planes (the bins
again, then numpy's sort of the projections: the filter's own path):

- ``tangent``: the kernel's tangent planes (``_bound_tangent``), declining
  where they would take more than ``CUTS`` totals;
- ``projections``: the kernel before the planes, the projections' bins
  with K by the number of points, declining where the bins crowd (a cloud
  in far modes; the sets where they do are counted).

Their answers are checked equal on every set. Reported per map, start and
count: the sets and their median number of distinct points; each search's
time per set (best of ``--repeat``, the two alternating) and its exact totals
(median and largest); and how often the planes gave way.

    python benchmarks/bench_median.py                       # writes benchmarks/results/median.json
    python benchmarks/bench_median.py --maps l-town --particles 1000 --steps 400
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

from pipeloc_cli.filters import median as M  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.jit import import_numba  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def map_path(name: str) -> Path:
    p = Path(name)
    return p if p.suffix == ".map" or p.exists() else ROOT / "maps" / f"{name}.map"


def clouds(hmap, particles: int, init: str, steps: int, every: int, seed: int) -> list:
    """The distinct resampled particles and their copy counts, every ``every`` steps after the first 50."""
    sc = load_scenario(None, ())
    start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(seed), steps)
    params = dataclasses.replace(filter_params(sc, "continuous"), particles=particles)
    f = filtering.start(filtering.make("continuous", hmap, params, np.random.default_rng(seed + 1)), init, start)
    out = []
    for i, m in enumerate(meas):
        f.step(m)
        if i >= 50 and i % every == 0:
            _, first, counts = np.unique(f.last_parents, return_index=True, return_counts=True)
            out.append((np.ascontiguousarray(f.xy[first]), counts.astype(np.float64)))
    return out


def searches():
    """Compiled loops over the sets, one per search, as the step's kernel runs it: (answer, exact totals) of each
    set, the answer -1 where the kernel declines (the filter then calls median_particle, :func:`declined`)."""
    numba = import_numba()

    def compiled(f):
        return f.compiled() if hasattr(f, "compiled") else f

    tangent, binned = compiled(M._bound_tangent), compiled(M._bound_binned)
    table = [M._direction_bounds(k) for k in M._KS]  # every K's directions in turn, and their c_max
    dirs, c_max = np.concatenate([u for u, _ in table]), np.array([c for _, c in table])

    @numba.njit
    def run_tangent(xys, ws, dirs, c_max, out, n_exact):
        for s in range(len(xys)):  # the kernel now: the planes, -1 where they give way
            out[s], n_exact[s] = tangent(xys[s], ws[s], np.int64(M.CUTS))

    @numba.njit
    def run_projections(xys, ws, dirs, c_max, out, n_exact):
        for s in range(len(xys)):  # the kernel before: the bins with K by the number of points, -1 where they crowd
            n = len(xys[s])
            q = (n >= M._K_BELOW[0]) + (n >= M._K_BELOW[1]) + (n >= M._K_BELOW[2])
            lo = M._KS[0] * (q > 0) + M._KS[1] * (q > 1) + M._KS[2] * (q > 2)
            out[s], n_exact[s] = binned(xys[s], ws[s], dirs[lo : lo + M._KS[q]], c_max[q])

    return {"tangent": run_tangent, "projections": run_projections}, dirs, c_max


def declined(sets, out, n_exact) -> float:
    """The sets a kernel declined, as the filter then finds their median particle (median_particle without the
    planes: the bins again, then numpy's sort of the projections); their answers and totals into ``out`` and
    ``n_exact``; returns the time it took."""
    t = time.perf_counter()
    for s in np.flatnonzero(out < 0):
        out[s], e = M._median_particle(sets[s][0], sets[s][1], None, 0, cuts=0)
        n_exact[s] = max(n_exact[s], 0) + e
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--maps", nargs="+", default=["l-town", "grid", "rural"])
    ap.add_argument("--particles", nargs="+", type=int, default=[400, 1000, 10000])
    ap.add_argument("--inits", nargs="+", default=["known", "global"], choices=["known", "global"])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "median.json"))
    a = ap.parse_args(argv)
    if a.steps <= 50 + a.every or a.every < 1 or a.repeat < 1:
        ap.error("--steps must exceed 50 + --every, and --every and --repeat be at least 1")
    numba = import_numba()
    run, dirs, c_max = searches()
    rows = []
    for name in a.maps:
        hmap = read_map(map_path(name))
        for init in a.inits:
            for m in a.particles:
                sets = clouds(hmap, m, init, a.steps, a.every, a.seed)
                xys, ws = numba.typed.List([s[0] for s in sets]), numba.typed.List([s[1] for s in sets])
                res = {k: (np.empty(len(sets), np.int64), np.empty(len(sets), np.int64)) for k in run}
                best, declines = {k: np.inf for k in run}, {}
                for r in range(a.repeat + 1):  # the first compiles and warms: left out
                    for k in (run if r % 2 == 0 else list(run)[::-1]):
                        t = time.perf_counter()
                        run[k](xys, ws, dirs, c_max, *res[k])
                        loop = time.perf_counter() - t
                        declines[k] = int((res[k][0] < 0).sum())
                        spent = loop + declined(sets, *res[k])
                        if r:
                            best[k] = min(best[k], spent)
                if not np.array_equal(res["tangent"][0], res["projections"][0]):
                    raise SystemExit(f"{name} {init} M={m}: the two searches' median particles differ")
                row = {"map": name, "init": init, "particles": m, "sets": len(sets),
                       "distinct_median": float(np.median([len(s[0]) for s in sets])),
                       "gave_way": declines["tangent"], "bins_crowd": declines["projections"]}
                for k in run:
                    row[f"{k}_us"] = 1e6 * best[k] / len(sets)
                    row[f"{k}_exact_median"] = float(np.median(res[k][1]))
                    row[f"{k}_exact_max"] = int(res[k][1].max())
                row["speedup"] = row["projections_us"] / row["tangent_us"]
                rows.append(row)
                print(f"{name:8s} {init:6s} M={m:6d}  {len(sets):4d} sets of {row['distinct_median']:7.0f} distinct  "
                      f"tangent {row['tangent_us']:8.1f} us ({row['tangent_exact_median']:.0f} totals, "
                      f"at most {row['tangent_exact_max']}; gave way {row['gave_way']})  "
                      f"projections {row['projections_us']:8.1f} us ({row['projections_exact_median']:.0f}, "
                      f"at most {row['projections_exact_max']}; bins crowd {row['bins_crowd']})  x{row['speedup']:.2f}", flush=True)
    record.write(a.out, {"command": "python benchmarks/bench_median.py " + " ".join(sys.argv[1:] if argv is None else argv),
                         "machine": record.machine(), "cuts": M.CUTS, "rows": rows})


if __name__ == "__main__":
    main()
