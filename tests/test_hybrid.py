"""The hybrid filter (paper section IV): each equation on hand-made maps."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.filters.base import Measurement
from pipeloc_cli.filters.hybrid import HybridFilter
from pipeloc_cli.network.model import HybridMap, HybridPose, wrap_angle

from conftest import params

QUIET = dict(sigma_psi=0.0, sigma_n=5.0, turn_weight="fixed", sigma_rho=1.0, sigma_g=5.0, epsilon_alpha=0.1,
             beta_p=0.0, beta_n=0.0, motion="gaussian")


def chain(lengths):
    """Nodes on the x axis joined in order by links of the given lengths."""
    xs = np.concatenate([[0.0], np.cumsum(lengths)])
    n = len(xs)
    return HybridMap.from_parts(np.column_stack([xs, np.zeros(n)]), np.arange(n - 1), np.arange(1, n))


def tee():
    """A T junction: node 0 at the centre; stem to the south, bar west-east, each 100 m."""
    xy = [[0, 0], [-100, 0], [100, 0], [0, -100]]
    return HybridMap.from_parts(xy, [1, 0, 3], [0, 2, 0])  # link 0: W->C, link 1: C->E, link 2: S->C


def hparams(M, **kw):
    """The hybrid filter's typed parameters: Table II under the variance reading, QUIET, then ``kw``."""
    return params("hybrid", particles=M, **{"noise_reading": "variance", **QUIET, **kw})


def filt(hmap, M=50, seed=0, **kw):
    return HybridFilter(hmap, hparams(M, **kw), np.random.default_rng(seed))


def test_particle_crosses_three_short_links_in_one_step():
    m = chain([1.0, 1.0, 1.0, 10.0])
    f = filt(m, M=4, mixture=False)
    f.init_known(HybridPose(False, 0, 0.5, 1))
    passed, arr = f._predict(4.0)  # 0.5 left in link 0, 1 + 1 in links 1 and 2, 1.5 into link 3
    assert np.all(passed == 3)
    assert np.all(f.idx == 3) and np.all(f.d == 1)
    np.testing.assert_allclose(f.x, 1.5)
    assert np.all(m.adj_link[arr] == 2)  # arrived at the last node by link 2


def test_backwards_particle_crosses_links_and_reaches_dead_end():
    m = chain([2.0, 2.0, 50.0])
    f = filt(m, M=3, mixture=False)
    f.init_known(HybridPose(False, 2, 1.0, -1))
    passed, _ = f._predict(4.0)  # 1 m to node 2, link 1 (2 m), 1 m into link 0 towards node 0
    assert np.all(passed == 2) and np.all(f.idx == 0) and np.all(f.d == -1)
    np.testing.assert_allclose(f.x, 1.0)
    passed, _ = f._predict(3.0)  # 1 m to the dead end at node 0, turn back, 2 m into link 0
    assert np.all(passed == 1) and np.all(f.idx == 0) and np.all(f.d == 1)
    np.testing.assert_allclose(f.x, 2.0)


def test_eq18_motion_noise_variance():
    m = chain([1e6])
    M = 20000
    f = filt(m, M=M, sigma_psi=0.2, mixture=False)
    f.init_known(HybridPose(False, 0, 1000.0, 1))
    f._predict(5.0)
    s = f.x - 1000.0
    var = 0.2 * 5.0
    # The sample variance of M normals lies within a 5-sigma chi-square band.
    assert abs(s.var(ddof=1) / var - 1) < 5 * math.sqrt(2 / (M - 1))
    assert abs(s.mean() - 5.0) < 5 * math.sqrt(var / M)


@pytest.mark.parametrize("reading", ["std", "variance"])
def test_eq18_noise_follows_the_reading(reading):
    """sigma_psi dx is the std of the move under the std reading, its variance under the variance reading (D1)."""
    m = chain([1e6])
    M = 20000
    f = filt(m, M=M, sigma_psi=0.2, mixture=False, noise_reading=reading)
    f.init_known(HybridPose(False, 0, 1000.0, 1))
    f._predict(5.0)
    var = (0.2 * 5.0) ** 2 if reading == "std" else 0.2 * 5.0
    assert abs((f.x - 1005.0).var(ddof=1) / var - 1) < 5 * math.sqrt(2 / (M - 1))


def test_drift_motion_follows_eq4_per_particle():
    """Under drift motion each particle's bias follows eq. 4 with the filter's u_psi, k_psi, and its move is
    dx (1 + b / dx_cmd): after one step b is uniform on (1 - k) u [-1, 1]; after many its variance tends to
    the AR(1)'s (1 - k) / (1 + k) u^2 / 3."""
    from scipy import stats

    m = chain([1e7])
    M, u, k = 20000, 2.0, 0.8
    f = filt(m, M=M, mixture=False, motion="drift", u_psi=u, k_psi=k, step_dx=5.0)
    f.init_known(HybridPose(False, 0, 0.0, 1))
    f._predict(5.0)
    b1 = f.b.copy()
    np.testing.assert_allclose(f.x, 5.0 + b1)
    assert stats.kstest(b1 / ((1 - k) * u), "uniform", args=(-1, 2)).pvalue > 1e-4
    x0 = f.x.copy()
    f._predict(2.5)  # a half step (stopped at a node): the bias scales with it
    np.testing.assert_allclose(f.x - x0, 2.5 * (1 + f.b / 5.0))
    np.testing.assert_allclose(f.b, k * b1 + (f.b - k * b1))  # the new bias builds on the old one
    for _ in range(60):
        f._predict(5.0)
    var = (1 - k) / (1 + k) * u**2 / 3
    assert abs(f.b.var(ddof=1) / var - 1) < 5 * math.sqrt(2 / (M - 1)) + 0.03  # 0.03: uniform fourth moment


def test_drift_survives_resampling_and_proposals_carry_the_mean_drift():
    """Resampling keeps each particle's drift with it; a proposal at a node gets the mean drift of the particles
    that gave the node its eq. 28 mass, weighted as they did. With u_psi = 0 eq. 4 is deterministic (b <- k b),
    so every drift after a step is known in advance."""

    def make():
        f = filt(tee(), M=400, mixture=True, motion="drift", u_psi=0.0, k_psi=0.5, step_dx=5.0, sigma_n=5.0)
        f.init_known(HybridPose(False, 0, 80.0, 1))
        f.b[:] = np.linspace(-4.0, 4.0, 400)
        return f

    g = make()
    g._predict(5.0)
    np.testing.assert_allclose(g.b, 0.5 * np.linspace(-4.0, 4.0, 400))
    np.testing.assert_allclose(g.x, 80.0 + 5.0 * (1 + g.b / 5.0))
    L = g._L[g.idx]
    p_node, _, _, p_b, _ = g._proposals(g.idx, g.x, L, 0.0)
    s2 = g.sigma_n**2 + g.sigma_g**2
    k0 = np.exp(-0.5 * (L - g.x) ** 2 / s2)  # node 0 is link 0's end
    assert set(p_node.tolist()) == {0}
    np.testing.assert_allclose(p_b, np.sum(k0 * g.b) / np.sum(k0))
    f = make()
    f.step(Measurement(5.0, 0.0, 0.0, True))
    allowed = np.concatenate([g.b, p_b])
    assert np.all(np.isclose(f.b[:, None], allowed[None, :], rtol=0, atol=1e-12).any(axis=1))


def test_auto_motion_follows_the_robot():
    assert filt(chain([10.0]), motion="auto", robot_motion="uniform").drift
    assert not filt(chain([10.0]), motion="auto", robot_motion="gaussian").drift
    assert filt(chain([10.0]), motion="drift", robot_motion="gaussian").drift


@pytest.mark.parametrize("reading", ["std", "variance"])
def test_eq23_kernel_follows_the_gyro(reading):
    """turn_weight: gyro: the kernel std of a measured turn is its eq. 5 std under the reading, sigma_rho
    per radian turned, plus the floor (D18); the exit probabilities at a tee are the kernel's ratios."""
    m = tee()
    sigma_rho, floor = 0.2, 0.05
    turn = -math.pi / 2
    f = filt(m, M=4000, mixture=False, sigma_n=1e-3, turn_weight="gyro", sigma_rho=sigma_rho, sigma_rho_min=floor,
             noise_reading=reading)
    rho = sigma_rho * abs(turn) + floor if reading == "std" else math.sqrt(sigma_rho * abs(turn) + floor**2)
    assert f.turn_kernel_std(turn) == pytest.approx(rho)
    assert f.turn_kernel_std(0.0) == pytest.approx(floor)  # straight through: only the floor
    f.init_known(HybridPose(False, 0, 95.0, 1))
    f.step(Measurement(5.0, 0.0, turn, True))
    other = math.exp(-((math.pi / 2) ** 2) / (2 * rho**2))
    np.testing.assert_allclose(f.last_w_reg, 0.5 * (1 + other))
    took = m.adj_link[m.adj_ptr[f.idx] + f.d - 1]
    p = 1 / (1 + other)
    assert abs(np.mean(took == 2) - p) < 5 * math.sqrt(p * (1 - p) / 4000) + 1e-12


@pytest.mark.parametrize("xi", [0.0, 2.0, 5.0, 9.0])
def test_eq19_transition_probability(xi):
    """P(transition) = exp(-xi^2 / 2 sigma_n^2): binomial 5-sigma bound."""
    m = chain([100.0, 100.0])
    M = 4000
    beta_p, eps = 0.2, 0.1
    f = filt(m, M=M, mixture=False, beta_p=beta_p, epsilon_alpha=eps)
    # Particles end the move xi metres before node 1 (x = 100 on link 0).
    f.init_known(HybridPose(False, 0, 100.0 - xi - 5.0, 1))
    f.step(Measurement(5.0, 0.0, None, True))
    trans = np.isclose(f.last_w_reg, 1 - beta_p)
    assert np.all(trans | np.isclose(f.last_w_reg, beta_p + eps))  # eq. 20: only the two values
    p = math.exp(-(xi**2) / (2 * 5.0**2))
    k = trans.sum()
    assert abs(k - M * p) <= 5 * math.sqrt(M * p * (1 - p)) + 1e-9


def test_eq20_weights_node_detection():
    m = chain([100.0, 100.0])
    beta_p, eps = 0.15, 0.1
    f = filt(m, M=2, mixture=False, beta_p=beta_p, epsilon_alpha=eps, sigma_n=1e-3)
    f.init_known(HybridPose(False, 0, 50.0, 1))
    f.x[:] = [95.0, 40.0]  # one reaches node 1 exactly, one stays mid-link
    f.step(Measurement(5.0, 0.0, None, True))
    np.testing.assert_allclose(f.last_w_reg, [1 - beta_p, beta_p + eps])


def test_eq21_weights_link_detection():
    m = chain([10.0, 100.0])
    beta_n, eps = 0.25, 0.1
    f = filt(m, M=3, mixture=False, beta_n=beta_n, epsilon_alpha=eps)
    f.init_known(HybridPose(False, 0, 0.0, 1))
    f.x[:] = [0.0, 8.0, 0.0]
    f.is_node[2] = True  # third particle leaves node 0 by link 0 (d = +1)
    f.idx[2] = 0
    f._any_node = True
    f.step(Measurement(5.0, 0.0, None, False))
    # Stayed in its link: 1 - beta_n; passed node 1 unseen: beta_n + eps; came from a node: 1 - beta_n.
    np.testing.assert_allclose(f.last_w_reg, [1 - beta_n, beta_n + eps, 1 - beta_n])


def test_eq23_turn_at_a_tee_picks_the_matching_branch():
    """Arriving from the west, a right turn (-90 deg) leaves by the stem (south), no turn by the bar (east)."""
    m = tee()
    sigma_rho = 0.3
    for turn, leave_link in [(-math.pi / 2, 2), (0.0, 1)]:
        f = filt(m, M=2000, mixture=False, sigma_n=1e-3, sigma_rho=sigma_rho)
        f.init_known(HybridPose(False, 0, 95.0, 1))
        f.step(Measurement(5.0, 0.0, turn, True))
        w = f.last_w_reg
        # eq. 23 averaged over the two other branches: heading error 0 for one, pi/2 for the other.
        expected = 0.5 * (1 + math.exp(-((math.pi / 2) ** 2) / (2 * sigma_rho**2)))
        np.testing.assert_allclose(w, expected)
        row = m.adj_ptr[f.idx] + f.d - 1
        took = m.adj_link[row]
        share = np.mean(took == leave_link)
        p = 1 / (1 + math.exp(-((math.pi / 2) ** 2) / (2 * sigma_rho**2)))
        assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / 2000)


def test_eq23_backwards_transition_gets_one_half():
    m = tee()
    f = filt(m, M=200, mixture=False, sigma_n=1e4)
    f.init_known(HybridPose(False, 1, 0.0, 1))  # leaving the centre eastwards; node 0 stays behind
    f.step(Measurement(1.0, 0.0, 0.3, True))
    # With sigma_n = 10 km every particle 1 m past the centre transitions (eq. 19: p = 1 - 5e-9) ...
    assert f.is_node.all() and np.all(f.idx == 0)
    # ... backwards: weight 1/2 (eq. 23, d > 0), still leaving by the link it was in.
    np.testing.assert_allclose(f.last_w_reg, 0.5)
    assert np.all(m.adj_link[m.adj_ptr[0] + f.d - 1] == 1)


def test_mixture_proposals_cover_every_direction_of_adjacent_nodes():
    m = tee()
    f = filt(m, M=10, mixture=True, sigma_n=5.0, sigma_g=5.0)
    f.init_known(HybridPose(False, 0, 40.0, 1))
    L = f._L[f.idx]
    p_node, p_d, p_w, _, _ = f._proposals(f.idx, f.x, L, 0.0)
    # Link 0 joins nodes 1 (degree 1) and 0 (degree 3): 2 * (1 + 3) proposals.
    assert len(p_node) == 8
    assert set(zip(p_node.tolist(), np.abs(p_d).tolist())) == {(0, 1), (0, 2), (0, 3), (1, 1)}
    # eq. 28: node mass = sigma_n / sqrt(sigma_n^2 + sigma_g^2) exp(-xi^2 / 2 (sigma_n^2 + sigma_g^2)).
    s2 = 50.0
    mass0 = 5.0 / math.sqrt(s2) * math.exp(-(60.0**2) / (2 * s2))
    back = p_w[len(p_w) // 2 :]  # the +k proposals carry the node's share times 1/2 (eq. 23)
    back_at_0 = back[p_node[len(p_w) // 2 :] == 0]
    np.testing.assert_allclose(back_at_0, mass0 / 6 * 0.5)


def test_mixture_proposes_only_where_the_weight_is_not_negligible():
    m = tee()
    f = filt(m, M=10, mixture=True)
    f.init_known(HybridPose(False, 0, 99.0, 1))
    p_node, _, _, _, _ = f._proposals(f.idx, f.x, f._L[f.idx], 0.0)
    assert set(p_node.tolist()) == {0}  # node 1 lies 99 m behind every particle


def test_noise_free_motion_tracks_exactly():
    """A robot driving W -> centre -> S with exact odometry and turns: the estimate is the truth."""
    m = tee()
    f = filt(m, M=100, sigma_rho=0.05, sigma_n=1.0)
    f.init_known(HybridPose(False, 0, 0.0, 1))
    for k in range(19):
        e = f.step(Measurement(5.0, 0.0, None, False))
        assert (e.is_node, e.index, e.d) == (False, 0, 1)
        assert e.x == pytest.approx(5.0 * (k + 1))
    e = f.step(Measurement(5.0, 0.0, -math.pi / 2, True))  # arrive at the centre, turn right onto the stem
    assert e.is_node and e.index == 0
    assert m.adj_link[m.adj_ptr[0] + e.d - 1] == 2
    assert (e.gx, e.gy) == (0.0, 0.0)
    assert e.theta == pytest.approx(-math.pi / 2)
    for k in range(10):
        e = f.step(Measurement(5.0, 0.0, None, False))
        assert (e.is_node, e.index, e.d) == (False, 2, -1)  # link 2 runs S -> C: travelling against it
        assert e.x == pytest.approx(100.0 - 5.0 * (k + 1))
        assert (e.gx, e.gy) == pytest.approx((0.0, -5.0 * (k + 1)))


def test_weights_never_nan_and_collapse_recovers():
    m = tee()
    f = filt(m, M=30, epsilon_alpha=0.0, beta_p=0.0, sigma_rho=1e-6, mixture=False, sigma_n=1e-3)
    f.init_known(HybridPose(False, 0, 10.0, 1))
    # A node detection where no particle can be at a node: every weight is beta_p + eps = 0.
    e = f.step(Measurement(5.0, 0.0, 1.0, True))
    assert f.n_recoveries == 1
    assert np.isfinite([e.x, e.gx, e.gy, e.theta, e.spread]).all()


def test_determinism_for_a_seed():
    m = tee()
    runs = []
    for _ in range(2):
        f = filt(m, M=200, seed=7, sigma_psi=0.3, sigma_rho=1.0)
        f.init_global()
        out = [f.step(Measurement(5.0, 0.0, (0.0 if k % 7 == 6 else None), k % 7 == 6)) for k in range(60)]
        runs.append(out)
    assert runs[0] == runs[1]


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    steps=st.lists(st.tuples(st.floats(0.0, 30.0), st.booleans(), st.floats(-3.2, 3.2) | st.none()), min_size=1, max_size=25),
)
def test_particles_stay_on_the_network(seed, steps):
    """Whatever the measurements, every particle is a valid hybrid pose and weights stay finite."""
    m = HybridMap.from_parts(
        [[0, 0], [30, 0], [30, 30], [0, 30], [60, 0]],
        [0, 1, 2, 3, 1, 4, 2],
        [1, 2, 3, 0, 4, 4, 2],
        geometries=[None, None, None, None, [[30, 0], [45, 10], [60, 0]], None, [[30, 30], [40, 40], [30, 40], [30, 30]]],
    )
    f = HybridFilter(m, hparams(64, sigma_psi=0.5), np.random.default_rng(seed))
    f.init_global()
    for dx, z, turn in steps:
        e = f.step(Measurement(dx, 0.0, turn if z else None, z))
        links = ~f.is_node
        assert np.all((f.x[links] >= 0) & (f.x[links] <= m.link_length[f.idx[links]] + 1e-9))
        assert np.all(np.abs(f.d[links]) == 1)
        nodes = f.is_node
        assert np.all((f.d[nodes] >= 1) & (f.d[nodes] <= m.degree[f.idx[nodes]]))
        assert np.isfinite([e.gx, e.gy, e.theta, e.spread]).all()
        assert abs(wrap_angle(e.theta)) <= math.pi


def test_kidnapped_robot_relocalizes_with_mixture_sampling():
    """Start the filter on the wrong link (where the robot will be 8 steps later, across a node):
    with mixture sampling it relocalizes (error under 25 m over the last 60 of 300 steps) in most
    trajectories, and fails more often without it."""
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.sim import robot
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    sc = load_scenario(None)
    ok = {True: 0, False: 0}
    trials = 0
    for seed in range(60):
        rng = np.random.default_rng(seed)
        start = robot.draw_start(m, sc, rng)
        data = list(robot.run(m, sc, rng, 300, start))
        ahead = data[7][1]
        if ahead["element"] != "link" or ahead["index"] == start.index:
            continue  # not on another link: no kidnapping to recover from
        trials += 1
        wrong = HybridPose(False, ahead["index"], ahead["x"], ahead["d"])
        for mixture in (True, False):
            f = HybridFilter(m, params("hybrid", sc, mixture=mixture, particles=100), np.random.default_rng(1000 + seed))
            f.init_known(wrong)
            err = []
            for meas, truth in data:
                e = f.step(Measurement(meas["dx"], meas["bend"], meas["turn"], meas["z"] == "node"))
                err.append(math.hypot(e.gx - truth["gx"], e.gy - truth["gy"]))
            ok[mixture] += bool(np.all(np.array(err[-60:]) < 25.0))
    assert trials >= 10
    assert ok[True] >= 2 * trials / 3
    assert ok[True] > ok[False]


@pytest.mark.parametrize("M", [1, 37, 1024])
def test_estimate_of_particles_on_links_takes_the_same_arithmetic_either_way(M):
    """The estimate of particles all on links (one gather of both cell tables) equals the general path's, bit for bit."""
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.mapfile import read_map

    hmap = read_map(bundled_map())
    f = HybridFilter(hmap, hparams(M), np.random.default_rng(M))
    f.init_global()
    x = f.x.copy()
    x[: M // 3] = f._L[f.idx[: M // 3]]  # at the far end exactly: the clamp of the last cell
    parts = (f.is_node, f.idx, x, f.d)
    fast, general = f.estimate_of(parts, None, any_node=False), f.estimate_of(parts, None, any_node=True)
    assert fast == general


@pytest.mark.parametrize("motion", ["gaussian", "drift"])
def test_the_one_call_step_without_a_detection_is_the_general_steps(motion):
    """Where some particle passed a node and none was detected, the step is one kernel call
    (hybridstep.missed_resample) when every step resamples; the general path composes the same equations:
    the two give the same particles, weights and estimates, bit for bit, from the same seed."""
    grid_xy = [(60.0 * i, 45.0 * k) for k in range(4) for i in range(4)]
    u = [a for a in range(16) if a % 4 < 3] + list(range(12))
    v = [a + 1 for a in range(16) if a % 4 < 3] + [a + 4 for a in range(12)]
    hmap = HybridMap.from_parts(grid_xy, u, v)
    rng = np.random.default_rng(5)
    meas = [Measurement(dx=float(rng.uniform(2.0, 9.0)), turn=float(rng.normal(0, 1.5)) if z else None, z_node=z)
            for z in rng.random(300) < 0.1]
    runs = []
    for fused in (True, False):
        f = filt(hmap, M=200, seed=3, sigma_psi=0.05, beta_n=0.1, beta_p=0.05, motion=motion, u_psi=0.5, k_psi=0.5)
        f.init_global()
        f._resample_each_step = fused
        runs.append([(f.step(m), f.idx.copy(), f.x.copy(), f.d.copy(), f.b.copy(), f.last_w_reg) for m in meas])
    passed_steps = 0
    for a, b in zip(*runs):
        assert a[0] == b[0]
        for p, q in zip(a[1:5], b[1:5]):
            assert np.array_equal(p, q)
        assert (a[5] is None) == (b[5] is None) and (a[5] is None or np.array_equal(a[5], b[5]))
        passed_steps += a[5] is not None
    assert passed_steps > 100  # the one-call path ran, many times


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.integers(1, 600), st.integers(1, 400))
def test_turn_kernel_of_each_arrival_is_its_rows_own(seed, n, distinct):
    """Eq. 22-23's exponents are computed once per distinct arrival row (a hash table finds them): every
    arrival gets its own row's, as if it had arrived alone, and the distinct rows are each counted once."""
    from pipeloc_cli.filters import hybridstep
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.mapfile import read_map

    m = read_map(bundled_map())
    rng = np.random.default_rng(seed)
    row_node = np.repeat(np.arange(m.n_nodes), m.degree)
    K = int(m.degree.max())
    pool = rng.choice(len(row_node), size=min(distinct, len(row_node)), replace=False)
    arr = pool[rng.integers(0, len(pool), n)]
    turn, rho = float(rng.uniform(-3, 3)), float(rng.uniform(0.05, 1.0))

    def exponents(a):
        inv, rows = np.empty(len(a), dtype=np.int64), np.empty((len(a), K), dtype=np.int64)
        valid, arg = np.empty((len(a), K), dtype=bool), np.empty((len(a), K))
        n_u = hybridstep.turn_exponents(a, turn, rho, row_node, m.degree, m.adj_ptr, m.adj_heading_out, inv, rows,
                                        valid, arg)
        return n_u, inv, rows, valid, arg

    n_u, inv, rows, valid, arg = exponents(arr)
    assert n_u == len(np.unique(arr)) and inv.min() >= 0 and inv.max() < n_u
    for i in rng.integers(0, n, 20):
        _, _, r1, v1, a1 = exponents(arr[i:i + 1])
        assert np.array_equal(rows[inv[i]], r1[0]) and np.array_equal(valid[inv[i]], v1[0])
        assert np.array_equal(arg[inv[i]], a1[0])


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(1, 3000), st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.2, 0.9]))
def test_the_estimate_is_its_definition(M, seed, at_nodes):
    """The estimate of equally weighted particles, the filter's every step: the mode (D13), its pose (eq. 2), the
    median distance (numpy.partition's middle value, by rank M // 2) and the share within the radius of at most
    1024 particles, evenly strided, each at the centre of its 1 m cell; with many particles at nodes, many
    distances are equal."""
    from pipeloc_cli.filters.base import share_within
    from pipeloc_cli.filters.hybrid import _strided
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.mapfile import read_map

    hmap = read_map(bundled_map())
    rng = np.random.default_rng(seed)
    f = HybridFilter(hmap, hparams(M), rng)
    f.init_global()
    f.is_node[rng.random(M) < at_nodes] = True
    f.idx[f.is_node] = rng.integers(0, min(hmap.n_nodes, 5), int(f.is_node.sum()))  # a few nodes: ties
    is_node, idx, x, d = snap = f.snapshot()
    got = f.estimate_of(snap)  # equal weights: the step's own kernel
    est = f._cells_of.pose_mode(is_node, idx, x, d, None, True)
    gx, gy, _ = hmap.pose_at(*est)
    s = _strided(len(idx), 1024)
    c = f._fine.cells(is_node[s], idx[s], x[s], True)
    dist = np.sqrt((f._fine.cx[c] - gx) ** 2 + (f._fine.cy[c] - gy) ** 2)
    assert (got.is_node, got.index, got.x, got.d) == tuple(est)
    assert (got.gx, got.gy) == (gx, gy)
    assert got.spread == np.partition(dist, len(dist) // 2)[len(dist) // 2]
    assert got.confidence == share_within(dist, f.radius)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(1, 3000), st.integers(0, 2**32 - 1), st.booleans())
def test_the_weighted_estimate_is_its_definition(M, seed, counts):
    """A smoother's copy counts (zeros left out) and ESS weights: the weighted mode (D13), its pose (eq. 2),
    the weighted median distance and weighted share within the radius of at most 1024 particles, evenly
    strided, each at the centre of its 1 m cell (numpy's stable cumulative sum)."""
    from pipeloc_cli.filters.base import share_within
    from pipeloc_cli.filters.hybrid import _strided
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.mapfile import read_map

    hmap = read_map(bundled_map())
    rng = np.random.default_rng(seed)
    f = HybridFilter(hmap, hparams(M), rng)
    f.init_global()
    f.is_node[rng.random(M) < 0.2] = True  # some at nodes
    f.idx[f.is_node] = rng.integers(0, hmap.n_nodes, int(f.is_node.sum()))
    snap = f.snapshot()
    if counts:
        w = rng.integers(0, 3, M)
        w[0] = max(w[0], 1)
        got = f.estimate_of_counts(snap, w)
        keep = np.flatnonzero(w)
    else:
        w = rng.random(M) * (rng.random(M) < 0.9)
        w[0] = max(w[0], 0.1)
        got = f.estimate_of(snap, w)
        keep = np.arange(M)
    is_node, idx, x, d = (a[keep] for a in snap)
    ww = np.asarray(w, dtype=np.float64)[keep]
    est = f._cells_of.pose_mode(is_node, idx, x, d, ww, True)
    gx, gy, _ = hmap.pose_at(*est)
    s = _strided(len(idx), 1024)
    c = f._fine.cells(is_node[s], idx[s], x[s], True)
    dist = np.sqrt((f._fine.cx[c] - gx) ** 2 + (f._fine.cy[c] - gy) ** 2)
    o = np.argsort(dist, kind="stable")
    cw = np.cumsum(ww[s][o])
    assert (got.is_node, got.index, got.x, got.d) == tuple(est)
    assert (got.gx, got.gy) == (gx, gy)
    assert got.spread == dist[o][min(int(np.searchsorted(cw, 0.5 * cw[-1])), len(cw) - 1)]
    assert got.confidence == share_within(dist, f.radius, ww[s])
