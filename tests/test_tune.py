"""pipeloc tune: the maximum-likelihood estimates of flows/tune.py are those of the robot's equations, the
drift's variance is eq. 4's, and the command recovers the robot's noise from logs without their truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from conftest import cli, ok, one_line_error
from pipeloc_cli.flows.tune import Residuals, _drift_gain, estimate, path_log_likelihood
from pipeloc_cli.scenario import load_scenario

ROBOT = {"motion_noise": "gaussian", "sigma_x": 0.1, "u_x": 1.0, "k_v": 0.8, "sigma_theta": 0.2,
         "beta_p": 0.02, "beta_n": 0.05, "dx": 1.0}


def synthetic(rng, n_links: int, n_turns: int, std_reading: bool) -> Residuals:
    """Residuals drawn from eq. 3 and eq. 5 with ROBOT's sigmas, on a path known to be the robot's."""
    res = Residuals()
    sx, st = ROBOT["sigma_x"], ROBOT["sigma_theta"]
    for _ in range(n_links):
        k = int(rng.integers(2, 40))
        dx = rng.uniform(0.5, 1.5, k)
        s = float(np.sum(dx * dx)) if std_reading else float(np.sum(dx))  # eq. 3's variance over sigma_x^2 (or sigma_x)
        var = sx * sx * s if std_reading else sx * s
        res.odo.append((float(rng.normal(0.0, math.sqrt(var))), s, k))
    for _ in range(n_turns):
        tau = float(rng.uniform(0.1, math.pi))
        var = (st * tau) ** 2 if std_reading else st * tau
        res.turns.append((float(rng.normal(0.0, math.sqrt(var))), tau))
    return res


@pytest.mark.parametrize("std_reading", [True, False])
def test_estimates_are_the_equations_maximum_likelihood(std_reading):
    rng = np.random.default_rng(7)
    n = 400
    res = synthetic(rng, n, n, std_reading)
    res.link_steps, res.false_pos, res.passages, res.missed = 1000, 23, 200, 11
    got = estimate(res, ROBOT, ("sigma_x", "sigma_theta", "beta_p", "beta_n"), std_reading)
    # mean(r^2 / S) is sigma^2 (std reading) or sigma (variance reading) times chi^2_n / n: relative std sqrt(2 / n).
    bound = 4.0 * math.sqrt(2.0 / n)
    for key in ("sigma_x", "sigma_theta"):
        q_true = ROBOT[key] ** 2 if std_reading else ROBOT[key]
        q = got[key] ** 2 if std_reading else got[key]
        assert abs(q / q_true - 1.0) < bound, (key, got[key])
    assert got["beta_p"] == 23 / 1000 and got["beta_n"] == 11 / 200
    # The estimate maximizes the path's likelihood: any other value of a parameter gives less.
    best = path_log_likelihood(res, dict(ROBOT, **got), std_reading)
    for key in ("sigma_x", "sigma_theta", "beta_p", "beta_n"):
        for f in (0.9, 1.1):
            assert path_log_likelihood(res, {**ROBOT, **got, key: got[key] * f}, std_reading) < best


def test_a_parameter_with_nothing_to_go_on_keeps_its_value():
    assert estimate(Residuals(), ROBOT, ("sigma_x", "sigma_theta", "beta_p", "beta_n"), True) == {}


@pytest.mark.parametrize("k", [0.0, 0.5, 0.8, 0.95])
def test_drift_gain_is_the_variance_of_eq4s_drift_summed_over_a_link(k):
    """Eq. 4: b <- k b + (1 - k) u (2U - 1), stationary; the sum of n steps' b has variance u^2/3 g(n, k)."""
    rng = np.random.default_rng(11)
    reps, n, u = 40_000, 12, 1.0
    innov_var = (1 - k) ** 2 * u * u / 3.0
    b = rng.normal(0.0, 1.0, reps) * math.sqrt(innov_var / (1 - k * k))  # the stationary variance
    total = np.zeros(reps)
    for _ in range(n):
        b = k * b + (1 - k) * u * (2 * rng.random(reps) - 1)
        total += b
    expected = u * u / 3.0 * float(_drift_gain(np.array([n]), k)[0])
    # The sample variance of reps draws: relative std sqrt(2 / reps) (near-Gaussian sums).
    assert abs(total.var() / expected - 1.0) < 4.0 * math.sqrt(2.0 / reps)


def test_u_x_estimate_inverts_the_drift_gain():
    rng = np.random.default_rng(5)
    robot = dict(ROBOT, motion_noise="uniform", u_x=2.0)
    res = Residuals()
    for _ in range(500):
        n = int(rng.integers(1, 60))
        var = robot["u_x"] ** 2 / 3.0 * float(_drift_gain(np.array([n]), robot["k_v"])[0])
        res.odo.append((float(rng.normal(0.0, math.sqrt(var))), float(n), n))
    got = estimate(res, dict(robot, u_x=0.5), ("u_x",), True)["u_x"]
    assert abs((got / robot["u_x"]) ** 2 - 1.0) < 4.0 * math.sqrt(2.0 / 500)


# ------------------------------------------------------------------ the command
TRUTH = {"sigma_x": 0.1, "sigma_theta": 0.2}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    ok("simulate", "--map", "maps/l-town.map", "--trajectories", 1, "--steps", 300, "--seed", 3,
       "--set", f"robot.sigma_x={TRUTH['sigma_x']}", "--set", f"robot.sigma_theta={TRUTH['sigma_theta']}",
       "--set", "robot.beta_p=0.02", "--set", "robot.beta_n=0.05", "-o", d / "runs", "--workers", 1)
    return d


def test_tune_recovers_the_gyro_from_far_off_on_either_side(logs):
    from scipy.stats import chi2

    from pipeloc_cli.flows.tune import tune

    paths = sorted(str(p) for p in (logs / "runs").glob("*.mcap"))
    got = []
    for start in (0.05, 0.5):  # four times too small, two and a half times too large
        base = load_scenario(None, tuple(f"robot.{k}={v}" for k, v in TRUTH.items()) + (
            "robot.beta_p=0.02", "robot.beta_n=0.05", f"robot.sigma_theta={start}"))
        tuned, history = tune(paths, base, ("sigma_theta",), iterations=2, workers=1)
        assert tuned["robot"]["sigma_x"] == base["robot"]["sigma_x"]  # only the asked key moves
        n = history[-1]["turns"]
        assert n >= 3
        # On the robot's path each clean turn is a draw of eq. 5, so (estimate / truth)^2 is chi^2_n / n:
        # within its two-sided 1e-4 quantiles.
        q = (tuned["robot"]["sigma_theta"] / TRUTH["sigma_theta"]) ** 2
        assert chi2.ppf(1e-4, n) / n < q < chi2.ppf(1 - 1e-4, n) / n, (start, q, n)
        got.append(tuned["robot"]["sigma_theta"])
    assert got[0] == pytest.approx(got[1], rel=0.05)  # where it starts does not decide where it ends


def test_tune_writes_a_scenario_localize_takes_the_same_bytes_each_run(logs, tmp_path):
    out, out2 = tmp_path / "tuned.yaml", tmp_path / "again.yaml"
    args = ("tune", logs / "runs", "--params", "sigma_theta,beta_p", "--iterations", 1, "--workers", 1, "-o")
    ok(*args, out)
    ok(*args, out2)
    assert out2.read_bytes() == out.read_bytes()
    text = out.read_text()
    assert text.startswith("# pipeloc tune: 1 log(s), 1 round(s)")
    assert yaml.safe_load(text)["format"] == "pipeloc-scenario/1"
    load_scenario(str(out))
    log = next((logs / "runs").glob("*.mcap"))
    ok("localize", log, "--scenario", out, "-o", tmp_path / "est.mcap")
    assert (tmp_path / "est.mcap").stat().st_size > 0
    r = cli("tune", logs / "runs", "--iterations", 1, "--workers", 1, "-o", out)
    assert "exists" in one_line_error(r)  # no silent overwrite without --force


@pytest.mark.parametrize("args, says", [
    (("--params", "sigma_q"), "sigma_q"),
    (("--params", ","), "--params"),
])
def test_bad_params_are_one_line(logs, tmp_path, args, says):
    r = cli("tune", logs / "runs", *args, "-o", tmp_path / "t.yaml")
    assert says in one_line_error(r)
    assert not (tmp_path / "t.yaml").exists()


def test_stdin_and_missing_files_are_refused(logs, tmp_path):
    assert "give files, not -" in one_line_error(cli("tune", "-", "-o", tmp_path / "t.yaml"))
    assert "no such file" in one_line_error(cli("tune", tmp_path / "nope.mcap", "-o", tmp_path / "t.yaml"))
    assert not (tmp_path / "t.yaml").exists()


def test_tune_filter_names_the_filter_whose_parameters_it_writes(logs, tmp_path):
    out = tmp_path / "t.yaml"
    ok("tune", logs / "runs", "--params", "sigma_theta", "--filter", "continuous", "--iterations", 1,
       "--workers", 1, "-o", out)
    header = [line for line in out.read_text().splitlines() if line.startswith("# With it")][0]
    assert header.startswith("# With it, the continuous filter runs with:")
    assert "sigma_omega=" in header and "sigma_rho=" not in header  # the continuous filter's own keys
