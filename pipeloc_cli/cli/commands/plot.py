"""``pipeloc plot``: figures a person would rather look at than read.

A log gives the paper's Fig. 3 (trajectories on the map, error over time);
a sweep output directory (it holds results.csv) gives Fig. 4.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ...errors import InputError
from ...flows.plot import plot_log, plot_sweep
from ...flows.sweep.results import RESULTS
from ...io import check_output
from ...plots.figure import figure_format
from ...scoring import DEFAULT_THRESHOLD
from .. import options


@click.command("plot")
@click.argument("source")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Figure file: .png or .svg (or .pdf), by its suffix.")
@click.option("--max-steps", type=click.IntRange(min=1), default=None, metavar="N",
              help="Draw only the first N steps of a long log.")
@click.option("--threshold", type=options.Real(lo=0.0, lo_open=True), default=DEFAULT_THRESHOLD, show_default=True,
              help="Error threshold in metres (the line in the error panel).")
@click.option("--no-baseline", is_flag=True, help="Leave dead reckoning out of the figure.")
@options.force("Replace an existing figure.")
def plot(source, output, max_steps, threshold, no_baseline, force):
    """Draw SOURCE: a log (- for stdin), or a sweep output directory.

    For a log: (a) the map, the true trajectory and each filter's estimate,
    (b) the error of each filter over time with the threshold line and its
    error rate (the paper's Fig. 3). For a sweep directory (holding
    results.csv): the error rates over the grid (the paper's Fig. 4).

    \b
      pipeloc plot run.est.mcap -o run.png
      pipeloc plot run.est.mcap --max-steps 2000 -o run.svg
      pipeloc localize run.mcap -o - | pipeloc plot - -o run.png
      pipeloc plot sweep-out/ -o fig4.png
    """
    figure_format(output)
    check_output(output, force)  # refuse before any reading
    if source != "-" and Path(source).is_dir():
        if not (Path(source) / RESULTS).is_file():
            raise InputError(f"is a directory without {RESULTS}: give a log, or a sweep output directory", source)
        made = plot_sweep(Path(source), output, force)
    else:
        if source != "-" and not Path(source).exists():
            raise InputError("no such file", source)
        src = sys.stdin.buffer if source == "-" else source
        made = plot_log(src, output, max_steps, force=force, baseline=not no_baseline, threshold=threshold, name=source)
    if sys.stderr.isatty():
        click.echo(f"wrote {made}", err=True)


COMMANDS = [plot]
