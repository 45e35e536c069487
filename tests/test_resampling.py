"""Resampling schemes: unbiased copy counts, the guarantees of each scheme, one signature."""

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
