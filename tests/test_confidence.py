"""Confidence and its calibration in score; the lost detector, recovery and KLD sampling of the hybrid filter."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.filters import run as filtering
from pipeloc_cli.network.model import HybridPose
from pipeloc_cli.scoring import auroc, calibration

from conftest import ok, params


# ------------------------------------------------------------------ calibration metrics
def test_a_perfect_detector_has_auroc_one_and_a_reversed_one_zero():
    within = np.array([True, True, False, True, False, False])
    conf = within.astype(float)
    assert auroc(1 - conf, ~within) == 1.0
    assert auroc(conf, ~within) == 0.0
    assert auroc(np.full(6, 0.3), ~within) == 0.5  # ties count half
    assert auroc(np.ones(3), np.ones(3, dtype=bool)) is None  # one class only: undefined


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 5), st.booleans()), min_size=2, max_size=40))
def test_auroc_is_the_share_of_ordered_pairs(pairs):
    """AUROC = P(score of a positive > score of a negative) + P(tie) / 2, by counting every pair."""
    score = np.array([p[0] for p in pairs], dtype=float)
    pos = np.array([p[1] for p in pairs])
    got = auroc(score, pos)
    if pos.all() or not pos.any():
        assert got is None
        return
    sp, sn = score[pos][:, None], score[~pos][None, :]
    want = (np.sum(sp > sn) + 0.5 * np.sum(sp == sn)) / (pos.sum() * (~pos).sum())
    assert got == pytest.approx(want)


def test_a_constant_confidence_at_the_base_rate_has_its_brier_score():
    rng = np.random.default_rng(0)
    error = rng.exponential(20.0, 500)
    within = error <= 25.0
    rate = within.mean()
    cal = calibration(np.full(500, rate), error, 25.0)
    assert cal["brier"] == pytest.approx(rate * (1 - rate))
    assert cal["auroc"] == 0.5
    assert sum(b["steps"] for b in cal["reliability"]) == 500
    assert cal["confident_steps"] + cal["flagged_steps"] == 500


def test_reliability_table_and_confident_error_rate():
    conf = np.array([0.05, 0.15, 0.95, 0.95, 0.99, 0.55])
    error = np.array([100.0, 10.0, 1.0, 30.0, 2.0, 5.0])
    cal = calibration(conf, error, 25.0, level=0.9)
    table = {round(b["lo"], 1): b for b in cal["reliability"] if b["steps"]}
    assert table[0.9]["steps"] == 3 and table[0.9]["within_share"] == pytest.approx(2 / 3)
    assert table[0.0]["within_share"] == 0.0 and table[0.1]["within_share"] == 1.0
    assert cal["confident_steps"] == 3 and cal["error_rate_confident"] == pytest.approx(1 / 3)
    assert cal["brier"] == pytest.approx(np.mean((conf - (error <= 25)) ** 2))


def test_score_reports_calibration_of_the_confidence_in_the_log(tmp_path):
    from pipeloc_cli.logs.writer import LogWriter
    from pipeloc_cli.network.mapfile import map_to_bytes
    from pipeloc_cli.network.model import HybridMap

    m = map_to_bytes(HybridMap.from_parts([[0.0, 0.0], [10_000.0, 0.0]], [0], [1]))
    conf = [0.9, 0.2, 0.95, 0.1]
    off = [1.0, 40.0, 3.0, 30.0]  # error of each step: the estimate is shifted from the truth by this
    path = tmp_path / "log.mcap"
    meta = {"steps": 4, "seed": 0, "start_pose": {"element": "link", "index": 0, "link_id": "0", "x": 0.0, "d": 1}}
    with open(path, "wb") as f, LogWriter(f, meta, m, m) as w:
        for t in range(1, 5):
            gx = 5.0 * t
            w.write_step({"step": t, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"},
                         {"step": t, "element": "link", "index": 0, "x": gx, "d": 1, "gx": gx, "gy": 0.0, "theta": 0.0,
                          "event": "none", "distance": 5.0})
            w.write_estimate("hybrid", t, {"step": t, "element": "link", "index": 0, "x": gx, "d": 1, "gx": gx,
                                           "gy": off[t - 1], "theta": 0.0, "spread": 1.0, "confidence": conf[t - 1]})
    doc = json.loads(ok("score", path, "--json", "--confident", 0.5).output)
    cal = doc["filters"]["hybrid"]["calibration"]
    within = np.array(off) <= 25
    assert cal["auroc"] == 1.0 and cal["brier"] == pytest.approx(np.mean((np.array(conf) - within) ** 2))
    assert cal["confident_steps"] == 2 and cal["error_rate_confident"] == 0.0 and cal["flagged_steps"] == 2
    row = ok("score", path, "--csv").output.splitlines()
    assert row[0].endswith("brier,auroc,confident_steps,flagged_steps,error_rate_confident")


# ------------------------------------------------------------------ the filters' confidence
def test_every_filter_gives_a_confidence_and_a_likelihood():
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/tiny.map")
    start, meas, _ = simulate_in_memory(m, load_scenario(), np.random.default_rng(1), 40)
    pose = HybridPose(start.is_node, start.index, start.x, start.d)
    for name in ("hybrid", "continuous", "grid"):
        f = filtering.start(filtering.make(name, m, params(name), np.random.default_rng(0)), "known", pose)
        for x in meas:
            e = f.step(x)
            assert 0.0 <= e.confidence <= 1.0 and math.isfinite(e.log_likelihood)
            msg = e.to_message(1)
            assert msg["confidence"] == e.confidence and msg["log_likelihood"] == e.log_likelihood


def test_grid_confidence_is_its_posterior_mass_within_the_radius():
    from pipeloc_cli.filters.grid import GridFilter
    from pipeloc_cli.network.model import HybridMap

    m = HybridMap.from_parts([[0.0, 0.0], [1000.0, 0.0]], [0], [1])
    f = GridFilter(m, params("grid", radius=25.0), np.random.default_rng(0))
    f.init_global()
    e = f.estimate()
    # uniform over 1000 m in both directions: the mass within 25 m of any point is at most 50 / 1000
    assert e.confidence == pytest.approx(min(e.gx + 25, 1000) / 1000 - max(e.gx - 25, 0) / 1000, abs=2e-3)


# ------------------------------------------------------------------ KLD sampling
def test_kld_sampling_stays_within_its_bounds_and_shrinks_once_localized():
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    start, meas, _ = simulate_in_memory(m, load_scenario(), np.random.default_rng(2), 150)
    p = params("hybrid", adaptive="kld", particles_min=30, particles_max=800)
    f = filtering.start(filtering.make("hybrid", m, p, np.random.default_rng(0)), "global")
    counts = []
    for x in meas:
        f.step(x)
        counts.append(f.n_particles)
        assert 30 <= f.n_particles <= 800 and len(f.idx) == f.n_particles == len(f.x)
    g = filtering.start(filtering.make("hybrid", m, p, np.random.default_rng(0)), "known",
                        HybridPose(start.is_node, start.index, start.x, start.d))
    for x in meas:
        g.step(x)
    assert g.n_particles < 800  # localized: a few occupied bins need far fewer than the most


def test_kld_size_follows_fox_2003():
    from scipy import stats

    from pipeloc_cli.filters.hybrid import _kld_size

    k = np.array([1, 2, 10, 100])
    n = _kld_size(k, 0.05, 0.01)
    assert n[0] == 1
    exact = stats.chi2.ppf(0.99, k[1:] - 1) / (2 * 0.05)  # the chi-square quantile it approximates
    assert np.all(np.abs(n[1:] - exact) / exact < 0.05)


# ------------------------------------------------------------------ a kidnapped robot
def test_a_kidnapped_robot_is_detected_and_found_again_with_recovery():
    """The filter starts on a link far (over 500 m) from the robot. The lost detector fires within a few node
    detections; with recovery the filter is back within 25 m (and stays 20 steps) on most seeds, and sooner
    than without, whose mixture sampling reaches only the nodes around its own particles."""
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    sc = load_scenario()
    sooner, found, fired = 0, 0, []
    n = 8
    for seed in range(n):
        start, meas, truth = simulate_in_memory(m, sc, np.random.default_rng(seed), 400)
        rng = np.random.default_rng(100 + seed)
        ends = m.point_on_link(np.arange(m.n_links), np.zeros(m.n_links))[0]
        far = np.flatnonzero(np.hypot(*(ends - truth[0]).T) > 500)
        wrong = HybridPose(False, int(rng.choice(far)), 0.0, 1)
        back = {}
        for rec in ("off", "inject"):
            f = filtering.start(filtering.make("hybrid", m, params("hybrid", sc, recovery=rec), np.random.default_rng(1)),
                                "known", wrong)
            err, dets, lost_at = [], 0, None
            for x, tr in zip(meas, truth):
                e = f.step(x)
                err.append(math.hypot(e.gx - tr[0], e.gy - tr[1]))
                dets += x.z_node
                if lost_at is None and any(k == "lost" for k, _ in f.events):
                    lost_at = dets
            good = np.convolve(np.array(err) < 25, np.ones(20), "valid") == 20
            back[rec] = int(np.argmax(good)) if good.any() else len(meas)
            if rec == "inject":
                fired.append(lost_at)
        found += back["inject"] < len(meas)
        sooner += back["inject"] < back["off"]
    assert all(d is not None and d <= 8 for d in fired), fired
    # under no effect, "sooner" would be a coin: 7 or more of 8 has probability 3.5 %
    assert sooner >= 7 and found >= 6


def test_mixture_when_lost_proposes_only_while_the_filter_is_lost():
    """mixture_when: lost draws the eq. 24-28 proposals only while the lost detector fires: a run whose detector
    never fires is the run without mixture, draw for draw; from a global start (lost: its confidence is low)
    it proposes, and only while lost."""
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    sc = load_scenario()
    start, meas, truth = simulate_in_memory(m, sc, np.random.default_rng(3), 300)
    pose = HybridPose(start.is_node, start.index, start.x, start.d)

    def run(init, **kw):
        f = filtering.start(filtering.make("hybrid", m, params("hybrid", sc, **kw), np.random.default_rng(1)),
                            init, pose)
        calls, inner = [], f._proposals

        def spy(*a, **k):
            calls.append(f.detector.lost)
            return inner(*a, **k)

        f._proposals = spy
        out = [(e.gx, e.gy) for e in (f.step(x) for x in meas)]
        return np.array(out), calls

    # A detector made deaf (it fires only when the measurement is impossible): never lost from the known start.
    deaf = dict(recovery_ratio=1e-12, recovery_confidence=0.0)
    gated, calls = run("known", mixture_when="lost", **deaf)
    assert calls == []
    assert np.array_equal(gated, run("known", mixture=False, **deaf)[0])
    _, calls = run("global", mixture_when="lost")
    assert len(calls) > 0 and all(calls)
    _, always = run("global")
    assert len(always) == sum(x.z_node for x in meas)  # the paper's mixture: at every detection
