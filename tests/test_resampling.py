"""Resampling schemes: unbiased copy counts, the guarantees of each scheme, one signature."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.filters.resampling import SCHEMES, ess, normalise_log_weights, resample

weights = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40).filter(lambda w: sum(w) > 1e-6)


@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_copy_counts_are_unbiased(scheme):
    """E[N_n] = M W_n: the mean count over R repetitions lies within 5 standard errors."""
    rng = np.random.default_rng(3)
    W = np.array([0.5, 0.25, 0.125, 0.0625, 0.0625])
    M, R = 7, 4000
    counts = np.array([np.bincount(resample(scheme, W, M, rng), minlength=len(W)) for _ in range(R)])
    mean, sd = counts.mean(axis=0), counts.std(axis=0, ddof=1)
    assert np.all(np.abs(mean - M * W) <= 5 * sd / np.sqrt(R) + 1e-12)


@settings(max_examples=60, derandomize=True, deadline=None)
@given(w=weights, M=st.integers(1, 60), seed=st.integers(0, 2**31))
def test_every_scheme_returns_M_valid_sorted_indices(w, M, seed):
    W = np.array(w) / np.sum(w)
    for name in SCHEMES:
        a = resample(name, W, M, np.random.default_rng(seed))
        assert len(a) == M and a.dtype == np.int64
        assert np.all((a >= 0) & (a < len(W)))
        assert np.all(W[a] > 0)  # a particle of zero weight is never drawn
        assert np.all(np.diff(a) >= 0)


@settings(max_examples=80, derandomize=True, deadline=None)
@given(w=st.lists(st.sampled_from([0.0, 1e-300, 1e-17, 0.1, 0.3, 1.0]), min_size=1, max_size=40).filter(any),
       M=st.integers(1, 60), seed=st.integers(0, 2**31))
def test_inverse_cdf_is_a_search_of_the_cumulative_weights(w, M, seed):
    """The merge walk gives searchsorted's answer on the cumulative sum (its last entry 1), ties included:
    uniforms equal to a cumulative weight, and the weights of zero that repeat it."""
    from pipeloc_cli.filters.resampling import _inverse_cdf

    W = np.array(w) / np.sum(w)
    c = np.cumsum(W)
    c[-1] = 1.0
    rng = np.random.default_rng(seed)
    su = np.sort(np.concatenate([rng.random(M), rng.choice(c[:-1], M) if len(c) > 1 else []]))
    np.testing.assert_array_equal(_inverse_cdf(su, W), np.searchsorted(c, su, side="right"))


def _walk_and_runs(u, W):
    """The reference: the merge walk of the sorted uniforms, and the runs of its ancestors by numpy."""
    from pipeloc_cli.filters.resampling import _walk

    a = np.empty(len(u), dtype=np.int64)
    _walk(np.sort(u), np.ascontiguousarray(W, dtype=np.float64), a)
    parent, first, counts = np.unique(a, return_index=True, return_counts=True)
    return a, first, counts, parent


@functools.lru_cache(maxsize=None)
def _bounds_checked():
    """_multinomial_runs compiled with numba's bounds checks: a read past an array raises IndexError (guards
    past the arrays see only writes)."""
    from pipeloc_cli.filters import resampling
    from pipeloc_cli.jit import import_numba

    k = resampling._multinomial_runs
    return import_numba().njit(boundscheck=True)(getattr(k, "py_func", None) or k.fn)


def _runs_of(u, W):
    from pipeloc_cli.filters.resampling import _multinomial_runs

    m, n = len(u), len(W)
    room, guard = max(1, min(m, n + 1)), 4  # the room the docstring asks for, and guards past it that must stay
    a, first, counts, parent = (np.full(m + guard, -7, dtype=np.int64), np.full(room + guard, -7, dtype=np.int64),
                                np.full(room + guard, -7.0), np.full(room + guard, -7, dtype=np.int64))
    su, count = np.full(m + 3 + guard, -7.0), np.full(m + 2 + guard, -7, dtype=np.int64)
    k = _multinomial_runs(u, np.ascontiguousarray(W, dtype=np.float64), count[: m + 2], su[: m + 3], a[:m],
                          first[:room], counts[:room], parent[:room])
    assert k <= room and (a[m:] == -7).all() and (su[m + 3 :] == -7).all() and (count[m + 2 :] == -7).all()
    assert (first[room:] == -7).all() and (counts[room:] == -7).all() and (parent[room:] == -7).all()
    checked = (np.empty(m, dtype=np.int64), np.empty(room, dtype=np.int64), np.empty(room),
               np.empty(room, dtype=np.int64))
    assert _bounds_checked()(u, np.ascontiguousarray(W, dtype=np.float64), np.empty(m + 2, dtype=np.int64),
                             np.empty(m + 3), *checked) == k
    for g, e in zip(checked, (a[:m], first[:k], counts[:k], parent[:k])):
        np.testing.assert_array_equal(g[: len(e)], e)
    return a[:m], first[:k], counts[:k], parent[:k]


_weight_values = st.sampled_from([0.0, 1e-300, 1e-17, 0.1, 0.3, 1.0, 7.0, -0.2, np.nan, np.inf, -np.inf])


@settings(max_examples=400, derandomize=True, deadline=None)
@given(w=st.lists(_weight_values, min_size=0, max_size=50), M=st.integers(0, 80), seed=st.integers(0, 2**31),
       normalised=st.booleans(), crowd=st.sampled_from([0, 1, 2]))
def test_multinomials_ancestors_are_the_walks_of_the_sorted_uniforms(w, M, seed, normalised, crowd):
    """The ancestors by buckets, without sorting the uniforms, are the walk's of the sorted uniforms bit for
    bit, with the walk's runs: for any weights (zeros that repeat a cumulative weight, weights that do not sum
    to 1, negative, infinite and NaN ones), uniforms equal to a cumulative weight or to 0, many uniforms in a
    bucket, more uniforms than weights and fewer, and none of either."""
    W = np.array(w, dtype=np.float64)
    if normalised and len(W) and np.isfinite(W).all() and (W >= 0).all() and W.sum() > 0:
        W = W / W.sum()
    rng = np.random.default_rng(seed)
    u = rng.random(M)
    if M and crowd == 1:  # a bucket of many: values that share their first digits
        u = 0.5 + u * 1e-9
    elif M and crowd == 2:  # the cumulative weights themselves, 0, and repeats
        with np.errstate(invalid="ignore"):
            c = np.cumsum(W) if len(W) else np.zeros(1)
        c = c[(c >= 0) & (c < 1)]
        pool = np.concatenate([c, [0.0, np.nextafter(1.0, 0.0)], u[:3]])
        u = rng.choice(pool, M)
    got, want = _runs_of(u, W), _walk_and_runs(u, W)
    for g, e in zip(got, want):
        np.testing.assert_array_equal(g, e)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(w=st.lists(_weight_values, min_size=0, max_size=30),
       u=st.lists(st.sampled_from([0.0, 0.3, 0.999, 1.0, 2.5, -0.1, -np.inf, np.inf, np.nan]), max_size=40))
def test_multinomial_runs_stay_in_range_for_uniforms_outside_0_1(w, u):
    """Uniforms outside [0, 1) are outside the kernel's contract, but it stays in its arrays: the ancestors
    sorted and in [0, n], and the runs the runs of those ancestors."""
    W, u = np.array(w, dtype=np.float64), np.array(u, dtype=np.float64)
    a, first, counts, parent = _runs_of(u, W)
    assert np.all(np.diff(a) >= 0) and np.all((a >= 0) & (a <= len(W)))
    p, f, c = np.unique(a, return_index=True, return_counts=True)
    for g, e in zip((first, counts, parent), (f, c, p)):
        np.testing.assert_array_equal(g, e)


@settings(max_examples=30, derandomize=True, deadline=None)
@given(n=st.integers(1, 5000), seed=st.integers(0, 2**31), peaked=st.booleans())
def test_multinomial_at_filter_sizes(n, seed, peaked):
    """The same at the continuous filter's sizes, with weights like eq. 16's (most mass on a few particles
    when peaked), and ``multinomial``'s ancestors the walk's of numpy's sorted draws from the same seed."""
    from pipeloc_cli.filters.resampling import multinomial

    rng = np.random.default_rng(seed)
    W = np.exp(-rng.exponential(30.0 if peaked else 1.0, n))
    W /= W.sum()
    u = rng.random(n)
    for g, e in zip(_runs_of(u, W), _walk_and_runs(u, W)):
        np.testing.assert_array_equal(g, e)
    a = multinomial(W, n, np.random.default_rng(seed + 1))
    np.testing.assert_array_equal(a, _walk_and_runs(np.random.default_rng(seed + 1).random(n), W)[0])


@settings(max_examples=60, derandomize=True, deadline=None)
@given(w=weights, M=st.integers(1, 60), seed=st.integers(0, 2**31))
def test_low_variance_guarantees(w, M, seed):
    """The combination keeps floor(M W_n) copies of each particle, plus at most two residual draws
    (a residual interval is shorter than a stratum, so it meets at most two strata); systematic
    resampling keeps within one copy of M W_n."""
    W = np.array(w) / np.sum(w)
    c = np.bincount(resample("stratified_systematic", W, M, np.random.default_rng(seed)), minlength=len(W))
    assert np.all(c >= np.floor(M * W - 1e-9)) and np.all(c <= np.floor(M * W) + 2)
    c = np.bincount(resample("systematic", W, M, np.random.default_rng(seed)), minlength=len(W))
    assert np.all(np.abs(c - M * W) < 1 + 1e-9)


def test_log_weights_normalise_and_collapse():
    W, lm = normalise_log_weights(np.array([-1000.0, -1001.0, -np.inf]))
    np.testing.assert_allclose(W, [1 / (1 + np.exp(-1)), np.exp(-1) / (1 + np.exp(-1)), 0.0])
    assert np.isfinite(lm)
    W, lm = normalise_log_weights(np.full(4, -np.inf))
    np.testing.assert_allclose(W, 0.25)
    assert lm == -np.inf
    assert ess(np.full(10, 0.1)) == pytest.approx(10)


def test_same_seed_same_draw():
    W = np.random.default_rng(0).random(50)
    W /= W.sum()
    for name in SCHEMES:
        a = resample(name, W, 30, np.random.default_rng(9))
        b = resample(name, W, 30, np.random.default_rng(9))
        assert np.array_equal(a, b)
