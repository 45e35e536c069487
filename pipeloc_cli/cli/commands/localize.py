"""``pipeloc localize``: run the filters offline over logs."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from ...errors import InputError
from ...filters import REGISTRY
from ...filters.base import scenario_keys
from ...flows.localize import LocalizeSpec, localize_many, localize_to
from ...flows.parallel import sigterm_unwinds
from .. import options
from ..progress import progress_bar


def filter_overrides(filters, particles, no_mixture) -> tuple:
    """The scenario overrides the shorthand options stand for: --particles N and --no-mixture."""
    out = []
    if particles == "auto":  # KLD sampling, where a filter has it
        out += [f"filters.{f}.adaptive=kld" for f in filters if "adaptive" in scenario_keys(REGISTRY[f].Params)]
    elif particles is not None:  # every filter that has particles (the grid filter has none)
        out += [f"filters.{f}.particles={particles}" for f in filters if "particles" in scenario_keys(REGISTRY[f].Params)]
    if no_mixture:
        out.append("filters.hybrid.mixture=false")
    return tuple(out)


@click.command("localize")
@click.argument("logs", nargs=-1, required=True)
@options.filters()
@options.particles("Particles per filter (default: the scenario's, Table II), short for --set filters.F.particles=N; "
                   "auto: KLD sampling between filters.F.particles_min and particles_max.", auto=True)
@options.init()
@options.seed("Seed of the filters (default: the log's seed).")
@options.scenario("Take filter parameters from this scenario instead of the log's.")
@options.overrides("filters.hybrid.sigma_rho=0.5")
@click.option("--no-mixture", is_flag=True,
              help="Hybrid filter without mixture-distribution sampling (IV-B); short for --set filters.hybrid.mixture=false.")
@click.option("--particles-topic", type=click.IntRange(min=0), default=0, metavar="N",
              help="Also log up to N particles per step as foxglove.PosesInFrame (0: none).")
@click.option("--smooth", is_flag=True,
              help="Also estimates given the whole log, on FILTER.smoothed (and the grid filter's most likely path on "
                   "grid.viterbi).")
@click.option("--lag", type=click.IntRange(min=1), default=None, metavar="N",
              help="Smooth with a fixed lag instead: each estimate uses at least N later steps; constant memory.")
@options.workers("Parallel processes for several LOGs (default: number of CPUs).")
@click.option("-o", "--output", required=True, help="Output .mcap, - for stdout, or a directory for several LOGs.")
@options.force()
def localize(logs, filters, particles, init, seed, scenario_path, overrides, no_mixture, particles_topic, smooth, lag,
             workers, output, force):
    """Localize the robot of each LOG with the paper's particle filters.

    The output holds everything the input held plus, per filter, the
    estimate of every step (hybrid pose, global pose, spread) on
    /pipeloc/estimate/FILTER and a Foxglove pose on /estimate/FILTER/pose.
    With --smooth (or --lag) also FILTER.smoothed, and grid.viterbi.

    \b
      pipeloc localize run.mcap --filter hybrid -o run.est.mcap
      pipeloc localize run.mcap --filter hybrid --filter continuous -n 400 -o run.est.mcap
      pipeloc simulate --seed 1 -o - | pipeloc localize - -o - | pipeloc score -
      pipeloc localize runs/*.mcap --init global -o estimates/
      pipeloc localize run.mcap --filter grid --init global --smooth -o run.est.mcap
    """
    filters = tuple(dict.fromkeys(filters))
    spec = LocalizeSpec(
        filters=filters,
        init=init,
        seed=seed,
        scenario_path=None if scenario_path is None else os.fspath(scenario_path),
        overrides=tuple(overrides) + filter_overrides(filters, particles, no_mixture),
        particles_topic=particles_topic,
        smooth=smooth,
        lag=lag,
    )
    with sigterm_unwinds():
        if len(logs) == 1 and not (Path(output).is_dir() or output.endswith(("/", os.sep))):
            src = logs[0]
            if src != "-" and not Path(src).exists():
                raise InputError("no such file", src)
            with progress_bar(None, "localize") as cb:
                localize_to(sys.stdin.buffer if src == "-" else src, output, spec, force, name=src, progress=cb)
        else:
            if "-" in logs:
                raise click.UsageError("- (stdin) is for a single LOG")
            with progress_bar(len(logs), "localize") as cb:
                localize_many(logs, Path(output), spec, force, workers, progress=cb)


COMMANDS = [localize]
