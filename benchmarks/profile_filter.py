"""Where a filter's step spends its time: cProfile over one simulated trajectory, the functions by own time.

One trajectory of the default scenario is simulated in memory on a map; the
filter runs over it once untimed (so compiled kernels are loaded and
per-map indexes built), then again from the same start under cProfile. The
table lists the functions by the time spent in their own code, and the
median step time of an unprofiled pass is printed first (cProfile roughly
doubles the cost of numpy-heavy code, so read its shares, not its times).

    python benchmarks/profile_filter.py --filter grid --map grid --steps 400
    python benchmarks/profile_filter.py --filter hybrid --particles 100 --top 30
    python benchmarks/profile_filter.py --filter continuous --particles 1000 --sort cumulative
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeloc_cli.filters import NAMES  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--filter", default="hybrid", choices=sorted(NAMES))
    ap.add_argument("--map", default="l-town", help="a bundled map's name (maps/NAME.map) or a map file")
    ap.add_argument("--particles", type=int, default=None, help="M (default: the scenario's)")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--sort", default="tottime", choices=["tottime", "cumulative", "ncalls"])
    ap.add_argument("--top", type=int, default=25)
    a = ap.parse_args(argv)
    path = ROOT / "maps" / f"{a.map}.map"
    hmap = read_map(path if path.is_file() else Path(a.map))
    overrides = (f"filters.{a.filter}.particles={a.particles}",) if a.particles else ()
    scenario = load_scenario(None, overrides)
    start, meas, _ = simulate_in_memory(hmap, scenario, np.random.default_rng(a.seed), a.steps)

    def fresh():
        f = filtering.make(a.filter, hmap, filter_params(scenario, a.filter), np.random.default_rng(a.seed + 1))
        return filtering.start(f, "known", start)

    f = fresh()
    ts = np.empty(len(meas))
    for i, m in enumerate(meas):
        t = time.process_time()
        f.step(m)
        ts[i] = time.process_time() - t
    print(f"{a.filter} on {hmap.n_links} links, {len(meas)} steps: median step {np.median(ts) * 1e6:.1f} us, "
          f"mean {ts.mean() * 1e6:.1f} us (CPU time, unprofiled, the first pass)")
    f = fresh()
    prof = cProfile.Profile()
    prof.enable()
    for m in meas:
        f.step(m)
    prof.disable()
    pstats.Stats(prof).sort_stats(a.sort).print_stats(a.top)


if __name__ == "__main__":
    main()
