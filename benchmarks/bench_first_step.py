"""A filter's first step from an empty kernel cache, in CPU time: what compiling its step costs, for checkouts in turn.

Each run is a fresh process with an empty ``NUMBA_CACHE_DIR`` that imports ``pipeloc_cli`` from one checkout,
builds the filter on L-Town from the known start, compiles ``fill_normal`` first (a kernel of its own, which
the hybrid steps compile too, and the step's kernel links) and then times the first ``step``: the step's
kernels compiled. The
checkouts run in turn, ``--runs`` times each, and each one's median and range are reported. The demo
(``trace_demo_compile.py``, ``bench_pairs.py --fresh-cache -- demo --quick``) has the whole picture; this
isolates one filter's step.

    git worktree add /tmp/old 74c956f
    python benchmarks/bench_first_step.py --code /tmp/old . --runs 5

Writes ``benchmarks/results/first_step.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

# A child's filter: ``f`` built on L-Town from the known start, with ``meas`` to step it by, from the checkout
# sys.argv[1] (first on the path) and the filter named sys.argv[2]. compile_stages.py and compile_counts.py
# build theirs with it too.
FILTER_ON_LTOWN = """
import dataclasses, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import pipeloc_cli
from pipeloc_cli.filters import run as filtering
from pipeloc_cli.flows.simulate import simulate_in_memory
from pipeloc_cli.network.bundled import bundled_map
from pipeloc_cli.network.mapfile import read_map
from pipeloc_cli.scenario import filter_params, load_scenario
hmap, sc = read_map(bundled_map()), load_scenario(None)
start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(1), 5)
params = dataclasses.replace(filter_params(sc, sys.argv[2]), particles=200)
f = filtering.start(filtering.make(sys.argv[2], hmap, params, np.random.default_rng(2)), "known", start)
"""

_CHILD = FILTER_ON_LTOWN + """
import json, time
from pipeloc_cli import draws
draws.fill_normal(draws.Handles().of(np.random.default_rng(3)), np.empty(4))
t = time.process_time()
f.step(meas[0])
print(json.dumps({"seconds": time.process_time() - t, "package": pipeloc_cli.__file__}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--code", nargs="+", default=[str(HERE.parent)], help="checkouts whose pipeloc_cli is timed")
    ap.add_argument("--filter", default="continuous")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", default=str(HERE / "results" / "first_step.json"))
    a = ap.parse_args(argv)
    if a.runs < 1:
        ap.error("--runs must be at least 1")
    sys.path.insert(0, str(HERE))
    import record

    codes = [str(Path(c).resolve()) for c in a.code]
    seconds: dict = {c: [] for c in codes}
    for _ in range(a.runs):
        for c in codes:
            with tempfile.TemporaryDirectory() as cache:
                r = subprocess.run([sys.executable, "-c", _CHILD, c, a.filter], capture_output=True, text=True,
                                   cwd=cache, env={**os.environ, "NUMBA_CACHE_DIR": cache})
            if r.returncode != 0:
                raise SystemExit(f"{c}: {r.stderr}")
            got = json.loads(r.stdout.strip().splitlines()[-1])
            if not got["package"].startswith(c):
                raise SystemExit(f"{c}: pipeloc_cli was imported from {got['package']}")
            seconds[c].append(got["seconds"])
            print(f"{c}: {got['seconds']:.2f} s", flush=True)
    summary = {c: {"median_s": statistics.median(v), "range_s": [min(v), max(v)]} for c, v in seconds.items()}
    for c, s in summary.items():
        print(f"{c}: median {s['median_s']:.2f} s ({s['range_s'][0]:.2f}-{s['range_s'][1]:.2f}) of {a.runs}")
    record.write(a.out, {"command": "python benchmarks/bench_first_step.py " + " ".join(sys.argv[1:] if argv is None
                                                                                           else argv),
                         "machine": record.machine(), "filter": a.filter, "seconds": seconds, "summary": summary})


if __name__ == "__main__":
    main()
