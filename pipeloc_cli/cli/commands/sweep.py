"""``pipeloc sweep``: run a grid of scenarios x filters x particle counts (the paper's Fig. 4)."""

from __future__ import annotations

from pathlib import Path

import click

from ...flows.parallel import sigterm_unwinds
from ...flows.sweep import load_sweep, run_sweep
from .. import options
from ..progress import progress_bar
from ..render import sweep_medians_table, wide_console


@click.command("sweep")
@click.argument("sweep_file", metavar="SWEEP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Directory for results.csv and sweep.yaml; rerunning into it resumes.")
@options.workers("Local worker processes, also those of --dask local (default: number of CPUs).")
@click.option("--dask", "dask_address", metavar="ADDRESS", default=None,
              help="Run on a Dask distributed scheduler (tcp://host:8786, or 'local'); needs pipeloc[dask].")
@click.option("--trajectories", "-k", type=click.IntRange(1, options.MAX_TRAJECTORIES), default=None,
              help="Trajectories per condition (default: the sweep file's).")
@options.steps("Time steps per trajectory (default: the sweep file's).")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override a key of the base scenario under every condition, e.g. --set noise_reading=std.")
@options.force("Discard the results already in the directory and start over.")
def sweep(sweep_file, out_dir, workers, dask_address, trajectories, steps, overrides, force):
    """Run a sweep: scenarios x filters x particle counts x trajectories.

    \b
    Each run's error rate is appended to DIR/results.csv as it completes; a
    rerun into the same DIR skips what is done, so an interrupted sweep
    loses nothing finished. See docs/sweeps.md for the sweep file.

    \b
      pipeloc sweep scenarios/fig4.yaml -o fig4/
      pipeloc sweep scenarios/fig4.yaml -o quick/ --trajectories 2 --steps 100
      pipeloc sweep scenarios/fig4.yaml -o fig4-std/ --set noise_reading=std
      pipeloc sweep scenarios/fig4.yaml -o fig4/ --dask tcp://scheduler:8786
      pipeloc plot fig4/ -o fig4.png
    """
    sw = load_sweep(sweep_file, trajectories=trajectories, steps=steps, overrides=overrides)
    with sigterm_unwinds(), progress_bar(None, "sweep") as bar:
        run = run_sweep(sw, out_dir, workers=workers, dask=dask_address, force=force,
                        progress=lambda done, total: bar(done, total))
    skipped = f", {run.jobs_skipped} already done" if run.jobs_skipped else ""
    click.echo(f"{run.jobs_run} jobs run{skipped} ({run.jobs_total} in the sweep) in {run.seconds:.1f} s; "
               f"results in {run.out_dir / 'results.csv'}", err=True)
    wide_console().print(sweep_medians_table(sw, run.rows))


COMMANDS = [sweep]
