"""One job of a sweep: simulate a trajectory once, in memory, and run every filter x particle count on it.

A *run* is one (condition, filter, particle count, trajectory); a *job* is
one (condition, trajectory), so the filters and particle counts are compared
on the very same trajectories (a paired comparison). No log is written: the
error of each step is computed directly (D8) and summarised by
:func:`pipeloc_cli.scoring.score_errors`. Seeds: :mod:`pipeloc_cli.seeds`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ... import seeds
from ...filters import run as filtering
from ...network.mapfile import map_from_bytes
from ...network.model import HybridPose
from ...scenario import filter_params
from ...scoring import score_errors, step_errors
from ..simulate import believed_map_of, believed_start_pose, simulate_in_memory
from .spec import Job


@dataclass(frozen=True)
class JobContext:
    """What a worker needs, picklable and sent once: the map's bytes, the scenarios by job key, the settings.

    ``cache`` holds the maps a worker decoded (and indexed), so each is built once per process.
    """

    map_bytes: bytes
    map_hash: str
    scenarios: dict  # job key -> scenario
    world_crcs: dict  # job key -> crc32 of the world
    seed: int
    steps: int
    filters: tuple
    particles: tuple
    init: str
    threshold_m: float
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    def maps(self, scenario: dict):
        """(true map, believed map) of a scenario; the believed map keeps its spatial index between jobs."""
        true = self.cache.get("true")
        if true is None:
            true = self.cache["true"] = map_from_bytes(self.map_bytes)
        key = (float(scenario["map"]["dx_M"]), float(scenario["map"]["k_M"]))
        believed = self.cache.get(key)
        if believed is None:
            believed = self.cache[key] = believed_map_of(true, self.map_bytes, scenario)[0]
        return true, believed


def run_job(ctx: JobContext, job: Job) -> list[dict]:
    """Simulate the job's trajectory once and run every filter x particle count on it.

    Returns one dict per run: filter, particles, error_rate, rmse_m, median_m, steps, run_time_s.
    """
    scenario = ctx.scenarios[job.key]
    crc = ctx.world_crcs[job.key]
    j = job.trajectory
    true_map, believed_map = ctx.maps(scenario)
    start, meas, truth_xy = simulate_in_memory(true_map, scenario, seeds.rng(seeds.sweep_trajectory(ctx.seed, crc, j)), ctx.steps)
    # The filters start from the true start read in the map they are given (as a log's start_pose).
    sp = believed_start_pose(start, true_map, believed_map)
    pose = HybridPose(sp["element"] == "node", int(sp["index"]), float(sp["x"]), int(sp["d"]))
    steps_no = np.arange(1, len(meas) + 1)
    out = []
    for name in ctx.filters:
        base = filter_params(scenario, name)
        for m in ctx.particles:
            # A filter without particles (the grid) runs once, as particle count 0.
            params = dataclasses.replace(base, particles=int(m)) if m else base
            f = filtering.make(name, believed_map, params, seeds.rng(seeds.sweep_filter(ctx.seed, crc, j, name, m)))
            t0 = time.perf_counter()  # after construction: a map's spatial index is built once per worker
            filtering.start(f, ctx.init, pose)
            est = np.empty((len(meas), 2))
            for t, (_, e) in enumerate(filtering.track({name: f}, meas, lambda m_: m_)):
                est[t] = e[name].gx, e[name].gy
            secs = time.perf_counter() - t0
            s = score_errors(step_errors(est[:, 0], est[:, 1], truth_xy[:, 0], truth_xy[:, 1]), steps_no, ctx.threshold_m)
            out.append(
                {
                    "filter": name,
                    "particles": int(m),
                    "error_rate": s.error_rate,
                    "rmse_m": s.rmse_m,
                    "median_m": s.median_m,
                    "steps": s.steps,
                    "run_time_s": secs,
                }
            )
    return out
