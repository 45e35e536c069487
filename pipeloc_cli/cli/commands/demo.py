"""``pipeloc demo``: the whole pipeline on the bundled L-Town map, in under a minute."""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

from ...flows.demo import DEMO_FILTERS, run_demo
from ...flows.info import map_summary
from ...flows.parallel import sigterm_unwinds
from ...flows.plot import plot_log
from ...network.bundled import bundled_map
from ...network.mapfile import read_map
from ...scoring import DEFAULT_THRESHOLD, summarize
from .. import options
from ..progress import progress_bar
from ..render import console, map_info_table, per_log_table, score_table


@click.command("demo")
@click.option("--quick", is_flag=True, help="A smaller run for CI: 2 trajectories of 200 steps.")
@click.option("--trajectories", "-k", type=click.IntRange(1, 1000), default=None, help="Trajectories (default 6; 2 with --quick).")
@click.option("--steps", type=click.IntRange(1, 10**6), default=None, help="Steps per trajectory (default 1000; 200 with --quick).")
@click.option("--seed", type=click.IntRange(min=0), default=1, show_default=True)
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("pipeloc-demo"),
              show_default=True, help="Folder for the demo's logs and figures (its files are replaced on every run).")
@options.workers()
def demo(quick, trajectories, steps, seed, out_dir, workers):
    """Simulate, localize and score on the bundled L-Town map.

    Simulates a handful of trajectories with the paper's default scenario
    (Tables I and II), runs the filters on each, scores them against the
    25 m threshold beside dead reckoning, and says where the files are.

    \b
      pipeloc demo
      pipeloc demo --quick
    """
    con = console()
    t0 = time.perf_counter()
    k = trajectories or (2 if quick else 6)
    n_steps = steps or (200 if quick else 1000)
    map_path = bundled_map()
    con.print(map_info_table(map_summary(read_map(map_path)), "L-Town (bundled default map)"))
    con.print(f"simulating {k} trajectories of {n_steps} steps (seed {seed}) and running {', '.join(DEMO_FILTERS)} ...")
    with sigterm_unwinds(), progress_bar(k, "demo") as cb:
        result = run_demo(out_dir, k, n_steps, seed, workers, progress=cb)
    doc = summarize(result["scores"], DEFAULT_THRESHOLD)
    if len(doc["per_log"]) <= 4:
        con.print(per_log_table(doc))
    con.print(score_table(doc))
    figure = out_dir / "traj-0000.png"
    plot_log(result["estimates"][0], figure)
    con.print(f"logs:      {out_dir / 'logs'}/ (simulated: measurements, truth, maps; open in Foxglove)")
    con.print(f"estimates: {out_dir / 'estimates'}/ (the same plus each filter's estimates)")
    con.print(f"figure:    {figure} (the map, the true and estimated trajectories, the error over time)")
    con.print(f"next:      pipeloc score {out_dir / 'estimates'} --json   |   pipeloc info {os.fspath(result['estimates'][0])}")
    con.print(f"done in {time.perf_counter() - t0:.1f} s")


COMMANDS = [demo]
