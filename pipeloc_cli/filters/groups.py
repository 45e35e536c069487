"""Grouping particles by an integer key (a cell, a node, an incidence) at the cost of the particles, not the map.

Particles gather on a few links, so their keys usually span a narrow range
even on a map of 100 000 links: a dense table over that range costs what the
particles cost; a sort takes over when the keys are spread too wide.
"""

from __future__ import annotations

import numpy as np

from ..jit import jit

_DENSE_FACTOR = 16  # a table over 16 keys per particle costs about what sorting them does
_DENSE_MIN = 1024  # below this a table is cheaper than any sort's overhead
_COUNT_SORT_MAX = 1024  # up to this many keys, counting by sort beats the table (measured, docs/benchmarks.md)
_SMALL = 256  # dense_unique of up to this many keys in a compiled table (one call, not ten)


def ragged_arange(counts: np.ndarray) -> np.ndarray:
    """[0..c0-1, 0..c1-1, ...] for counts c."""
    return _ragged_arange(np.ascontiguousarray(counts, dtype=np.int64))


@jit
def _ragged_arange(counts):
    total = 0
    for c in counts:
        total += c
    out = np.empty(total, dtype=np.int64)
    k = 0
    for c in counts:
        for j in range(c):
            out[k] = j
            k += 1
    return out


def _key_span(keys: np.ndarray):
    """(offset, width) of a dense table for keys, or None when sorting them is cheaper.

    Particles gather on a few links, so their keys usually span a narrow range
    even on a map of 100 000 links: a table over that range costs what the
    particles cost, not what the map does.
    """
    if len(keys) == 0:
        return None
    lo, hi = _min_max(np.ascontiguousarray(keys))
    if hi - lo < _DENSE_FACTOR * len(keys) + _DENSE_MIN:
        return int(lo), int(hi - lo + 1)
    return None


@jit
def _min_max(keys):
    lo, hi = keys[0], keys[0]
    for k in keys:
        lo, hi = min(lo, k), max(hi, k)
    return lo, hi


def dense_unique(keys: np.ndarray):
    """(sorted distinct keys, inverse), as numpy.unique(keys, return_inverse=True): by a mark table when the
    key span is small, else by sorting.

    A few hundred keys (a detection's arrivals) go through a compiled table in one call; more (the grid
    filter's cells) through numpy's, whose passes over a wide table are vectorized."""
    keys = np.asarray(keys)
    span = _key_span(keys) if keys.dtype.kind in "iu" else None
    if span is None:
        return np.unique(keys, return_inverse=True)
    lo, width = span
    if len(keys) <= _SMALL:
        u, inv = _table_unique(np.ascontiguousarray(keys, dtype=np.int64), lo, width)
        return u.astype(keys.dtype, copy=False), inv
    k = keys - lo if lo else keys
    mark = np.zeros(width, dtype=bool)
    mark[k] = True
    u = mark.nonzero()[0]
    pos = np.empty(width, dtype=np.int64)
    pos[u] = np.arange(len(u))
    return (u + lo).astype(keys.dtype, copy=False), pos[k]


@jit
def _table_unique(keys, lo, width):
    pos = np.full(width, -1, dtype=np.int64)
    for k in keys:
        pos[k - lo] = 0
    m = 0
    for j in range(width):
        if pos[j] == 0:
            pos[j] = m
            m += 1
    u = np.empty(m, dtype=np.int64)
    for j in range(width):
        if pos[j] >= 0:
            u[pos[j]] = j + lo
    inv = np.empty(len(keys), dtype=np.int64)
    for i in range(len(keys)):
        inv[i] = pos[keys[i] - lo]
    return u, inv


def group_sum(keys: np.ndarray, weights):
    """Sorted distinct keys and the sum of weights (or the count) per key.

    A dense bincount (cost ~ keys + span) when the keys' span is small
    against the sort it replaces (cost ~ keys log keys), so the cost follows
    the particles and not the map's size.
    """
    if weights is None and len(keys) <= _COUNT_SORT_MAX:
        # Counting a few hundred keys: a sort and its run edges take fewer and smaller passes than a table
        # over their span (min, max, a bincount and a nonzero over up to 16 keys per particle).
        s = np.sort(keys)
        n = len(s)
        edge = np.empty(n + 1, dtype=bool)
        edge[0] = edge[n] = True
        np.not_equal(s[1:], s[:-1], out=edge[1:n])
        e = edge.nonzero()[0]
        return s[e[:-1]], e[1:] - e[:-1]
    kt = np.asarray(keys).dtype
    if weights is not None and len(keys) and (kt.kind == "i" or (kt.kind == "u" and kt.itemsize < 8)):
        # The dense path in one call: the span, the table of sums (bincount's, adding in the keys' order) and
        # the keys present.
        u, s, dense = _table_sums(np.ascontiguousarray(keys, dtype=np.int64),
                                  np.ascontiguousarray(weights, dtype=np.float64), _DENSE_FACTOR, _DENSE_MIN)
        if dense:
            return u, s
    span = _key_span(keys)
    if span is None:
        order = np.argsort(keys, kind="stable")
        s = keys[order]
        first = np.flatnonzero(np.concatenate(([True], s[1:] != s[:-1])))
        if weights is None:
            return s[first], np.diff(np.append(first, len(s)))
        return s[first], np.add.reduceat(np.asarray(weights)[order], first)
    lo, width = span
    k = keys - lo if lo else keys
    s = np.bincount(k, weights=weights, minlength=width)
    if weights is None:
        nz = s.nonzero()[0]
    else:  # a key is present by its count, not its sum: weights may sum to zero (a drift of 0)
        present = np.zeros(width, dtype=bool)
        present[k] = True
        nz = present.nonzero()[0]
    return nz + lo, s[nz]


@jit
def _table_sums(keys, weights, factor, minimum):
    """group_sum(keys, weights) by a table over the keys' span, as its numpy path computes it (np.bincount
    adds each weight to its key's sum in the keys' order; a key is present by its count, not its sum); or
    empty arrays and False where the span is too wide for a table (_key_span's rule)."""
    n = len(keys)
    lo, hi = keys[0], keys[0]
    for i in range(n):
        lo, hi = min(lo, keys[i]), max(hi, keys[i])
    if not hi - lo < factor * n + minimum:
        return np.empty(0, dtype=np.int64), np.empty(0), False
    width = hi - lo + 1
    s = np.zeros(width)
    count = np.zeros(width, dtype=np.int64)
    for i in range(n):
        k = keys[i] - lo
        s[k] += weights[i]
        count[k] += 1
    m = 0
    for j in range(width):
        m += count[j] > 0
    u, out = np.empty(m, dtype=np.int64), np.empty(m)
    r = 0
    for j in range(width):
        if count[j] > 0:
            u[r], out[r] = j + lo, s[j]
            r += 1
    return u, out, True
