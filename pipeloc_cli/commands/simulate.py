"""``pipeloc simulate``: drive the paper's robot on a map and write MCAP logs.

One trajectory goes to one log (``-o run.mcap``, or ``-o -`` for a pipe);
``--trajectories K`` writes ``OUT/traj-0000.mcap`` ... in parallel processes.
Trajectory ``j`` draws from ``numpy.random.SeedSequence(seed).spawn(K)[j]``,
which does not depend on K: ``traj-0000.mcap`` of any run is the single
trajectory of the same seed, byte for byte (docs/log-format.md, "Seeds").
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from pathlib import Path

import click
import numpy as np

from ..errors import InputError
from ..io import atomic_output, check_output
from ..logs.mcap_io import LogWriter
from ..network.mapfile import map_from_bytes, map_to_bytes, read_map

PROGRESS_EVERY = 250  # steps between progress callbacks


# ------------------------------------------------------------------ library
def trajectory_seed(seed: int, j: int) -> np.random.SeedSequence:
    """The seed of trajectory j: SeedSequence(seed).spawn(K)[j], for any K > j."""
    return np.random.SeedSequence(seed, spawn_key=(j,))


def believed_start_pose(start, true_map, believed_map) -> dict:
    """The start pose an operator would know: the true start, read in the believed map.

    Same element and direction; in a link the distance from its start node
    scales with the link's length (eq. 29 stretches links, it keeps topology).
    """
    index = int(start.index)
    if start.is_node:
        return {"element": "node", "index": index, "node_id": believed_map.node_id[index], "x": 0.0, "d": int(start.d)}
    true_len = float(true_map.link_length[index])
    new_len = float(believed_map.link_length[index])
    x = float(start.x) * (new_len / true_len) if true_len > 0 else 0.0
    return {"element": "link", "index": index, "link_id": believed_map.link_id[index], "x": x, "d": int(start.d)}


def believed_map_of(true_map, true_bytes: bytes, scenario: dict):
    """The map the filters are given: eq. 29 distortion of the true map (the same bytes when dx_M = 0)."""
    dx_m = float(scenario["map"]["dx_M"])
    if dx_m == 0.0:
        return true_map, true_bytes
    from ..network.distortion import distort

    k_m = float(scenario["map"]["k_M"])
    believed = distort(true_map, dx_m, k_m)
    provenance = {"distortion": {"equation": 29, "dx_M": dx_m, "k_M": k_m}, "true_map": _hash(true_bytes)}
    return believed, map_to_bytes(believed, provenance)


def _hash(data: bytes) -> str:
    from ..network.mapfile import map_hash

    return map_hash(data)


def write_trajectory(stream, true_map, true_bytes, believed_map, believed_bytes, scenario, seed, j, steps, progress=None):
    """Simulate trajectory j and write its log to a binary stream.

    ``progress(done_steps)`` is called every PROGRESS_EVERY steps.
    """
    from ..sim import robot

    rng = np.random.default_rng(trajectory_seed(seed, j))
    start = robot.draw_start(true_map, scenario, rng)
    metadata = {
        "generator": "pipeloc simulate",
        "scenario": scenario,
        "seed": int(seed),
        "trajectory": int(j),
        "seed_spawn_key": [int(j)],
        "steps": int(steps),
        "start_pose": believed_start_pose(start, true_map, believed_map),
    }
    with LogWriter(stream, metadata, true_bytes, believed_bytes) as w:
        for n, (measurement, truth) in enumerate(robot.run(true_map, scenario, rng, steps, start), 1):
            w.write_step(measurement, truth)
            if progress is not None and n % PROGRESS_EVERY == 0:
                progress(n)


def load_inputs(map_path, scenario_path, overrides, seed, steps):
    """Map bytes (validated), believed map, scenario dict with seed and steps set."""
    from ..sim.scenario import load_scenario

    true_map = read_map(map_path)  # the user's errors: missing file, not a map, corrupt
    true_bytes = Path(map_path).read_bytes()
    scenario = load_scenario(scenario_path, tuple(overrides))
    if seed is not None:
        scenario["seed"] = int(seed)
    if steps is not None:
        scenario["steps"] = int(steps)
    believed_map, believed_bytes = believed_map_of(true_map, true_bytes, scenario)
    return true_map, true_bytes, believed_map, believed_bytes, scenario


# -------------------------------------------------------- worker processes
_CTX: dict = {}


def _on_sigterm(signum, frame):
    # A terminated run unwinds like Ctrl-C, so atomic_output removes its temp file;
    # a second SIGTERM (the pool stopping its workers) must not cut that short.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(128 + signum)


def _worker_init(true_bytes, believed_bytes, scenario, seed, steps, out_dir, force, in_pool=True):
    if in_pool:
        signal.signal(signal.SIGTERM, _on_sigterm)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    true_map = map_from_bytes(true_bytes)
    believed_map = true_map if believed_bytes == true_bytes else map_from_bytes(believed_bytes)
    _CTX.update(
        true_map=true_map,
        true_bytes=true_bytes,
        believed_map=believed_map,
        believed_bytes=believed_bytes,
        scenario=scenario,
        seed=seed,
        steps=steps,
        out_dir=Path(out_dir),
        force=force,
        in_pool=in_pool,
    )


def trajectory_path(out_dir, j: int) -> Path:
    return Path(out_dir) / f"traj-{j:04d}.mcap"


def _worker_run(j: int) -> int:
    c = _CTX
    try:
        with atomic_output(trajectory_path(c["out_dir"], j), c["force"]) as f:
            write_trajectory(
                f, c["true_map"], c["true_bytes"], c["believed_map"], c["believed_bytes"], c["scenario"], c["seed"], j, c["steps"]
            )
    except SystemExit as e:
        if _CTX.get("in_pool"):
            # Terminated: the temporary file is gone; leave now rather than take the next queued trajectory.
            os._exit(e.code if isinstance(e.code, int) else 1)
        raise
    return j


# ------------------------------------------------------------------ command
def _default_map():
    try:
        from ..network.bundled import bundled_map
    except ImportError:
        raise click.UsageError("--map is required (no bundled map in this installation)") from None
    return bundled_map()


@contextlib.contextmanager
def _progress(total: int, label: str):
    """A rich progress bar on stderr when it is a terminal; a no-op callback otherwise."""
    if not sys.stderr.isatty():
        yield lambda done: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=True
    ) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.update(task, completed=done)


@contextlib.contextmanager
def _sigterm_unwinds():
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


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

    with _sigterm_unwinds():
        if trajectories is None:
            _simulate_one(output, force, true_map, true_bytes, believed_map, believed_bytes, scenario, seed, steps)
        else:
            _simulate_many(Path(output), trajectories, workers, force, true_bytes, believed_bytes, scenario, seed, steps)


def _simulate_one(output, force, true_map, true_bytes, believed_map, believed_bytes, scenario, seed, steps):
    args = (true_map, true_bytes, believed_map, believed_bytes, scenario, seed, 0, steps)
    with _progress(steps, "simulate") as cb:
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
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create the directory: {e.strerror or e}", out_dir) from None
    for j in range(k):  # refuse before any work is done
        check_output(trajectory_path(out_dir, j), force)
    workers = min(workers or os.cpu_count() or 1, k)
    init = (true_bytes, believed_bytes, scenario, seed, steps, os.fspath(out_dir), force)
    with _progress(k, "simulate") as cb:
        if workers == 1:
            _worker_init(*init, in_pool=False)
            for j in range(k):
                _worker_run(j)
                cb(j + 1)
            return
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=init)
        ok = False
        try:
            pending = {pool.submit(_worker_run, j) for j in range(k)}
            done_count = 0
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for fut in done:
                    fut.result()  # re-raises a worker's error (a PipelocError keeps its message)
                    done_count += 1
                cb(done_count)
            ok = True
        finally:
            if not ok:
                # Stop at once: queued trajectories are dropped; running ones get SIGTERM
                # and remove their temporary files.
                procs = list(getattr(pool, "_processes", {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                for p in procs:
                    with contextlib.suppress(Exception):
                        p.terminate()
                for p in procs:
                    with contextlib.suppress(Exception):
                        p.join(5)
            else:
                pool.shutdown(wait=True)


COMMANDS = [simulate]
