"""``pipeloc simulate``: drive the paper's robot on a map and write MCAP logs."""

from __future__ import annotations

from pathlib import Path

import click

from ...flows.parallel import sigterm_unwinds
from ...flows.simulate import load_world, simulate_many, simulate_to, write_trajectory
from ...io import binary_stdout
from ...network.bundled import bundled_map
from .. import options
from ..progress import progress_bar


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
@options.force()
def simulate(map_path, scenario_path, seed, steps, trajectories, overrides, workers, output, force):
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
    """
    if trajectories is not None and output == "-":
        raise click.UsageError("--trajectories writes files into a directory; -o - is for one trajectory")
    world = load_world(bundled_map() if map_path is None else map_path, scenario_path, overrides, seed, steps)
    n_steps = int(world.scenario["steps"])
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
