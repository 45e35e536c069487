"""``pipeloc export``: a log's results in another world's conventions (ROS 2)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ...errors import InputError
from ...flows.export import export_to
from .. import options
from ..render import stderr_console


@click.command("export")
@click.argument("log")
@click.option("--ros2", "ros2", is_flag=True, help="ROS 2 messages in one MCAP file (CDR, ros2msg schemas).")
@click.option("-o", "--output", required=True, help="Output .mcap file.")
@options.force()
def export(log, ros2, output, force):
    """Export the truth, estimates, particles and map of a LOG.

    \b
    --ros2: geometry_msgs/PoseStamped per step and a nav_msgs/Path per
    filter (and for the truth), the map as a visualization_msgs/MarkerArray,
    particles as geometry_msgs/PoseArray, all in frame "map" at the log's
    times; it opens in Foxglove, and in RViz after ros2 bag play.

    \b
      pipeloc export run.est.mcap --ros2 -o run.ros2.mcap
      ros2 bag play run.ros2.mcap      # then RViz, fixed frame: map
    """
    if not ros2:
        raise click.UsageError("choose the format to export: --ros2")
    if log != "-" and not Path(log).exists():
        raise InputError("no such file", log)
    d = export_to(sys.stdin.buffer if log == "-" else log, output, force, name=log)
    n = sum(d["topics"].values())
    stderr_console().print(f"export: {log} -> {output}: {n:,} ROS 2 messages on {len(d['topics'])} topics "
                           f"and the map", highlight=False, soft_wrap=True)


COMMANDS = [export]
