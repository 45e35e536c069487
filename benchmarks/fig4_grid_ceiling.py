"""The exact grid filter on a Fig. 4 sweep's own trajectories: the ceiling of the hybrid filter's model.

The sweep runs filters with particle counts; the grid filter has none, so it
runs here, through the sweep's own job code (`run_job`, the same seeds), on
the first ``--trajectories`` trajectories of every condition: its rows pair
with the particle filters' rows of the same (condition, trajectory) in the
sweep's results.csv. Rows go to OUT.csv in the sweep's columns, particle
count 0; medians, means and the paired comparison with the hybrid filter at
100 particles are printed.

    pipeloc sweep scenarios/fig4.yaml -o fig4-new/
    python benchmarks/fig4_grid_ceiling.py scenarios/fig4.yaml --trajectories 20 --against fig4-new/ \\
        --out benchmarks/results/fig4-grid-ceiling.csv
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeloc_cli.filters.gridstep import ReachError  # noqa: E402
from pipeloc_cli.flows.sweep import load_sweep  # noqa: E402
from pipeloc_cli.flows.sweep.job import JobContext, run_job  # noqa: E402
from pipeloc_cli.flows.sweep.results import read_results  # noqa: E402

_CTX = None


def _init(ctx):
    global _CTX
    _CTX = ctx


def _one(job):
    t = time.process_time()
    try:
        rows = run_job(_CTX, job)
    except ReachError as e:  # steps the grid filter refuses to follow (D20): no ceiling for this condition
        return job, str(e), time.process_time() - t
    return job, rows, time.process_time() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep")
    ap.add_argument("--trajectories", type=int, default=20)
    ap.add_argument("--against", help="the sweep's output directory, for the paired comparison")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    sweep = load_sweep(Path(a.sweep))
    map_path = Path(sweep.map_path)
    by_key: dict = {}
    for c in sweep.conditions:
        by_key.setdefault(c.job_key, []).append(c)
    ctx = JobContext(map_bytes=Path(map_path).read_bytes(), map_hash=sweep.map_hash,
                     scenarios={k: cs[0].scenario for k, cs in by_key.items()},
                     world_crcs={k: cs[0].world_crc for k, cs in by_key.items()}, seed=sweep.seed, steps=sweep.steps,
                     filters=("grid",), particles=(0,), init=sweep.init, threshold_m=sweep.threshold_m)
    jobs = [j for j in sweep.jobs() if j.trajectory < a.trajectories]
    out_rows, cpu, refused = [], 0.0, {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers, initializer=_init, initargs=(ctx,)) as ex:
        for job, rows, secs in ex.map(_one, jobs):
            cpu += secs
            if isinstance(rows, str):
                for c in by_key[job.key]:
                    refused[(c.panel, c.label)] = rows
                continue
            for c in by_key[job.key]:
                for r in rows:
                    out_rows.append({"panel": c.panel, "condition": c.label, "trajectory": job.trajectory, **r})
    wall = time.perf_counter() - t0
    cols = ["panel", "condition", "filter", "particles", "trajectory", "error_rate", "rmse_m", "median_m", "steps",
            "run_time_s"]
    out_rows.sort(key=lambda r: (r["panel"], r["condition"], r["trajectory"]))
    with open(a.out, "w", newline="") as f:
        w = csv.DictWriter(f, cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(out_rows)
    print(f"{len(jobs)} jobs, {len(out_rows)} rows in {wall:.0f} s ({cpu:.0f} s CPU) -> {a.out}")
    other = {}
    if a.against:
        for r in read_results(Path(a.against)):
            other[(r["panel"], r["condition"], r["filter"], int(r["particles"]), int(r["trajectory"]))] = r["error_rate"]
    for pname, conds in sweep.panels:
        for c in conds:
            if (pname, c.label) in refused:
                print(f"{pname} | {c.label}: refused on some trajectory: {refused[(pname, c.label)]}")
                continue
            mine = {r["trajectory"]: r["error_rate"] for r in out_rows if r["panel"] == pname and r["condition"] == c.label}
            v = np.array([mine[j] for j in sorted(mine)])
            line = f"{pname} | {c.label}: grid median {100 * np.median(v):.1f} %, mean {100 * v.mean():.1f} %"
            for f, m in (("hybrid", 100), ("hybrid", 400), ("continuous", 400)):
                o = [other.get((pname, c.label, f, m, j)) for j in sorted(mine)]
                if None not in o and o:
                    o = np.array(o)
                    line += (f"; {f} {m} on the same {len(o)}: median {100 * np.median(o):.1f} %, mean "
                             f"{100 * o.mean():.1f} %, grid lower on {int((v < o).sum())}, equal {int((v == o).sum())}")
            print(line)


if __name__ == "__main__":
    main()
