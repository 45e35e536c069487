"""Grouping particles by key (filters/groups.py) against a plain dictionary, on both of its paths."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.filters.groups import group_sum

# Small spans take the dense bincount path, wide ones the sort path.
keys_st = st.one_of(
    st.lists(st.integers(0, 50), min_size=1, max_size=200),
    st.lists(st.integers(0, 2**40), min_size=1, max_size=200),
)


@settings(max_examples=200, deadline=None)
@given(keys_st, st.data())
def test_group_sum_is_the_sum_per_distinct_key(keys, data):
    keys = np.array(keys, dtype=np.int64)
    # Weights that cancel or are zero must not lose their key: a drift of 0 sums to 0.
    w = np.array(data.draw(st.lists(st.sampled_from([0.0, 1.0, -1.0, 0.5]), min_size=len(keys), max_size=len(keys))))
    got_k, got_s = group_sum(keys, w)
    expect: dict[int, float] = {}
    for k, v in zip(keys.tolist(), w.tolist()):
        expect[k] = expect.get(k, 0.0) + v
    assert got_k.tolist() == sorted(expect)
    np.testing.assert_allclose(got_s, [expect[k] for k in sorted(expect)], atol=1e-12)
    got_k2, counts = group_sum(keys, None)
    assert got_k2.tolist() == sorted(expect)
    assert counts.tolist() == [int((keys == k).sum()) for k in sorted(expect)]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-500, 500), min_size=1, max_size=400), st.integers(0, 2**32 - 1),
       st.sampled_from([np.int64, np.int32, np.uint16]))
def test_group_sum_by_table_is_numpys_bincount_bit_for_bit(keys, seed, dtype):
    """The table of sums is np.bincount's (each weight added to its key's sum in the keys' order), so a
    filter's seeded numbers do not depend on which computed them. (Keys spanning at most 1000 take the
    table at every count; the sort's sums, np.add.reduceat's, round otherwise.)"""
    k = np.asarray(keys, dtype=np.int64)
    if dtype is np.uint16:
        k = k - k.min()
    k = k.astype(dtype)
    w = np.random.default_rng(seed).normal(0, 1, len(k)) * 10.0 ** np.random.default_rng(seed).integers(-8, 8, len(k))
    got_k, got_s = group_sum(k, w)
    lo = int(k.min())
    want = np.bincount(k.astype(np.int64) - lo, weights=w)
    present = np.bincount(k.astype(np.int64) - lo) > 0
    assert got_k.tolist() == (np.flatnonzero(present) + lo).tolist()
    assert np.array_equal(got_s, want[present])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 5000), min_size=0, max_size=1500))
def test_counting_by_sort_and_by_table_agree(keys):
    """Up to 1024 keys are counted by sorting them, more by a table: both give the same keys, counts and dtypes."""
    from pipeloc_cli.filters import groups

    k = np.asarray(keys, dtype=np.int64)
    a = group_sum(k, None)
    saved = groups._COUNT_SORT_MAX
    try:
        groups._COUNT_SORT_MAX = -1
        b = group_sum(k, None) if len(k) else (np.unique(k), np.zeros(0, dtype=np.int64))
    finally:
        groups._COUNT_SORT_MAX = saved
    for u, v in zip(a, b):
        assert u.dtype == v.dtype and np.array_equal(u, v)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.one_of(keys_st, st.lists(st.integers(0, 3000), min_size=257, max_size=1500)),
       st.sampled_from([np.int64, np.int32]))
def test_dense_unique_is_numpys_unique_with_inverse(keys, dtype):
    """On each of its paths (a compiled table for few keys, numpy's for more, a sort over a wide span), dtypes
    kept."""
    from pipeloc_cli.filters.groups import dense_unique

    k = np.array(keys, dtype=np.int64)
    if dtype is np.int32:
        k = (k % 2**31).astype(np.int32)
    u, inv = dense_unique(k)
    eu, einv = np.unique(k, return_inverse=True)
    assert u.dtype == eu.dtype
    np.testing.assert_array_equal(u, eu)
    np.testing.assert_array_equal(inv, einv)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(st.integers(0, 12), max_size=50))
def test_ragged_arange_counts_up_within_each_group(counts):
    from pipeloc_cli.filters.groups import ragged_arange

    got = ragged_arange(np.array(counts, dtype=np.int64))
    assert got.tolist() == [j for c in counts for j in range(c)]
