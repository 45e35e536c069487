"""Simulate: a map and a scenario in, logs (or trajectories in memory) out.

Trajectory ``j`` of a seed draws from :func:`pipeloc_cli.seeds.simulated_trajectory`,
so ``traj-0000.mcap`` of any run is the single trajectory of the same seed,
byte for byte (docs/log-format.md, "Seeds"). The believed map is the eq. 29
distortion of the true map (the same bytes when ``dx_M = 0``). The sweep
simulates in memory with :func:`simulate_in_memory`, writing no log.
:func:`write_bag` writes the same robot as a ROS 2 bag of raw sensor
streams instead (``simulate --ros2``, docs/ros2.md).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import seeds
from ..errors import ScenarioError
from ..filters.base import Measurement
from ..io import atomic_output, check_output, make_output_dir
from ..logs.schema import dumps
from ..logs.writer import LogWriter
from ..network.mapfile import map_from_bytes, map_hash, map_to_bytes, read_map
from ..network.model import HybridMap, HybridPose
from ..scenario import load_scenario
from ..sim import robot, sensors
from .parallel import run_parallel

PROGRESS_EVERY = 250  # steps between progress callbacks


@dataclass(frozen=True)
class World:
    """What a simulation needs: the true map, the believed map (each with its file bytes) and the scenario."""

    true_map: HybridMap
    true_bytes: bytes
    believed_map: HybridMap
    believed_bytes: bytes
    scenario: dict


def believed_start_pose(start: HybridPose, true_map: HybridMap, believed_map: HybridMap) -> dict:
    """The start pose an operator would know: the true start, read in the believed map (the log's start_pose).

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


def believed_map_of(true_map: HybridMap, true_bytes: bytes, scenario: dict) -> tuple[HybridMap, bytes]:
    """The map the filters are given: eq. 29 distortion of the true map (the same bytes when dx_M = 0)."""
    dx_m = float(scenario["map"]["dx_M"])
    if dx_m == 0.0:
        return true_map, true_bytes
    from ..network.distortion import distort

    k_m = float(scenario["map"]["k_M"])
    believed = distort(true_map, dx_m, k_m)
    provenance = {"distortion": {"equation": 29, "dx_M": dx_m, "k_M": k_m}, "true_map": map_hash(true_bytes)}
    return believed, map_to_bytes(believed, provenance)


def world_from_bytes(true_bytes: bytes, scenario: dict) -> World:
    true_map = map_from_bytes(true_bytes)
    believed, believed_bytes = believed_map_of(true_map, true_bytes, scenario)
    return World(true_map, true_bytes, believed, believed_bytes, scenario)


def load_world(map_path, scenario_path, overrides, seed, steps) -> World:
    """The user's map and scenario, checked, with seed and steps set (``None`` keeps the scenario's)."""
    true_map = read_map(map_path)  # the user's errors: missing file, not a map, corrupt
    true_bytes = Path(map_path).read_bytes()
    scenario = load_scenario(scenario_path, tuple(overrides))
    if seed is not None:
        scenario["seed"] = int(seed)
    if steps is not None:
        scenario["steps"] = int(steps)
    if scenario["start"] != "random":
        # A given start is checked against the map now, once, naming the scenario and the map.
        try:
            robot.draw_start(true_map, scenario, np.random.default_rng(0))
        except ScenarioError as e:
            source = "--set" if scenario_path is None else os.fspath(scenario_path)
            raise ScenarioError(f"{e.what} ({os.fspath(map_path)})", source) from None
    believed, believed_bytes = believed_map_of(true_map, true_bytes, scenario)
    return World(true_map, true_bytes, believed, believed_bytes, scenario)


def write_trajectory(stream, world: World, j: int, progress=None) -> None:
    """Simulate trajectory j of the scenario's seed and write its log to a binary stream.

    ``progress(done_steps)`` is called every PROGRESS_EVERY steps.
    """
    sc = world.scenario
    seed, steps = int(sc["seed"]), int(sc["steps"])
    rng = seeds.rng(seeds.simulated_trajectory(seed, j))
    start = robot.draw_start(world.true_map, sc, rng)
    metadata = {
        "generator": "pipeloc simulate",
        "scenario": sc,
        "seed": seed,
        "trajectory": int(j),
        "seed_spawn_key": [int(j)],
        "steps": steps,
        "start_pose": believed_start_pose(start, world.true_map, world.believed_map),
    }
    with LogWriter(stream, metadata, world.true_bytes, world.believed_bytes) as w:
        for n, (measurement, truth) in enumerate(robot.run(world.true_map, sc, rng, steps, start), 1):
            w.write_step(measurement, truth)
            if progress is not None and n % PROGRESS_EVERY == 0:
                progress(n)


def trajectory_path(out_dir, j: int) -> Path:
    return Path(out_dir) / f"traj-{j:04d}.mcap"


def simulate_to(output, world: World, force: bool = False, progress=None) -> None:
    """One trajectory (j = 0) into a file, atomically."""
    with atomic_output(output, force) as f:
        write_trajectory(f, world, 0, progress)


@dataclass(frozen=True)
class _ManyContext:
    """What each worker of :func:`simulate_many` needs, sent once: maps as bytes (decoded in the worker)."""

    true_bytes: bytes
    scenario: dict
    out_dir: str
    force: bool
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    def world(self) -> World:
        if "world" not in self.cache:
            self.cache["world"] = world_from_bytes(self.true_bytes, self.scenario)
        return self.cache["world"]


def _write_one(ctx: _ManyContext, j: int) -> int:
    with atomic_output(trajectory_path(ctx.out_dir, j), ctx.force) as f:
        write_trajectory(f, ctx.world(), j)
    return j


def simulate_many(out_dir, k: int, world: World, workers=None, force: bool = False, progress=None) -> list[Path]:
    """Trajectories 0..k-1 into ``OUT/traj-NNNN.mcap``, in parallel processes; refuses before any work."""
    make_output_dir(out_dir)
    paths = [trajectory_path(out_dir, j) for j in range(k)]
    for p in paths:
        check_output(p, force)
    ctx = _ManyContext(world.true_bytes, world.scenario, os.fspath(out_dir), force)
    run_parallel(_write_one, range(k), workers, context=ctx, progress=progress)
    return paths


def simulate_in_memory(true_map: HybridMap, scenario: dict, rng: np.random.Generator, steps: int):
    """One trajectory without a log -> (start pose, [Measurement] per step, truth xy (steps, 2))."""
    start = robot.draw_start(true_map, scenario, rng)
    meas, xy = [], np.empty((steps, 2))
    for t, (m, tr) in enumerate(robot.run(true_map, scenario, rng, steps, start)):
        turn = m["turn"]
        meas.append(Measurement(float(m["dx"]), float(m["bend"]), None if turn is None else float(turn), m["z"] == "node"))
        xy[t] = tr["gx"], tr["gy"]
    return start, meas, xy


# ------------------------------------------------------------- ROS 2 bags
BAG_START_NS = 1_700_000_000 * 1_000_000_000  # the bag's clock starts at 2023-11-14T22:13:20Z
BAG_TOPICS = {  # topic: message type (docs/ros2.md, "The simulated bag")
    "/odom": "nav_msgs/msg/Odometry",
    "/imu": "sensor_msgs/msg/Imu",
    "/node_detector": "std_msgs/msg/Bool",
    "/ground_truth/pose": "geometry_msgs/msg/PoseStamped",
}


def start_argument(pose: dict) -> str:
    """The ``import-log --start LINK:X:D`` of a log's start_pose in a link."""
    return f"{pose['link_id']}:{float(pose['x'])!r}:{int(pose['d'])}"


def bag_streams(world: World, j: int = 0, speed: float = sensors.SPEED):
    """Trajectory j as raw streams: (start_pose, the robot's steps [(measurement, truth, trace)], Streams)."""
    sc = world.scenario
    seed, steps = int(sc["seed"]), int(sc["steps"])
    rng = seeds.rng(seeds.simulated_trajectory(seed, j))  # the robot's draws are those of its log
    start = robot.draw_start(world.true_map, sc, rng)
    run = list(robot.run(world.true_map, sc, rng, steps, start, trace=True))
    streams = sensors.streams(world.true_map, run, sc, seeds.rng(seeds.sensor_streams(seed, j)), speed, BAG_START_NS)
    return believed_start_pose(start, world.true_map, world.believed_map), run, streams


def write_bag(stream, world: World, j: int = 0, speed: float = sensors.SPEED, progress=None) -> dict:
    """Trajectory j of the scenario's seed as a ROS 2 bag (one MCAP file, CDR); returns what a user needs next."""
    from ..logs import ros2

    ros2.require()
    start_pose, run, st = bag_streams(world, j, speed)
    sc = world.scenario
    n = {"odom": len(st.odom_t), "imu": len(st.imu_t), "det": len(st.det_t), "truth": len(st.truth_t)}
    order = np.argsort(np.concatenate([st.odom_t, st.imu_t, st.det_t, st.truth_t]), kind="stable")
    kinds = np.repeat(np.arange(4), list(n.values()))[order]
    first = np.cumsum([0] + list(n.values()))[:-1]
    w = ros2.BagWriter(stream)
    w.add_metadata("pipeloc.simulation", {
        "generator": "pipeloc simulate --ros2", "seed": sc["seed"], "trajectory": j, "steps": len(run),
        "speed_m_s": speed, "start": start_argument(start_pose), "map_hash": map_hash(world.true_bytes),
        "topics": dumps(BAG_TOPICS), "scenario": dumps(sc),
    })  # fmt: skip
    topics = list(BAG_TOPICS.items())
    for done, (kind, i) in enumerate(zip(kinds.tolist(), (order - first[kinds]).tolist()), 1):
        topic, type_name = topics[kind]
        if kind == 0:
            t = int(st.odom_t[i])
            msg = ros2.odometry(t, st.odom_xy[i, 0], st.odom_xy[i, 1], st.odom_yaw[i], st.odom_speed[i], st.odom_rate[i])
        elif kind == 1:
            t = int(st.imu_t[i])
            msg = ros2.imu(t, st.imu_wz[i])
        elif kind == 2:
            t = int(st.det_t[i])
            msg = {"data": bool(st.det_on[i])}
        else:
            t = int(st.truth_t[i])
            msg = ros2.pose_stamped(t, st.truth_xy[i, 0], st.truth_xy[i, 1], st.truth_yaw[i])
        w.write(topic, type_name, msg, t)
        if progress is not None and done % 10_000 == 0:
            progress(done)
    w.finish()
    return {"start": start_argument(start_pose), "steps": len(run), "messages": int(len(order)),
            "duration_s": (int(st.odom_t[-1]) - BAG_START_NS) / 1e9, "topics": dict(BAG_TOPICS)}


def simulate_bag_to(output, world: World, speed: float = sensors.SPEED, force: bool = False, progress=None) -> dict:
    """One trajectory (j = 0) as a ROS 2 bag into a file, atomically."""
    with atomic_output(output, force) as f:
        return write_bag(f, world, 0, speed, progress)
