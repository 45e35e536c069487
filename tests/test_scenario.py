"""Scenario loading, validation, expressions and --set overrides."""

from dataclasses import asdict
from pathlib import Path

import numpy as np

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.errors import ScenarioError
from pipeloc_cli.scenario import SYMBOLS, apply_overrides, default_path, filter_params, load_scenario
from pipeloc_cli.values import parse_expression


def resolved(scenario, name) -> dict:
    return asdict(filter_params(scenario, name))

ROOT = Path(__file__).resolve().parents[1]


def test_bundled_default_is_scenarios_default():
    assert (ROOT / "scenarios" / "default.yaml").read_bytes() == default_path().read_bytes()


def test_default_is_tables_I_and_II():
    s = load_scenario()
    assert s["format"] == "pipeloc-scenario/1"
    # D1: Table II's sigmas are in m and rad, the units of a standard deviation
    assert s["steps"] == 1000 and s["start"] == "random" and s["noise_reading"] == "std"
    assert s["threshold"] == 25.0  # section V's error threshold, the filters' confidence radius
    # Table I
    assert s["robot"] == {
        "dx": 5.0,
        "motion_noise": "gaussian",
        "sigma_x": 0.2,
        "u_x": 1.0,
        "k_v": 0.8,
        "sigma_theta": 0.1,
        "beta_p": 0.0,
        "beta_n": 0.0,
    }
    assert s["map"] == {"dx_M": 0.0, "k_M": 0.01}
    # Table II, 1D: sigma_psi = 1.2 sigma_x (matched to eq. 3, D17), sigma_n = dx, sigma_g = "5x m" read as 5 dx (D4);
    # the eq. 23 kernel from the gyro's eq. 5 model of the measured turn (D18), Table II's fixed 10 sigma_theta selectable
    h = resolved(s, "hybrid")
    assert h == pytest.approx(
        {
            "particles": 100,
            "motion": "auto",
            "sigma_psi": 1.2 * 0.2,
            "u_psi": 1.2 * 1.0,
            "k_psi": 0.8,
            "sigma_n": 5.0,
            "turn_weight": "gyro",
            "sigma_rho": 2 * 0.1,
            "sigma_rho_min": 0.05,
            "sigma_g": 25.0,
            "epsilon_alpha": 0.1,
            "mixture": True,
            "mixture_weight": 1.0,
            "mixture_when": "always",  # the paper: proposals at every detection
            # the paper's filter: resampling every step, M fixed, no recovery beyond mixture sampling
            "resample": "always",
            "ess_threshold": 0.5,
            "adaptive": "off",
            "particles_min": 50,
            "particles_max": 2000,
            "kld_epsilon": 0.05,
            "kld_delta": 0.01,
            "recovery": "off",
            "recovery_slow": 0.01,
            "recovery_fast": 0.3,
            "recovery_ratio": 0.5,
            "recovery_confidence": 0.3,
            "recovery_max": 0.3,
            "beta_p": 0.0,
            "beta_n": 0.0,
            "noise_reading": "std",
            "robot_motion": "gaussian",
            "step_dx": 5.0,
            "radius": 25.0,
        }
    )
    # Table II, 2D: sigma_psi = 1.2 sigma_x, sigma_omega = 1.2 sigma_theta, 0.1 rad, sigma_l = sigma_n = dx
    c = resolved(s, "continuous")
    assert c == pytest.approx(
        {
            "particles": 100,
            "motion": "auto",
            "sigma_psi": 1.2 * 0.2,
            "u_psi": 1.2 * 1.0,
            "k_psi": 0.8,
            "sigma_omega": 1.2 * 0.1,
            "sigma_omega_min": 0.1,
            "sigma_l": 5.0,
            "sigma_n": 5.0,
            "noise_reading": "std",
            "robot_motion": "gaussian",
            "step_dx": 5.0,
            "radius": 25.0,
        }
    )


def test_map_error_overrides_apply_only_under_distortion():
    s = load_scenario(overrides=["map.dx_M=5"])
    # section V: sigma_psi = 0.4, sigma_omega = 0.2, sigma_l = 10, sigma_n = 10, sigma_rho = 2.5 (a fixed kernel)
    h = resolved(s, "hybrid")
    c = resolved(s, "continuous")
    assert (h["sigma_psi"], h["sigma_n"], h["sigma_rho"], h["sigma_g"]) == pytest.approx((0.4, 10, 2.5, 25.0))
    assert h["turn_weight"] == "fixed"
    assert (c["sigma_psi"], c["sigma_omega"], c["sigma_l"], c["sigma_n"]) == pytest.approx((0.4, 0.2, 10, 10))
    assert "sigma_omega" not in h and "sigma_rho" not in c and "turn_weight" not in c
    d = load_scenario()
    assert resolved(d, "hybrid")["turn_weight"] == "gyro" and resolved(d, "hybrid")["sigma_n"] == 5.0


def test_expressions_follow_the_robot_section():
    s = load_scenario(overrides=["robot.sigma_x=0.5", "robot.dx=4", "robot.sigma_theta=0.3", "robot.u_x=2"])
    h = resolved(s, "hybrid")
    assert h["sigma_psi"] == pytest.approx(1.2 * 0.5)
    assert h["sigma_n"] == 4.0 and h["sigma_g"] == 5 * 4.0
    assert h["sigma_rho"] == pytest.approx(2 * 0.3) and h["u_psi"] == pytest.approx(1.2 * 2)
    assert s["filters"]["hybrid"]["sigma_psi"] == "matched" and s["filters"]["hybrid"]["u_psi"] == "1.2 * u_x"


@pytest.mark.parametrize("reading", ["std", "variance"])
@pytest.mark.parametrize("u_x, dx", [(1.0, 5.0), (4.0, 5.0), (8.0, 2.5)])
def test_matched_sigma_psi_has_eq4s_long_run_variance(reading, u_x, dx):
    """Under eq. 4, sigma_psi: matched gives each Gaussian step 1.2 times the drift's long-run std, u_x / sqrt(3):
    the variance of a sum of n eq. 4 steps over n tends to Var(U[-u, u]) = u^2 / 3 whatever k_v (D17)."""
    from pipeloc_cli import noise

    s = load_scenario(overrides=[f"noise_reading={reading}", "robot.motion_noise=uniform", f"robot.u_x={u_x}", f"robot.dx={dx}"])
    h = filter_params(s, "hybrid")
    assert noise.std(h.sigma_psi, dx, reading == "std") == pytest.approx(1.2 * u_x / np.sqrt(3))
    assert h.uses_drift() and not filter_params(load_scenario(overrides=[f"noise_reading={reading}"]), "hybrid").uses_drift()
    # The long-run variance of eq. 4 itself, by simulation: the sum of 400 steps, 4000 times.
    rng = np.random.default_rng(0)
    b, total = np.zeros(4000), np.zeros(4000)
    for _ in range(400):
        b = noise.drift_step(b, 0.8, u_x, rng.random(4000))
        total += b
    per_step = total.var() / 400
    # The AR(1) start-up costs the sum about 2 k / (1 - k) steps' worth: (400 - 8) / 400 of u^2/3; 4000 samples: +-5 %
    assert per_step == pytest.approx(u_x**2 / 3 * (1 - 8 / 400), rel=0.08)


@pytest.mark.parametrize(
    "text, factor, symbol",
    [("1.2 * sigma_x", 1.2, "sigma_x"), ("dx", 1.0, "dx"), ("sigma_theta*10", 10.0, "sigma_theta"), ("2.5e-1*u_x", 0.25, "u_x")],
)
def test_parse_expression(text, factor, symbol):
    assert parse_expression(text, SYMBOLS) == (pytest.approx(factor), symbol)


@pytest.mark.parametrize(
    "expr", ["dx + 1", "2 * 3", "2 ** dx", "__import__('os').system('true')", "sigma_q", "1.2 * sigma_x * 2", "dx()"]
)
def test_bad_expression_is_an_error_naming_the_key(expr):
    with pytest.raises(ScenarioError, match=r"^--set: filters\.continuous\.sigma_l: "):
        apply_overrides(load_scenario(), [f"filters.continuous.sigma_l={expr}"])


def test_expression_resolving_out_of_range_names_the_filter_key():
    with pytest.raises(ScenarioError, match=r"^--set: filters\.hybrid\.sigma_rho: .*must be in \[0\.001, 100\]; give filters\.hybrid\.sigma_rho a number"):
        load_scenario(overrides=["robot.sigma_theta=0"])
    # with a number instead, a noise-free gyro is fine
    s = load_scenario(overrides=["robot.sigma_theta=0", "filters.hybrid.sigma_rho=0.5"])
    assert resolved(s, "continuous")["sigma_omega"] == 0.0


BAD = [
    ("robot:\n  sigam_x: 0.3\n", "robot.sigam_x", "unknown key (did you mean 'robot.sigma_x'?)"),
    ("sigma_x: 0.3\n", "sigma_x", "did you mean 'robot.sigma_x'"),
    ("robot:\n  dx: five\n", "robot.dx", "must be a number"),
    ("robot:\n  dx: 0\n", "robot.dx", "must be in [0.001, 1000], got 0"),
    ("robot:\n  sigma_x: -0.1\n", "robot.sigma_x", "must be in [0, 10], got -0.1"),
    ("robot:\n  sigma_theta: -1\n", "robot.sigma_theta", "must be in [0, 10], got -1"),
    # the extremes that broke the simulator or the filters (overflow, underflow, division by zero)
    ("robot:\n  dx: 1.0e+308\n", "robot.dx", "must be in [0.001, 1000], got 1e+308"),
    ("robot:\n  dx: 1.0e-300\n", "robot.dx", "must be in [0.001, 1000], got 1e-300"),
    ("robot:\n  sigma_x: 1.0e+308\n", "robot.sigma_x", "must be in [0, 10], got 1e+308"),
    ("robot:\n  u_x: 1.0e+308\n", "robot.u_x", "must be in [0, 1000], got 1e+308"),
    ("map:\n  dx_M: 1000000\n", "map.dx_M", "must be in [0, 1000], got 1000000"),
    ("map:\n  k_M: 1.0e+308\n", "map.k_M", "must be in [0, 10], got 1e+308"),
    ("filters:\n  continuous:\n    sigma_l: 1.0e-300\n", "filters.continuous.sigma_l", "must be in [0.001, 100000], got 1e-300"),
    ("filters:\n  hybrid:\n    sigma_g: 1.0e+308\n", "filters.hybrid.sigma_g", "must be in [0.001, 100000], got 1e+308"),
    ("filters:\n  hybrid:\n    sigma_psi: 1.0e+308\n", "filters.hybrid.sigma_psi", "must be in [0, 100], got 1e+308"),
    ("filters:\n  continuous:\n    sigma_omega: 1.0e+308\n", "filters.continuous.sigma_omega", "must be in [0, 100], got 1e+308"),
    ("filters:\n  hybrid:\n    particles: 1000000000000\n", "filters.hybrid.particles", "particles need about"),
    ("steps: 100000000000\n", "steps", "must be <= 1 000 000 000"),
    ("robot:\n  beta_p: 1.5\n", "robot.beta_p", "must be in [0, 1], got 1.5"),
    ("robot:\n  beta_n: -0.01\n", "robot.beta_n", "must be in [0, 1]"),
    ("robot:\n  k_v: 1.0\n", "robot.k_v", "must be in [0, 1)"),
    ("robot:\n  motion_noise: normal\n", "robot.motion_noise", "must be one of 'gaussian', 'uniform'"),
    ("robot:\n  beta_p: true\n", "robot.beta_p", "must be a number, got true"),
    ("noise_reading: stdev\n", "noise_reading", "must be one of 'variance', 'std'"),
    ("steps: 0\n", "steps", "must be >= 1"),
    ("steps: 10.5\n", "steps", "must be an integer"),
    ("seed: -3\n", "seed", "must be >= 0"),
    ("format: pipeloc-scenario/9\n", "format", "unsupported scenario format"),
    ("filters:\n  hybrid:\n    particles: 0\n", "filters.hybrid.particles", "must be >= 1"),
    ("filters:\n  hybrid:\n    mixture: 1\n", "filters.hybrid.mixture", "must be true or false"),
    ("filters:\n  continuous:\n    sigma_l: -5\n", "filters.continuous.sigma_l", "must be in [0.001, 100000]"),
    ("filters:\n  map_error:\n    sigma_rho: -1 * sigma_theta\n", "filters.map_error.sigma_rho", "must be in [0.001, 100]"),
    ("filters:\n  hybird: {}\n", "filters.hybird", "did you mean 'filters.hybrid'"),
    ("map:\n  dx_M: -1\n", "map.dx_M", "must be in [0, 1000], got -1"),
    ("robot: 5\n", "robot", "must be a section"),
    ("start: {link: P1, d: 2}\n", "start", "d must be 1 or -1"),
    ("start: {link: P1, x: -1}\n", "start", "x must be a distance >= 0"),
    ("start: {x: 3}\n", "start", "needs the link id"),
    ("start: somewhere\n", "start", "must be 'random'"),
]


@pytest.mark.parametrize("text, key, what", BAD)
def test_bad_scenario_file_names_file_and_key(tmp_path, text, key, what):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(e.value).startswith(f"{p}: {key}: ")
    assert e.value.where == str(p)
    assert what in str(e.value), str(e.value)


@pytest.mark.parametrize("text, key, what", [b for b in BAD if b[0].count("\n") == 2 and ":" in b[0]])
def test_bad_override_names_set_and_key(text, key, what):
    import yaml

    data = yaml.safe_load(text)
    section = next(iter(data))
    leaf = data[section]
    (k, v), = leaf.items()
    with pytest.raises(ScenarioError) as e:
        apply_overrides(load_scenario(), [f"{section}.{k}={v}"])
    assert str(e.value).startswith(f"--set: {key}: "), str(e.value)
    assert what in str(e.value), str(e.value)


def test_top_level_must_be_a_mapping(tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="must be a mapping"):
        load_scenario(p)


def test_invalid_yaml_names_the_line(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("robot:\n  dx: 5\n  sigma_x: [0.2\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert e.value.where == str(p) and e.value.row is not None and "invalid YAML" in str(e.value)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(ScenarioError, match="nope.yaml: cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_partial_file_takes_the_defaults(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("robot:\n  sigma_x: 1e-3\n  dx: 4\nfilters:\n  hybrid:\n    particles: 400\nstart: {link: 7, x: 2}\n")
    s = load_scenario(p)
    d = load_scenario()
    assert s["robot"]["sigma_x"] == 0.001  # YAML 1.1 reads 1e-3 as a string; taken as the number
    assert s["robot"]["dx"] == 4.0 and isinstance(s["robot"]["dx"], float)
    assert s["filters"]["hybrid"]["particles"] == 400
    assert s["filters"]["hybrid"]["sigma_n"] == d["filters"]["hybrid"]["sigma_n"]
    assert s["filters"]["continuous"] == d["filters"]["continuous"]
    assert s["start"] == {"link": "7", "x": 2.0, "d": 1}
    assert s["steps"] == d["steps"]


def test_overrides_of_start_and_top_level_keys():
    s = load_scenario(overrides=["start.link=P1", "start.d=-1", "steps=50", "seed=9", "noise_reading=std"])
    assert s["start"] == {"link": "P1", "x": 0.0, "d": -1}
    assert (s["steps"], s["seed"], s["noise_reading"]) == (50, 9, "std")
    s = apply_overrides(s, ["start=random"])
    assert s["start"] == "random"
    s = apply_overrides(s, ["start={link: A, x: 3.5, d: 1}"])
    assert s["start"] == {"link": "A", "x": 3.5, "d": 1}


@pytest.mark.parametrize(
    "item, fragment",
    [
        ("robot.sigma_x", "expected section.key=value"),
        ("robot=3", "robot: is a section"),
        ("robot.sigma_x.y=3", "robot.sigma_x.y: unknown key"),
        ("filters.hybrid=1", "filters.hybrid: is a section"),
        ("robot.sigma_x=", "robot.sigma_x: must be a number"),
        ("robot.sigma_x=[1", "robot.sigma_x: cannot read the value"),
    ],
)
def test_malformed_overrides(item, fragment):
    with pytest.raises(ScenarioError) as e:
        apply_overrides(load_scenario(), [item])
    assert str(e.value).startswith("--set: ") and fragment in str(e.value)


def test_overrides_do_not_change_the_input():
    s = load_scenario()
    apply_overrides(s, ["robot.sigma_x=0.9"])
    assert s["robot"]["sigma_x"] == 0.2


RATE_KEYS = ["robot.beta_p", "robot.beta_n"]


@settings(max_examples=40, deadline=None, derandomize=True)
@given(key=st.sampled_from(RATE_KEYS), value=st.floats(0, 1))
def test_any_rate_in_range_is_kept(key, value):
    s = load_scenario(overrides=[f"{key}={value!r}"])
    assert s["robot"][key.split(".")[1]] == value


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    key=st.sampled_from(RATE_KEYS),
    value=st.one_of(st.floats(max_value=-1e-9, allow_infinity=False), st.floats(min_value=1 + 1e-9, allow_infinity=False)),
)
def test_any_rate_out_of_range_names_the_key(key, value):
    with pytest.raises(ScenarioError, match=rf"^--set: {key}: must be in \[0, 1\]"):
        load_scenario(overrides=[f"{key}={value!r}"])


def test_filter_params_take_the_detector_rates_and_the_noise_reading():
    """Eq. 20-21 weigh with the robot's beta_p, beta_n; every filter reads the scenario's noise_reading."""
    s = load_scenario(overrides=["noise_reading=std", "robot.beta_p=0.03", "robot.beta_n=0.07"])
    h = filter_params(s, "hybrid")
    assert (h.beta_p, h.beta_n, h.noise_reading) == (0.03, 0.07, "std")
    assert filter_params(s, "continuous").noise_reading == "std"
