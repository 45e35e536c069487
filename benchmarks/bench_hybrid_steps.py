"""The hybrid filter's step time by kind of step: where no particle reaches a node, where some do (eq. 21's
weights, resampling), and node detections (eq. 19-28).

The median step over a trajectory falls between the first two kinds (each
about half the steps at 100 particles), so this says which one to work on.
One 1000-step trajectory of the default scenario on L-Town is simulated in
memory; the filter runs over it once untimed (compiled kernels load), then
``--repeat`` times from the known start, each step timed on its own
(``time.perf_counter_ns``); the figures are medians per kind, the best of the
repeats.

``--root`` runs the pipeloc_cli of another checkout (a worktree of an earlier
commit), so before and after can be measured one right after the other:

    git worktree add /tmp/before <commit>
    python benchmarks/bench_hybrid_steps.py --particles 100 100000 --root /tmp/before
    python benchmarks/bench_hybrid_steps.py --particles 100 100000
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", nargs="+", type=int, default=[100])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1]), help="the checkout to run")
    a = ap.parse_args(argv)
    sys.path.insert(0, a.root)
    from pipeloc_cli.filters import run as filtering
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import filter_params, load_scenario

    hmap = read_map(Path(a.root) / "maps" / "l-town.map")
    for n in a.particles:
        sc = load_scenario(None, (f"filters.hybrid.particles={n}",))
        start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(a.seed), a.steps)

        def run():
            f = filtering.make("hybrid", hmap, filter_params(sc, "hybrid"), np.random.default_rng(a.seed + 1))
            f = filtering.start(f, "known", start)
            ts, kinds = np.empty(len(meas)), []
            for i, m in enumerate(meas):
                t = time.perf_counter_ns()
                f.step(m)
                ts[i] = (time.perf_counter_ns() - t) / 1000
                kinds.append("detection" if m.z_node else ("passed a node" if f.last_w_reg is not None else "none"))
            return ts, np.array(kinds)

        run()
        best = {}
        for _ in range(a.repeat):
            ts, kinds = run()
            rows = {"all": ts, **{k: ts[kinds == k] for k in ("none", "passed a node", "detection")}}
            for k, v in rows.items():
                med = float(np.median(v)) if len(v) else float("nan")
                best[k] = (len(v), min(best.get(k, (0, med))[1], med))
        print(f"M={n:>6} " + "  ".join(f"{k}: {c} steps, median {m:.1f} us" for k, (c, m) in best.items()), flush=True)


if __name__ == "__main__":
    main()
