"""The simulated robot against its models: eq. 3, eq. 4, eq. 5, detection rates, and the network."""

import copy
import inspect
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipeloc_cli.errors import ScenarioError
from pipeloc_cli.network.model import HybridPose
from pipeloc_cli.network.model import HybridMap, wrap_angle
from pipeloc_cli.sim.robot import draw_start, run
from pipeloc_cli.scenario import load_scenario

P = 1e-6  # two-sided tail probability of every statistical bound below


def scenario(noise_reading="variance", **robot):
    s = copy.deepcopy(load_scenario())
    s["robot"].update(robot)
    s["noise_reading"] = noise_reading
    return s


def simulate(m, s, steps, start, seed=0):
    rng = np.random.default_rng(seed)
    return list(run(m, s, rng, steps, start))


def chi2_ok(sum_sq_normalised, n):
    """sum of n squared standard normals within the two-sided chi-square(n) bound."""
    return stats.chi2.ppf(P / 2, n) <= sum_sq_normalised <= stats.chi2.isf(P / 2, n)


def binom_ok(k, n, p):
    return stats.binom.ppf(P / 2, n, p) <= k <= stats.binom.isf(P / 2, n, p)


# ------------------------------------------------------------------ maps
def straight(length=1e6):
    return HybridMap.from_parts([[0, 0], [length, 0]], [0], [1])


def square(side=12.0):
    """Four degree-2 corners: every node arrival is a right-angle turn."""
    return HybridMap.from_parts([[0, 0], [side, 0], [side, side], [0, side]], [0, 1, 2, 3], [1, 2, 3, 0])


def square_loop(side=10.0):
    """One node and one self-loop whose polyline has three right-angle bends."""
    g = [[0, 0], [side, 0], [side, side], [0, side], [0, 0]]
    return HybridMap.from_parts([[0, 0]], [0], [0], geometries=[g])


def dead_ends(length=12.0):
    return HybridMap.from_parts([[0, 0], [length, 0]], [0], [1])


def random_map(rng):
    """A connected multigraph with curved links, parallel links, a self-loop and odd length columns."""
    n = int(rng.integers(2, 10))
    xy = rng.uniform(0, 100, (n, 2))
    u = [int(rng.integers(0, i)) for i in range(1, n)]
    v = list(range(1, n))
    for _ in range(int(rng.integers(0, 4))):
        a, b = rng.integers(0, n, 2)
        if a != b:
            u.append(int(a))
            v.append(int(b))
    geoms = []
    for a, b in zip(u, v):
        k = int(rng.integers(0, 4))
        geoms.append(None if k == 0 else np.vstack([xy[a], rng.uniform(0, 100, (k, 2)), xy[b]]))
    if rng.random() < 0.5:  # a self-loop needs a polyline
        c = int(rng.integers(0, n))
        u.append(c)
        v.append(c)
        geoms.append(np.vstack([xy[c], xy[c] + rng.uniform(5, 30, 2), xy[c] + [rng.uniform(5, 30), 0], xy[c]]))
    m0 = HybridMap.from_parts(xy, u, v, geometries=geoms)
    scale = np.where(rng.random(len(u)) < 0.3, rng.uniform(0.5, 2.0, len(u)), 1.0)
    return HybridMap.from_parts(xy, u, v, link_length=m0.poly_length * scale, geometries=geoms)


# --------------------------------------------------------------- eq. 3
@pytest.mark.parametrize("reading, sigma_x, variance", [("variance", 0.3, 0.3 * 5.0), ("std", 0.1, (0.1 * 5.0) ** 2)])
def test_gaussian_steps_have_the_eq3_variance(reading, sigma_x, variance):
    n = 4000
    out = simulate(straight(), scenario(reading, sigma_x=sigma_x), n, HybridPose(False, 0, 0.0, 1))
    v = np.array([t["distance"] for _, t in out]) - 5.0
    assert all(m["dx"] == 5.0 and m["z"] == "link" and m["turn"] is None for m, _ in out)
    assert chi2_ok(np.sum(v**2) / variance, n)
    # the truth follows the true distance along the pipe (d = +1)
    x = np.array([t["x"] for _, t in out])
    np.testing.assert_allclose(np.diff(x), v[1:] + 5.0, atol=1e-6)


# --------------------------------------------------------------- eq. 4
def test_integrated_uniform_noise_follows_eq4():
    n, k_v, u_x = 20000, 0.8, 1.0
    s = scenario(motion_noise="uniform", k_v=k_v, u_x=u_x)
    out = simulate(straight(), s, n, HybridPose(False, 0, 0.0, 1))
    v = np.array([t["distance"] for _, t in out]) - 5.0
    assert all(m["dx"] == 5.0 for m, _ in out)
    # innovations: v_t = k_v v_{t-1} + (1 - k_v) u_t with v_0 = 0, u_t ~ U[-u_x, u_x]
    u = (v - k_v * np.concatenate([[0.0], v[:-1]])) / (1 - k_v)
    assert np.all(np.abs(u) <= u_x + 1e-9)
    assert stats.kstest(u / u_x, stats.uniform(-1, 2).cdf).pvalue > P
    # lag-1 autocorrelation near k_v: standard error sqrt((1 - k_v^2) / n) (Bartlett)
    vc = v - v.mean()
    r1 = np.sum(vc[1:] * vc[:-1]) / np.sum(vc**2)
    assert abs(r1 - k_v) < 5 * math.sqrt((1 - k_v**2) / n)
    # stationary variance (1 - k_v)^2 (u_x^2 / 3) / (1 - k_v^2); the Gaussian-innovation standard error
    # 2 (1 + k^2) / (1 - k^2) / n bounds it (uniform innovations have negative excess kurtosis)
    model = (1 - k_v) ** 2 * (u_x**2 / 3) / (1 - k_v**2)
    se = model * math.sqrt(2 * (1 + k_v**2) / (1 - k_v**2) / n)
    assert abs(np.mean(v**2) - model) < 5 * se


# --------------------------------------------------------------- eq. 5
@pytest.mark.parametrize("reading", ["variance", "std"])
def test_turn_noise_at_right_angle_turns(reading):
    sigma_theta = 0.1
    out = simulate(square(), scenario(reading, sigma_theta=sigma_theta), 6000, HybridPose(False, 0, 3.0, 1))
    w, prev = [], out[0][1]["theta"]
    for m, t in out[1:]:
        if t["event"] == "node":
            dtheta = float(wrap_angle(t["theta"] - prev))  # prev: heading along the straight arriving link
            assert abs(abs(dtheta) - math.pi / 2) < 1e-12
            w.append(m["turn"] - dtheta)
        else:
            assert m["turn"] is None and m["bend"] == 0.0
        prev = t["theta"]
    var = (sigma_theta * math.pi / 2) ** 2 if reading == "std" else sigma_theta * math.pi / 2
    assert len(w) > 1500
    assert chi2_ok(np.sum(np.square(w)) / var, len(w))


@pytest.mark.parametrize("d", [1, -1])
def test_bends_along_a_polyline_each_get_eq5_noise(d):
    sigma_theta = 0.2
    side = 10.0
    m = square_loop(side)
    out = simulate(m, scenario(sigma_theta=sigma_theta), 8000, HybridPose(False, 0, 1.0, d))
    verts = np.array([side, 2 * side, 3 * side])
    p = 1.0
    e2, count = 0.0, 0
    for meas, t in out:
        if d > 0:
            q = 4 * side if t["element"] == "node" else t["x"]
            k = int(np.sum((verts > p) & (verts <= q)))
        else:
            q = 0.0 if t["element"] == "node" else t["x"]
            k = int(np.sum((verts > q) & (verts <= p)))
        err = meas["bend"] - d * k * math.pi / 2  # each bend of the square is +pi/2 for d = +1, -pi/2 for d = -1
        if k == 0:
            assert meas["bend"] == 0.0
        else:
            e2 += err**2 / (k * sigma_theta * math.pi / 2)
            count += 1
        if t["element"] == "node":
            # the self-loop's other end: on round the same way (incidence 1 is x = 0, 2 is x = length)
            assert t["d"] == (1 if d > 0 else 2)
            p = 0.0 if d > 0 else 4 * side
        else:
            p = t["x"]
    assert count > 1000
    assert chi2_ok(e2, count)


def test_shortened_step_odometry_noise_scales_with_the_step():
    # sides of 12 m: the step that stops at a corner is about 2 m; small noise so odometry is never clipped at 0
    sigma_x = 0.02
    out = simulate(square(), scenario(sigma_x=sigma_x), 8000, HybridPose(False, 0, 0.0, 1))
    z = [
        (m["dx"] - t["distance"]) / math.sqrt(sigma_x * t["distance"])
        for m, t in out
        if t["event"] == "node" and t["distance"] > 0.5
    ]
    assert len(z) > 2000
    assert chi2_ok(np.sum(np.square(z)), len(z))
    assert all(m["dx"] == 5.0 for m, t in out if t["event"] != "node")


def test_shortened_step_under_uniform_noise_carries_the_scaled_bias():
    u_x, dx = 1.0, 5.0
    out = simulate(square(), scenario(motion_noise="uniform", u_x=u_x), 3000, HybridPose(False, 0, 0.0, 1))
    nodes = [(m["dx"], t["distance"]) for m, t in out if t["event"] == "node"]
    assert len(nodes) > 300
    for odo, r in nodes:
        assert abs(odo - r) <= r * u_x / dx + 1e-12  # |v_t| <= u_x, scaled by r / dx


# ------------------------------------------------------- detection errors
def test_false_positive_rate():
    n, beta_p = 20000, 0.2
    out = simulate(straight(), scenario(beta_p=beta_p), n, HybridPose(False, 0, 0.0, 1))
    fp = [(m, t) for m, t in out if t["event"] == "false_positive"]
    assert binom_ok(len(fp), n, beta_p)
    for m, t in fp:
        assert m["z"] == "node" and m["turn"] == 0.0 and m["dx"] == 5.0 and t["element"] == "link"
    for m, t in out:
        if t["event"] == "none":
            assert m["z"] == "link" and m["turn"] is None


def test_false_negative_rate_and_missed_turns_unmeasured():
    beta_n = 0.3
    out = simulate(square(side=12.0), scenario(beta_n=beta_n), 6000, HybridPose(False, 0, 0.0, 1))
    # sides of 12 m and steps below 12 m: a step meets at most one corner
    assert max(t["distance"] for _, t in out) < 12.0
    missed = [(m, t) for m, t in out if t["event"] == "missed_node"]
    detected = sum(t["event"] == "node" for _, t in out)
    assert binom_ok(len(missed), len(missed) + detected, beta_n)
    prev = {t["step"]: t for _, t in out}
    for m, t in missed:
        assert m["z"] == "link" and m["turn"] is None and m["bend"] == 0.0 and m["dx"] == 5.0
        assert t["element"] == "link"
        before = prev.get(t["step"] - 1)
        if before is not None:  # the unmeasured right-angle turn happened
            assert abs(abs(float(wrap_angle(t["theta"] - before["theta"]))) - math.pi / 2) < 1e-12


def test_no_detection_errors_at_zero_rates():
    out = simulate(square(), scenario(), 2000, HybridPose(False, 0, 0.0, 1))
    assert {t["event"] for _, t in out} == {"node", "none"}


# ------------------------------------------------------------ topology
def test_dead_end_turns_back_by_pi():
    m = dead_ends(12.0)
    out = simulate(m, scenario(sigma_theta=0.0), 300, HybridPose(False, 0, 6.0, 1))
    prev = out[0][1]
    n_nodes = 0
    for meas, t in out[1:]:
        if t["event"] == "node":
            n_nodes += 1
            assert meas["turn"] == math.pi
            assert abs(float(wrap_angle(t["theta"] - prev["theta"] - math.pi))) < 1e-12
            assert t["d"] == 1  # the only incidence
        prev = t
    assert n_nodes > 50


def _link_entry(m, t):
    """(link, x, d) the robot leaves a node truth by."""
    slot = int(m.adj_ptr[t["index"]]) + t["d"] - 1
    l = int(m.adj_link[slot])
    return (l, 0.0, 1) if m.adj_end[slot] == 0 else (l, float(m.link_length[l]), -1)


def check_trajectory(m, out, misses=False):
    """Truth on the network (eq. 2), no reversing inside a pipe, no U-turn at a junction.

    With ``misses`` (beta_n > 0) a step that ends at a node may have passed others, so its arrival is unknown.
    """
    truth = [t for _, t in out]
    is_node = np.array([t["element"] == "node" for t in truth])
    idx = np.array([t["index"] for t in truth])
    x = np.array([t["x"] for t in truth])
    d = np.array([t["d"] for t in truth])
    g = np.array([[t["gx"], t["gy"], t["theta"]] for t in truth])
    ref = m.to_global(is_node, idx, x, d)
    np.testing.assert_allclose(g[:, :2], ref[:, :2], atol=1e-7)
    assert np.all(np.abs(wrap_angle(g[:, 2] - ref[:, 2])) < 1e-9)
    _, _, off = m.locate(g[:, :2])
    assert np.all(off < 1e-6)
    lk = ~is_node
    assert np.all((x[lk] >= 0) & (x[lk] <= m.link_length[idx[lk]]))
    assert np.all(np.isin(d[lk], [-1, 1]))
    assert np.all((d[is_node] >= 1) & (d[is_node] <= m.degree[idx[is_node]]))
    assert all(t["distance"] >= 0 for t in truth)
    for a, b in zip(truth, truth[1:]):
        if b["event"] not in ("none", "false_positive") or b["element"] != "link":
            continue
        # a step inside one link: same link, same direction, x moved by d * distance
        la, xa, da = _link_entry(m, a) if a["element"] == "node" else (a["index"], a["x"], a["d"])
        assert b["index"] == la and b["d"] == da
        assert (b["x"] - xa) * da >= -1e-9
        assert abs(b["x"] - xa - da * b["distance"]) < 1e-6
    for a, b in zip(truth, truth[1:]):
        if misses or b["event"] != "node":
            continue
        # arriving at the end of a's link: the robot leaves by another incidence unless a dead end (D5)
        la, _, da = _link_entry(m, a) if a["element"] == "node" else (a["index"], a["x"], a["d"])
        arrive = int(m.link_end_slot[la, 1 if da > 0 else 0])
        first = int(m.adj_ptr[b["index"]])
        assert first <= arrive < int(m.adj_ptr[b["index"] + 1])
        assert (first + b["d"] - 1 != arrive) == (m.degree[b["index"]] > 1)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    noise=st.sampled_from(["gaussian", "uniform"]),
    beta_p=st.sampled_from([0.0, 0.3]),
    dx=st.sampled_from([5.0, 20.0]),
)
def test_robot_stays_on_the_network_and_never_turns_round_in_a_pipe(seed, noise, beta_p, dx):
    rng = np.random.default_rng(seed)
    m = random_map(rng)
    s = scenario(motion_noise=noise, beta_p=beta_p, dx=dx)
    start = draw_start(m, s, rng)
    check_trajectory(m, list(run(m, s, rng, 300, start)))


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), beta_n=st.sampled_from([0.2, 0.7]))
def test_missed_nodes_keep_the_robot_on_the_network(seed, beta_n):
    rng = np.random.default_rng(seed)
    m = random_map(rng)
    s = scenario(beta_n=beta_n, dx=30.0)  # long steps pass several nodes
    out = list(run(m, s, rng, 300, draw_start(m, s, rng)))
    check_trajectory(m, out, misses=True)
    for meas, t in out:
        assert (meas["turn"] is None) == (meas["z"] == "link")
        assert (t["event"] == "missed_node") <= (meas["z"] == "link")


# ----------------------------------------------------------- start pose
def test_random_start_is_uniform_over_length():
    m = HybridMap.from_parts([[0, 0], [1, 0], [10, 0], [13, 0]], [0, 2], [1, 3])  # lengths 1 and 3
    rng = np.random.default_rng(5)
    s = scenario()
    starts = [draw_start(m, s, rng) for _ in range(4000)]
    assert all(not p.is_node and 0 <= p.x <= m.link_length[p.index] and p.d in (1, -1) for p in starts)
    assert binom_ok(sum(p.index == 0 for p in starts), 4000, 0.25)
    assert binom_ok(sum(p.d == 1 for p in starts), 4000, 0.5)
    assert binom_ok(sum(p.x < 1.5 for p in starts if p.index == 1), sum(p.index == 1 for p in starts), 0.5)


def test_given_start_is_checked_against_the_map():
    m = HybridMap.from_parts([[0, 0], [10, 0]], [0], [1], link_id=["Pipe1"])
    s = load_scenario(overrides=["start={link: Pipe1, x: 2.5, d: -1}"])
    assert draw_start(m, s, np.random.default_rng(0)) == HybridPose(False, 0, 2.5, -1)
    with pytest.raises(ScenarioError, match=r"^start\.link: no link 'Pipe2' in the map \(did you mean 'Pipe1'\?\)"):
        draw_start(m, load_scenario(overrides=["start.link=Pipe2"]), np.random.default_rng(0))
    with pytest.raises(ScenarioError, match=r"^start\.link: no link 'X' in the map$"):
        draw_start(m, load_scenario(overrides=["start.link=X"]), np.random.default_rng(0))
    with pytest.raises(ScenarioError, match=r"^start\.x: 11 m is beyond the end of link 'Pipe1'"):
        draw_start(m, load_scenario(overrides=["start={link: Pipe1, x: 11}"]), np.random.default_rng(0))


def test_start_at_a_node_leaves_by_its_incidence():
    m = square()
    out = simulate(m, scenario(), 1, HybridPose(True, 0, 0.0, 2))
    slot = int(m.adj_ptr[0]) + 1
    assert out[0][1]["index"] == int(m.adj_link[slot])


# -------------------------------------------------------- determinism
def test_same_seed_same_trajectory():
    rng = np.random.default_rng(11)
    m = random_map(rng)
    s = scenario(beta_p=0.1, beta_n=0.1, motion_noise="uniform")

    def go(seed):
        r = np.random.default_rng(seed)
        return list(run(m, s, r, 500, draw_start(m, s, r)))

    assert go(3) == go(3)
    assert go(3) != go(4)


def test_run_is_a_lazy_generator():
    it = run(straight(), scenario(), np.random.default_rng(0), 10**15, HybridPose(False, 0, 0.0, 1))
    assert inspect.isgenerator(it)
    first = [next(it) for _ in range(3)]
    assert [m["step"] for m, _ in first] == [1, 2, 3]


def test_false_positives_do_not_change_the_path():
    rng = np.random.default_rng(2)
    m = random_map(rng)
    start = draw_start(m, scenario(), rng)
    a = simulate(m, scenario(beta_p=0.0), 400, start, seed=8)
    b = simulate(m, scenario(beta_p=0.4), 400, start, seed=8)
    assert [t for _, t in a] == [dict(t, event="none" if t["event"] == "false_positive" else t["event"]) for _, t in b]
    assert any(t["event"] == "false_positive" for _, t in b)


def test_missed_count_matches_the_false_negative_rate():
    """Every node reached is either detected or counted in `missed`; the share missed is beta_n
    within a binomial 5-sigma bound."""
    import math

    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.sim import robot as R
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    beta_n = 0.3
    sc = load_scenario(None, ("robot.beta_n=0.3",))
    rng = np.random.default_rng(4)
    steps = list(R.run(m, sc, rng, 4000, R.draw_start(m, sc, rng)))
    detected = sum(t["event"] == "node" for _, t in steps)
    missed = sum(t["missed"] for _, t in steps)
    assert all(t["missed"] == 0 for _, t in steps if t["event"] in ("none", "false_positive"))
    n = detected + missed
    assert abs(missed - beta_n * n) <= 5 * math.sqrt(n * beta_n * (1 - beta_n))
