"""Options shared by several commands, defined once (each a decorator), and the option types.

Every number a command line gives goes through :mod:`pipeloc_cli.values`,
the checkers the scenario uses: :class:`Real` refuses NaN and infinity and
checks a range, and ``--particles`` refuses up front a count whose filter
cannot fit in memory. A refusal is one line naming the option (exit 2).
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from ..filters import NAMES as FILTER_NAMES
from ..filters import REGISTRY
from ..filters.run import INITS
from ..values import MAX_STEPS, Number, check_memory, fmt_g

MAX_WORKERS = 1024  # processes: more would exhaust the machine before doing any work
MAX_TRAJECTORIES = 10**6  # files or sweep rows a command can list and check up front


class Real(click.ParamType):
    """A finite number in a range: ``--threshold nan`` or ``inf`` is refused, not silently accepted."""

    name = "number"

    def __init__(self, lo=None, hi=None, lo_open=False, hi_open=False):
        self.rule = Number(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)

    def convert(self, value, param, ctx):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            v = float(value)
        else:
            try:
                v = float(str(value).strip())
            except ValueError:
                self.fail(f"must be a number, got {value!r}", param, ctx)
        if not math.isfinite(v):
            self.fail(f"must be a finite number, got {fmt_g(v)}", param, ctx)
        if not self.rule.in_range(v):
            self.fail(f"{self.rule.range_text()}, got {value}", param, ctx)
        return v


def _particles_fit(ctx, param, value):
    if isinstance(value, int):
        # The leanest filter's cost: what no filter could fit; the scenario checks each chosen filter's own.
        least = min(int(getattr(cls, "bytes_per_particle", 1000)) for cls in REGISTRY.values())
        try:
            check_memory(value * least, f"{value} particles")
        except ValueError as e:
            raise click.BadParameter(str(e), ctx, param) from None
    return value


def particles(help_text: str = "Particles per filter (default: the scenario's, Table II); short for --set filters.F.particles=N.",
              auto: bool = False):
    """``--particles N``; with ``auto`` also the word ``auto`` (KLD sampling)."""
    return click.option("--particles", "-n", type=Particles() if auto else click.IntRange(min=1), default=None,
                        callback=_particles_fit, help=help_text)


class Particles(click.ParamType):
    """A particle count (an integer >= 1) or ``auto`` (KLD sampling between the scenario's minimum and maximum)."""

    name = "N|auto"

    def convert(self, value, param, ctx):
        if isinstance(value, int) or value == "auto":
            return value
        try:
            n = int(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is neither a particle count nor 'auto'", param, ctx)
        if n < 1:
            self.fail(f"{n} is not a particle count (>= 1)", param, ctx)
        return n


def overrides(help_example: str = "robot.beta_n=0.1"):
    return click.option(
        "--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
        help=f"Override a scenario key, e.g. --set {help_example} (repeatable).",
    )


def scenario(help_text: str = "Scenario YAML (default: the paper's Tables I and II)."):
    return click.option("--scenario", "scenario_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
                        help=help_text)


def seed(help_text: str = "Seed (default: the scenario's)."):
    return click.option("--seed", type=click.IntRange(min=0), default=None, help=help_text)


def steps(help_text: str = "Time steps per trajectory (default: the scenario's)."):
    return click.option("--steps", type=click.IntRange(1, MAX_STEPS), default=None, help=help_text)


def workers(help_text: str = "Parallel processes (default: number of CPUs)."):
    return click.option("--workers", "-j", type=click.IntRange(1, MAX_WORKERS), default=None, help=help_text)


def force(help_text: str = "Replace existing output files."):
    return click.option("--force", is_flag=True, help=help_text)


def filters(default=("hybrid",)):
    return click.option("--filter", "filters", multiple=True, type=click.Choice(FILTER_NAMES), default=default,
                        show_default=True, help="Filter to run; repeat to run several on the same log.")


def init():
    return click.option("--init", type=click.Choice(INITS), default="known", show_default=True,
                        help="known: start at the log's start pose; global: uniform over the network.")


def checked(option: str, value, check):
    """A number from the command line through its values.py checker; a bad one is a one-line error."""
    from ..errors import InputError

    try:
        return check.check(value)
    except ValueError as e:
        raise InputError(str(e), option) from None
