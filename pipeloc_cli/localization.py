"""Run filters offline over a log: measurements in, estimates out.

The filters see only what a robot has: the measurements of each step, the
believed map and the start pose of the log's metadata. Ground truth and the
true map are copied through to the output for scoring, never shown to a
filter (tests check that a log without truth gives byte-identical estimates).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from .errors import InputError, ScenarioError
from .filters.base import StartPose
from .logs import schema as S
from .logs.mcap_io import LogWriter, open_log
from .sim.scenario import apply_overrides, load_scenario, resolved_filter_params, validate

FILTERS = ("hybrid", "continuous")


@dataclass(frozen=True)
class LocalizeSpec:
    """What to run: filters, particle count (None: the scenario's), initialisation and overrides."""

    filters: tuple = ("hybrid",)
    particles: int | None = None
    init: str = "known"
    seed: int | None = None
    scenario_path: str | None = None
    overrides: tuple = ()
    mixture: bool | None = None
    particles_topic: int = 0  # particles per step to log (0: none)


def make_filter(name: str, hmap, params: dict, rng: np.random.Generator, n_particles: int):
    if name == "hybrid":
        from .filters.hybrid import HybridFilter

        return HybridFilter(hmap, params, rng, n_particles)
    if name == "continuous":
        from .filters.continuous import ContinuousFilter

        return ContinuousFilter(hmap, params, rng, n_particles)
    raise ValueError(f"unknown filter {name!r}")


def filter_rng(seed: int, name: str, trajectory: int = 0) -> np.random.Generator:
    """Each filter's own stream: independent of the robot's, of the other filter's, and of the
    other trajectories of the same seed (so K logs of one simulate run are K independent runs)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(trajectory), zlib.crc32(name.encode())]))


def scenario_for(meta: dict, spec: LocalizeSpec, where: str) -> dict:
    """The scenario the filters take their parameters from: --scenario, else the log's; then --set."""
    if spec.scenario_path is not None:
        return load_scenario(spec.scenario_path, spec.overrides)
    sc = meta.get("scenario")
    if not isinstance(sc, dict):
        raise InputError("log metadata has no scenario; give one with --scenario", where)
    try:
        sc = validate(sc, where=f"{where}:scenario")
    except ScenarioError:
        raise
    return apply_overrides(sc, list(spec.overrides)) if spec.overrides else sc


def filter_params(scenario: dict, name: str, spec: LocalizeSpec) -> tuple[dict, int]:
    params = dict(resolved_filter_params(scenario, name))
    robot = scenario["robot"]
    # Eq. 20-21 weigh the detector's known error rates.
    params.setdefault("beta_p", float(robot["beta_p"]))
    params.setdefault("beta_n", float(robot["beta_n"]))
    if spec.mixture is not None:
        params["mixture"] = bool(spec.mixture)
    n = spec.particles if spec.particles is not None else int(params.get("particles", 100))
    return params, n


def start_pose(meta: dict, where: str, hmap=None) -> StartPose:
    """The start pose of the log's metadata, checked against the believed map when given."""
    sp = meta.get("start_pose")
    try:
        pose = StartPose(sp["element"] == "node", int(sp["index"]), float(sp["x"]), int(sp["d"]))
    except (TypeError, KeyError, ValueError):
        raise InputError("log metadata has no usable start_pose (needed by --init known)", where) from None
    if hmap is not None:
        n = hmap.n_nodes if pose.is_node else hmap.n_links
        ok = 0 <= pose.index < n and (
            abs(pose.d) <= hmap.degree[pose.index] if pose.is_node else (abs(pose.d) == 1 and np.isfinite(pose.x))
        )
        if not ok:
            raise InputError(f"start_pose {sp} is not a pose of the believed map", where)
    return pose


def localize_log(source, out_stream, spec: LocalizeSpec, name: str | None = None, progress=None) -> dict:
    """Read a log from ``source``, run the filters, write the log plus estimates to ``out_stream``.

    Returns a small summary (steps, filters, recoveries). ``progress(done, total)``
    is called every 100 steps when given.
    """
    reader = open_log(source, name)
    where = reader.path or "-"
    meta = reader.metadata
    scenario = scenario_for(meta, spec, where)
    seed = spec.seed if spec.seed is not None else int(meta.get("seed", 0))
    trajectory = int(meta.get("trajectory", 0))
    hmap = reader.believed_map
    runs = []
    record = {}
    for fname in spec.filters:
        params, n = filter_params(scenario, fname, spec)
        f = make_filter(fname, hmap, params, filter_rng(seed, fname, trajectory), n)
        if spec.init == "known":
            f.init_known(start_pose(meta, where, hmap))
        else:
            f.init_global()
        runs.append((fname, f))
        record[fname] = {"particles": n, "init": spec.init, "seed": seed, "trajectory": trajectory, "params": params}
    out_meta = {k: v for k, v in meta.items() if k not in ("format", "format_version", "maps")}
    out_meta["localize"] = {**meta.get("localize", {}), **record}
    replaced = tuple(S.estimate_topic(f) for f in spec.filters) + tuple(
        f"/estimate/{f}/" for f in spec.filters
    )
    total = int(meta.get("steps", 0)) or None
    with LogWriter(out_stream, out_meta, reader.true_map_bytes, reader.believed_map_bytes) as w:
        n_steps = 0
        for step in reader.steps():
            if n_steps == 0:  # messages at time 0 are read with the first step
                w.copy_raw([r for r in reader.preamble if not r.topic.startswith(replaced)])
            m = step.measurement
            w.write_step(m, step.truth)
            w.copy_raw([r for r in step.raw if not r.topic.startswith(replaced)])
            dx, bend, turn, z = float(m["dx"]), float(m.get("bend", 0.0)), m.get("turn"), m["z"] == "node"
            for fname, f in runs:
                est = f.step(dx, bend, None if turn is None else float(turn), z)
                parts = f.particles_xyt(spec.particles_topic) if spec.particles_topic else None
                w.write_estimate(fname, step.step, est.to_message(step.step), parts)
            n_steps += 1
            if progress is not None and n_steps % 100 == 0:
                progress(n_steps, total)
        if n_steps == 0:
            w.copy_raw([r for r in reader.preamble if not r.topic.startswith(replaced)])
    if progress is not None:
        progress(n_steps, n_steps)
    return {
        "steps": n_steps,
        "filters": {fname: {"recoveries": int(getattr(f, "n_recoveries", 0))} for fname, f in runs},
    }
