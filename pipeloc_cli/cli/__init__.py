"""The ``pipeloc`` command: a click group whose subcommands live in ``pipeloc_cli/cli/commands``.

A command parses its options (shared ones in :mod:`.options`), calls one
flow (:mod:`pipeloc_cli.flows`) and renders what it returns (every table is
in :mod:`.render`); no algorithm lives here.

The error contract (docs/errors.md) is kept here, once for every command:
a :class:`PipelocError`, a wrong option or argument, an I/O error (a full
disk, a closed stdout) and running out of memory all become one line
``error: ...`` on stderr and exit status 2, without a traceback; a reader
that closes stdout early (``| head``) ends the command quietly with the
conventional 141.
"""

from __future__ import annotations

import errno
import os
import sys

import click

from .. import __version__
from ..errors import EXIT_ERROR, EXIT_PIPE, PipelocError, os_error_text

_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO}


def _fail(message: str):
    click.echo(f"error: {message}", err=True)
    sys.exit(EXIT_ERROR)


def _usage(e: click.UsageError):
    """A wrong option or argument as one line, with where to find help."""
    hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
    _fail(f"{e.format_message()}{hint}")


def _closed_pipe():
    """The reader of stdout went away: nothing more to say, exit 141 (and no flush error at exit)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, AttributeError, ValueError):
        pass
    sys.stderr.flush()
    sys.exit(EXIT_PIPE)


class PipelocGroup(click.Group):
    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as e:
            if type(e).__name__ == "NoArgsIsHelpError":
                raise
            _usage(e)

    def invoke(self, ctx):
        try:
            rv = super().invoke(ctx)
            if sys.stdout is not None:
                sys.stdout.flush()  # a closed pipe shows here, not as a message at exit
            return rv
        except PipelocError as e:
            click.echo(f"error: {e.message}", err=True)
            sys.exit(e.exit_code)
        except click.UsageError as e:
            _usage(e)
        except BrokenPipeError:
            _closed_pipe()
        except OSError as e:
            if e.errno == errno.EPIPE:
                _closed_pipe()
            where = e.filename or ("the output" if e.errno in _WRITE_ERRNOS else None)
            _fail(f"{where}: {os_error_text(e)}" if where else os_error_text(e))
        except MemoryError:
            _fail("out of memory: give fewer particles, steps or workers")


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
