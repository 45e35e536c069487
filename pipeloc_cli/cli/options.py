"""Options shared by several commands, defined once (each a decorator)."""

from __future__ import annotations

from pathlib import Path

import click

from ..filters import NAMES as FILTER_NAMES
from ..filters.run import INITS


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
    return click.option("--steps", type=click.IntRange(min=1), default=None, help=help_text)


def workers(help_text: str = "Parallel processes (default: number of CPUs)."):
    return click.option("--workers", "-j", type=click.IntRange(min=1), default=None, help=help_text)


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
