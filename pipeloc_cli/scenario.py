"""The scenario: robot (Table I), filters (Table II), steps, start pose, seed.

A scenario is a YAML file read with the strict safe loader of :mod:`pipeloc_cli.io`
(no duplicate keys, bounded nesting) and validated against
the schema below into a plain nested dict. Keys a file leaves out take the
bundled default (``scenarios/default.yaml``, Tables I and II of the paper),
so a scenario only needs to say what differs. ``--set section.key=value``
overrides one key from the command line, the value read as YAML.

A filter parameter may be a number, ``"SYMBOL"`` or ``"FACTOR * SYMBOL"``
(Table II writes ``1.2 sigma_x``, ``10 sigma_theta``, ``dx``), where SYMBOL is
a key of the robot section. The validated dict keeps the expression, so an
override of ``robot.sigma_x`` carries through to ``sigma_psi``;
:func:`filter_params` evaluates it into the filter's typed parameters.
Expressions are parsed by a regular expression, never evaluated as Python.

The filters' sections are not written here: each filter declares its keys
and their rules in its ``Params`` dataclass (:mod:`pipeloc_cli.filters`),
and their defaults are in the bundled ``default.yaml`` only.

Every mistake raises :class:`ScenarioError` as ``FILE: section.key: what is
wrong``, FILE being the scenario path or ``--set`` for an override.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
from dataclasses import fields
from importlib import resources

from . import noise
from .errors import PipelocError, ScenarioError
from .filters import REGISTRY, filter_class
from .filters.base import scenario_keys
from .io import load_yaml_text, read_yaml
from .values import (
    Check,
    Exactly,
    Expression,
    MAX_STEPS,
    Integer,
    Number,
    OneOf,
    as_number,
    bounded,
    check_memory,
    did_you_mean,
    fmt_g,
    get_dotted,
    parse_expression,
    show_value,
)

FORMAT = "pipeloc-scenario/1"


class _Start(Check):
    """``random`` or {link: id, x: metres from the link's start, d: +1 or -1}."""

    def check(self, value):
        if value == "random":
            return value
        if not isinstance(value, dict):
            raise ValueError(f"must be 'random' or {{link: ID, x: METRES, d: 1 or -1}}, got {show_value(value)}")
        unknown = sorted(set(value) - {"link", "x", "d"})
        if unknown:
            raise ValueError(f"unknown key '{unknown[0]}'{did_you_mean(str(unknown[0]), ['link', 'x', 'd'])}")
        if "link" not in value:
            raise ValueError("needs the link id: {link: ID, x: METRES, d: 1 or -1}")
        link = value["link"]
        if isinstance(link, bool) or not isinstance(link, (str, int)):
            raise ValueError(f"link must be a link id, got {show_value(link)}")
        x = as_number(value.get("x", 0.0))
        if x is None or not math.isfinite(x) or x < 0:
            raise ValueError(f"x must be a distance >= 0 from the link's start, got {show_value(value.get('x'))}")
        d = value.get("d", 1)
        if isinstance(d, bool) or d not in (1, -1):
            raise ValueError(f"d must be 1 or -1, got {show_value(d)}")
        return {"link": str(link), "x": x, "d": int(d)}


ROBOT = {
    "dx": bounded("step_m"),
    "motion_noise": OneOf("gaussian", "uniform"),
    "sigma_x": bounded("robot_sigma"),
    "u_x": bounded("noise_m"),
    "k_v": Number(lo=0.0, hi=1.0, hi_open=True),
    "sigma_theta": bounded("robot_sigma"),
    "beta_p": Number(lo=0.0, hi=1.0),
    "beta_n": Number(lo=0.0, hi=1.0),
}
#: Robot keys that may appear as SYMBOL in a filter parameter.
SYMBOLS = tuple(k for k, v in ROBOT.items() if isinstance(v, Number))


def _filter_section(params_cls) -> dict:
    """The scenario keys of a filter, from its Params declaration (filters/base.py)."""
    out = {}
    for key, f in scenario_keys(params_cls).items():
        check = f.metadata["check"]
        if f.metadata["expression"] and isinstance(check, Number):
            check = Expression.over(check, SYMBOLS, tuple(f.metadata["keywords"]))
        out[key] = check
    return out


SCHEMA = {
    "format": Exactly(FORMAT, "scenario format"),
    "seed": Integer(0),
    "steps": Integer(1, MAX_STEPS),
    "start": _Start(),
    "noise_reading": OneOf(*noise.READINGS),
    "threshold": Number(lo=0.0, lo_open=True),
    "robot": ROBOT,
    "map": {
        "dx_M": bounded("distortion_m"),
        "k_M": bounded("frequency"),
    },
    "filters": {
        **{name: _filter_section(cls.Params) for name, cls in REGISTRY.items()},
        # Section V: replaces these keys, in whichever filter has them, when map.dx_M > 0.
        "map_error": {
            "sigma_psi": Expression.over(bounded("filter_sigma"), SYMBOLS),
            "sigma_omega": Expression.over(bounded("filter_sigma"), SYMBOLS),
            "sigma_l": Expression.over(bounded("std_m"), SYMBOLS),
            "sigma_n": Expression.over(bounded("std_m"), SYMBOLS),
            "sigma_rho": Expression.over(bounded("std_rad"), SYMBOLS),
            "turn_weight": OneOf("gyro", "fixed"),
        },
    },
}



def _paths(spec, prefix=""):
    for key, sub in spec.items():
        path = f"{prefix}{key}"
        if isinstance(sub, dict):
            yield from _paths(sub, path + ".")
        else:
            yield path


ALL_KEYS = tuple(_paths(SCHEMA))


# --------------------------------------------------------------- validation
def _check_mapping(data, spec, prefix, where):
    """Validate ``data`` (a mapping) against ``spec`` -> normalised dict of the keys present."""
    out = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if not isinstance(key, str) or key not in spec:
            raise ScenarioError(f"{path}: unknown key{_suggest(path, spec)}", where)
        sub = spec[key]
        if isinstance(sub, dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"{path}: must be a section (a mapping of keys), got {show_value(value)}", where)
            out[key] = _check_mapping(value, sub, path + ".", where)
        else:
            try:
                out[key] = sub.check(value)
            except ValueError as e:
                raise ScenarioError(f"{path}: {e}", where) from None
    return out


def _suggest(path, siblings=()):
    """" (did you mean 'robot.sigma_x'?)" for a misspelt key (among its siblings) or an unqualified one."""
    prefix, _, leaf = path.rpartition(".")
    close = [f"{prefix}.{c}" if prefix else c for c in difflib.get_close_matches(leaf, list(siblings), n=1, cutoff=0.6)]
    if not close:
        close = difflib.get_close_matches(path, ALL_KEYS, n=1, cutoff=0.6)
    if not close:
        close = [k for k in ALL_KEYS if k.rsplit(".", 1)[-1] == leaf][:1]
    return f" (did you mean '{close[0]}'?)" if close else ""


def _merge(base, over):
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "start":
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _check_resolved(scenario, where):
    """Filter parameters must be in range once their expressions are evaluated."""
    robot = scenario["robot"]
    for fname, params in scenario["filters"].items():
        spec = SCHEMA["filters"][fname]
        for key, value in params.items():
            leaf = spec[key]
            if not isinstance(leaf, Expression) or not isinstance(value, str) or value in leaf.keywords:
                continue
            v = leaf.evaluate(value, robot)
            if not leaf.in_range(v):
                sym = parse_expression(value, SYMBOLS)[1]
                raise ScenarioError(
                    f"filters.{fname}.{key}: {value} = {fmt_g(v)} with robot.{sym} = {fmt_g(robot[sym])}, "
                    f"{leaf.range_text()}; give filters.{fname}.{key} a number",
                    where,
                )


def validate(data, where="scenario", base=None):
    """Validate a scenario mapping -> complete normalised dict (missing keys from ``base``, the default).

    ``where`` names the source in error messages (the file path, or ``--set``).
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario must be a mapping of keys, got {show_value(data)}", where)
    checked = _check_mapping(data, SCHEMA, "", where)
    if base is None:
        base = default_scenario()
    scenario = _merge(base, checked)
    _check_resolved(scenario, where)
    _check_memory(scenario, where)
    return scenario


def _check_memory(scenario, where):
    """A particle count whose filter cannot fit in this machine's memory is refused now, not mid-run."""
    for fname, section in scenario["filters"].items():
        n = section.get("particles")
        if isinstance(n, int) and fname in REGISTRY:
            cost = n * int(getattr(REGISTRY[fname], "bytes_per_particle", 1000))
            try:
                check_memory(cost, f"{n} particles")
            except ValueError as e:
                raise ScenarioError(f"filters.{fname}.particles: {e}", where) from None


def apply_overrides(scenario, overrides):
    """Apply ``--set section.key=value`` overrides (value read as YAML) -> new validated dict."""
    out = copy.deepcopy(scenario)
    for item in overrides:
        where = "--set"
        if not isinstance(item, str) or "=" not in item:
            raise ScenarioError(f"{item!r}: expected section.key=value, e.g. robot.sigma_x=0.4", where)
        path, text = item.split("=", 1)
        path = path.strip()
        try:
            value = load_yaml_text(text, where) if text.strip() else None
        except PipelocError as e:
            why = e.what.removeprefix("invalid YAML: ")
            raise ScenarioError(f"{path}: cannot read the value {text!r} as YAML ({why})", where) from None
        keys = path.split(".")
        spec = SCHEMA
        node = out
        for i, key in enumerate(keys[:-1]):
            sub = spec.get(key) if isinstance(spec, dict) else None
            if key == "start" and i == len(keys) - 2 and isinstance(sub, _Start):
                # start.link=ID (x and d default to 0 and +1 when start was random)
                if not isinstance(node.get("start"), dict):
                    node["start"] = {"link": None, "x": 0.0, "d": 1}
                spec, node = None, node["start"]
                break
            if not isinstance(sub, dict):
                raise ScenarioError(f"{path}: unknown key{_suggest('.'.join(keys[: i + 1]), spec)}", where)
            spec, node = sub, node[key]
        last = keys[-1]
        if spec is None:  # inside start
            node[last] = value
        else:
            if last not in spec:
                raise ScenarioError(f"{path}: unknown key{_suggest(path, spec)}", where)
            if isinstance(spec[last], dict):
                example = next(iter(_paths(spec[last], path + ".")))
                raise ScenarioError(f"{path}: is a section; set one of its keys, e.g. {example}=...", where)
            node[last] = value
    return validate(out, where="--set", base=scenario)


# -------------------------------------------------------------------- load
def default_path():
    """The bundled default scenario (package data; identical to scenarios/default.yaml)."""
    return resources.files("pipeloc_cli") / "data" / "default.yaml"


_DEFAULT_CACHE = {}
_MISSING = object()


def default_scenario():
    """Tables I and II as a validated dict (a fresh copy)."""
    if "d" not in _DEFAULT_CACHE:
        data = load_yaml_text(default_path().read_text(encoding="utf-8"), "default.yaml")
        checked = _check_mapping(data, SCHEMA, "", "default.yaml")
        missing = [k for k in ALL_KEYS if get_dotted(checked, k, _MISSING) is _MISSING]
        if missing:
            raise RuntimeError(f"bundled default.yaml lacks {missing}")
        _DEFAULT_CACHE["d"] = checked
    return copy.deepcopy(_DEFAULT_CACHE["d"])


def load_scenario(path=None, overrides=()):
    """Read, validate and override a scenario -> dict. ``path=None`` is the bundled default."""
    if path is None:
        scenario = default_scenario()
    else:
        where = os.fspath(path)
        scenario = validate(read_yaml(path, "scenario", ScenarioError), where=where)
    if overrides:
        scenario = apply_overrides(scenario, overrides)
    return scenario


# -------------------------------------------------------------- accessors
def filter_params(scenario: dict, name: str):
    """The typed parameters of filter ``name`` (its ``Params`` dataclass) from a validated scenario.

    Expressions are evaluated against the robot section; when ``map.dx_M > 0``
    the section V overrides (``filters.map_error``) replace the keys this
    filter has. Fields declared ``from_scenario`` take their scenario key.
    """
    cls = filter_class(name).Params
    keys = scenario_keys(cls)
    robot = scenario["robot"]
    section = dict(scenario["filters"][name])
    if scenario["map"]["dx_M"] > 0:
        section.update({k: v for k, v in scenario["filters"]["map_error"].items() if k in section})
        leaves = {**SCHEMA["filters"][name], **{k: v for k, v in SCHEMA["filters"]["map_error"].items() if k in section}}
    else:
        leaves = SCHEMA["filters"][name]
    values = {}
    for key, value in section.items():
        leaf = leaves[key]
        if isinstance(leaf, Expression) and isinstance(value, str) and value in leaf.keywords:
            values[key] = float(keys[key].metadata["keywords"][value](scenario))
        elif isinstance(leaf, Expression):
            values[key] = leaf.evaluate(value, robot)
        else:
            values[key] = value
    others = {}
    for f in fields(cls):
        if "from" in f.metadata:
            values[f.name] = get_dotted(scenario, f.metadata["from"])
        elif "same_as" in f.metadata:
            other, key = f.metadata["same_as"]
            if other not in others:
                others[other] = filter_params(scenario, other)
            values[f.name] = getattr(others[other], key)
    return cls(**values)
