"""The sweep file: a grid of scenarios x filters x particle counts (docs/sweeps.md), read and checked.

A sweep file (YAML, ``scenarios/fig4.yaml``) names a base scenario, the map,
panels of conditions (each condition a set of scenario overrides
``section.key: value``), the filters, the particle counts, the number of
trajectories and their length, and a seed. :func:`load_sweep` reads it into a
:class:`Sweep`; every mistake raises a PipelocError naming the file and the key.

Conditions that resolve to the same scenario (the Table I baseline appears in
four of the paper's five panels) share one job key, so they are simulated
and filtered once; *world* is the canonical text of what a simulated
trajectory depends on, whose crc32 seeds the trajectories (seeds.py).
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import os
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from ...errors import InputError, ScenarioError
from ...filters import NAMES as FILTERS
from ...filters import REGISTRY
from ...filters.run import INITS
from ...io import read_yaml
from ...network.bundled import bundled_map
from ...network.mapfile import map_hash, read_map
from ...scenario import load_scenario, validate
from ...scoring import DEFAULT_THRESHOLD
from ...values import MAX_STEPS, check_memory
from ...values import show_value as _show

FORMAT = "pipeloc-sweep/1"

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
MAX_TRAJECTORIES = 10**6  # per condition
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


class Job(NamedTuple):
    """A condition's job key (conditions that resolve to one scenario share it) and a trajectory."""

    key: str
    trajectory: int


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
        from .results import HEAD_COLUMNS, RUN_COLUMNS

        return HEAD_COLUMNS + self.axis_keys + RUN_COLUMNS

    def jobs(self) -> list[Job]:
        """Every job, trajectory-major: a partial sweep covers every cell."""
        keys = list(dict.fromkeys(c.job_key for c in self.conditions))
        return [Job(k, j) for j in range(self.trajectories) for k in keys]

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


def _int(data, key, where, lo, default, hi=None):
    v = data.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise InputError(f"{key}: must be an integer >= {lo}, got {_show(v)}", where)
    if hi is not None and v > hi:
        raise InputError(f"{key}: must be an integer <= {hi}, got {v}", where)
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
    n_traj = _int(data, "trajectories", where, 1, 100, MAX_TRAJECTORIES) if trajectories is None else int(trajectories)
    n_steps = _int(data, "steps", where, 1, 1000, MAX_STEPS) if steps is None else int(steps)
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
        for f in filters:
            try:
                check_memory(m * int(getattr(REGISTRY[f], "bytes_per_particle", 1000)), f"{m} particles of the {f} filter")
            except ValueError as e:
                raise InputError(f"particles: {e}", where) from None
    if len(set(particles)) != len(particles):
        raise InputError("particles: a particle count is named twice", where)
    init = data.get("init", "known")
    if init not in INITS:
        raise InputError(f"init: must be one of {', '.join(INITS)}, got {_show(init)}", where)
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
