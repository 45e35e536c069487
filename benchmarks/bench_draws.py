"""The kernels' random numbers: numpy's PCG64 stepped in the kernels, against the path any other generator takes.

``pipeloc_cli.draws`` steps PCG64's state inside the kernels where the handle's
fourth address is set (every generator pipeloc makes), and draws any other
generator through its ``next_uint64`` and ``next_double``, a value at a
time, where it is 0. Both give the same stream, so one process can time
both on the same work, alternating, with nothing else different:

- ``fill``: 2000 normals (the continuous filter's two a particle at 1000
  particles) and 1000 uniforms, each way, and numpy's own
  ``standard_normal(out=)`` and ``random(out=)`` beside them; the least of
  ``--repeat`` rounds of 300 calls each;
- ``steps``: two filters built alike (same map, seed and start) step over the
  same measurements of a simulated trajectory on L-Town, one with the handle's
  fourth address 0 and one stepping PCG64, in turn, the order swapped every
  step; their estimates are checked equal at every step. Per filter and
  particle count: the median step of each, and the median of the per-step
  ratios.

The other generators' path is not the code before PCG64 was stepped here
(that drew every normal through the calls, inlined, and is measured against
this code with ``bench_filters_speed.py`` in alternating processes,
docs/benchmarks.md "PCG64 stepped in the kernels"); it is what a filter given
another generator costs.

    python benchmarks/bench_draws.py                          # writes benchmarks/results/draws.json
    python benchmarks/bench_draws.py --particles 100 1000 --steps 1000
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

from pipeloc_cli import draws  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402


class ThroughCalls(draws.Handles):
    """A filter's handle with the fourth address 0: drawn as any other generator is, through its C functions."""

    def of(self, rng):
        h = draws.Handles.of(self, rng)
        if h[3]:
            h = h.copy()  # the copy holds no reference to the generator: the filter's rng keeps it alive
            h[3] = 0
            self._h = h
        return h


def time_fill(repeat: int) -> dict:
    rng = np.random.default_rng(3)
    stepped = draws.handle(rng)
    calls = stepped.copy()  # the copy holds no reference to rng, which this function's frame keeps alive
    calls[3] = 0
    normals, uniforms = np.empty(2000), np.empty(1000)
    ways = {
        "normals_stepped_us": lambda: draws.fill_normal(stepped, normals),
        "normals_other_us": lambda: draws.fill_normal(calls, normals),
        "normals_numpy_us": lambda: rng.standard_normal(out=normals),
        "uniforms_stepped_us": lambda: draws.fill_uniform(stepped, uniforms),
        "uniforms_other_us": lambda: draws.fill_uniform(calls, uniforms),
        "uniforms_numpy_us": lambda: rng.random(out=uniforms),
    }
    for f in ways.values():
        f()  # compiled, or loaded from the cache
    best = dict.fromkeys(ways, float("inf"))
    for _ in range(repeat):
        for k, f in ways.items():
            t = time.perf_counter()
            for _ in range(300):
                f()
            best[k] = min(best[k], (time.perf_counter() - t) / 300 * 1e6)
    return best


def time_steps(name: str, hmap, n: int, steps: int, seed: int) -> dict:
    sc = load_scenario(None, ())
    start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(seed), steps)
    params = dataclasses.replace(filter_params(sc, name), particles=n)
    calls = filtering.start(filtering.make(name, hmap, params, np.random.default_rng(seed + 1)), "known", start)
    stepped = filtering.start(filtering.make(name, hmap, params, np.random.default_rng(seed + 1)), "known", start)
    calls._gen = ThroughCalls()
    clock = time.perf_counter_ns
    tc, ts = np.empty(len(meas)), np.empty(len(meas))
    for i, m in enumerate(meas):
        order = ((calls, tc), (stepped, ts)) if i % 2 else ((stepped, ts), (calls, tc))
        out = []
        for f, times in order:
            t = clock()
            out.append(f.step(m))
            times[i] = clock() - t
        if out[0] != out[1]:
            raise SystemExit(f"{name}: the two ways' estimates differ at step {i + 1}")
    tc, ts = tc[10:] / 1e3, ts[10:] / 1e3  # the first steps load the kernels
    return {"filter": name, "particles": n, "steps": len(meas), "other_us": float(np.median(tc)),
            "stepped_us": float(np.median(ts)), "paired_ratio": float(np.median(ts / tc))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--filters", nargs="+", default=["hybrid", "continuous"])
    ap.add_argument("--particles", nargs="+", type=int, default=[100, 1000, 100_000])
    ap.add_argument("--steps", type=int, default=1000, help="steps a run (a tenth of it at 100 000 particles and up)")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "draws.json"))
    a = ap.parse_args(argv)
    if a.steps < 30 or a.repeat < 1:
        ap.error("--steps must be at least 30 (the first 10 are left out) and --repeat at least 1")
    fill = time_fill(a.repeat)
    print("  ".join(f"{k} {v:.1f}" for k, v in fill.items()), flush=True)
    hmap = read_map(bundled_map())
    rows = []
    for name in a.filters:
        for n in a.particles:
            if name == "continuous" and n > 10_000:
                continue  # its exact median particle at 100 000 takes seconds a step
            r = time_steps(name, hmap, n, a.steps if n < 100_000 else max(20, a.steps // 10), a.seed)
            rows.append(r)
            print(f"{name:10s} M={n:>6}  other generators' path {r['other_us']:9.1f} us  PCG64 stepped {r['stepped_us']:9.1f} us"
                  f"  paired ratio {r['paired_ratio']:.3f}", flush=True)
    record.write(a.out, {"machine": record.machine(), "fill": fill, "steps": rows})


if __name__ == "__main__":
    main()
