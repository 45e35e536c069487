"""The compiled kernels' one-off costs: importing numba, compiling each kernel, loading it from the cache.

Each measurement runs in a fresh Python process. ``compile``: an empty cache
directory (``NUMBA_CACHE_DIR``), so every kernel is compiled on its first
call, as on a fresh install; ``cached``: the same directory again, so every
kernel is loaded from disk, as on every later run. Within the process each
kernel is called once on small inputs and that call is timed (wall clock);
then 50 steps of each filter, in which its kernels not called before
compile (the passage through nodes, eq. 21, the continuous filter's move
and lookups). Also `pipeloc demo --quick` in both states, the acceptance test of
a fresh install.

    python benchmarks/bench_jit.py            # writes benchmarks/results/jit.json
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # benchmarks/record.py

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
import numpy as np
from pipeloc_cli.exact import pairwise_sum
from pipeloc_cli.filters import mode, hybridstep, median, resampling
from pipeloc_cli import draws
t2 = time.perf_counter()
out = {"import_numba_s": t1 - t0, "import_pipeloc_s": t2 - t1}
rng = np.random.default_rng(0)
n = 64
x, w = rng.random(n), rng.random(n)
idx = np.zeros(n, dtype=np.int64); d = np.ones(n, dtype=np.int64); nodes = np.zeros(n, dtype=np.bool_)
cell = np.arange(n, dtype=np.int64)
tab = np.arange(100 * n + 2, dtype=np.int64); flags = np.ones(100 * n + 2, dtype=np.bool_)
xy = rng.random((n, 2)); u = np.array([[1.0, 0.0], [0.0, 1.0]]); gen = draws.handle(rng)
calls = {
    "pairwise_sum": lambda: pairwise_sum(x),
    "mode._cells": lambda: mode._cells(nodes, idx, x, True, tab, x, tab, n, np.empty(n, dtype=np.int64)),
    "mode.cell_mode (counts)": lambda: mode.cell_mode(cell, x, d, None, flags, tab, tab, tab, n + 1, 1),
    "mode.cell_mode (weights, wide)": lambda: mode.cell_mode(cell * 100, x, d, w, flags, tab, tab, tab, 100 * n + 1, 1),
    "hybridstep.advance": lambda: hybridstep.advance(x.copy(), 1.0, 5.0, x.copy(), d, idx, x, np.empty(n),
                                               np.empty(n, dtype=np.int64)),
    "draws.fill_normal": lambda: draws.fill_normal(gen, np.empty(n)),
    "resampling.stratified_systematic": lambda: resampling.stratified_systematic(w / w.sum(), n, rng),
    "mode._spread": lambda: mode._spread(nodes, idx, x, True, tab, x, tab, n, x, x, 0.0, 0.0, 25.0),
    "median.median_particle": lambda: median.median_particle(xy, w),
}
for name, call in calls.items():
    t = time.perf_counter(); call(); out[name] = time.perf_counter() - t
from pipeloc_cli.filters import run as filtering
from pipeloc_cli.flows.simulate import simulate_in_memory
from pipeloc_cli.network.bundled import bundled_map
from pipeloc_cli.network.mapfile import read_map
from pipeloc_cli.scenario import filter_params, load_scenario
hmap = read_map(bundled_map()); sc = load_scenario(None, ())
start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(1), 50)
for name in ("hybrid", "continuous"):
    f = filtering.start(filtering.make(name, hmap, filter_params(sc, name), np.random.default_rng(1)), "known", start)
    t = time.perf_counter()
    for m in meas: f.step(m)
    out[f"50 steps of {name} (its other kernels compile here)"] = time.perf_counter() - t
print(json.dumps(out))
"""


def probe(cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    r = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, cwd=ROOT, check=True)
    return json.loads(r.stdout)


def demo(cache: str, work: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t = time.perf_counter()
    subprocess.run(["pipeloc", "demo", "--quick"], env=env, cwd=work, check=True, capture_output=True)
    return time.perf_counter() - t


def main():
    res = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as work:
        res["compile"] = probe(cache)
        res["cached"] = probe(cache)
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as work:
        res["demo_quick_s"] = {"compile": demo(cache, work), "cached": demo(cache, work)}
    for k in res["compile"]:
        print(f"{k:32s} compile {res['compile'][k]:8.3f} s   cached {res['cached'][k]:8.3f} s")
    print(f"pipeloc demo --quick: fresh cache {res['demo_quick_s']['compile']:.1f} s, "
          f"cached {res['demo_quick_s']['cached']:.1f} s")
    doc = {"command": "python benchmarks/bench_jit.py",
           "machine": record.machine(),
           "at": time.strftime("%Y-%m-%d"), **res}
    record.write(Path(__file__).parent / "results" / "jit.json", doc)


if __name__ == "__main__":
    main()
