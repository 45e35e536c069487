"""The continuous 2-D particle filter (paper section III, eq. 13-17)."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipeloc_cli.filters.base import Measurement
from pipeloc_cli.filters.continuous import ContinuousFilter
from pipeloc_cli.filters.median import (BRUTE_BELOW, CUTS, _KS, _bound_tangent, _direction_bounds, _median_particle,
                                        _total_grad, median_in_kernel, median_particle, total_distance)
from pipeloc_cli.network.model import HybridMap, HybridPose, wrap_angle

from conftest import params

NOISE_FREE = dict(sigma_psi=0.0, sigma_omega=0.0, sigma_omega_min=0.0, sigma_l=5.0, sigma_n=5.0)
DX = 5.0


def cparams(values: dict, particles: int):
    """The continuous filter's typed parameters: Table II with ``values``, the particle count, the variance
    reading unless ``values`` names one."""
    return params("continuous", particles=particles, **{"noise_reading": "variance", **values})


def corner_and_curve_map():
    """A -> B straight east (20 m), a left corner at B, B -> C north (10 m), C -> D a curved polyline.

    C -> D has segments of dx/2, dx, dx, dx/2 with bends at the vertices, so
    that steps of dx from C cross each vertex half-way.
    """
    a, b, c = np.array([0.0, 0.0]), np.array([20.0, 0.0]), np.array([20.0, 10.0])
    headings = np.pi / 2 - 0.5 + np.cumsum([0.0, -0.3, -0.4, 0.2])
    lengths = [DX / 2, DX, DX, DX / 2]
    pts = [c]
    for h, s in zip(headings, lengths):
        pts.append(pts[-1] + s * np.array([np.cos(h), np.sin(h)]))
    curve = np.array(pts)
    d = curve[-1]
    hmap = HybridMap.from_parts([a, b, c, d], [0, 1, 2], [1, 2, 3], geometries=[None, None, curve])
    return hmap, headings


def scripted_run(hmap, headings):
    """Noise-free measurements and the true global pose after each step, derived from the map."""
    bends = np.diff(headings)
    steps = []  # (dx, bend, turn, z_node, true (x, y, theta))
    for k in (1, 2, 3):  # along A -> B
        xy, h = hmap.point_on_link(0, k * DX)
        steps.append((DX, 0.0, None, False, (*xy, h)))
    steps.append((DX, 0.0, np.pi / 2, True, (20.0, 0.0, np.pi / 2)))  # arrive at B, turn left
    steps.append((DX, 0.0, None, False, (20.0, 5.0, np.pi / 2)))
    steps.append((DX, 0.0, headings[0] - np.pi / 2, True, (20.0, 10.0, headings[0])))  # arrive at C, turn
    for k, bend in enumerate(bends[:2], start=1):  # along the curve, each vertex crossed mid-step
        xy, h = hmap.point_on_link(2, k * DX)
        steps.append((DX, bend, None, False, (*xy, h)))
    d = hmap.node_xy[3]
    steps.append((DX, bends[2], np.pi, True, (d[0], d[1], wrap_angle(headings[3] + np.pi))))  # dead end, back
    for k, bend in ((1, -bends[2]), (2, -bends[1])):  # back along the curve
        xy, h = hmap.point_on_link(2, hmap.link_length[2] - k * DX)
        steps.append((DX, bend, None, False, (*xy, wrap_angle(h + np.pi))))
    return steps


def test_noise_free_motion_tracks_exactly():
    hmap, headings = corner_and_curve_map()
    f = ContinuousFilter(hmap, cparams(NOISE_FREE, 50), np.random.default_rng(0))
    f.init_known(HybridPose(False, 0, 0.0, 1))
    for dx, bend, turn, z_node, (tx, ty, tth) in scripted_run(hmap, headings):
        e = f.step(Measurement(dx, bend, turn, z_node))
        p = f.particles_xyt()
        np.testing.assert_allclose(p[:, 0], tx, atol=1e-9)
        np.testing.assert_allclose(p[:, 1], ty, atol=1e-9)
        np.testing.assert_allclose(wrap_angle(p[:, 2] - tth), 0.0, atol=1e-9)
        assert (e.gx, e.gy) == pytest.approx((tx, ty), abs=1e-9)
        # The hybrid pose of the estimate is the same place (eq. 2).
        g = hmap.to_global(e.is_node, e.index, e.x, e.d)
        assert g[:2] == pytest.approx((tx, ty), abs=1e-9)
        if not z_node:  # inside a link: the direction too
            assert abs(wrap_angle(g[2] - tth)) < 1e-9
        assert e.spread == pytest.approx(0.0, abs=1e-9)
        assert f.estimate() == dataclasses.replace(e, log_likelihood=None)  # the same particles, no step
    assert f.n_recoveries == 0


def test_weights_follow_eq_16():
    """alpha = exp(-zeta^2 / sigma^2), sigma_l for the nearest link (z = L), sigma_n for the nearest node (z = N)."""
    hmap = HybridMap.from_parts([[0.0, 0.0], [100.0, 0.0]], [0], [1])
    f = ContinuousFilter(hmap, cparams(dict(NOISE_FREE, sigma_l=4.0, sigma_n=9.0), 6), np.random.default_rng(0))
    off = np.array([0.0, 1.0, 2.0, 4.0, 6.0, 10.0])
    f.init_particles(np.column_stack([np.full(6, 50.0), off, np.zeros(6)]))
    f.step(Measurement(0.0, 0.0, None, False))  # dx = 0 and no heading noise: the particles stay where they are
    expected = np.exp(-(off**2) / 4.0**2)
    np.testing.assert_allclose(f.weights, expected / expected.sum(), rtol=1e-12)
    np.testing.assert_allclose(f.log_weights, -(off**2) / 16.0, rtol=1e-12)

    along = np.array([0.0, 3.0, 9.0, 20.0, 97.0, 100.0])  # nearest node: min(x, 100 - x)
    f.init_particles(np.column_stack([along, np.zeros(6), np.zeros(6)]))
    f.step(Measurement(0.0, 0.0, None, True))
    zeta = np.minimum(along, 100.0 - along)
    expected = np.exp(-(zeta**2) / 9.0**2)
    np.testing.assert_allclose(f.weights, expected / expected.sum(), rtol=1e-12)


def test_step_likelihood_is_the_mean_of_eq_16_alpha():
    """log p(z_t | z_1..t-1) = log mean_i (sigma sqrt(2 pi))^-1 exp(-zeta_i^2 / sigma^2)."""
    hmap = HybridMap.from_parts([[0.0, 0.0], [100.0, 0.0]], [0], [1])
    f = ContinuousFilter(hmap, cparams(dict(NOISE_FREE, sigma_l=4.0), 5), np.random.default_rng(0))
    off = np.array([0.0, 1.0, 3.0, 7.0, 30.0])
    f.init_particles(np.column_stack([np.full(5, 50.0), off, np.zeros(5)]))
    e = f.step(Measurement(0.0, 0.0, None, False))
    alpha = np.exp(-(off**2) / 16.0) / (4.0 * np.sqrt(2 * np.pi))
    assert e.log_likelihood == pytest.approx(np.log(alpha.mean()), rel=1e-12)


def test_spread_and_confidence_are_the_median_distance_and_the_share_within_the_radius():
    """The spread over the distinct particles with their copy counts is numpy.median of every particle's
    distance, bit for bit, and the count within the radius every particle's."""
    from pipeloc_cli.filters.continuousstep import _spread_near

    rng = np.random.default_rng(9)
    for m in (1, 2, 5, 400, 1001):
        xy = rng.normal(0, 20, (m, 2)) + 2000.0
        xy[rng.integers(0, m, m // 3)] = xy[0]  # copies: equal distances
        xy[rng.integers(0, m, m // 5)] = xy[m // 2]
        distinct, first, copies = np.unique(xy, axis=0, return_index=True, return_counts=True)
        for k in (0, m - 1):
            dist = np.sqrt(np.sum(np.square(xy - xy[k]), axis=1))
            i = int(np.flatnonzero(first == k)[0]) if k in first else int(np.flatnonzero((distinct == xy[k]).all(1))[0])
            spread, near = _spread_near(distinct, copies.astype(np.float64), i, 25.0)
            assert spread == float(np.median(dist))
            assert near == int(np.sum(dist <= 25.0))


def test_zero_sigma_is_the_limit_and_collapse_recovers_with_uniform_weights():
    hmap = HybridMap.from_parts([[0.0, 0.0], [100.0, 0.0]], [0], [1])
    f = ContinuousFilter(hmap, cparams(dict(NOISE_FREE, sigma_l=0.0), 4), np.random.default_rng(0))
    f.init_particles([[10.0, 0.0, 0.0], [20.0, 0.0, 0.0], [30.0, 1.0, 0.0], [40.0, 2.0, 0.0]])
    f.step(Measurement(0.0, 0.0, None, False))
    np.testing.assert_allclose(f.weights, [0.5, 0.5, 0.0, 0.0])
    assert f.n_recoveries == 0
    # Every particle off the link with sigma_l = 0: all impossible.
    f.init_particles([[10.0, 1.0, 0.0], [20.0, 1.0, 0.0], [30.0, 1.0, 0.0], [40.0, 2.0, 0.0]])
    f.step(Measurement(0.0, 0.0, None, False))
    assert f.n_recoveries == 1
    np.testing.assert_array_equal(f.weights, np.full(4, 0.25))

    # Every particle far from the map: exp(-zeta^2/sigma^2) underflows for all of them.
    m = 200
    g = ContinuousFilter(hmap, cparams(dict(NOISE_FREE, sigma_l=1.0, sigma_omega_min=0.01), m), np.random.default_rng(1))
    rng = np.random.default_rng(2)
    g.init_particles(np.column_stack([rng.uniform(0, 100, m), rng.uniform(1e3, 1e4, m), rng.uniform(-3, 3, m)]))
    e = g.step(Measurement(5.0, 0.0, None, False))
    assert g.n_recoveries == 1
    assert np.all(np.isfinite(g.weights))
    np.testing.assert_array_equal(g.weights, np.full(m, 1.0 / m))
    assert np.all(np.isfinite(g.particles_xyt()))
    assert all(np.isfinite([e.gx, e.gy, e.theta, e.x, e.spread]))


@st.composite
def point_sets(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.sampled_from([1, 2, 3, 17, 150, 400, 1200]))
    kind = draw(st.sampled_from(["blob", "line", "two", "grid", "dup", "ulp"]))
    if kind == "blob":
        xy = rng.normal(0, 10, (n, 2))
    elif kind == "line":  # particles along a pipe
        xy = np.column_stack([rng.normal(0, 30, n), rng.normal(0, 0.3, n)])
    elif kind == "two":  # two modes of nearly the same mass
        xy = rng.normal(0, 3, (n, 2)) + np.where(rng.random(n) < 0.5, 0.0, 200.0)[:, None]
    elif kind == "grid":  # many exact ties
        xy = np.column_stack([rng.integers(0, 4, n), rng.integers(0, 4, n)]).astype(float)
    elif kind == "dup":  # resampled copies
        base = rng.normal(0, 5, (max(1, n // 5), 2))
        xy = base[rng.integers(0, len(base), n)]
    else:  # a few ulp apart: the sort keys' low bits, which carry the index, reorder such projections
        xy = 1.0 + rng.integers(0, 64, (n, 2)) * np.spacing(1.0)
    if kind != "ulp":
        xy = xy + rng.uniform(-3000, 3000, 2)  # map coordinates: far from the origin
    counts = rng.integers(1, 6, n) if draw(st.booleans()) else None
    k = draw(st.sampled_from([None, 4, 8, 16, 32]))
    return xy, counts, k


@settings(max_examples=120, deadline=None, derandomize=True)
@given(point_sets(), st.sampled_from([CUTS, 0, 5]))
def test_median_particle_is_the_brute_force_argmin(case, cuts):
    """At every size, by the tangent planes (CUTS), by the projections alone (0), and by the planes giving way
    to the projections after a few totals (5): the point of least total, and the same point as every total's."""
    xy, counts, k = case
    w = np.ones(len(xy)) if counts is None else counts.astype(float)
    d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
    total = d @ w  # brute force: the full M x M matrix
    i = median_particle(xy, counts, n_directions=k, brute_below=0, cuts=cuts)  # the bounds at every size
    assert total[i] <= total.min() * (1 + 1e-12) + 1e-9
    assert median_particle(xy, counts, n_directions=k, brute_below=len(xy)) == i  # every total: the same point


@settings(max_examples=60, deadline=None, derandomize=True)
@given(point_sets())
def test_the_total_and_its_tangent_plane(case):
    """_total_grad's total at a point of the set is _total's, bit for bit (the search's totals are the
    projections' search's); its gradient is numpy's within the rounding of n terms; the plane there, less the
    search's slack, is below every point's computed total (the total is convex, and the slack covers the
    rounding of both); and Weiszfeld's step from near that point is numpy's within rounding."""
    from pipeloc_cli.filters.median import _EPS, _total, _weiszfeld

    xy, counts, _ = case
    n = len(xy)
    w = np.ones(n) if counts is None else counts.astype(float)
    xs, ys = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    bufs = [np.empty(256) for _ in range(3)]
    totals = total_distance(xy, w, np.arange(n))
    span = w.sum() * (np.ptp(xs) + np.ptp(ys))
    for q in sorted({0, n // 2, n - 1}):
        f, gx, gy = _total_grad(xs, ys, w, q, *bufs)
        assert f == _total(xs, ys, w, q, bufs[0])
        dx, dy = xs - xs[q], ys - ys[q]
        d = np.hypot(dx, dy)
        r = np.divide(w, d, out=np.zeros(n), where=d > 0)
        bound = 8 * n * np.finfo(float).eps * w.sum() + 1e-300
        assert abs(gx + (r * dx).sum()) <= bound and abs(gy + (r * dy).sum()) <= bound
        slack = 4.0 * (n + 16) * _EPS * (f + span)
        assert np.all(f + gx * dx + gy * dy - slack <= totals)
        x, y = xs[q] + 0.25, ys[q]
        d = np.hypot(xs - x, ys - y)
        r = np.divide(w, d, out=np.zeros(n), where=d > 0)
        want = ((r * xs).sum() / r.sum(), (r * ys).sum() / r.sum()) if r.sum() > 0 else (x, y)
        got = _weiszfeld(xs, ys, w, x, y, *bufs)
        scale = np.abs(xy).max()
        assert np.allclose(got, want, rtol=0, atol=16 * n * np.finfo(float).eps * scale)


def test_the_tangent_planes_take_few_totals_around_one_mode():
    """A cloud around one mode, a blob or particles along a pipe, at any size: the planes at a few points
    near the minimum rule out every other, so the search ends well within CUTS totals, and at the least."""
    rng = np.random.default_rng(9)
    for n in (300, 3000, 20000):
        for xy in (rng.normal(0, 10, (n, 2)), np.column_stack([rng.normal(0, 30, n), rng.normal(0, 0.3, n)])):
            xy = xy @ np.array([[0.6, 0.8], [-0.8, 0.6]]) + 2000.0
            w = rng.integers(1, 4, n).astype(float)
            i, n_exact = _bound_tangent(xy, w, np.int64(CUTS))
            assert 0 <= i and n_exact <= CUTS // 2
            assert i == _median_particle(xy, w, None, 0, cuts=0)[0]


def test_the_tangent_planes_give_way_where_every_point_ties():
    """Points evenly spaced on a circle all have the same total (but for rounding, far inside D22's 1e-12):
    every one is tied with the least, so every one must be evaluated. The search gives way to the projections
    (-1) once it has taken its budget of totals, and median_particle's answer is the brute force's, the first
    point."""
    n = 600
    a = 2 * np.pi * np.arange(n) / n
    xy = np.column_stack([100 * np.cos(a), 100 * np.sin(a)]) + 1500.0
    i, n_exact = _bound_tangent(xy, np.ones(n), np.int64(CUTS))
    assert i == -1 and n_exact == CUTS
    total = total_distance(xy, np.ones(n), np.arange(n))
    assert np.all(total <= total.min() * (1 + 1e-12))
    assert median_particle(xy, brute_below=0) == median_particle(xy, brute_below=n) == 0


def test_the_tangent_planes_decline_points_that_are_not_finite():
    """A NaN among the points, or squared distances beyond the floats' range: the search declines before
    any total, and the projections' bounds decide."""
    rng = np.random.default_rng(11)
    xy = rng.normal(0, 1, (100, 2))
    xy[7, 0] = np.nan
    assert _bound_tangent(xy, np.ones(100), np.int64(CUTS)) == (-1, 0)
    huge = rng.normal(0, 1, (100, 2)) * 1e160
    assert _bound_tangent(huge, np.ones(100), np.int64(CUTS)) == (-1, 0)
    # Distances between the points beyond the floats' range, though not to their middle: every total is inf, a
    # tie, and the first point is the answer.
    apart = np.zeros((50, 2))
    apart[:24, 0], apart[24:, 0] = 0.8e154, -0.7e154
    assert _bound_tangent(apart, np.ones(50), np.int64(CUTS)) == (-1, 0)
    assert median_particle(apart, brute_below=0) == median_particle(apart, brute_below=50) == 0
    # Spread over less than 1e-100, where squared distances underflow: declined too; but one point, or copies of
    # one, total 0 each, exactly: the first.
    assert _bound_tangent(rng.normal(0, 1, (100, 2)) * 1e-120, np.ones(100), np.int64(CUTS)) == (-1, 0)
    for copies in (np.full((1, 2), 3.0), np.full((60, 2), 3.0)):
        assert _bound_tangent(copies, np.arange(1.0, len(copies) + 1), np.int64(CUTS)) == (0, 0)
        assert median_particle(copies, brute_below=0) == 0


def test_median_particle_is_a_point_of_the_set_where_distances_underflow():
    """Points spread over 1e-170 to 1e-140: squared distances underflow and no bound is rigorous any more (the
    planes decline; median_particle's docstring). The projections' search still answers a point of the set:
    where rounding put every bound above the first point's own total, it evaluated none and read an index
    never written."""
    rng = np.random.default_rng(13)
    for scale in (1e-170, 1e-160, 1e-150, 1e-140):
        for _ in range(25):
            n = int(rng.integers(41, 300))
            xy = rng.normal(0, 1, (n, 2)) * scale
            for cuts in (CUTS, 0):
                assert 0 <= median_particle(xy, brute_below=0, cuts=cuts) < n


@settings(max_examples=80, deadline=None, derandomize=True)
@given(point_sets())
def test_the_step_kernels_median_particle_is_the_brute_force_argmin(case):
    """median_in_kernel, the step kernel's own median particle (the tangent planes): the point of least total
    with D22's ties (every total computed), or -1 where median_particle computes every total or the planes
    give way, and then only."""
    xy, counts, _ = case
    w = np.ones(len(xy)) if counts is None else counts.astype(float)
    i = median_in_kernel(np.ascontiguousarray(xy), w, BRUTE_BELOW)
    every = median_particle(xy, counts, brute_below=len(xy))
    if i < 0:  # the caller's median_particle then, without the planes (as the filter calls it)
        assert median_particle(xy, counts, brute_below=0, cuts=0) == every
        return
    assert i == every


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2, 7, 8, 9, 255, 256, 257, 520, 1000]))
def test_total_distance_is_the_sum_of_the_distances(seed, n):
    """The exact totals, summed a block of distances at a time in partial sums: numpy's sum of the same
    distances, within the rounding of n terms, at every size around the blocks' and partial sums' edges."""
    rng = np.random.default_rng(seed)
    xy = rng.normal(0, 50, (n, 2)) + rng.uniform(-3000, 3000, 2)
    w = rng.integers(1, 6, n).astype(float)
    rows = rng.integers(0, n, 5)
    d = np.sqrt(((xy[rows, None, :] - xy[None, :, :]) ** 2).sum(axis=-1))
    want = d @ w
    got = total_distance(xy, w, rows)
    assert np.all(np.abs(got - want) <= 4 * n * np.finfo(float).eps * (d * w).sum(axis=1) + 1e-300)


def test_median_particle_ties_go_to_the_smallest_index():
    """D22: of the totals within a relative 1e-12 of the least, the first. Collinear points with as much
    weight on either side of the two middle ones: the criterion is flat between them, and they tie."""
    rng = np.random.default_rng(7)
    for left in (rng.integers(-90, -2, 150).astype(float), -2.0 - rng.random(150) * 90):  # exact sums, rounded
        right = -left[rng.permutation(150)]
        x = np.concatenate([left, [-1.0, 1.0], right])
        order = rng.permutation(len(x))
        xy = np.column_stack([x[order], np.full(len(x), 0.5)]) @ np.array([[0.6, 0.8], [-0.8, 0.6]])  # a pipe
        total = total_distance(xy, np.ones(len(x)), np.arange(len(x)))
        tied = np.flatnonzero(total <= total.min() * (1 + 1e-12))
        assert len(tied) == 2
        for brute_below in (0, len(x)):
            assert median_particle(xy, brute_below=brute_below) == tied[0]


def test_median_particle_with_far_outliers_is_the_brute_force_argmin():
    """A far outlier stretches every projection's range until its bins crowd: the bounds then come from the
    sorted projections (the bins decline), and the answer is still the brute force's, with the tangent planes
    or without (cuts=0: the projections' bounds at once). A blob takes the bins."""
    from pipeloc_cli.filters.median import _bound_binned

    rng = np.random.default_rng(12)
    u, c_max = _direction_bounds(8)
    for far, counts in ((1e4, None), (1e6, rng.integers(1, 4, 900))):
        xy = rng.normal(0, 2, (900, 2)) + 500.0
        xy[:2] += far
        w = np.ones(len(xy)) if counts is None else counts.astype(float)
        assert _bound_binned(xy, w, u, c_max)[0] == -1  # crowded bins: the sorted projections
        total = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1) @ w
        for cuts in (CUTS, 0):
            i = median_particle(xy, counts, brute_below=0, cuts=cuts)
            assert total[i] <= total.min() * (1 + 1e-12)
    blob = rng.normal(0, 2, (900, 2)) + 500.0
    assert _bound_binned(blob, np.ones(900), u, c_max)[0] >= 0


def test_median_particle_needs_few_exact_totals():
    rng = np.random.default_rng(4)
    xy = rng.normal(0, 10, (4000, 2)) + 1000.0
    i, n_exact = _median_particle(xy, None, None, 128, cuts=0)
    assert n_exact < 400  # the projection bounds rule out more than 90 % of the particles
    f = total_distance(xy - xy.mean(axis=0), np.ones(len(xy)), np.arange(len(xy)))
    assert f[i] <= f.min() * (1 + 1e-12)


def test_direction_bound_holds_for_every_direction():
    rng = np.random.default_rng(5)
    for k in (4, 8, 16, 32):
        u, c_max = _direction_bounds(k)
        v = rng.normal(size=(50_000, 2))
        ratio = np.abs(v @ u.T).sum(axis=1) / np.linalg.norm(v, axis=1)
        assert ratio.max() <= c_max
        assert c_max <= ratio.max() * (1 + 1e-3)  # and the bound is tight
        assert ratio.min() >= ratio.max() * np.cos(np.pi / (2 * k)) * (1 - 1e-9)  # within 1 / cos(pi / 2K)


def run_measurements(f, measurements):
    out = []
    for dx, bend, turn, z in measurements:
        e = f.step(Measurement(dx, bend, turn, z))
        out.append((e, f.particles_xyt().copy()))
    return out


def random_measurements(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        z = bool(rng.random() < 0.2)
        out.append((float(rng.uniform(0, 5)), float(rng.normal(0, 0.1)), float(rng.choice([-1.5, 0, 1.5])) if z else None, z))
    return out


def test_same_seed_same_output_different_seed_different():
    hmap, _ = corner_and_curve_map()
    values = dict(sigma_psi=0.24, sigma_omega=0.12, sigma_omega_min=0.1, sigma_l=5.0, sigma_n=5.0)
    meas = random_measurements(30, 0)

    def run(seed):
        f = ContinuousFilter(hmap, cparams(values, 300), np.random.default_rng(seed))
        f.init_global()
        return run_measurements(f, meas)

    a, b, c = run(7), run(7), run(8)
    for (ea, pa), (eb, pb) in zip(a, b):
        assert ea == eb
        np.testing.assert_array_equal(pa, pb)
    assert any(not np.array_equal(pa, pc) for (_, pa), (_, pc) in zip(a, c))


def test_the_filter_only_takes_measurements():
    """No ground truth can reach the filter: step takes one Measurement (tests/test_architecture.py checks
    that no filter module imports the simulator or the logs)."""
    assert list(inspect.signature(ContinuousFilter.step).parameters) == ["self", "m"]
    assert [f.name for f in dataclasses.fields(Measurement)] == ["dx", "bend", "turn", "z_node"]


# ------------------------------------------------------------------ eq. 14 noise statistics
CHI_LO, CHI_HI = 1e-4, 1 - 1e-4


def assert_variance(sample, var):
    """Sample variance (known zero mean) within a two-sided chi-square bound at 1e-4 each side."""
    n = len(sample)
    q = float(np.sum(sample**2) / var)
    assert stats.chi2.ppf(CHI_LO, n) < q < stats.chi2.ppf(CHI_HI, n), (q, n)


@pytest.mark.parametrize("reading", ["variance", "std"])
def test_prediction_noise_matches_eq_14(reading):
    hmap = HybridMap.from_parts([[0.0, 0.0], [1000.0, 0.0]], [0], [1])
    values = dict(sigma_psi=0.24, sigma_omega=0.12, sigma_omega_min=0.1, sigma_l=5.0, sigma_n=5.0, noise_reading=reading)
    m = 20000
    f = ContinuousFilter(hmap, cparams(values, m), np.random.default_rng(11))
    for bend, turn in ((0.0, np.pi / 2), (0.3, -1.2), (0.0, None)):
        f.init_particles(np.column_stack([np.full(m, 500.0), np.zeros(m), np.zeros(m)]))
        f.predict(DX, bend, turn)
        t = 0.0 if turn is None else turn
        # The move: (dx + psi) cos(bend / 2) along bend / 2 (heading 0 before the step).
        along = np.array([np.cos(bend / 2), np.sin(bend / 2)])
        move = f.xy - [500.0, 0.0]
        np.testing.assert_allclose(move @ [-along[1], along[0]], 0.0, atol=1e-9)  # no sideways motion
        psi = (move @ along) / np.cos(bend / 2) - DX
        omega = wrap_angle(f.theta - (bend + t))
        if reading == "variance":
            var_psi = 0.24 * DX
            var_omega = 0.12 * (abs(bend) + abs(t)) + 0.1**2  # sigma_omega_min is given in rad (D1)
        else:
            var_psi = (0.24 * DX) ** 2
            var_omega = (0.12 * np.hypot(bend, t) + 0.1) ** 2
        assert_variance(psi, var_psi)
        assert_variance(omega, var_omega)


def test_init_global_is_uniform_by_length_along_the_links():
    # Links of very different lengths, one curved.
    node_xy = [[0.0, 0.0], [100.0, 0.0], [100.0, 300.0], [400.0, 300.0]]
    curve = np.array([[100.0, 300.0], [200.0, 250.0], [300.0, 350.0], [400.0, 300.0]])
    hmap = HybridMap.from_parts(node_xy, [0, 1, 2], [1, 2, 3], geometries=[None, None, curve])
    m = 30000
    f = ContinuousFilter(hmap, cparams(NOISE_FREE, m), np.random.default_rng(3))
    f.init_global()
    link, x, dist = hmap.locate(f.xy)
    assert dist.max() < 1e-9  # on the network
    counts = np.bincount(link, minlength=3)
    expected = m * hmap.link_length / hmap.total_length
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < stats.chi2.ppf(1 - 1e-4, 2)
    # Uniform along each link: x / length ~ U(0, 1) (Kolmogorov-Smirnov at 1e-4).
    assert stats.kstest(x / hmap.link_length[link], "uniform").pvalue > 1e-4
    # Headings along the link, both directions equally often.
    _, forward = hmap.point_on_link(link, x)
    c = np.cos(f.theta - forward)
    assert np.all(np.abs(np.abs(c) - 1.0) < 1e-9)
    n_back = int(np.sum(c < 0))
    assert stats.binom.ppf(1e-4, m, 0.5) < n_back < stats.binom.ppf(1 - 1e-4, m, 0.5)


def test_init_known_at_a_node_with_unknown_direction():
    hmap, _ = corner_and_curve_map()
    f = ContinuousFilter(hmap, cparams(NOISE_FREE, 500), np.random.default_rng(0))
    f.init_known(HybridPose(True, 1, 0.0, 0))  # node B, leaving west (to A) or north (to C)
    np.testing.assert_allclose(f.xy, np.tile([20.0, 0.0], (500, 1)))
    heads = set(np.round(f.theta, 9).tolist())
    assert heads == {round(float(wrap_angle(np.pi)), 9), round(np.pi / 2, 9)}
    f.init_known(HybridPose(False, 2, 7.5, -1))
    xy, h = hmap.point_on_link(2, 7.5)
    np.testing.assert_allclose(f.particles_xyt(), np.tile([*xy, wrap_angle(h + np.pi)], (500, 1)))


def test_bad_parameters_are_refused():
    hmap, _ = corner_and_curve_map()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="sigma_l"):
        ContinuousFilter(hmap, cparams(dict(NOISE_FREE, sigma_l=float("nan")), 10), rng)
    with pytest.raises(ValueError, match="sigma_psi"):
        ContinuousFilter(hmap, cparams(dict(NOISE_FREE, sigma_psi=-1.0), 10), rng)
    with pytest.raises(ValueError, match="noise_reading"):
        ContinuousFilter(hmap, cparams(dict(NOISE_FREE, noise_reading="sd"), 10), rng)
    with pytest.raises(ValueError, match="particles"):
        ContinuousFilter(hmap, cparams(NOISE_FREE, 0), rng)


def test_drift_motion_follows_eq4_and_survives_resampling():
    """Under drift motion each particle advances dx (1 + b / dx_cmd), b following eq. 4 (D17), and resampling
    keeps each particle's drift with it."""
    from scipy import stats

    hmap = HybridMap.from_parts([[0.0, 0.0], [1e6, 0.0]], [0], [1])
    m, u, k = 20000, 2.0, 0.8
    f = ContinuousFilter(hmap, cparams(dict(NOISE_FREE, motion="drift", u_psi=u, k_psi=k, step_dx=5.0), m),
                         np.random.default_rng(5))
    f.init_particles(np.column_stack([np.full(m, 100.0), np.zeros(m), np.zeros(m)]))
    f.predict(5.0, 0.0, None)
    np.testing.assert_allclose(f.xy[:, 0], 105.0 + f.b, rtol=0, atol=1e-9)
    assert stats.kstest(f.b / ((1 - k) * u), "uniform", args=(-1, 2)).pvalue > 1e-4
    pairs = dict(zip(np.round(f.xy[:, 0], 9), np.round(f.b, 12)))
    f.weigh(False)
    f.resample()
    assert all(pairs[x] == b for x, b in zip(np.round(f.xy[:, 0], 9), np.round(f.b, 12)))


def test_the_kernels_estimate_on_the_links_is_locate_points():
    """The step's kernel places its median particle on the links with the link grid and its table; where the
    grid does not cover the particle, the filter locates it in Python (locate_point). A filter given the grid
    of the map moved ten kilometres away takes that path at every step: the same estimates and particles as
    the kernel's, on L-Town's trajectory."""
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.candidates import MapDistance
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import load_scenario

    hmap = read_map(bundled_map())
    start, meas, _ = simulate_in_memory(hmap, load_scenario(None), np.random.default_rng(6), 40)
    far = HybridMap.from_parts(hmap.node_xy + 1e4, hmap.link_u, hmap.link_v,
                               geometries=[hmap.geom_xy[hmap.geom_ptr[k] : hmap.geom_ptr[k + 1]] + 1e4
                                           for k in range(hmap.n_links)])
    moved = MapDistance(far)
    p = cparams(dict(motion="gaussian"), 300)
    a, b = (ContinuousFilter(hmap, p, np.random.default_rng(9)) for _ in range(2))
    b._estimate_args = (*moved.links.packed_with([moved.link_table.ravel()], [[BRUTE_BELOW]]), b.radius)
    located = {a: [], b: []}
    for f in (a, b):
        f._pose_estimate = lambda *args, _f=f._pose_estimate, _n=located[f]: _n.append(1) or _f(*args)
        f.init_known(start)
    for m in meas:
        assert a.step(m) == b.step(m)
        np.testing.assert_array_equal(a.particles_xyt(), b.particles_xyt())
    assert (len(located[a]), len(located[b])) == (0, len(meas))  # the kernel's locate, and locate_point


@pytest.mark.parametrize("layout", ["spread", "far", "crowd"])
@pytest.mark.parametrize("z_node", [False, True])
@pytest.mark.parametrize("motion", ["gaussian", "drift"])
def test_a_step_is_predict_weigh_resample_and_estimate(z_node, motion, layout):
    """step() moves, weighs, resamples, gathers, finds the runs of copies and makes the estimate in one kernel
    call (without drift): the same particles, log-weights, draws, ancestors and estimate as predict(), weigh(),
    resample() and the estimate of the ancestors on the same generator. Also with particles beyond the
    distance grid (their distances from the exact index, then the resampling in a call of its own), and with
    a blob and a few particles far along the map, which crowd the median's bins (its tangent planes find it)."""
    hmap, _ = corner_and_curve_map()
    rng = np.random.default_rng(11)
    m = 2000 if layout == "crowd" else 300
    xyt = np.column_stack([rng.uniform(-5, 30, m), rng.uniform(-5, 25, m), rng.uniform(-np.pi, np.pi, m)])
    if layout == "far":
        xyt[:40, :2] += 5e4  # far off the map: off the grid
    elif layout == "crowd":
        xyt[20:] = [2.0, 0.0, 0.0] + rng.normal(0, 0.01, (m - 20, 3))  # a blob on A -> B, heading east
        xyt[:20, :2] = [20.0, 10.0]  # and a few at C
    p = cparams(dict(sigma_psi=0.1, sigma_omega=0.05, sigma_omega_min=0.02, sigma_l=2.0, sigma_n=3.0, motion=motion,
                     u_psi=0.5, k_psi=0.5), m)
    a, b = (ContinuousFilter(hmap, p, np.random.default_rng(3)) for _ in range(2))
    for f in (a, b):
        f.init_particles(xyt)
    meas = Measurement(DX, 0.2, 1.0 if z_node else None, z_node)
    estimate = a.step(meas)
    b.predict(meas.dx, meas.bend, meas.turn)
    ll = b._weigh(z_node)
    if layout == "crowd" and motion == "gaussian":  # the bins crowd; the tangent planes find the median in the kernel
        from pipeloc_cli.filters.median import _K_BELOW, _bound_binned

        _, first, counts = np.unique(a.last_parents, return_index=True, return_counts=True)
        xy, w = np.ascontiguousarray(a.xy[first]), counts.astype(float)
        assert _bound_binned(xy, w, *_direction_bounds(_KS[sum(len(xy) >= k for k in _K_BELOW)]))[0] == -1
        assert _bound_tangent(xy, w, np.int64(CUTS))[0] >= 0
    if layout == "far":
        assert np.isfinite(b.log_weights[:40]).all() and (b.log_weights[:40] < -1e6).all()  # far, but exact
    np.testing.assert_array_equal(a.log_weights, b.log_weights)
    np.testing.assert_array_equal(a.weights, b.weights)
    parents = b.resample()
    np.testing.assert_array_equal(a.last_parents, parents)
    np.testing.assert_array_equal(a.particles_xyt(), b.particles_xyt())
    np.testing.assert_array_equal(a.b, b.b)
    assert len(np.unique(parents)) > 1  # the median of several distinct particles
    assert estimate == b._estimate(parents, ll)


def test_the_continuous_step_calls_no_numpy_transcendental():
    """D23, D25: numpy computes float64 cos, exp, log, ... with SIMD code on CPUs with AVX-512 and libm's
    elsewhere, so a value it computes in a step could move the particles' last bits from one CPU to another.
    Inside the continuous filter's functions they are libm's (math, or the kernels'); numpy's only at import."""
    import ast
    from pathlib import Path

    simd = {"sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh", "exp", "exp2",
            "expm1", "log", "log2", "log10", "log1p", "power", "hypot", "cbrt"}
    pkg = Path(__file__).resolve().parents[1] / "pipeloc_cli" / "filters"
    found = []
    for name in ("continuous.py", "continuousstep.py"):
        tree = ast.parse((pkg / name).read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                f = node.func if isinstance(node, ast.Call) else None
                if (isinstance(f, ast.Attribute) and f.attr in simd and isinstance(f.value, ast.Name)
                        and f.value.id in ("np", "numpy")):
                    found.append(f"{name}:{node.lineno}: np.{f.attr}")
    assert not found, found
