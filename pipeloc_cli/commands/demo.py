"""``pipeloc demo``: the whole pipeline on the bundled L-Town map, in under a minute.

Simulates a handful of trajectories with the paper's default scenario
(Tables I and II), runs the filters on each, scores them against the
25 m threshold beside dead reckoning, and says where the files are.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

from ..errors import InputError
from ..io import atomic_output
from ..parallel import progress_bar, run_parallel, sigterm_unwinds

DEMO_FILTERS = ("hybrid", "continuous")


def _demo_job(job):
    """Simulate trajectory j and localize it: one log with truth and estimates."""
    from ..localization import LocalizeSpec, localize_log
    from ..network.mapfile import map_from_bytes
    from ..simulation import believed_map_of, write_trajectory

    map_bytes, scenario, seed, j, steps, filters, raw_path, est_path = job
    true_map = map_from_bytes(map_bytes)
    believed, believed_bytes = believed_map_of(true_map, map_bytes, scenario)
    with atomic_output(raw_path, force=True) as f:
        write_trajectory(f, true_map, map_bytes, believed, believed_bytes, scenario, seed, j, steps)
    with atomic_output(est_path, force=True) as f:
        localize_log(raw_path, f, LocalizeSpec(filters=filters))
    return est_path


@click.command("demo")
@click.option("--quick", is_flag=True, help="A smaller run for CI: 2 trajectories of 200 steps.")
@click.option("--trajectories", "-k", type=click.IntRange(min=1), default=None, help="Trajectories (default 6; 2 with --quick).")
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Steps per trajectory (default 1000; 200 with --quick).")
@click.option("--seed", type=click.IntRange(min=0), default=1, show_default=True)
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("pipeloc-demo"),
              show_default=True, help="Folder for the demo's logs and figures (its files are replaced on every run).")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None, help="Parallel processes (default: number of CPUs).")
def demo(quick, trajectories, steps, seed, out_dir, workers):
    """Simulate, localize and score on the bundled L-Town map.

    \b
      pipeloc demo
      pipeloc demo --quick
    """
    from ..network.bundled import bundled_map
    from ..network.mapfile import map_from_bytes
    from ..scoring import score_log, summarize
    from ..sim.scenario import load_scenario
    from .maps import _map_info_table, map_summary
    from .score import console, render_per_log, render_table

    con = console()
    t0 = time.perf_counter()
    k = trajectories or (2 if quick else 6)
    n_steps = steps or (200 if quick else 1000)
    map_path = bundled_map()
    map_bytes = map_path.read_bytes()
    hmap = map_from_bytes(map_bytes, os.fspath(map_path))
    con.print(_map_info_table(map_summary(hmap), "L-Town (bundled default map)"))
    scenario = load_scenario(None)
    scenario["steps"] = n_steps
    filters = DEMO_FILTERS
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", out_dir)
    for sub in ("logs", "estimates"):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
        for old in (out_dir / sub).glob("traj-*.mcap"):  # a previous run's: not mixed into this one's
            old.unlink()
    jobs = [
        (map_bytes, scenario, seed, j, n_steps, filters, out_dir / "logs" / f"traj-{j:04d}.mcap", out_dir / "estimates" / f"traj-{j:04d}.mcap")
        for j in range(k)
    ]
    con.print(f"simulating {k} trajectories of {n_steps} steps (seed {seed}) and running {', '.join(filters)} ...")
    with sigterm_unwinds(), progress_bar(k, "demo") as cb:
        est_paths = run_parallel(_demo_job, jobs, workers, progress=cb)
    doc = summarize([score_log(p, baseline=True) for p in est_paths], 25.0)
    if len(doc["per_log"]) <= 4:
        con.print(render_per_log(doc))
    con.print(render_table(doc))
    from ..plots import plot_log

    figure = out_dir / "traj-0000.png"
    plot_log(est_paths[0], figure)
    con.print(f"logs:      {out_dir / 'logs'}/ (simulated: measurements, truth, maps; open in Foxglove)")
    con.print(f"estimates: {out_dir / 'estimates'}/ (the same plus each filter's estimates)")
    con.print(f"figure:    {figure} (the map, the true and estimated trajectories, the error over time)")
    con.print(f"next:      pipeloc score {out_dir / 'estimates'} --json   |   pipeloc info {jobs[0][7]}")
    con.print(f"done in {time.perf_counter() - t0:.1f} s")


COMMANDS = [demo]
