"""Time the Fig. 4 sweep (scenarios/fig4.yaml) on this machine.

Usage (from the repository root)::

    python benchmarks/bench_sweep.py [--trajectories 10] [--workers N] [--out DIR]

The full grid is 15 conditions x 2 filters x 3 particle counts x 100
trajectories of 1000 steps: 9000 filter runs (the Table I baseline appears in
four panels and is run once, so 7200 of them are computed). By default a
reduced grid of ``--trajectories`` trajectories per condition is run (every
condition, filter and particle count, at full length) and the time is
extrapolated linearly to 100 trajectories: jobs are independent and equal in
cost on average, so the time is proportional to their number.

Two figures are reported: the wall time measured (on a machine shared with
other work it includes waiting for the CPU), and the CPU time of the sweep
(this process and its workers) divided by the number of workers, which is
what the wall time would be on an otherwise idle machine with that many cores.
The load average before and after is recorded to show how shared the machine
was. Results go to ``benchmarks/results/sweep.json``.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import record  # noqa: E402  (benchmarks/record.py)

ROOT = Path(__file__).resolve().parent.parent
FULL_TRAJECTORIES = 100
TARGET_S = 20 * 60


def cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def commit() -> str | None:
    """The commit measured: git's HEAD, or a COMMIT file in an exported tree (git archive)."""
    import subprocess

    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        f = ROOT / "COMMIT"
        return f.read_text().strip() if f.is_file() else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectories", type=int, default=10, help="trajectories per condition (100: the full grid)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=None, help="keep the sweep directory here (default: a temporary one)")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks/results/sweep.json")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT))
    from pipeloc_cli.flows.sweep import load_sweep, run_sweep

    sweep = load_sweep(ROOT / "scenarios/fig4.yaml", trajectories=args.trajectories)
    tmp = None
    out = args.out
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench-sweep-")
        out = Path(tmp.name) / "fig4"
    load_before = os.getloadavg()
    cpu0, t0 = cpu_seconds(), time.perf_counter()
    run = run_sweep(sweep, out, workers=args.workers, force=True)
    wall = time.perf_counter() - t0
    cpu = cpu_seconds() - cpu0
    load_after = os.getloadavg()

    scale = FULL_TRAJECTORIES / args.trajectories
    filter_runs = len(sweep.conditions) * len(sweep.filters) * len(sweep.particles) * args.trajectories
    computed = run.jobs_run * len(sweep.filters) * len(sweep.particles)
    per_filter: dict = {}
    for r in run.rows:
        key = f"{r['filter']} {r['particles']}"
        per_filter.setdefault(key, []).append(r["run_time_s"])
    doc = {
        "benchmark": "pipeloc sweep scenarios/fig4.yaml",
        "commit": commit(),
        "machine": record.machine(),
        "workers": args.workers,
        "grid": {
            "conditions": len(sweep.conditions),
            "distinct_conditions": len({c.job_key for c in sweep.conditions}),
            "filters": list(sweep.filters),
            "particles": list(sweep.particles),
            "trajectories": args.trajectories,
            "steps": sweep.steps,
            "jobs": run.jobs_run,
            "filter_runs": filter_runs,
            "filter_runs_computed": computed,
        },
        "measured": {"wall_s": wall, "cpu_s": cpu, "cpu_per_worker_s": cpu / args.workers},
        "load_average_before": list(load_before),
        "load_average_after": list(load_after),
        "extrapolated_full_grid": {
            "trajectories": FULL_TRAJECTORIES,
            "filter_runs": filter_runs * scale,
            "wall_s_shared_machine": wall * scale,
            "wall_s_idle_machine": cpu / args.workers * scale,
        },
        "target_s": TARGET_S,
        "mean_run_time_s": {k: sum(v) / len(v) for k, v in per_filter.items()},
        "extrapolated": args.trajectories != FULL_TRAJECTORIES,
    }
    record.write(args.json, doc)
    ex = doc["extrapolated_full_grid"]
    print(
        f"{run.jobs_run} jobs ({filter_runs} filter runs) in {wall:.0f} s wall, {cpu:.0f} s CPU on {args.workers} workers "
        f"(load {load_before[0]:.1f} -> {load_after[0]:.1f}); full grid: {ex['wall_s_shared_machine'] / 60:.1f} min here, "
        f"{ex['wall_s_idle_machine'] / 60:.1f} min on an idle machine (target {TARGET_S / 60:.0f} min); -> {args.json}"
    )
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
