"""Relocalization of the hybrid filter from a wrong start, with and without mixture sampling.

Each trial simulates a trajectory on L-Town (default scenario) and starts the
filter where the robot will be 8 steps later, on another link; a trial
relocalizes when the error stays under 25 m over the last fifth of the steps.
Compared for several kernel widths sigma_g (eq. 27), to choose the reading of
Table II's "5x m" (docs/algorithms.md).

    python benchmarks/bench_relocalization.py                 # 60 seeds, 300 steps, sigma_g 5 and 25
    python benchmarks/bench_relocalization.py --sigma-g 5 10 25 50 --seeds 200
    python benchmarks/bench_relocalization.py --sigma-g 25 --mixture-when always lost

Writes benchmarks/results/relocalization.json (or --out).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeloc_cli.filters.base import Measurement  # noqa: E402
from pipeloc_cli.filters.hybrid import HybridFilter  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.network.model import HybridPose  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402
from pipeloc_cli.sim import robot  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=60)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--sigma-g", type=float, nargs="+", default=[5.0, 25.0])
    ap.add_argument("--mixture-when", nargs="+", default=["always"], choices=["always", "lost"],
                    help="when the proposals are drawn (filters.hybrid.mixture_when), each compared")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "relocalization.json"))
    a = ap.parse_args(argv)
    m = read_map(bundled_map())
    sc = load_scenario(None)
    trials = []
    for seed in range(a.seeds):
        rng = np.random.default_rng(seed)
        start = robot.draw_start(m, sc, rng)
        data = list(robot.run(m, sc, rng, a.steps, start))
        ahead = data[7][1]
        if ahead["element"] == "link" and ahead["index"] != start.index:
            trials.append((seed, data, HybridPose(False, ahead["index"], ahead["x"], ahead["d"])))
    tail = a.steps // 5
    rows = []
    t0 = time.perf_counter()
    for sg in a.sigma_g:
        for mixture, when in ((True, "always"), (True, "lost"), (False, "always")):
            if mixture and when not in a.mixture_when:
                continue
            ok = 0
            for seed, data, wrong in trials:
                p = dataclasses.replace(filter_params(sc, "hybrid"), mixture=mixture, mixture_when=when, sigma_g=sg,
                                        particles=a.particles)
                f = HybridFilter(m, p, np.random.default_rng(1000 + seed))
                f.init_known(wrong)
                err = []
                for meas, truth in data:
                    e = f.step(Measurement(meas["dx"], meas["bend"], meas["turn"], meas["z"] == "node"))
                    err.append(math.hypot(e.gx - truth["gx"], e.gy - truth["gy"]))
                ok += bool(np.all(np.array(err[-tail:]) < 25.0))
            rows.append({"sigma_g": sg, "mixture": mixture, "mixture_when": when if mixture else None,
                         "relocalized": ok, "trials": len(trials)})
            print(f"sigma_g {sg:5.1f} m  mixture {str(mixture):5s} {when if mixture else '':6s}  relocalized {ok} of "
                  f"{len(trials)}", flush=True)
    doc = {"command": "python benchmarks/bench_relocalization.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "steps": a.steps, "particles": a.particles, "seconds": time.perf_counter() - t0, "rows": rows}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
