"""``pipeloc localize``: run the filters offline over logs."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from ..errors import InputError
from ..io import atomic_output, check_output
from ..localization import FILTERS, LocalizeSpec, localize_log
from ..parallel import progress_bar, run_parallel, sigterm_unwinds


def _localize_file(job):
    src, dst, spec, force = job
    with atomic_output(dst, force) as f:
        return localize_log(src, f, spec)


@click.command("localize")
@click.argument("logs", nargs=-1, required=True)
@click.option("--filter", "filters", multiple=True, type=click.Choice(FILTERS), default=("hybrid",), show_default=True,
              help="Filter to run; repeat to run several on the same log.")
@click.option("--particles", "-n", type=click.IntRange(min=1), default=None,
              help="Particles per filter (default: the scenario's, Table II).")
@click.option("--init", type=click.Choice(["known", "global"]), default="known", show_default=True,
              help="known: start at the log's start pose; global: uniform over the network.")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Seed of the filters (default: the log's seed).")
@click.option("--scenario", "scenario_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Take filter parameters from this scenario instead of the log's.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override a scenario key, e.g. --set filters.hybrid.sigma_rho=0.5 (repeatable).")
@click.option("--no-mixture", is_flag=True, help="Hybrid filter without mixture-distribution sampling (IV-B).")
@click.option("--particles-topic", type=click.IntRange(min=0), default=0, metavar="N",
              help="Also log up to N particles per step as foxglove.PosesInFrame (0: none).")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None,
              help="Parallel processes for several LOGs (default: number of CPUs).")
@click.option("-o", "--output", required=True, help="Output .mcap, - for stdout, or a directory for several LOGs.")
@click.option("--force", is_flag=True, help="Replace existing output files.")
def localize(logs, filters, particles, init, seed, scenario_path, overrides, no_mixture, particles_topic, workers, output, force):
    """Localize the robot of each LOG with the paper's particle filters.

    The output holds everything the input held plus, per filter, the
    estimate of every step (hybrid pose, global pose, spread) on
    /pipeloc/estimate/FILTER and a Foxglove pose on /estimate/FILTER/pose.

    \b
      pipeloc localize run.mcap --filter hybrid -o run.est.mcap
      pipeloc localize run.mcap --filter hybrid --filter continuous -n 400 -o run.est.mcap
      pipeloc simulate --seed 1 -o - | pipeloc localize - -o - | pipeloc score -
      pipeloc localize runs/*.mcap --init global -o estimates/
    """
    spec = LocalizeSpec(
        filters=tuple(dict.fromkeys(filters)),
        particles=particles,
        init=init,
        seed=seed,
        scenario_path=None if scenario_path is None else os.fspath(scenario_path),
        overrides=tuple(overrides),
        mixture=False if no_mixture else None,
        particles_topic=particles_topic,
    )
    with sigterm_unwinds():
        if len(logs) == 1 and not (Path(output).is_dir() or output.endswith(("/", os.sep))):
            _one(logs[0], output, spec, force)
        else:
            _many(logs, Path(output), spec, force, workers)


def _one(src, output, spec, force):
    source = sys.stdin.buffer if src == "-" else src
    if src != "-" and not Path(src).exists():
        raise InputError("no such file", src)
    with progress_bar(None, "localize") as cb:
        if output == "-":
            out = sys.stdout.buffer
            if out.isatty():
                raise InputError("refusing to write a binary log to a terminal; redirect stdout or give a file", "-o -")
            localize_log(source, out, spec, name=src, progress=cb)
            out.flush()
        else:
            with atomic_output(output, force) as f:
                localize_log(source, f, spec, name=src, progress=cb)


def _many(logs, out_dir: Path, spec, force, workers):
    if "-" in logs:
        raise click.UsageError("- (stdin) is for a single LOG")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", out_dir)
    names = [Path(p).name for p in logs]
    if len(set(names)) != len(names):
        raise click.UsageError("several LOGs share a file name; they would overwrite each other in the output directory")
    for p in logs:
        if not Path(p).is_file():
            raise InputError("no such file", p)
    if not out_dir.parent.is_dir():
        raise InputError("folder does not exist", out_dir.parent)
    out_dir.mkdir(exist_ok=True)
    jobs = [(p, out_dir / n, spec, force) for p, n in zip(logs, names)]
    for _, dst, _, _ in jobs:  # refuse before any work is done
        check_output(dst, force)
    with progress_bar(len(jobs), "localize") as cb:
        run_parallel(_localize_file, jobs, workers, progress=cb)


COMMANDS = [localize]
