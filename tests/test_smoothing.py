"""Smoothing: estimates given the whole log, exact for the grid filter, genealogical for the particle filters."""

import io
import math

import numpy as np
import pytest

from pipeloc_cli.filters import run as filtering
from pipeloc_cli.filters.base import Measurement
from pipeloc_cli.network.model import HybridMap, HybridPose

from conftest import ok, params


def fork():
    """From S three pipes of 200 m: two end blind (A1 east, A2 south), one (B, north) turns left to C.

    The robot leaves S by B, so nothing tells the branches apart until the node at B and its left turn: there
    the blind ends would have turned the robot back. B is the last link, so a tie goes to the blind branches."""
    xy = [[0, 0], [200, 0], [0, -200], [0, 200], [-200, 200]]
    return HybridMap.from_parts(xy, [0, 0, 0, 3], [1, 2, 3, 4])


def fork_log(steps_after=5):
    meas = [Measurement(5.0, 0.0, None, False)] * 39 + [Measurement(5.0, 0.0, math.pi / 2, True)]
    return meas + [Measurement(5.0, 0.0, None, False)] * steps_after


def run(name, m, meas, lag=None, **p):
    f = filtering.make(name, m, params(name, **p), np.random.default_rng(7))
    filtering.start(f, "known", HybridPose(True, 0, 0.0, 0))  # at S, leaving by an unknown pipe
    sm = f.smoother(lag, viterbi=True)
    est, smooth = [], []
    for t, x in enumerate(meas):
        est.append(f.step(x))
        smooth += sm.record(t, x)
    smooth += sm.finish()
    out = {}
    for kind, t, e in smooth:
        out.setdefault(kind, [None] * len(meas))[t] = e
    return est, out


def on_link(estimates, link):
    return [e.index == link and not e.is_node for e in estimates]


def test_a_node_at_the_end_pulls_the_grid_smoother_onto_the_true_link():
    m = fork()
    est, sm = run("grid", m, fork_log())
    before = slice(2, 38)  # after the start node, before the node at B
    assert not any(on_link(est[before], 2))  # the filter cannot know (a tie: the lowest cell, a blind branch)
    assert all(on_link(sm["smoothed"][before], 2))
    assert all(on_link(sm["viterbi"][before], 2))
    assert all(not e.is_node and e.index == 3 for e in sm["smoothed"][41:])  # on to C, as the filter is
    assert all(e.index == 3 for e in est[41:])


def test_the_lineage_smoother_pulls_particles_onto_the_true_link():
    m = fork()
    est, sm = run("hybrid", m, fork_log(), particles=3000, mixture=False)
    assert all(on_link(sm["smoothed"][2:38], 2))
    # ... while before the node at B the filter's particles were shared between the branches
    f = filtering.start(filtering.make("hybrid", m, params("hybrid", particles=3000, mixture=False),
                                       np.random.default_rng(7)), "known", HybridPose(True, 0, 0.0, 0))
    for x in fork_log()[:30]:
        f.step(x)
    share = np.bincount(f.idx, minlength=4)[:3] / 3000
    assert np.all(np.abs(share - 1 / 3) < 0.05)


def test_fixed_lag_covering_the_log_is_the_whole_log_smoother():
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/tiny.map")
    _, meas, _ = simulate_in_memory(m, load_scenario(), np.random.default_rng(3), 60)

    def smoothed(lag):
        f = filtering.start(filtering.make("grid", m, params("grid"), np.random.default_rng(0)), "global")
        sm = f.smoother(lag)
        out = []
        for t, x in enumerate(meas):
            f.step(x)
            out += sm.record(t, x)
        return sorted(e for e in out + sm.finish() if e[0] == "smoothed")

    whole, lagged = smoothed(None), smoothed(1000)
    assert [t for _, t, _ in whole] == list(range(60)) == [t for _, t, _ in lagged]
    for (_, _, a), (_, _, b) in zip(whole, lagged):
        assert math.hypot(a.gx - b.gx, a.gy - b.gy) < 1e-9


@pytest.mark.parametrize("lag", [None, 7])
def test_smoothing_never_reads_the_truth(tmp_path, lag):
    """The stripped-truth test of the filters, for the smoothed estimates of every filter."""
    from pipeloc_cli.flows.localize import LocalizeSpec, localize_log
    from pipeloc_cli.logs.reader import open_log
    from pipeloc_cli.logs.writer import LogWriter

    log = tmp_path / "run.mcap"
    ok("simulate", "--map", "maps/tiny.map", "--seed", 2, "--steps", 40, "-o", log)
    bare = tmp_path / "bare.mcap"
    r = open_log(log)
    with open(bare, "wb") as f, LogWriter(f, r.metadata, r.true_map_bytes, r.believed_map_bytes) as w:
        for s in r.steps():
            w.write_step(s.measurement, None)
    spec = LocalizeSpec(filters=("grid", "hybrid", "continuous"), init="global", smooth=lag is None, lag=lag)
    outs = []
    for src in (log, bare):
        buf = io.BytesIO()
        localize_log(str(src), buf, spec)
        outs.append([(s.step, s.estimates) for s in open_log(io.BytesIO(buf.getvalue())).steps()])
    assert outs[0] == outs[1]
    names = set(outs[0][0][1])
    want = {"grid", "hybrid", "continuous", "grid.smoothed", "hybrid.smoothed", "continuous.smoothed"}
    assert names == (want | {"grid.viterbi"} if lag is None else want)
    assert len(outs[0]) == 40


def test_score_takes_a_smoothed_topic_as_one_more_filter(tmp_path):
    log = tmp_path / "run.mcap"
    est = tmp_path / "run.est.mcap"
    ok("simulate", "--map", "maps/tiny.map", "--seed", 2, "--steps", 30, "-o", log)
    ok("localize", log, "--filter", "grid", "--smooth", "-o", est)
    import json

    doc = json.loads(ok("score", est, "--json").output)
    assert set(doc["filters"]) == {"grid", "grid.smoothed", "grid.viterbi"}


def test_grid_smoother_keeps_operators_without_changing_an_estimate(monkeypatch):
    """The backward pass reuses the forward pass's operators of small supports: its estimates are bit for bit
    those of operators built again, over a log that crosses checkpoints and has wide and narrow beliefs."""
    import dataclasses

    import pipeloc_cli.filters.smoothing as smoothing
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/tiny.map")
    _, meas, _ = simulate_in_memory(m, load_scenario(), np.random.default_rng(5), 150)

    def smoothed(keep):
        monkeypatch.setattr(smoothing, "_KEEP_OPERATOR", keep)
        f = filtering.start(filtering.make("grid", m, params("grid"), np.random.default_rng(0)), "global")
        sm = smoothing.GridSmoother(f, None, viterbi=False, checkpoint=16)
        for t, x in enumerate(meas):
            f.step(x)
            sm.record(t, x)
        return [dataclasses.astuple(e) for _, _, e in sm.finish()]

    kept, built = smoothed(10**9), smoothed(-1)
    assert len(kept) == len(meas) and kept == built
