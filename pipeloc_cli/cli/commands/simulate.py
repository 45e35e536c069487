"""``pipeloc simulate``: drive the paper's robot on a map and write MCAP logs."""

from __future__ import annotations

from pathlib import Path

import click

from ...flows.parallel import sigterm_unwinds
from ...flows.simulate import load_world, simulate_bag_to, simulate_many, simulate_to, write_trajectory
from ...io import binary_stdout
from ...network.bundled import bundled_map
from ...sim.sensors import SPEED
from ...values import Number
from .. import options
from ..progress import progress_bar
from ..render import duration, stderr_console


@click.command("simulate")
@click.option("--map", "map_path", type=click.Path(dir_okay=True, path_type=Path), default=None,
              help="Map file (pipeloc import-map). Default: the bundled L-Town map.")
@options.scenario()
@options.seed()
@options.steps()
@click.option("--trajectories", "-k", type=click.IntRange(1, options.MAX_TRAJECTORIES), default=None,
              help="Write K trajectories into the directory OUT, one file each.")
@options.overrides("robot.beta_n=0.1")
@options.workers("Parallel processes for --trajectories (default: number of CPUs).")
@click.option("-o", "--output", required=True, help="Output .mcap file, - for stdout, or a directory with --trajectories.")
@click.option("--ros2", is_flag=True, help="Write a ROS 2 bag of raw sensor streams (odometry 20 Hz, IMU 100 Hz, "
              "node detector, true pose) instead of a log; see docs/ros2.md.")
@click.option("--speed", default=None, show_default=str(SPEED), metavar="M/S",
              help="With --ros2: the robot's speed along the pipe.")
@options.force()
def simulate(map_path, scenario_path, seed, steps, trajectories, overrides, workers, output, ros2, speed, force):
    """Drive the robot on the map and write its log (MCAP).

    \b
    The log holds per time step the robot's measurements (odometry, gyro,
    node detection) and the ground truth, with the true and believed maps
    attached; see docs/log-format.md. It opens in Foxglove as it is.
    Trajectory j of a seed is the same whatever K (docs/log-format.md, "Seeds").

    \b
      pipeloc simulate --map town.map --seed 1 -o run.mcap
      pipeloc simulate --map town.map --set robot.beta_n=0.1 -o - | pipeloc localize - -o run.est.mcap
      pipeloc simulate --map town.map --trajectories 100 -o runs/
      pipeloc simulate --map town.map --ros2 --steps 200 -o bag.mcap
    """
    if trajectories is not None and output == "-":
        raise click.UsageError("--trajectories writes files into a directory; -o - is for one trajectory")
    if ros2 and (trajectories is not None or output == "-"):
        raise click.UsageError("--ros2 writes one bag into a file")
    if speed is not None and not ros2:
        raise click.UsageError("--speed is the speed of the robot of a --ros2 bag")
    speed = options.checked("--speed", SPEED if speed is None else speed, Number(lo=0.0, lo_open=True))
    world = load_world(bundled_map() if map_path is None else map_path, scenario_path, overrides, seed, steps)
    n_steps = int(world.scenario["steps"])
    if ros2:
        with sigterm_unwinds(), progress_bar(None, "simulate --ros2") as cb:
            d = simulate_bag_to(output, world, speed, force, progress=cb)
        stderr_console().print(
            f"simulate --ros2: {output}: {d['messages']:,} messages, {duration(d['duration_s'])} of recording; "
            f"the robot starts at --start {d['start']}", highlight=False, soft_wrap=True)
        return
    with sigterm_unwinds():
        if trajectories is not None:
            with progress_bar(trajectories, "simulate") as cb:
                simulate_many(Path(output), trajectories, world, workers, force, progress=cb)
        elif output == "-":
            out = binary_stdout()
            with progress_bar(n_steps, "simulate") as cb:
                write_trajectory(out, world, 0, progress=cb)
            out.flush()
        else:
            with progress_bar(n_steps, "simulate") as cb:
                simulate_to(output, world, force, progress=cb)


COMMANDS = [simulate]
