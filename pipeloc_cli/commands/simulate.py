"""``pipeloc simulate``: drive the paper's robot on a map and write MCAP logs.

One trajectory goes to one log (``-o run.mcap``, or ``-o -`` for a pipe);
``--trajectories K`` writes ``OUT/traj-0000.mcap`` ... in parallel processes.
Trajectory ``j`` draws from ``numpy.random.SeedSequence(seed).spawn(K)[j]``,
which does not depend on K: ``traj-0000.mcap`` of any run is the single
trajectory of the same seed, byte for byte (docs/log-format.md, "Seeds").
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from ..errors import InputError
from ..io import atomic_output, check_output, make_output_dir
from ..network.mapfile import map_from_bytes
from ..parallel import progress_bar, run_parallel, sigterm_unwinds
from ..simulation import load_inputs, trajectory_path, write_trajectory


# -------------------------------------------------------- worker processes
_CTX: dict = {}


def _worker_init(true_bytes, believed_bytes, scenario, seed, steps, out_dir, force):
    true_map = map_from_bytes(true_bytes)
    believed_map = true_map if believed_bytes == true_bytes else map_from_bytes(believed_bytes)
    _CTX.update(true_map=true_map, true_bytes=true_bytes, believed_map=believed_map, believed_bytes=believed_bytes,
                scenario=scenario, seed=seed, steps=steps, out_dir=Path(out_dir), force=force)


def _worker_run(j: int) -> int:
    c = _CTX
    with atomic_output(trajectory_path(c["out_dir"], j), c["force"]) as f:
        write_trajectory(f, c["true_map"], c["true_bytes"], c["believed_map"], c["believed_bytes"], c["scenario"],
                         c["seed"], j, c["steps"])
    return j


# ------------------------------------------------------------------ command
def _default_map():
    from ..network.bundled import bundled_map

    return bundled_map()


@click.command("simulate")
@click.option("--map", "map_path", type=click.Path(dir_okay=True, path_type=Path), default=None,
              help="Map file (pipeloc import-map). Default: the bundled L-Town map.")
@click.option("--scenario", "scenario_path", type=click.Path(path_type=Path), default=None,
              help="Scenario YAML (default: the paper's Tables I and II).")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Seed (default: the scenario's).")
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Time steps per trajectory (default: the scenario's).")
@click.option("--trajectories", "-k", type=click.IntRange(min=1), default=None,
              help="Write K trajectories into the directory OUT, one file each.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override a scenario key, e.g. --set robot.beta_n=0.1 (repeatable).")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None,
              help="Parallel processes for --trajectories (default: number of CPUs).")
@click.option("-o", "--output", required=True, help="Output .mcap file, - for stdout, or a directory with --trajectories.")
@click.option("--force", is_flag=True, help="Replace existing output files.")
def simulate(map_path, scenario_path, seed, steps, trajectories, overrides, workers, output, force):
    """Drive the robot on the map and write its log (MCAP).

    \b
    The log holds per time step the robot's measurements (odometry, gyro,
    node detection) and the ground truth, with the true and believed maps
    attached; see docs/log-format.md. It opens in Foxglove as it is.

    \b
      pipeloc simulate --map town.map --seed 1 -o run.mcap
      pipeloc simulate --map town.map --set robot.beta_n=0.1 -o - | pipeloc localize - -o run.est.mcap
      pipeloc simulate --map town.map --trajectories 100 -o runs/
    """
    if map_path is None:
        map_path = _default_map()
    if trajectories is not None and output == "-":
        raise click.UsageError("--trajectories writes files into a directory; -o - is for one trajectory")
    true_map, true_bytes, believed_map, believed_bytes, scenario = load_inputs(map_path, scenario_path, overrides, seed, steps)
    seed, steps = int(scenario["seed"]), int(scenario["steps"])

    with sigterm_unwinds():
        if trajectories is None:
            _simulate_one(output, force, true_map, true_bytes, believed_map, believed_bytes, scenario, seed, steps)
        else:
            _simulate_many(Path(output), trajectories, workers, force, true_bytes, believed_bytes, scenario, seed, steps)


def _simulate_one(output, force, true_map, true_bytes, believed_map, believed_bytes, scenario, seed, steps):
    args = (true_map, true_bytes, believed_map, believed_bytes, scenario, seed, 0, steps)
    with progress_bar(steps, "simulate") as cb:
        if output == "-":
            out = sys.stdout.buffer
            if out.isatty():
                raise InputError("refusing to write a binary log to a terminal; redirect stdout or give a file", "-o -")
            write_trajectory(out, *args, progress=cb)
            out.flush()
        else:
            with atomic_output(output, force) as f:
                write_trajectory(f, *args, progress=cb)


def _simulate_many(out_dir: Path, k: int, workers, force, true_bytes, believed_bytes, scenario, seed, steps):
    make_output_dir(out_dir)
    for j in range(k):  # refuse before any work is done
        check_output(trajectory_path(out_dir, j), force)
    init = (true_bytes, believed_bytes, scenario, seed, steps, os.fspath(out_dir), force)
    with progress_bar(k, "simulate") as cb:
        run_parallel(_worker_run, range(k), workers, initializer=_worker_init, initargs=init, progress=cb)


COMMANDS = [simulate]
