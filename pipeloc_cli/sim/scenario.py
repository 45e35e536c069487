"""The scenario: robot (Table I), filters (Table II), steps, start pose, seed.

A scenario is a YAML file read with ``yaml.safe_load`` and validated against
the schema below into a plain nested dict. Keys a file leaves out take the
bundled default (``scenarios/default.yaml``, Tables I and II of the paper),
so a scenario only needs to say what differs. ``--set section.key=value``
overrides one key from the command line, the value read as YAML.

A filter parameter may be a number, ``"SYMBOL"`` or ``"FACTOR * SYMBOL"``
(Table II writes ``1.2 sigma_x``, ``10 sigma_theta``, ``dx``), where SYMBOL is
a key of the robot section. The validated dict keeps the expression, so an
override of ``robot.sigma_x`` carries through to ``sigma_psi``;
:func:`resolved_filter_params` evaluates it. Expressions are parsed by a
regular expression, never evaluated as Python.

Every mistake raises :class:`ScenarioError` as ``FILE: section.key: what is
wrong``, FILE being the scenario path or ``--set`` for an override.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
import re
from importlib import resources

import yaml

from ..errors import ScenarioError

FORMAT = "pipeloc-scenario/1"
FILTERS = ("hybrid", "continuous")


# ------------------------------------------------------------------ schema
class _Leaf:
    """One scenario key: how to check and normalise its value."""

    def check(self, value):  # -> normalised value, or raises ValueError(what is wrong)
        raise NotImplementedError


class _Float(_Leaf):
    def __init__(self, lo=None, hi=None, lo_open=False, hi_open=False):
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open

    def range_text(self):
        if self.hi is None:
            return f"must be {'>' if self.lo_open else '>='} {_num(self.lo)}"
        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        return f"must be in {left}{_num(self.lo)}, {_num(self.hi)}{right}"

    def in_range(self, v):
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return False
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            return False
        return True

    def check(self, value):
        v = _as_number(value)
        if v is None:
            raise ValueError(f"must be a number, got {show_value(value)}")
        if not math.isfinite(v):
            raise ValueError(f"must be a finite number, got {show_value(value)}")
        if not self.in_range(v):
            raise ValueError(f"{self.range_text()}, got {show_value(value)}")
        return v


class _Int(_Leaf):
    def __init__(self, lo):
        self.lo = lo

    def check(self, value):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"must be an integer, got {show_value(value)}")
        if value < self.lo:
            raise ValueError(f"must be >= {self.lo}, got {value}")
        return int(value)


class _Bool(_Leaf):
    def check(self, value):
        if not isinstance(value, bool):
            raise ValueError(f"must be true or false, got {show_value(value)}")
        return value


class _Choice(_Leaf):
    def __init__(self, *choices):
        self.choices = choices

    def check(self, value):
        if value not in self.choices or not isinstance(value, str):
            names = ", ".join(f"'{c}'" for c in self.choices)
            raise ValueError(f"must be one of {names}, got {show_value(value)}")
        return value


class _Const(_Leaf):
    def __init__(self, value):
        self.value = value

    def check(self, value):
        if value != self.value:
            raise ValueError(f"unsupported scenario format {show_value(value)}, expected '{self.value}'")
        return value


class _Param(_Float):
    """A filter parameter: a number or "FACTOR * SYMBOL"; the range applies to the resolved value."""

    def check(self, value):
        if isinstance(value, str) and _as_number(value) is None:
            parse_expression(value)  # raises ValueError
            return value.strip()
        return super().check(value)


class _Start(_Leaf):
    """``random`` or {link: id, x: metres from the link's start, d: +1 or -1}."""

    def check(self, value):
        if value == "random":
            return value
        if not isinstance(value, dict):
            raise ValueError(f"must be 'random' or {{link: ID, x: METRES, d: 1 or -1}}, got {show_value(value)}")
        unknown = sorted(set(value) - {"link", "x", "d"})
        if unknown:
            raise ValueError(f"unknown key '{unknown[0]}'{_did_you_mean(str(unknown[0]), ['link', 'x', 'd'])}")
        if "link" not in value:
            raise ValueError("needs the link id: {link: ID, x: METRES, d: 1 or -1}")
        link = value["link"]
        if isinstance(link, bool) or not isinstance(link, (str, int)):
            raise ValueError(f"link must be a link id, got {show_value(link)}")
        x = _as_number(value.get("x", 0.0))
        if x is None or not math.isfinite(x) or x < 0:
            raise ValueError(f"x must be a distance >= 0 from the link's start, got {show_value(value.get('x'))}")
        d = value.get("d", 1)
        if isinstance(d, bool) or d not in (1, -1):
            raise ValueError(f"d must be 1 or -1, got {show_value(d)}")
        return {"link": str(link), "x": x, "d": int(d)}


_VAR = dict(lo=0.0)  # a variance or rate per metre: >= 0
_STD = dict(lo=0.0, lo_open=True)  # a standard deviation used as a divisor: > 0

SCHEMA = {
    "format": _Const(FORMAT),
    "seed": _Int(0),
    "steps": _Int(1),
    "start": _Start(),
    "noise_reading": _Choice("variance", "std"),
    "robot": {
        "dx": _Float(lo=0.0, lo_open=True),
        "motion_noise": _Choice("gaussian", "uniform"),
        "sigma_x": _Float(**_VAR),
        "u_x": _Float(lo=0.0),
        "k_v": _Float(lo=0.0, hi=1.0, hi_open=True),
        "sigma_theta": _Float(**_VAR),
        "beta_p": _Float(lo=0.0, hi=1.0),
        "beta_n": _Float(lo=0.0, hi=1.0),
    },
    "map": {
        "dx_M": _Float(lo=0.0),
        "k_M": _Float(lo=0.0),
    },
    "filters": {
        "hybrid": {
            "particles": _Int(1),
            "sigma_psi": _Param(**_VAR),
            "sigma_n": _Param(**_STD),
            "sigma_rho": _Param(**_STD),
            "sigma_g": _Param(**_STD),
            "epsilon_alpha": _Param(lo=0.0),
            "mixture": _Bool(),
            "mixture_weight": _Param(lo=0.0),
        },
        "continuous": {
            "particles": _Int(1),
            "sigma_psi": _Param(**_VAR),
            "sigma_omega": _Param(**_VAR),
            "sigma_omega_min": _Param(**_VAR),
            "sigma_l": _Param(**_STD),
            "sigma_n": _Param(**_STD),
        },
        "map_error": {
            "sigma_psi": _Param(**_VAR),
            "sigma_omega": _Param(**_VAR),
            "sigma_l": _Param(**_STD),
            "sigma_n": _Param(**_STD),
            "sigma_rho": _Param(**_STD),
        },
    },
}

#: Robot keys that may appear as SYMBOL in a filter parameter.
SYMBOLS = tuple(k for k, v in SCHEMA["robot"].items() if isinstance(v, _Float))


def _paths(spec, prefix=""):
    for key, sub in spec.items():
        path = f"{prefix}{key}"
        if isinstance(sub, dict):
            yield from _paths(sub, path + ".")
        else:
            yield path


ALL_KEYS = tuple(_paths(SCHEMA))


# ------------------------------------------------------------------ helpers
_NUM = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_SYM = r"[A-Za-z_][A-Za-z0-9_]*"
_NUM_RE = re.compile(rf"^\s*{_NUM}\s*$")
_EXPR_RES = (
    re.compile(rf"^\s*(?P<f>{_NUM})\s*\*\s*(?P<s>{_SYM})\s*$"),
    re.compile(rf"^\s*(?P<s>{_SYM})\s*\*\s*(?P<f>{_NUM})\s*$"),
    re.compile(rf"^\s*(?P<s>{_SYM})\s*$"),
)


def _as_number(value):
    """A finite or infinite float from an int, float or numeric string (YAML 1.1 reads 1e-3 as a string)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str) and _NUM_RE.match(value):
        return float(value)
    return None


def _num(v):
    return f"{v:g}"


def show_value(value):
    """A value as the user wrote it in YAML (for error messages, here and in sweep files)."""
    if value is None:
        return "null (nothing)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return str(value)


def _did_you_mean(word, candidates):
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def parse_expression(text):
    """Parse "FACTOR * SYMBOL", "SYMBOL * FACTOR" or "SYMBOL" -> (factor, symbol); ValueError if not."""
    for rx in _EXPR_RES:
        m = rx.match(text)
        if m:
            factor = float(m.group("f")) if "f" in rx.groupindex else 1.0
            sym = m.group("s")
            if sym not in SYMBOLS:
                raise ValueError(
                    f"unknown symbol '{sym}' in {text!r}{_did_you_mean(sym, SYMBOLS)}; symbols are robot keys: "
                    + ", ".join(SYMBOLS)
                )
            return factor, sym
    raise ValueError(f"must be a number, 'SYMBOL' or 'FACTOR * SYMBOL' (e.g. '1.2 * sigma_x'), got {text!r}")


def evaluate(value, robot):
    """A filter parameter's value: a number as is, an expression against the robot section."""
    if isinstance(value, str):
        n = _as_number(value)
        if n is not None:
            return n
        factor, sym = parse_expression(value)
        return factor * float(robot[sym])
    return float(value)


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
            if not isinstance(leaf, _Param) or not isinstance(value, str):
                continue
            v = evaluate(value, robot)
            if not leaf.in_range(v):
                sym = parse_expression(value)[1]
                raise ScenarioError(
                    f"filters.{fname}.{key}: {value} = {_num(v)} with robot.{sym} = {_num(robot[sym])}, "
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
    return scenario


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
            value = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError:
            raise ScenarioError(f"{path}: cannot read the value {text!r} as YAML", where) from None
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


def default_scenario():
    """Tables I and II as a validated dict (a fresh copy)."""
    if "d" not in _DEFAULT_CACHE:
        data = yaml.safe_load(default_path().read_text(encoding="utf-8"))
        checked = _check_mapping(data, SCHEMA, "", "default.yaml")
        missing = [k for k in ALL_KEYS if not _has(checked, k)]
        if missing:
            raise RuntimeError(f"bundled default.yaml lacks {missing}")
        _DEFAULT_CACHE["d"] = checked
    return copy.deepcopy(_DEFAULT_CACHE["d"])


def _has(d, path):
    for key in path.split("."):
        if not isinstance(d, dict) or key not in d:
            return False
        d = d[key]
    return True


def load_scenario(path=None, overrides=()):
    """Read, validate and override a scenario -> dict. ``path=None`` is the bundled default."""
    if path is None:
        scenario = default_scenario()
    else:
        from ..io import read_yaml

        where = os.fspath(path)
        scenario = validate(read_yaml(path, "scenario", ScenarioError), where=where)
    if overrides:
        scenario = apply_overrides(scenario, overrides)
    return scenario


# -------------------------------------------------------------- accessors
def resolved_filter_params(scenario, name):
    """Numbers only for filter ``name`` ("hybrid" or "continuous"), plus ``noise_reading``.

    Expressions are evaluated against the robot section; when ``map.dx_M > 0``
    the section V overrides (``filters.map_error``) replace the keys this
    filter has.
    """
    if name not in FILTERS:
        raise ValueError(f"unknown filter {name!r}; expected one of {FILTERS}")
    robot = scenario["robot"]
    params = {}
    for key, value in scenario["filters"][name].items():
        if isinstance(value, bool) or (key == "particles" and isinstance(value, int)):
            params[key] = value
        else:
            params[key] = evaluate(value, robot)
    if scenario["map"]["dx_M"] > 0:
        for key, value in scenario["filters"]["map_error"].items():
            if key in params:
                params[key] = evaluate(value, robot)
    params["noise_reading"] = scenario["noise_reading"]
    return params


def robot_params(scenario):
    """The robot section (Table I) plus ``noise_reading``, as plain Python values."""
    p = dict(scenario["robot"])
    p["noise_reading"] = scenario["noise_reading"]
    return p
