"""The grid filter: the exact filter of the hybrid model (eq. 18-23) on cells of the network."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.filters.base import Measurement
from pipeloc_cli.filters.grid import GridFilter
from pipeloc_cli.filters.gridstep import Belief
from pipeloc_cli.filters.hybrid import HybridFilter
from pipeloc_cli.network.model import HybridMap, HybridPose

from conftest import params

QUIET = dict(sigma_n=5.0, turn_weight="fixed", sigma_rho=0.3, epsilon_alpha=0.1, beta_p=0.0, beta_n=0.0)


def grid(hmap, cell=1.0, prune=0.0, reading="std", **kw):
    p = params("grid", cell=cell, prune=prune, noise_reading=reading, **{**QUIET, "sigma_psi": 0.2, **kw})
    return GridFilter(hmap, p, np.random.default_rng(0))


def chain(lengths):
    xs = np.concatenate([[0.0], np.cumsum(lengths)])
    return HybridMap.from_parts(np.column_stack([xs, np.zeros(len(xs))]), np.arange(len(xs) - 1), np.arange(1, len(xs)))


def tee():
    """A T junction: node 0 at the centre; stem to the south, bar west-east, each 100 m."""
    return HybridMap.from_parts([[0, 0], [-100, 0], [100, 0], [0, -100]], [1, 0, 3], [0, 2, 0])


def link_moments(f, link=0):
    links, xs, _ = f.cells.poses(f.belief.cells)
    on = links == link
    w, x = f.belief.p[on], xs[on]
    m = np.sum(w * x) / w.sum()
    return m, np.sum(w * (x - m) ** 2) / w.sum(), w.sum()


@pytest.mark.parametrize("h", [0.5, 1.0])
def test_one_straight_link_is_a_gaussian_moving_along_it(h):
    """z = L on a long link: the posterior is eq. 18's Gaussian walk: mean x0 + n dx, variance n sigma^2 (the
    kernel's variance is reduced by h^2/12 for the rounding to cell centres, so the grid keeps the model's)."""
    f = grid(chain([2000.0]), cell=h, sigma_psi=0.2)
    f.init_known(HybridPose(False, 0, 100.0 + h / 2, 1))
    n = 40
    for _ in range(n):
        f.step(Measurement(5.0, 0.0, None, False))
    mean, var, _ = link_moments(f)
    sigma = 0.2 * 5.0
    # The rounded Gaussian kernel has mean mu and variance sigma_eff^2 + h^2/12 = sigma^2 (Sheppard's
    # correction, exact up to exp(-2 pi^2 sigma^2 / h^2)): n steps give the model's moments.
    assert mean == pytest.approx(100.0 + h / 2 + n * 5.0, abs=1e-3)
    assert var == pytest.approx(n * sigma**2, rel=2e-3)


def test_probability_is_conserved_by_the_motion():
    """With every weight 1 (beta 0, epsilon_alpha 1 for z = L) a step only moves mass: the total stays 1."""
    f = grid(tee(), sigma_psi=0.3, epsilon_alpha=1.0)
    f.init_global()
    for dx in (5.0, 2.5, 7.0, 0.0):
        op = f.operator(f.belief, Measurement(dx, 0.0, None, False))
        out = op.forward(f.belief.p, f.belief.q)
        assert out.total == pytest.approx(1.0, abs=1e-12)
        assert np.all(np.isfinite(out.p)) and np.all(out.p >= 0)
        f.step(Measurement(dx, 0.0, None, False))


def test_missed_node_is_penalized_by_eq21():
    """Mass that crosses a node the robot did not detect gets beta_n + epsilon_alpha against 1 - beta_n."""
    m = chain([50.0, 100.0])
    beta_n, eps = 0.2, 0.1
    f = grid(m, sigma_psi=0.3, beta_n=beta_n, epsilon_alpha=eps)
    f.init_known(HybridPose(False, 0, 47.5, 1))  # 2.5 m before node 1: half the mass crosses it in a 2.5 m step
    before = f.operator(f.belief, Measurement(2.5, 0.0, None, False))
    f.step(Measurement(2.5, 0.0, None, False))
    link, _, _ = f.cells.poses(f.belief.cells)
    crossed = f.belief.p[link == 1].sum()
    stayed = f.belief.p[link == 0].sum()
    # before the update: P(cross) from the kernel, weights (beta_n + eps) and (1 - beta_n)
    g = before.g
    p_cross = g[3:].sum()  # from the cell centre at 47.5 + ... the moves of 3 cells or more pass x = 50
    expect = p_cross * (beta_n + eps) / (p_cross * (beta_n + eps) + (1 - p_cross) * (1 - beta_n))
    assert crossed == pytest.approx(expect, rel=1e-9)
    assert crossed + stayed == pytest.approx(1.0)


def test_tee_turn_exit_probabilities_match_eq23():
    """Arriving at a tee from the west with a measured right turn: the node states' masses are the eq. 23
    kernel of each exit over the exits (D11), the no-turn exit east and the right turn south."""
    m = tee()
    rho = 0.3
    f = grid(m, sigma_psi=0.05, sigma_n=0.5, sigma_rho=rho)
    f.init_known(HybridPose(False, 0, 95.5, 1))  # 4.5 m before the centre
    f.step(Measurement(4.5, 0.0, -math.pi / 2, True))
    rows, q = f.belief.rows, f.belief.q
    at_centre = f.cells.row_node[rows] == 0
    links = m.adj_link[rows[at_centre]]
    mass = {int(l): float(v) for l, v in zip(links, q[at_centre])}
    k_south = 1.0  # heading error 0
    k_east = math.exp(-((math.pi / 2) ** 2) / (2 * rho**2))
    assert mass[2] / mass[1] == pytest.approx(k_south / k_east, rel=1e-9)


def test_adjoint_is_the_transpose():
    """<A x, y> = <x, A^T y> for the step operator: every measurement kind, random beliefs (the backward pass of
    smoothing is exact only if this holds)."""
    m = HybridMap.from_parts([[0, 0], [30, 0], [30, 30], [0, 30], [60, 0]], [0, 1, 2, 3, 1, 4], [1, 2, 3, 0, 4, 4])
    f = grid(m, sigma_psi=0.4)
    rng = np.random.default_rng(1)
    f.init_global()
    for meas in (Measurement(5.0, 0.0, None, False), Measurement(3.0, 0.0, 1.2, True), Measurement(4.0, 0.0, None, True)):
        cells = np.sort(rng.choice(f.cells.n_cells, 40, replace=False))
        rows = np.sort(rng.choice(len(m.adj_link), 5, replace=False))
        x = Belief(cells, rng.random(40), rows, rng.random(5))
        op = f.operator(x, meas)
        ax = op.forward(x.p, x.q)
        y = Belief(ax.cells, rng.random(len(ax.cells)), ax.rows, rng.random(len(ax.rows)))
        aty = op.adjoint(y)
        # bit for bit the transposed step written with numpy's whole-buffer operations
        out = np.concatenate([y.p, y.q])
        mid = np.zeros(op.n_mid)
        mid[: op.n_out] = out
        if len(op.t_src):
            mid += np.bincount(op.t_src, weights=op.t_coef * out[op.t_dst], minlength=op.n_mid)
        b_mot = np.bincount(op.e_src, weights=op.e_coef * mid[op.e_dst], minlength=op.n_buf)
        K = len(op.g)
        corr0 = np.convolve(b_mot, op.g0[::-1])[K - 1 : K - 1 + op.n_buf]
        corr = np.convolve(b_mot, op.g[::-1])[K - 1 : K - 1 + op.n_buf]
        assert np.array_equal(aty[0], corr[op.pos_cells]) and np.array_equal(aty[1], corr0[op.pos_rows])
        mot = _dense_motion(op, x.p, x.q)
        fwd = np.bincount(op.e_dst, weights=op.e_coef * mot[op.e_src], minlength=op.n_mid)
        fwd = fwd[: op.n_out] + (np.bincount(op.t_dst, weights=op.t_coef * fwd[op.t_src], minlength=op.n_out)
                                 if len(op.t_src) else 0.0)
        assert np.array_equal(np.concatenate([ax.p, ax.q]), fwd)
        lhs = float(np.dot(ax.p, y.p) + np.dot(ax.q, y.q))
        rhs = float(np.dot(x.p, aty[0]) + np.dot(x.q, aty[1]))
        assert lhs == pytest.approx(rhs, rel=1e-12)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(steps=st.lists(st.tuples(st.floats(0, 12), st.booleans(), st.floats(-3.1, 3.1)), min_size=1, max_size=25))
def test_belief_stays_a_distribution_on_the_network(steps):
    """Whatever the measurements: masses finite and non-negative, summing to 1, every state a state of the map."""
    m = HybridMap.from_parts(
        [[0, 0], [30, 0], [30, 30], [0, 30], [60, 0]], [0, 1, 2, 3, 1, 4, 2], [1, 2, 3, 0, 4, 4, 2],
        geometries=[None, None, None, None, [[30, 0], [45, 10], [60, 0]], None, [[30, 30], [40, 40], [30, 40], [30, 30]]],
    )
    f = grid(m, sigma_psi=0.5, prune=1e-9, epsilon_alpha=0.1)
    f.init_global()
    for dx, z, turn in steps:
        e = f.step(Measurement(dx, 0.0, turn if z else None, z))
        b = f.belief
        assert np.all(np.isfinite(b.p)) and np.all(b.p >= 0) and np.all(b.q >= 0)
        assert b.total == pytest.approx(1.0, abs=1e-9)
        assert np.all((b.cells >= 0) & (b.cells < f.cells.n_cells))
        assert np.all(np.diff(b.cells) > 0) and np.all(np.diff(b.rows) > 0)
        assert np.isfinite([e.gx, e.gy, e.theta, e.spread]).all()


def test_deterministic():
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/tiny.map")
    sc = load_scenario()
    _, meas, _ = simulate_in_memory(m, sc, np.random.default_rng(2), 80)

    def run():
        f = GridFilter(m, params("grid"), np.random.default_rng(0))
        f.init_global()
        return [f.step(x) for x in meas]

    assert run() == run()


def test_pruning_is_accounted_for():
    """What pruning drops is summed; without pruning nothing is dropped and the estimates are the same here."""
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    sc = load_scenario()
    start, meas, _ = simulate_in_memory(m, sc, np.random.default_rng(4), 60)
    pose = HybridPose(start.is_node, start.index, start.x, start.d)
    out = {}
    for prune in (0.0, 1e-9):
        f = GridFilter(m, params("grid", prune=prune), np.random.default_rng(0))
        f.init_known(pose)
        out[prune] = ([f.step(x) for x in meas], f.pruned, f.tv_bound)
    assert out[0.0][1] == 0.0 and out[0.0][2] == 0.0
    assert 0 < out[1e-9][1] < 1e-6
    for a, b in zip(out[0.0][0], out[1e-9][0]):
        assert math.hypot(a.gx - b.gx, a.gy - b.gy) < 1e-6


def test_hybrid_filter_converges_to_the_grid_filter():
    """With many particles (and no mixture sampling, which the exact filter does not need) the hybrid filter's
    estimate is the grid filter's on nearly every step of a short log."""
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    m = read_map("maps/l-town.map")
    sc = load_scenario()
    close = []
    for seed in (5, 6):
        start, meas, _ = simulate_in_memory(m, sc, np.random.default_rng(seed), 80)
        pose = HybridPose(start.is_node, start.index, start.x, start.d)
        g = GridFilter(m, params("grid", cell=0.5), np.random.default_rng(0))
        g.init_known(pose)
        h = HybridFilter(m, params("hybrid", particles=30000, mixture=False), np.random.default_rng(seed))
        h.init_known(pose)
        for x in meas:
            a, b = g.step(x), h.step(x)
            close.append(math.hypot(a.gx - b.gx, a.gy - b.gy) < 3.0)
    assert np.mean(close) >= 0.95, np.mean(close)


def test_global_start_is_uniform_by_length():
    m = chain([10.0, 30.5])
    f = grid(m, cell=1.0)
    f.init_global()
    link, _, d = f.cells.poses(f.belief.cells)
    assert f.belief.p[link == 1].sum() == pytest.approx(30.5 / 40.5)
    assert f.belief.p[d > 0].sum() == pytest.approx(0.5)
    assert f.belief.total == pytest.approx(1.0)


def _dense_motion(op, p, q):
    """Eq. 18's motion as the two convolutions of whole buffers: the cells' with g and the rows' with g0."""
    buf, buf0 = np.zeros(op.n_buf), np.zeros(op.n_buf)
    buf[op.pos_cells], buf0[op.pos_rows] = p, q
    return np.convolve(buf, op.g)[: op.n_buf] + np.convolve(buf0, op.g0)[: op.n_buf]


@settings(max_examples=40, deadline=None, derandomize=True)
@given(dx=st.floats(0, 12), sigma_psi=st.floats(0.02, 0.6), n_cells=st.integers(1, 120), n_rows=st.integers(0, 14),
       seed=st.integers(0, 2**16))
def test_motion_adds_each_rows_kernel_where_it_lands(dx, sigma_psi, n_cells, n_rows, seed):
    """The rows' kernels are added where they land, not convolved over a buffer of zeros: bit for bit the two
    convolutions, for supports of a few cells and for the whole map's layout (links of 0 to 30 m, dead ends)."""
    m = HybridMap.from_parts([[0, 0], [30, 0], [30, 30], [0, 30], [60, 0], [60, 0.5], [31, 1]],
                             [0, 1, 2, 3, 1, 4, 2], [1, 2, 3, 0, 4, 5, 6])
    f = grid(m, sigma_psi=sigma_psi)
    rng = np.random.default_rng(seed)
    n_cells = min(n_cells, f.cells.n_cells)
    cells = np.sort(rng.choice(f.cells.n_cells, n_cells, replace=False))
    rows = np.sort(rng.choice(len(m.adj_link), min(n_rows, len(m.adj_link)), replace=False))
    x = Belief(cells, rng.random(len(cells)), rows, rng.random(len(rows)))
    op = f.operator(x, Measurement(dx, 0.0, None, False))
    assert np.array_equal(op._motion(x.p, x.q), _dense_motion(op, x.p, x.q))


def test_positions_sample_states_by_mass_beyond_the_exact_support():
    """Beyond EXACT_SUPPORT states the spread's positions are the systematic sample by mass of every state's
    position, cells and node states alike."""
    from pipeloc_cli.filters.grid import EXACT_SUPPORT

    m = chain([1500.0, 700.0, 900.0])
    f = grid(m, cell=0.5)
    rng = np.random.default_rng(3)
    cells = np.sort(rng.choice(f.cells.n_cells, 3 * EXACT_SUPPORT, replace=False))
    rows = np.arange(len(m.adj_link))
    b = Belief(cells, rng.random(len(cells)), rows, 40.0 * rng.random(len(rows)))  # heavy rows: sampled too
    xy, w = f._positions(b)
    every = np.concatenate([f.cells.xy(b.cells), m.node_xy[f.cells.row_node[b.rows]]])
    mass = np.concatenate([b.p, b.q])
    u = (np.arange(EXACT_SUPPORT) + 0.5) / EXACT_SUPPORT * mass.sum()
    pick = np.minimum(np.searchsorted(np.cumsum(mass), u), len(mass) - 1)
    assert (pick >= len(cells)).any()
    assert np.array_equal(xy, every[pick]) and np.array_equal(w, np.ones(EXACT_SUPPORT))


def test_pruning_never_drops_the_whole_belief():
    """At the largest prune (1e-3) a global start over more than a thousand states holds each below it: the
    belief is kept whole, not emptied, and the filter goes on."""
    f = grid(chain([800.0, 700.0]), prune=1e-3, epsilon_alpha=1.0)
    f.init_global()
    assert f.belief.p.max() < 1e-3
    for _ in range(3):
        e = f.step(Measurement(5.0, 0.0, None, False))
        assert f.belief.size > 1000 and f.belief.total == pytest.approx(1.0) and math.isfinite(e.gx)
    assert f.pruned == 0.0


def _passage_by_numpy(c, j, o, r, max_in_flight, max_landed):
    """The passage through nodes (gridstep.passage) as whole-array numpy passes: the specification."""
    from pipeloc_cli.filters.gridstep import _MIN_SHARE

    share = np.ones(len(j))
    q = [], [], [], []
    landed = 0
    while len(j):
        a, e, n_exits = c.exits(r)
        j, o, r_in, share = j[a], o[a], r[a], share[a] / n_exits[a]
        dl2 = c.row_dl[e]
        L2 = c.dl_len[dl2]
        land = o < L2
        i2 = np.minimum((o[land] / c.h).astype(np.int64), c.ncell[dl2[land]] - 1)
        for lst, v in zip(q, (j[land], r_in[land], c.off[dl2[land]] + i2, share[land])):
            lst.append(v)
        go = ~land & (share > _MIN_SHARE)
        j, o, r, share = j[go], o[go] - L2[go], c.end_row[dl2[go]], share[go]
        landed += int(land.sum())
        if landed >= max_landed:
            break
        if len(j) > max_in_flight:  # the largest shares, equal ones by their order
            keep = np.sort(np.argsort(-share, kind="stable")[:max_in_flight])
            j, o, r, share = j[keep], o[keep], r[keep], share[keep]
    return [np.concatenate(v) if v else np.zeros(0) for v in q]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**16), n=st.integers(0, 40), reach=st.floats(0.0, 150.0), cap=st.integers(1, 60),
       landed=st.integers(1, 400))
def test_passage_through_nodes_is_the_pass_by_pass_numpy_one(seed, n, reach, cap, landed):
    """Shares crossing nodes, on a map of short links (0 to 31 m: many passes), a loop and dead ends: the same
    positions, rows, cells and shares in the same order as the numpy passes, with the in-flight and landed
    budgets at small values so that both bind."""
    from pipeloc_cli.filters.gridstep import passage

    m = HybridMap.from_parts([[0, 0], [30, 0], [30, 30], [0, 30], [60, 0], [60, 0.5], [31, 1]],
                             [0, 1, 2, 3, 1, 4, 2], [1, 2, 3, 0, 4, 5, 6])
    c = grid(m).cells
    rng = np.random.default_rng(seed)
    j = np.sort(rng.choice(10**6, n, replace=False)).astype(np.int64)
    o = rng.random(n) * reach
    r = rng.integers(0, len(m.adj_link), n).astype(np.int64)
    got = passage(j, o, r, c.h, c.ptr, c.deg, c.row_node, c.row_dl, c.dl_len, c.end_row, c.off, c.ncell, cap, landed)
    want = _passage_by_numpy(c, j, o, r, cap, landed)
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
