"""The bounds of scenario numbers (values.BOUNDS, docs/scenarios.md "Bounds") are sane: at either end of
every range the simulator and every filter still run to finite estimates; just outside they are
refused with the key and the bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeloc_cli import noise, seeds
from pipeloc_cli.errors import ScenarioError
from pipeloc_cli.filters import NAMES
from pipeloc_cli.filters import run as filtering
from pipeloc_cli.filters.base import scenario_keys
from pipeloc_cli.filters.gridstep import MAX_REACH_M, ReachError
from pipeloc_cli.flows.simulate import believed_map_of, believed_start_pose, simulate_in_memory
from pipeloc_cli.network.mapfile import read_map
from pipeloc_cli.network.model import HybridPose
from pipeloc_cli.scenario import SCHEMA, filter_params, load_scenario
from pipeloc_cli.values import Expression, Number
from pipeloc_cli import filters as registry

STEPS, PARTICLES = 25, 30


@pytest.fixture(scope="module")
def town():
    p = "maps/l-town.map"
    return read_map(p), open(p, "rb").read()


def bounded_keys():
    """(dotted key, lo, hi) of every scenario number with both ends bounded."""
    out = []
    for section in ("robot", "map"):
        for k, rule in SCHEMA[section].items():
            if isinstance(rule, Number) and rule.hi is not None:
                out.append((f"{section}.{k}", rule.lo, rule.hi))
    for name in NAMES:
        for k, f in scenario_keys(registry.REGISTRY[name].Params).items():
            rule = f.metadata["check"]
            if isinstance(rule, Number) and rule.hi is not None:
                out.append((f"filters.{name}.{k}", rule.lo, rule.hi))
    for k, rule in SCHEMA["filters"]["map_error"].items():
        if isinstance(rule, Expression) and rule.hi is not None:
            out.append((f"filters.map_error.{k}", rule.lo, rule.hi))
    return out


def rule_of(key: str):
    parts = key.split(".")
    if parts[0] == "filters" and parts[1] in NAMES:
        return scenario_keys(registry.REGISTRY[parts[1]].Params)[parts[2]].metadata["check"]
    node = SCHEMA
    for k in parts:
        node = node[k]
    return node


def test_every_continuous_scenario_number_is_bounded():
    keys = {k for k, _, _ in bounded_keys()}
    for section in ("robot", "map"):
        for k, rule in SCHEMA[section].items():
            if isinstance(rule, Number):
                assert f"{section}.{k}" in keys, f"{section}.{k} has no upper bound"


def run_all(hmap, mbytes, overrides):
    """Simulate and run every filter; -> the estimates' (x, y) of each filter."""
    # The grid filter on 5 m cells unless the cell is the key tested: the bounds are of the model, not the
    # resolution, and a wide kernel on 1 m cells follows millions of paths through L-Town's junctions.
    cell = () if any(o.startswith("filters.grid.cell=") for o in overrides) else ("filters.grid.cell=5",)
    sc = load_scenario(None, cell + tuple(overrides) + ("steps=25",))
    true_map = hmap
    believed = believed_map_of(true_map, mbytes, sc)[0] if sc["map"]["dx_M"] > 0 else true_map
    start, meas, truth = simulate_in_memory(true_map, sc, seeds.rng(seeds.simulated_trajectory(1, 0)), STEPS)
    assert np.all(np.isfinite(truth))
    sp = believed_start_pose(start, true_map, believed)
    pose = HybridPose(sp["element"] == "node", int(sp["index"]), float(sp["x"]), int(sp["d"]))
    out = {}
    for name in NAMES:
        import dataclasses

        params = filter_params(sc, name)
        if "particles" in {f.name for f in dataclasses.fields(params)}:  # the grid filter has none
            params = dataclasses.replace(params, particles=PARTICLES)
        f = filtering.start(filtering.make(name, believed, params, np.random.default_rng(0)), "known", pose)
        try:
            out[name] = [(e[name].gx, e[name].gy) for _, e in filtering.track({name: f}, meas, lambda m: m)]
        except ReachError:
            # The grid filter refuses, in one line, only a step whose kernel truly reaches beyond its limit.
            reach = max(m.dx + 6.0 * noise.std(params.sigma_psi, abs(m.dx), noise.is_std(params.noise_reading))
                        for m in meas)
            assert name == "grid" and reach > MAX_REACH_M
    return out


EXTREMES = [
    ["noise_reading=std", "robot.dx=1000", "robot.sigma_x=10", "filters.hybrid.sigma_psi=100",
     "filters.continuous.sigma_psi=100"],
    ["robot.dx=1000", "robot.beta_n=1", "robot.motion_noise=uniform", "robot.u_x=1000"],
    ["robot.dx=0.001", "robot.beta_p=1", "filters.hybrid.sigma_g=100000", "filters.continuous.sigma_l=100000"],
    ["map.dx_M=1000", "map.k_M=10"],
    ["noise_reading=std", "filters.continuous.sigma_omega=100", "filters.continuous.sigma_omega_min=100"],
    ["filters.hybrid.epsilon_alpha=1", "filters.hybrid.mixture_weight=1000000"],
]


@pytest.mark.parametrize("key, end", [(k, e) for k, _, _ in bounded_keys() for e in ("lo", "hi")])
def test_each_bound_runs(town, key, end):
    rule = rule_of(key)
    value = rule.lo if end == "lo" else rule.hi
    if (end == "lo" and rule.lo_open) or (end == "hi" and rule.hi_open):
        value = math.nextafter(value, rule.hi if end == "lo" else rule.lo)  # just inside an open end
    sets = [f"{key}={value!r}"]
    if key.startswith("filters.map_error"):
        sets.append("map.dx_M=5")
    if key == "robot.u_x":
        sets.append("robot.motion_noise=uniform")
    if end == "lo" and key in ("robot.sigma_theta",):
        sets += ["filters.hybrid.sigma_rho=0.5"]  # 10 * sigma_theta = 0 is below its own bound
    est = run_all(*town, sets)
    for name, xy in est.items():
        assert len(xy) == STEPS and all(math.isfinite(x) and math.isfinite(y) for x, y in xy), name


@pytest.mark.parametrize("sets", EXTREMES, ids=[" ".join(s) for s in EXTREMES])
def test_extremes_together_run(town, sets):
    est = run_all(*town, sets)
    for name, xy in est.items():
        assert all(math.isfinite(x) and math.isfinite(y) for x, y in xy), name


@pytest.mark.parametrize("key, lo, hi", bounded_keys())
def test_just_outside_a_bound_is_refused_naming_key_and_bound(key, lo, hi):
    sets = [f"{key}={hi * 1.5 + 1!r}"]
    if key.startswith("filters.map_error"):
        sets.append("map.dx_M=5")
    with pytest.raises(ScenarioError, match=rf"^--set: {key.replace('.', r'[.]')}: must be in [\[(]") as e:
        load_scenario(None, tuple(sets))
    assert f"{hi:g}" in str(e.value)
