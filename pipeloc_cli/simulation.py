"""Simulate trajectories into logs: the library behind ``pipeloc simulate`` (and the demo).

Trajectory ``j`` of a seed draws from ``numpy.random.SeedSequence(seed,
spawn_key=(j,))``, which equals ``SeedSequence(seed).spawn(K)[j]`` for any
``K > j``: ``traj-0000.mcap`` of any run is the single trajectory of the same
seed, byte for byte (docs/log-format.md, "Seeds"). The believed map is the
eq. 29 distortion of the true map (the same bytes when ``dx_M = 0``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .logs.mcap_io import LogWriter
from .network.mapfile import map_hash, map_to_bytes, read_map

PROGRESS_EVERY = 250  # steps between progress callbacks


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
    from .network.distortion import distort

    k_m = float(scenario["map"]["k_M"])
    believed = distort(true_map, dx_m, k_m)
    provenance = {"distortion": {"equation": 29, "dx_M": dx_m, "k_M": k_m}, "true_map": _hash(true_bytes)}
    return believed, map_to_bytes(believed, provenance)


def _hash(data: bytes) -> str:
    return map_hash(data)


def write_trajectory(stream, true_map, true_bytes, believed_map, believed_bytes, scenario, seed, j, steps, progress=None):
    """Simulate trajectory j and write its log to a binary stream.

    ``progress(done_steps)`` is called every PROGRESS_EVERY steps.
    """
    from .sim import robot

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
    from .sim.scenario import load_scenario

    true_map = read_map(map_path)  # the user's errors: missing file, not a map, corrupt
    true_bytes = Path(map_path).read_bytes()
    scenario = load_scenario(scenario_path, tuple(overrides))
    if seed is not None:
        scenario["seed"] = int(seed)
    if steps is not None:
        scenario["steps"] = int(steps)
    if scenario["start"] != "random":
        # A given start is checked against the map now, once, naming the scenario and the map.
        from .errors import ScenarioError
        from .sim import robot

        try:
            robot.draw_start(true_map, scenario, np.random.default_rng(0))
        except ScenarioError as e:
            source = "--set" if scenario_path is None else os.fspath(scenario_path)
            raise ScenarioError(f"{e.what} ({os.fspath(map_path)})", source) from None
    believed_map, believed_bytes = believed_map_of(true_map, true_bytes, scenario)
    return true_map, true_bytes, believed_map, believed_bytes, scenario


def trajectory_path(out_dir, j: int) -> Path:
    return Path(out_dir) / f"traj-{j:04d}.mcap"
