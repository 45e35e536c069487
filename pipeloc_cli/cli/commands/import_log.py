"""``pipeloc import-log``: a robot's recording (a ROS 2 bag or a CSV) into a pipeloc log."""

from __future__ import annotations

from pathlib import Path

import click

from ...flows.import_log import ImportSpec, import_log_to
from ...values import Number
from .. import options
from ..render import import_summary, stderr_console


@click.command("import-log")
@click.argument("recording", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--map", "map_path", required=True, type=click.Path(path_type=Path), help="Map file (pipeloc import-map).")
@click.option("--odom", metavar="TOPIC", help="Odometry: nav_msgs/msg/Odometry (or a PoseStamped) topic.")
@click.option("--imu", metavar="TOPIC", help="IMU: sensor_msgs/msg/Imu topic; its yaw rate gives the heading. "
              "Without it, the odometry's orientation does.")
@click.option("--detections", metavar="TOPIC", help="Node detector: std_msgs/msg/Bool, or any message with a "
              "true/false or number field (--detection-field).")
@click.option("--detection-field", default="data", show_default=True, metavar="FIELD",
              help="Field of the detector's message that says 'at a node' (dotted for nested fields).")
@click.option("--truth", metavar="TOPIC", help="True pose in the map's frame (PoseStamped, Odometry or "
              "PoseWithCovarianceStamped), for scoring.")
@click.option("--start", metavar="LINK:X:D | X,Y[,THETA]",
              help="Start pose: a link id, metres from its start node and direction (+1/-1), or map coordinates "
              "snapped to the nearest link. Without it, localize with --init global.")
@click.option("--dx", default="5", show_default=True, metavar="METRES", help="Odometry per step (the paper's Δx).")
@click.option("--debounce", default="1", show_default=True, metavar="METRES",
              help="A detection counts when the detector read false over this much odometry before it; "
              "the turn at a node is read over half of it on each side.")
@click.option("--keep-topics", is_flag=True, help="Carry every message of the bag into the log, at its own time.")
@click.option("-o", "--output", required=True, help="Output log (.mcap), or - for stdout.")
@options.force()
def import_log(recording, map_path, odom, imu, detections, detection_field, truth, start, dx, debounce,
               keep_topics, output, force):
    """Turn a recording into a pipeloc log on the recording's clock.

    \b
    The streams are cut into the paper's steps: a step ends after DX metres
    of odometry or at a node detection; it holds the distance, the heading
    change along the pipe (bend), the turn at a detected node and z.
    See docs/ros2.md for the rules and the supported message types.

    \b
      pipeloc import-log run.mcap --map town.map --odom /odom --imu /imu \\
          --detections /node_detector --start p626:80.2:1 -o run.log.mcap
      pipeloc import-log run.csv --map town.map --start 812.5,303.0 -o run.log.mcap
    """
    spec = ImportSpec(
        map_path=str(map_path), odom=odom, detections=detections, imu=imu, truth=truth,
        detection_field=detection_field, start=start,
        dx=options.checked("--dx", dx, Number(lo=0.0, lo_open=True)),
        debounce=options.checked("--debounce", debounce, Number(lo=0.0)),
        keep_topics=keep_topics,
    )  # fmt: skip
    summary = import_log_to(str(recording), output, spec, force)
    stderr_console().print(import_summary(summary, str(recording), output), highlight=False, soft_wrap=True)


COMMANDS = [import_log]
