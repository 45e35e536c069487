"""``pipeloc sweep``: run a grid of scenarios x filters x particle counts (the paper's Fig. 4)."""

from __future__ import annotations

from pathlib import Path

import click

from ..parallel import progress_bar, sigterm_unwinds


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def render_medians(sweep, rows):
    """A rich table: one line per panel and condition, one column per filter and particle count."""
    from rich.table import Table

    from ..experiments import median_table

    cells = {(e["panel"], e["condition"], e["filter"], e["particles"]): e for e in median_table(sweep, rows)}
    n = sorted({e["n"] for e in cells.values()})
    n_text = "no runs" if not n else (f"{n[0]}" if len(n) == 1 else f"{n[0]}-{n[-1]}")
    t = Table(
        title=f"median error rate (share of steps with error > {sweep.threshold_m:g} m) over {n_text} trajectories",
        title_justify="left",
    )
    t.add_column("panel")
    t.add_column("condition")
    for f in sweep.filters:
        for m in sweep.particles:
            t.add_column(f"{f} {m}", justify="right")
    for pname, conds in sweep.panels:
        for i, c in enumerate(conds):
            vals = []
            for f in sweep.filters:
                for m in sweep.particles:
                    e = cells.get((pname, c.label, f, m))
                    vals.append("-" if e is None else _pct(e["median"]))
            t.add_row(pname if i == 0 else "", c.label, *vals, end_section=i == len(conds) - 1)
    return t


@click.command("sweep")
@click.argument("sweep_file", metavar="SWEEP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Directory for results.csv and sweep.yaml; rerunning into it resumes.")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None,
              help="Local worker processes, also those of --dask local (default: number of CPUs).")
@click.option("--dask", "dask_address", metavar="ADDRESS", default=None,
              help="Run on a Dask distributed scheduler (tcp://host:8786, or 'local'); needs pipeloc[dask].")
@click.option("--trajectories", "-k", type=click.IntRange(min=1), default=None,
              help="Trajectories per condition (default: the sweep file's).")
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Time steps per trajectory (default: the sweep file's).")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override a key of the base scenario under every condition, e.g. --set noise_reading=std.")
@click.option("--force", is_flag=True, help="Discard the results already in the directory and start over.")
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
    from rich.console import Console

    from ..experiments import load_sweep, run_sweep

    sw = load_sweep(sweep_file, trajectories=trajectories, steps=steps, overrides=overrides)
    with sigterm_unwinds(), progress_bar(None, "sweep") as bar:
        run = run_sweep(sw, out_dir, workers=workers, dask=dask_address, force=force,
                        progress=lambda done, total: bar(done, total))
    skipped = f", {run.jobs_skipped} already done" if run.jobs_skipped else ""
    click.echo(f"{run.jobs_run} jobs run{skipped} ({run.jobs_total} in the sweep) in {run.seconds:.1f} s; "
               f"results in {run.out_dir / 'results.csv'}", err=True)
    out = Console()
    if not out.is_terminal:
        out = Console(width=1000)  # a file or a pipe: the table as wide as its content, never wrapped
    out.print(render_medians(sw, run.rows))


COMMANDS = [sweep]
