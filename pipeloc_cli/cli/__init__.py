"""The ``pipeloc`` command: a click group whose subcommands live in ``pipeloc_cli/cli/commands``.

A command parses its options (shared ones in :mod:`.options`), calls one
flow (:mod:`pipeloc_cli.flows`) and renders what it returns (every table is
in :mod:`.render`); no algorithm lives here. Every :class:`PipelocError`
becomes ``error: MESSAGE`` on stderr and exit status 2, with no traceback.
"""

from __future__ import annotations

import sys

import click

from .. import __version__
from ..errors import PipelocError


class PipelocGroup(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except PipelocError as e:
            click.echo(f"error: {e.message}", err=True)
            sys.exit(e.exit_code)
        except BrokenPipeError:
            # A reader such as `head` closed the pipe: not an error of ours.
            sys.stderr.close()
            sys.exit(0)


@click.group(cls=PipelocGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="pipeloc")
def main():
    """Localize robots in buried pipe networks.

    \b
    A pipeline of subcommands, each working on files or on - (stdin/stdout):
      pipeloc import-map pipes.csv -o town.map
      pipeloc simulate --map town.map --seed 1 -o run.mcap
      pipeloc localize run.mcap --filter hybrid -o run.est.mcap
      pipeloc score run.est.mcap
    A ROS 2 robot's bag in, ROS 2 messages out (docs/ros2.md):
      pipeloc import-log bag.mcap --map town.map --odom /odom --detections /det -o run.mcap
      pipeloc export run.est.mcap --ros2 -o run.ros2.mcap
    """


def _register():
    from .commands import demo, export, import_log, localize, maps, plot, score, simulate, sweep, tune

    for mod in (maps, simulate, import_log, localize, score, plot, export, sweep, tune, demo):
        for cmd in mod.COMMANDS:
            main.add_command(cmd)


_register()
