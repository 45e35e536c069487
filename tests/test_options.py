"""Every localize option reaches the filter it is meant for: the filters are replaced by spies that record
how they were built and started, and each option is checked where it acts."""

import dataclasses

import numpy as np
import pytest

from pipeloc_cli import filters as registry
from pipeloc_cli import seeds
from pipeloc_cli.filters.base import scenario_keys
from pipeloc_cli.scenario import default_scenario, filter_params
from pipeloc_cli.values import Flag, Integer, Number, OneOf

from conftest import ok


class Spy:
    """Records every filter made: its class name, params, first random draw and how it was started."""

    made: list = []


def spy_of(cls):
    class Recording(cls):
        def __init__(self, hmap, params, rng):
            self.rng_state = rng.bit_generator.state
            self.started = None
            super().__init__(hmap, params, rng)
            Spy.made.append(self)

        def init_known(self, pose):
            self.started = ("known", pose)
            super().init_known(pose)

        def init_global(self):
            self.started = ("global", None)
            super().init_global()

    Recording.__name__ = cls.__name__
    return Recording


@pytest.fixture
def spies(monkeypatch):
    Spy.made = []
    for name, cls in list(registry.REGISTRY.items()):
        monkeypatch.setitem(registry.REGISTRY, name, spy_of(cls))
    yield Spy.made


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    p = tmp_path_factory.mktemp("opts") / "run.mcap"
    ok("simulate", "--seed", 2, "--steps", 12, "-o", p)
    return p


def localize(log, tmp_path, *args):
    ok("localize", log, *args, "-o", tmp_path / "out.mcap", "--force")


def by_name(made):
    return {f.name: f for f in made}


def test_defaults_are_the_scenarios(spies, log, tmp_path):
    localize(log, tmp_path)
    (f,) = spies
    assert f.name == "hybrid" and f.started[0] == "known"
    sc = default_scenario()
    assert f.params.particles == sc["filters"]["hybrid"]["particles"] and f.params.mixture is True


def test_filter_chooses_the_filters(spies, log, tmp_path):
    localize(log, tmp_path, "--filter", "continuous")
    assert [f.name for f in spies] == ["continuous"]
    Spy.made.clear()
    localize(log, tmp_path, "--filter", "continuous", "--filter", "hybrid")
    assert sorted(f.name for f in spies) == ["continuous", "hybrid"]


def test_particles_reaches_every_filter(spies, log, tmp_path):
    localize(log, tmp_path, "--filter", "hybrid", "--filter", "continuous", "--particles", 37)
    for f in spies:
        assert f.params.particles == 37 and f.n_particles == 37 and len(f.particles_xyt()) == 37


def test_no_mixture_reaches_the_hybrid_filter(spies, log, tmp_path):
    localize(log, tmp_path, "--no-mixture")
    assert by_name(spies)["hybrid"].params.mixture is False and by_name(spies)["hybrid"].mixture is False


def test_init_global_starts_uniform(spies, log, tmp_path):
    localize(log, tmp_path, "--init", "global", "--filter", "hybrid", "--filter", "continuous")
    assert all(f.started == ("global", None) for f in spies) and len(spies) == 2


def test_seed_chooses_each_filters_stream(spies, log, tmp_path):
    localize(log, tmp_path, "--seed", 41, "--filter", "hybrid", "--filter", "continuous")
    for f in spies:
        want = np.random.default_rng(seeds.localize_filter(41, f.name, 0)).bit_generator.state
        assert f.rng_state == want


def _other_value(check, current):
    """A valid value different from ``current`` for a parameter checked by ``check``."""
    if isinstance(check, Flag):
        return not current
    if isinstance(check, OneOf):
        return next(c for c in check.choices if c != current)
    if isinstance(check, Integer):
        return int(current) + 3
    assert isinstance(check, Number)
    v = float(current) * 1.5 + 0.25
    if check.hi is not None and not check.in_range(v):
        v = (float(current) + float(check.hi)) / 2
    assert check.in_range(v)
    return v


CASES = [(name, key) for name, cls in registry.REGISTRY.items() for key in scenario_keys(cls.Params)]


@pytest.mark.parametrize("name, key", CASES, ids=[f"{n}.{k}" for n, k in CASES])
def test_every_set_key_of_every_filter_reaches_it(spies, log, tmp_path, name, key):
    sc = default_scenario()
    base = registry.REGISTRY[name].Params
    check = scenario_keys(base)[key].metadata["check"]
    current = getattr(filter_params(sc, name), key)
    value = _other_value(check, current)
    text = ("true" if value else "false") if isinstance(value, bool) else (value if isinstance(value, str) else repr(value))
    localize(log, tmp_path, "--filter", name, "--set", f"filters.{name}.{key}={text}")
    (f,) = spies
    assert getattr(f.params, key) == value
    assert dataclasses.replace(f.params, **{key: current}) == filter_params(sc, name)  # nothing else moved


def test_particles_auto_turns_on_kld_sampling(spies, log, tmp_path):
    localize(log, tmp_path, "--particles", "auto")
    (f,) = spies
    assert f.params.adaptive == "kld" and f.kld


def test_smooth_and_lag_reach_the_smoothers(log, tmp_path):
    from pipeloc_cli.logs.reader import open_log

    for args, want in ((("--smooth",), {"grid.smoothed", "grid.viterbi"}), (("--lag", 3), {"grid.smoothed"})):
        out = tmp_path / "s.mcap"
        ok("localize", log, "--filter", "grid", *args, "-o", out, "--force")
        first = next(iter(open_log(out).steps()))
        assert set(first.estimates) == {"grid"} | want
