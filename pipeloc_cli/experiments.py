"""Sweeps: the paper's experiment (section V, Fig. 4) over a grid of scenarios.

A sweep file (YAML, see docs/sweeps.md and ``scenarios/fig4.yaml``) names a
base scenario, the map, panels of conditions (each condition a set of
scenario overrides ``section.key: value``), the filters, the particle
counts, the number of trajectories and their length, and a seed.

A *run* is one (condition, filter, particle count, trajectory). A *job* is
one (condition, trajectory): it simulates the trajectory once, in memory,
and runs every filter at every particle count on it, so the filters and
particle counts are compared on the very same trajectories (a paired
comparison). No log is written: the error of each step is computed
directly, the estimate read in the believed map against the truth in the
true map (decision 8), and summarised by :func:`pipeloc_cli.scoring.score_errors`.

Seeds. Trajectory ``j`` of a condition draws from
``SeedSequence([seed, crc32(world), j])``, where *world* is the canonical
text of what the simulation depends on (the scenario's robot and map
sections, start and noise reading); the filter of a run draws from
``SeedSequence([seed, crc32(world), j, crc32(filter), particles])``. A run's
result therefore depends only on the sweep file and its seed: not on the
executor, the number of workers or the order jobs finish in. Conditions that
resolve to the same scenario (the Table I baseline appears in four of the
paper's five panels) are one job, whose rows are written under each of them.

Results go to ``DIR/results.csv``, one tidy row per run, appended by the
parent process as jobs complete and flushed row by row. A rerun into the
same directory skips the runs already there, so an interrupted sweep loses
nothing it finished; a half-written last line is cut off. ``DIR/sweep.yaml``
holds the resolved sweep: a rerun with a different sweep is refused (only
the number of trajectories may change, to extend or shorten a sweep).

Executors: local worker processes (default, all cores) or a Dask
distributed cluster (``pipeloc[dask]``).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import difflib
import io
import json
import math
import os
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .errors import InputError, PipelocError, ScenarioError
from .sim.scenario import show_value as _show

FORMAT = "pipeloc-sweep/1"
FILTERS = ("hybrid", "continuous")
INITS = ("known", "global")
RESULTS = "results.csv"
SWEEP_COPY = "sweep.yaml"

#: The columns of results.csv around the axis columns (one per scenario key the sweep varies).
HEAD_COLUMNS = ("panel", "condition")
RUN_COLUMNS = ("filter", "particles", "trajectory", "error_rate", "rmse_m", "median_m", "steps", "run_time_s")
INT_COLUMNS = ("particles", "trajectory", "steps")
FLOAT_COLUMNS = ("error_rate", "rmse_m", "median_m", "run_time_s")
#: Every column but run_time_s is a function of the sweep file alone.
TIMING_COLUMNS = ("run_time_s",)

TOP_KEYS = {
    "format": "pipeloc-sweep/1",
    "name": "a name for the sweep",
    "scenario": "base scenario path (relative to the sweep file); default: the bundled Tables I and II",
    "map": "map file path (relative to the sweep file); default: the bundled L-Town map",
    "seed": "integer >= 0",
    "trajectories": "integer >= 1",
    "steps": "integer >= 1",
    "filters": "list of filter names",
    "particles": "list of particle counts",
    "init": "known or global",
    "threshold_m": "error threshold of the error rate (m)",
    "panels": "list of panels",
}
PANEL_KEYS = ("name", "set", "conditions")
#: Scenario keys a condition may not set: the sweep owns them.
SWEEP_OWNED = ("format", "seed", "steps")


# ------------------------------------------------------------------ the sweep
@dataclass(frozen=True)
class Condition:
    """One column of a panel: a label, its overrides and the scenario they resolve to."""

    panel: str
    label: str
    overrides: dict  # dotted key -> value, the panel's ``set`` and the condition's own
    scenario: dict  # the validated scenario (steps and seed of the sweep)
    job_key: str  # equal for conditions that resolve to the same scenario
    world_crc: int  # crc32 of what the simulation depends on: the trajectories' seed


@dataclass(frozen=True)
class Sweep:
    path: str
    name: str
    base: dict
    map_path: str
    map_hash: str
    seed: int
    trajectories: int
    steps: int
    filters: tuple
    particles: tuple
    init: str
    threshold_m: float
    panels: tuple  # ((panel name, (Condition, ...)), ...)
    axis_keys: tuple  # dotted scenario keys the sweep varies, in order of appearance

    @property
    def conditions(self) -> list[Condition]:
        return [c for _, conds in self.panels for c in conds]

    @property
    def columns(self) -> tuple:
        return HEAD_COLUMNS + self.axis_keys + RUN_COLUMNS

    def jobs(self) -> list[tuple[str, int]]:
        """(job key, trajectory) of every job, trajectory-major: a partial sweep covers every cell."""
        keys = list(dict.fromkeys(c.job_key for c in self.conditions))
        return [(k, j) for j in range(self.trajectories) for k in keys]

    def runs_of(self, job_key: str, j: int) -> list[tuple]:
        """Row identities (panel, condition, filter, particles, trajectory) a job produces."""
        return [
            (c.panel, c.label, f, m, j)
            for c in self.conditions
            if c.job_key == job_key
            for f in self.filters
            for m in self.particles
        ]

    def resolved(self) -> dict:
        """The resolved sweep as plain data: what DIR/sweep.yaml holds."""
        return {
            "format": FORMAT,
            "name": self.name,
            "seed": self.seed,
            "trajectories": self.trajectories,
            "steps": self.steps,
            "filters": list(self.filters),
            "particles": list(self.particles),
            "init": self.init,
            "threshold_m": self.threshold_m,
            "map": {"path": self.map_path, "hash": self.map_hash},
            "scenario": copy.deepcopy(self.base),
            "panels": [
                {"name": name, "conditions": [{"label": c.label, "set": dict(c.overrides)} for c in conds]}
                for name, conds in self.panels
            ],
        }


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def world_of(scenario: dict) -> dict:
    """What a simulated trajectory depends on (besides the map, seed and steps)."""
    return {k: scenario[k] for k in ("robot", "map", "start", "noise_reading")}


def trajectory_seed(seed: int, world_crc: int, j: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed), int(world_crc), int(j)])


def filter_seed(seed: int, world_crc: int, j: int, name: str, particles: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed), int(world_crc), int(j), zlib.crc32(name.encode()), int(particles)])


# ------------------------------------------------------------- sweep file
def _int(data, key, where, lo, default):
    v = data.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise InputError(f"{key}: must be an integer >= {lo}, got {_show(v)}", where)
    return int(v)


def _flatten(d: dict, prefix: str, where: str, loc: str) -> dict:
    """{"robot": {"sigma_x": 1}} or {"robot.sigma_x": 1} -> {"robot.sigma_x": 1}."""
    out = {}
    for key, value in d.items():
        if not isinstance(key, str) or not key:
            raise InputError(f"{loc}: a key must be a scenario key such as robot.sigma_x, got {_show(key)}", where)
        path = prefix + key
        if isinstance(value, dict) and path != "start":
            out.update(_flatten(value, path + ".", where, loc))
        else:
            out[path] = value
    return out


def _nest(flat: dict) -> dict:
    out: dict = {}
    for path, value in flat.items():
        node = out
        *parents, leaf = path.split(".")
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(path)
        node[leaf] = value
    return out


def _overrides(raw, where, loc) -> dict:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise InputError(f"{loc}: must be a mapping of scenario overrides (robot.sigma_x: 0.4), got {_show(raw)}", where)
    flat = _flatten(raw, "", where, loc)
    for path in flat:
        top = path.split(".", 1)[0]
        if top in SWEEP_OWNED:
            raise InputError(f"{loc}: {path}: set by the sweep itself (top-level {top}), not per condition", where)
    return flat


def _resolve(base: dict, flat: dict, where: str, loc: str) -> dict:
    from .sim.scenario import validate

    try:
        nested = _nest(flat)
    except ValueError as e:
        raise InputError(f"{loc}: {e}: a key cannot be both a value and a section", where) from None
    try:
        return validate(nested, where=where, base=base)
    except ScenarioError as e:
        raise ScenarioError(f"{loc}: {e.what}", where) from None


def _value_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (dict, list)):
        return _canonical(v)
    return str(v)


def _default_label(flat: dict) -> str:
    if not flat:
        return "default"
    return ", ".join(f"{k.rsplit('.', 1)[-1]}={_value_text(v)}" for k, v in flat.items())


def load_sweep(path, trajectories: int | None = None, steps: int | None = None, overrides=()) -> Sweep:
    """Read and validate a sweep file -> Sweep; ``trajectories``/``steps`` override the file's.

    ``overrides`` (``section.key=value``, as ``--set``) change the base
    scenario under every condition, e.g. ``noise_reading=std``.

    Every mistake raises a PipelocError naming the file and the key.
    """
    from .network.mapfile import map_hash, read_map
    from .sim.scenario import load_scenario

    from .io import read_yaml

    where = os.fspath(path)
    data = read_yaml(path, "sweep file")
    if not isinstance(data, dict):
        raise InputError(f"a sweep file must be a mapping of keys, got {_show(data)}", where)
    for key in data:
        if key not in TOP_KEYS:
            close = difflib.get_close_matches(str(key), list(TOP_KEYS), n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else f"; keys are {', '.join(TOP_KEYS)}"
            raise InputError(f"{key}: unknown key{hint}", where)
    if "format" in data and data["format"] != FORMAT:
        raise InputError(f"format: unsupported sweep format {_show(data['format'])}, expected '{FORMAT}'", where)
    here = Path(path).parent

    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise InputError(f"name: must be a text, got {_show(name)}", where)
    seed = _int(data, "seed", where, 0, 0)
    n_traj = _int(data, "trajectories", where, 1, 100) if trajectories is None else int(trajectories)
    n_steps = _int(data, "steps", where, 1, 1000) if steps is None else int(steps)
    if n_traj < 1 or n_steps < 1:
        raise InputError("--trajectories and --steps must be >= 1")

    filters = data.get("filters", list(FILTERS))
    if not isinstance(filters, list) or not filters:
        raise InputError(f"filters: must be a list of filter names ({', '.join(FILTERS)}), got {_show(filters)}", where)
    for f in filters:
        if f not in FILTERS:
            raise InputError(f"filters: unknown filter {_show(f)}; filters are {', '.join(FILTERS)}", where)
    if len(set(filters)) != len(filters):
        raise InputError("filters: a filter is named twice", where)
    particles = data.get("particles", [100])
    if not isinstance(particles, list) or not particles:
        raise InputError(f"particles: must be a list of particle counts, e.g. [100, 200, 400], got {_show(particles)}", where)
    for m in particles:
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise InputError(f"particles: a particle count must be an integer >= 1, got {_show(m)}", where)
    if len(set(particles)) != len(particles):
        raise InputError("particles: a particle count is named twice", where)
    init = data.get("init", "known")
    if init not in INITS:
        raise InputError(f"init: must be one of {', '.join(INITS)}, got {_show(init)}", where)
    from .scoring import DEFAULT_THRESHOLD

    thr = data.get("threshold_m", DEFAULT_THRESHOLD)
    if isinstance(thr, bool) or not isinstance(thr, (int, float)) or not math.isfinite(thr) or thr < 0:
        raise InputError(f"threshold_m: must be a distance >= 0 (m), got {_show(thr)}", where)

    # the base scenario and the map, relative to the sweep file
    sc_path = data.get("scenario")
    if sc_path is not None and not isinstance(sc_path, str):
        raise InputError(f"scenario: must be a path to a scenario file, got {_show(sc_path)}", where)
    base = load_scenario(None if sc_path is None else here / sc_path, tuple(overrides))
    base["seed"], base["steps"] = seed, n_steps
    map_path = data.get("map")
    if map_path is None:
        from .network.bundled import bundled_map

        map_file = bundled_map()
    elif isinstance(map_path, str):
        map_file = here / map_path
        if not map_file.is_file():
            raise InputError(f"map: no such map file: {map_file}", where)
    else:
        raise InputError(f"map: must be a path to a map file, got {_show(map_path)}", where)
    read_map(map_file)  # the user's errors: not a map, corrupt
    mhash = map_hash(Path(map_file).read_bytes())

    panels_raw = data.get("panels")
    if not isinstance(panels_raw, list) or not panels_raw:
        raise InputError(f"panels: must be a list of panels ({{name, set, conditions}}), got {_show(panels_raw)}", where)
    panels, axis_keys, names = [], {}, set()
    for i, p in enumerate(panels_raw):
        loc = f"panels[{i}]"
        if not isinstance(p, dict):
            raise InputError(f"{loc}: must be a mapping with name and conditions, got {_show(p)}", where)
        for key in p:
            if key not in PANEL_KEYS:
                close = difflib.get_close_matches(str(key), PANEL_KEYS, n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else f"; keys are {', '.join(PANEL_KEYS)}"
                raise InputError(f"{loc}.{key}: unknown key{hint}", where)
        pname = p.get("name")
        if not isinstance(pname, str) or not pname.strip():
            raise InputError(f"{loc}.name: every panel needs a name, e.g. '(a) Gaussian motion noise'", where)
        if pname in names:
            raise InputError(f"{loc}.name: panel {pname!r} is named twice", where)
        names.add(pname)
        common = _overrides(p.get("set"), where, f"{loc}.set")
        _resolve(base, common, where, f"{loc}.set")  # the panel's own mistakes, named as such
        conds_raw = p.get("conditions")
        if not isinstance(conds_raw, list) or not conds_raw:
            raise InputError(f"{loc}.conditions: must be a list of scenario overrides, got {_show(conds_raw)}", where)
        conds, labels = [], set()
        for k, c in enumerate(conds_raw):
            cloc = f"{loc}.conditions[{k}]"
            if c is None:
                c = {}
            if not isinstance(c, dict):
                raise InputError(f"{cloc}: must be a mapping of scenario overrides (robot.sigma_x: 0.4), got {_show(c)}", where)
            c = dict(c)
            label = c.pop("label", None)
            own = _overrides(c, where, cloc)
            if label is None:
                label = _default_label(own)
            if not isinstance(label, str) or not label:
                raise InputError(f"{cloc}.label: must be a text, got {_show(label)}", where)
            if label in labels:
                raise InputError(f"{cloc}: label {label!r} is used twice in panel {pname!r}; give one a label:", where)
            labels.add(label)
            flat = {**common, **own}
            scenario = _resolve(base, flat, where, cloc)
            for key in flat:
                axis_keys.setdefault(key, None)
            body = {k: v for k, v in scenario.items() if k not in ("seed", "steps")}
            conds.append(
                Condition(
                    panel=pname,
                    label=label,
                    overrides=flat,
                    scenario=scenario,
                    job_key=f"{zlib.crc32(_canonical(body).encode()):08x}",
                    world_crc=zlib.crc32(_canonical(world_of(scenario)).encode()),
                )
            )
        panels.append((pname, tuple(conds)))
    return Sweep(
        path=where,
        name=name,
        base=base,
        map_path=os.fspath(map_file),
        map_hash=mhash,
        seed=seed,
        trajectories=n_traj,
        steps=n_steps,
        filters=tuple(filters),
        particles=tuple(particles),
        init=init,
        threshold_m=float(thr),
        panels=tuple(panels),
        axis_keys=tuple(axis_keys),
    )


def scenario_value(scenario: dict, dotted: str):
    node = scenario
    for key in dotted.split("."):
        node = node[key]
    return node


# ---------------------------------------------------------------- one job
@dataclass(frozen=True)
class JobContext:
    """What a worker needs, picklable: the map's bytes, the scenarios by job key and the run settings."""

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


_MAPS: dict = {}  # per worker process: decoded maps, so each is read (and indexed) once


def _maps_for(ctx: JobContext, scenario: dict):
    """(true map, believed map) of a scenario, cached: the believed map keeps its spatial index."""
    from .simulation import believed_map_of
    from .network.mapfile import map_from_bytes

    true = _MAPS.get(ctx.map_hash)
    if true is None:
        true = _MAPS[ctx.map_hash] = map_from_bytes(ctx.map_bytes)
    key = (ctx.map_hash, float(scenario["map"]["dx_M"]), float(scenario["map"]["k_M"]))
    believed = _MAPS.get(key)
    if believed is None:
        believed = _MAPS[key] = believed_map_of(true, ctx.map_bytes, scenario)[0]
    return true, believed


def simulate_trajectory(true_map, scenario: dict, rng: np.random.Generator, steps: int):
    """One trajectory in memory -> (start pose, measurements [(dx, bend, turn, z_node)], truth xy (steps, 2))."""
    from .sim import robot

    start = robot.draw_start(true_map, scenario, rng)
    meas, xy = [], np.empty((steps, 2))
    for t, (m, tr) in enumerate(robot.run(true_map, scenario, rng, steps, start)):
        turn = m["turn"]
        meas.append((float(m["dx"]), float(m["bend"]), None if turn is None else float(turn), m["z"] == "node"))
        xy[t] = tr["gx"], tr["gy"]
    return start, meas, xy


def run_filter(hmap, name: str, params: dict, rng, particles: int, start, init: str, meas):
    """Run one filter over a trajectory's measurements -> (estimated xy (steps, 2), seconds)."""
    from .localization import make_filter

    f = make_filter(name, hmap, params, rng, particles)
    t0 = time.perf_counter()  # after construction: a map's spatial index is built once per worker
    if init == "known":
        f.init_known(start)
    else:
        f.init_global()
    est = np.empty((len(meas), 2))
    step = f.step
    for t, (dx, bend, turn, z) in enumerate(meas):
        e = step(dx, bend, turn, z)
        est[t] = e.gx, e.gy
    return est, time.perf_counter() - t0


def run_job(ctx: JobContext, job_key: str, j: int) -> list[dict]:
    """Job (condition, trajectory j): simulate once, run every filter x particle count on it.

    Returns one dict per run: filter, particles, error_rate, rmse_m, median_m, steps, run_time_s.
    """
    from .simulation import believed_start_pose
    from .localization import LocalizeSpec, filter_params
    from .localization import start_pose as start_from_meta
    from .scoring import score_errors

    scenario = ctx.scenarios[job_key]
    crc = ctx.world_crcs[job_key]
    true_map, believed_map = _maps_for(ctx, scenario)
    rng = np.random.default_rng(trajectory_seed(ctx.seed, crc, j))
    start, meas, truth_xy = simulate_trajectory(true_map, scenario, rng, ctx.steps)
    # The filters start from the true start read in the map they are given.
    start_b = start_from_meta({"start_pose": believed_start_pose(start, true_map, believed_map)}, "sweep")
    steps_no = np.arange(1, len(meas) + 1)
    out = []
    for name in ctx.filters:
        for m in ctx.particles:
            params, _ = filter_params(scenario, name, LocalizeSpec(particles=m))
            frng = np.random.default_rng(filter_seed(ctx.seed, crc, j, name, m))
            est, secs = run_filter(believed_map, name, params, frng, m, start_b, ctx.init, meas)
            err = np.hypot(est[:, 0] - truth_xy[:, 0], est[:, 1] - truth_xy[:, 1])  # decision 8
            s = score_errors(err, steps_no, ctx.threshold_m)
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


# -------------------------------------------------------------- executors
_LOCAL: dict = {}


def _local_init(ctx: JobContext):
    _LOCAL["ctx"] = ctx


def _local_job(job):
    return job, run_job(_LOCAL["ctx"], *job)


def _run_local(ctx: JobContext, jobs, workers: int, on_done):
    from .parallel import run_parallel

    run_parallel(_local_job, jobs, workers, initializer=_local_init, initargs=(ctx,), on_done=lambda job, r: on_done(*r))


def _dask_job(ctx: JobContext, job):
    return job, run_job(ctx, *job)


def dask_client(address, workers: int | None = None):
    """A dask.distributed Client for ADDRESS (``local``: a LocalCluster of ``workers`` processes); clear errors."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise PipelocError(
            "--dask needs Dask distributed, an optional dependency: pip install 'pipeloc[dask]'"
        ) from None
    if address == "local":
        # One thread per process: a filter step is mostly Python, which holds the GIL.
        return Client(processes=True, n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, dashboard_address=None)
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise PipelocError(f"cannot connect to the Dask scheduler: {e}", f"--dask {address}") from None


def _run_dask(ctx: JobContext, jobs, client, on_done):
    from dask.distributed import as_completed

    [ctx_f] = client.scatter([ctx], broadcast=True)
    tag = f"{zlib.crc32(_canonical([ctx.map_hash, sorted(ctx.scenarios), ctx.seed, ctx.steps]).encode()):08x}"
    futs = [client.submit(_dask_job, ctx_f, job, key=f"pipeloc-sweep-{tag}-{job[0]}-{job[1]}", pure=False) for job in jobs]
    try:
        for fut in as_completed(futs):
            on_done(*fut.result())
    finally:
        client.cancel(futs)


# ---------------------------------------------------------- results files
def _cell(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # shortest text that reads back to the same float
    if isinstance(v, (dict, list)):
        return _canonical(v)
    return str(v)


def _parse(col: str, text: str):
    if col in INT_COLUMNS:
        return int(text)
    if col in FLOAT_COLUMNS:
        return float(text)
    if col in HEAD_COLUMNS or col in ("filter",):
        return text
    try:
        return float(text)
    except ValueError:
        return text


def _repair_tail(path: Path) -> int:
    """Cut a half-written last line (a killed sweep) -> bytes removed."""
    with open(path, "rb+") as f:
        data = f.read()
        if not data or data.endswith(b"\n"):
            return 0
        keep = data.rfind(b"\n") + 1
        f.truncate(keep)
        return len(data) - keep


def read_results(sweep_dir, columns: tuple | None = None) -> list[dict]:
    """The rows of DIR/results.csv, typed, sorted by (panel, condition, filter, particles, trajectory).

    A half-written last line is ignored. Duplicate runs keep their first row.
    """
    path = Path(sweep_dir) / RESULTS
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read the sweep results: {e.strerror or e}", path) from None
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
    reader = csv.reader(io.StringIO(raw.decode("utf-8"), newline=""))
    header = next(reader, None)
    if header is None:
        return []
    if columns is not None and tuple(header) != tuple(columns):
        raise InputError(f"columns {header} are not this sweep's {list(columns)}", path, row=1)
    missing = [c for c in HEAD_COLUMNS + RUN_COLUMNS if c not in header]
    if missing:
        raise InputError(f"not a sweep results table: no column {missing[0]!r}", path, row=1)
    rows, seen = [], set()
    for n, rec in enumerate(reader, start=2):
        if len(rec) != len(header):
            raise InputError(f"{len(rec)} fields, expected {len(header)}", path, row=n)
        try:
            row = {c: _parse(c, v) for c, v in zip(header, rec)}
        except ValueError:
            raise InputError("a number column holds text", path, row=n) from None
        k = run_key(row)
        if k not in seen:
            seen.add(k)
            rows.append(row)
    rows.sort(key=lambda r: (r["panel"], r["condition"], r["filter"], r["particles"], r["trajectory"]))
    return rows


def run_key(row: dict) -> tuple:
    return (row["panel"], row["condition"], row["filter"], int(row["particles"]), int(row["trajectory"]))


def _diff(a, b, prefix=""):
    """The first key where two plain-data documents differ, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return f"{prefix}{k}"
            d = _diff(a[k], b[k], f"{prefix}{k}.")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            d = _diff(x, y, f"{prefix}[{i}].".replace(".[", "["))
            if d:
                return d
        return None
    return None if _canonical(a) == _canonical(b) else prefix.rstrip(".")


def _comparable(resolved: dict) -> dict:
    out = copy.deepcopy(resolved)
    out.pop("trajectories", None)
    out.get("map", {}).pop("path", None)  # the same map bytes anywhere are the same map
    return out


def prepare_dir(sweep: Sweep, out_dir, force: bool = False) -> Path:
    """Create DIR, check or write DIR/sweep.yaml, repair results.csv -> DIR.

    Refuses a directory that holds a different sweep unless ``force``
    (which discards its results).
    """
    from .io import atomic_write_bytes, make_output_dir

    out = make_output_dir(out_dir)
    copy_path, results = out / SWEEP_COPY, out / RESULTS
    resolved = sweep.resolved()
    if force:
        for p in (results, copy_path):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    if copy_path.exists():
        try:
            old = yaml.safe_load(copy_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            raise InputError("cannot read this directory's sweep copy; use --force to start over", copy_path) from None
        if not isinstance(old, dict):
            raise InputError("is not a sweep copy; use --force to start over", copy_path)
        key = _diff(_comparable(old), _comparable(resolved))
        if key is not None:
            raise InputError(
                f"holds a different sweep (they differ at {key!r}); write to another directory or use --force to start over",
                copy_path,
            )
    elif results.exists():
        raise InputError(f"has no {SWEEP_COPY} beside it: not a pipeloc sweep directory; use --force to start over", results)
    atomic_write_bytes(copy_path, yaml.safe_dump(resolved, sort_keys=False, allow_unicode=True).encode("utf-8"), force=True)
    if results.exists():
        _repair_tail(results)
    return out


@dataclass
class SweepRun:
    """What :func:`run_sweep` did."""

    out_dir: Path
    jobs_total: int
    jobs_skipped: int
    jobs_run: int = 0
    rows_written: int = 0
    seconds: float = 0.0
    rows: list = field(default_factory=list)  # every row of results.csv at the end


def run_sweep(sweep: Sweep, out_dir, workers: int | None = None, dask=None, force: bool = False, progress=None) -> SweepRun:
    """Run every job of the sweep not yet in DIR/results.csv; append rows as jobs complete.

    ``workers``: local processes (default: all cores; 1 runs in this process).
    ``dask``: a scheduler address, ``"local"``, or a dask.distributed Client;
    then the jobs run on that cluster. ``progress(done, total)`` is called
    after each job of this run.
    """
    out = prepare_dir(sweep, out_dir, force)
    results = out / RESULTS
    columns = sweep.columns
    done = {run_key(r) for r in read_results(out, columns)} if results.exists() else set()
    jobs = sweep.jobs()
    todo = [job for job in jobs if any(k not in done for k in sweep.runs_of(*job))]
    run = SweepRun(out_dir=out, jobs_total=len(jobs), jobs_skipped=len(jobs) - len(todo))
    by_key: dict = {}
    for c in sweep.conditions:
        by_key.setdefault(c.job_key, []).append(c)
    _check_starts(sweep)
    ctx = JobContext(
        map_bytes=Path(sweep.map_path).read_bytes(),
        map_hash=sweep.map_hash,
        scenarios={k: cs[0].scenario for k, cs in by_key.items()},
        world_crcs={k: cs[0].world_crc for k, cs in by_key.items()},
        seed=sweep.seed,
        steps=sweep.steps,
        filters=sweep.filters,
        particles=sweep.particles,
        init=sweep.init,
        threshold_m=sweep.threshold_m,
    )
    t0 = time.perf_counter()
    new = not results.exists() or results.stat().st_size == 0
    with open(results, "a", newline="", encoding="utf-8") as f:
        _lock(f, results)
        w = csv.writer(f, lineterminator="\n")
        if new:
            w.writerow(columns)
            f.flush()

        def on_done(job, out_rows):
            key, j = job
            for c in by_key[key]:
                axis = [_cell(scenario_value(c.scenario, a)) for a in sweep.axis_keys]
                for r in out_rows:
                    ident = (c.panel, c.label, r["filter"], r["particles"], j)
                    if ident in done:
                        continue
                    w.writerow([c.panel, c.label, *axis, r["filter"], r["particles"], j] + [_cell(r[k]) for k in RUN_COLUMNS[3:]])
                    f.flush()
                    done.add(ident)
                    run.rows_written += 1
            os.fsync(f.fileno())
            run.jobs_run += 1
            if progress is not None:
                progress(run.jobs_run, len(todo))

        if progress is not None:
            progress(0, len(todo))
        if todo:
            if dask is None:
                _run_local(ctx, todo, max(1, min(workers or os.cpu_count() or 1, len(todo))), on_done)
            else:
                client = dask_client(dask, workers) if isinstance(dask, str) else dask
                try:
                    _run_dask(ctx, todo, client, on_done)
                finally:
                    if client is not dask:
                        client.close()
    run.seconds = time.perf_counter() - t0
    run.rows = read_results(out, columns)
    return run


def _check_starts(sweep: Sweep):
    """A fixed start the map lacks is the user's mistake: report it before any work."""
    from .network.mapfile import read_map
    from .sim import robot

    fixed = [c for c in sweep.conditions if c.scenario["start"] != "random"]
    if fixed:
        m = read_map(sweep.map_path)
        for c in fixed:
            try:
                robot.draw_start(m, c.scenario, np.random.default_rng(0))
            except ScenarioError as e:
                raise ScenarioError(f"panel {c.panel!r}, condition {c.label!r}: {e.what}", sweep.path) from None


def _lock(f, path):
    """One sweep at a time per directory: two writers would duplicate runs."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise InputError("another pipeloc sweep is writing to this directory", path) from None


# ---------------------------------------------------------------- summaries
def median_table(sweep: Sweep, rows: list[dict]) -> list[dict]:
    """Median error rate per (panel, condition, filter, particles), in the sweep's order.

    Each entry: panel, condition, filter, particles, n (trajectories), median, mean.
    """
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["panel"], r["condition"], r["filter"], r["particles"]), []).append(r["error_rate"])
    out = []
    for pname, conds in sweep.panels:
        for c in conds:
            for f in sweep.filters:
                for m in sweep.particles:
                    v = groups.get((pname, c.label, f, m))
                    if not v:
                        continue
                    a = np.asarray(v)
                    out.append(
                        {
                            "panel": pname,
                            "condition": c.label,
                            "filter": f,
                            "particles": m,
                            "n": len(a),
                            "median": float(np.median(a)),
                            "mean": float(a.mean()),
                        }
                    )
    return out


def load_sweep_dir(sweep_dir) -> tuple[dict, list[dict]]:
    """(resolved sweep of DIR/sweep.yaml, rows of DIR/results.csv): what plots need."""
    d = Path(sweep_dir)
    p = d / SWEEP_COPY
    try:
        resolved = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"not a sweep directory: no {SWEEP_COPY} (run pipeloc sweep -o DIR first)", d) from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        raise InputError("cannot read the sweep copy", p) from None
    if not isinstance(resolved, dict) or resolved.get("format") != FORMAT:
        raise InputError("is not a pipeloc sweep copy", p)
    if not (d / RESULTS).exists():
        return resolved, []
    return resolved, read_results(d)
