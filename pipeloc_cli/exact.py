"""numpy's own answers, bit for bit, inside kernels: its pairwise sums, its stable order, its selections.

A kernel that sums many floats, orders keys or picks the k-th value calls these, so that it returns what the
numpy expression it replaced returned (:mod:`pipeloc_cli.jit`, "the same IEEE operations in the same order").
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit


@jit
def pairwise_sum(a):
    """``a.sum()`` bit for bit, for a 1-D float64 array: numpy adds the pairwise sum to the identity 0.

    (numpy 1.x sums more than 8192 values a buffer of 8192 at a time, and its sum of so many can differ from
    this one in the last bit; numpy 2 sums them whole, as here.)"""
    return 0.0 + _pairwise(a, np.int64(0), len(a))  # not a literal 0: _pairwise and _block compile once


@jit
def _pairwise(a, lo, n):
    """numpy's pairwise summation: blocks of at most 128 summed with 8 accumulators, halves above.

    numpy recurses; this walks the same tree with a stack (numba cannot load a recursive function
    from its cache), so the additions are associated exactly as numpy's.
    """
    if n <= 128:
        return _block(a, lo, n)
    st_lo = np.empty(64, dtype=np.int64)
    st_n = np.empty(64, dtype=np.int64)
    st_state = np.zeros(64, dtype=np.int64)  # 0: left half next, 1: right half next, 2: both done
    st_left = np.empty(64)
    sp = 0
    st_lo[0], st_n[0] = lo, n
    ret = 0.0
    while sp >= 0:
        m = st_n[sp]
        if m <= 128:
            ret = _block(a, st_lo[sp], m)
            sp -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if st_state[sp] == 0:
            st_state[sp] = 1
            sp += 1
            st_lo[sp], st_n[sp], st_state[sp] = st_lo[sp - 1], n2, 0
        elif st_state[sp] == 1:
            st_left[sp] = ret
            st_state[sp] = 2
            sp += 1
            st_lo[sp], st_n[sp], st_state[sp] = st_lo[sp - 1] + n2, m - n2, 0
        else:
            ret = st_left[sp] + ret
            sp -= 1
    return ret


@jit
def _block(a, lo, n):
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    m = n - n % 8
    while i < m:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def stable_order(keys):
    """``numpy.argsort(keys, kind="stable")`` for a 1-D integer array: a bottom-up merge sort.

    Plain loops: numba's own sorts take seconds each to compile, this a fraction of one."""
    n = len(keys)
    a = np.arange(n)
    b = np.empty(n, dtype=np.int64)
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid, hi = min(lo + width, n), min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if keys[a[j]] < keys[a[i]]:  # the left run's first on equal keys: stable
                    b[k] = a[j]
                    j += 1
                else:
                    b[k] = a[i]
                    i += 1
                k += 1
            while i < mid:
                b[k] = a[i]
                i += 1
                k += 1
            while j < hi:
                b[k] = a[j]
                j += 1
                k += 1
        a, b = b, a
        width *= 2
    return a


@jit
def weighted_median(v, w):
    """The weighted median of ``v`` with weights ``w`` >= 0: in increasing order of ``v`` (equal values in
    index order), the first value at which the running sum of the weights reaches half their total; the
    last value if none does (a NaN total). numpy's ``v[o][searchsorted(cumsum(w[o]), cumsum(w[o])[-1] / 2)]``
    with ``o`` a stable argsort.

    Integer weights (a smoother's copy counts) sum exactly in any order, so the order of equal values
    cannot matter and a selection finds the same value without the sort (:func:`_weighted_select`)."""
    n = len(v)
    integral = True
    big = 0.0
    for i in range(n):
        integral = integral and w[i] == math.floor(w[i])
        big += abs(w[i])
    if integral and big <= 9007199254740992.0:  # 2^53: every partial sum exact
        return _weighted_select(v, w, 0.5 * big)
    o = stable_order(v)
    total = 0.0
    for i in range(n):
        total += w[o[i]]
    half = 0.5 * total
    run = 0.0
    for i in range(n):
        run += w[o[i]]
        if run >= half:
            return v[o[i]]
    return v[o[n - 1]]


@jit
def _weighted_select(v, w, half):
    """weighted_median for exact sums: three-way partitions (quickselect) of the values with their weights,
    keeping the part where the running sum first reaches ``half``."""
    a, b = v.copy(), w.copy()
    lo, hi = 0, len(a)
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        lt, i, gt = lo, lo, hi
        w_lt, w_eq = 0.0, 0.0
        while i < gt:
            if a[i] < pivot:
                a[lt], a[i] = a[i], a[lt]
                b[lt], b[i] = b[i], b[lt]
                w_lt += b[lt]
                lt += 1
                i += 1
            elif a[i] > pivot:
                gt -= 1
                a[gt], a[i] = a[i], a[gt]
                b[gt], b[i] = b[i], b[gt]
            else:
                w_eq += b[i]
                i += 1
        if lt > lo and w_lt >= half:
            hi = lt
        elif w_lt + w_eq >= half:
            return pivot
        else:
            half -= w_lt + w_eq
            lo = gt
    top = -np.inf  # not reached (the weights' total reaches its half): the largest value
    for i in range(len(a)):
        top = max(top, a[i])
    return top


@jit
def kth_smallest(v, k):
    """``numpy.partition(v, k)[k]``, the k-th smallest value (0-based), by quickselect on a copy of ``v``."""
    return select(v.copy(), k)


@jit
def select(a, k):
    """Quickselect in place: afterwards ``a[k]`` is the k-th smallest value (returned), none of ``a[:k]`` is
    larger and none of ``a[k + 1:]`` smaller."""
    lo, hi = 0, len(a) - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


_SELECT_BUCKETS = 2048  # select_pair's buckets at most: their counts stay in cache


@jit(inline=True)
def select_pair(a, k, top):
    """(the (k-1)-th, the k-th smallest of ``a``), both the k-th for k = 0, for values in [0, ``top``] with
    ``top`` their largest; ``a`` is left as it is.

    Quickselect's branches follow the data, and mispredicted they cost more than its comparisons. Here the
    values are counted in B buckets (B = n, at most 2048) by ``floor(a_i B / top)``, which is monotone, so the
    buckets hold the values in order; then quickselect (:func:`select`) orders only the values of the buckets
    the two ranks fall in, a few where the values spread. Where they crowd (a far outlier), that is most of
    them: no slower than quickselect. Selection returns values of ``a``, so the pair is the same whatever the
    method. A NaN or an infinite ``top``: quickselect on all of them.
    """
    n = len(a)
    if not top < np.inf:  # NaN or inf
        return _select_below(a.copy(), k)
    nb = min(n, _SELECT_BUCKETS)
    scale = nb / top if top > 0.0 else 0.0
    count = np.zeros(nb, dtype=np.int64)
    for i in range(n):
        count[min(max(np.int64(a[i] * scale), 0), nb - 1)] += 1
    b_lo, start, b_hi = _bucket_span(count, k)
    c = np.empty(n)
    m = 0
    for i in range(n):  # no branch: each value written, kept if its bucket is one of them
        b = min(max(np.int64(a[i] * scale), 0), nb - 1)
        c[m] = a[i]
        m += b_lo <= b and b <= b_hi
    return _select_below(c[:m], k - start)


@jit(inline=True)
def select_pair_counted(a, copies, k, top):
    """:func:`select_pair` of the values ``a`` each taken ``copies`` times (whole numbers, as floats; k counts
    them): the same pair as select_pair of the values repeated, the buckets counting each value's copies and
    only the values of the two ranks' buckets repeated, in order: the same values to quickselect, in the same
    order, as select_pair's of the values repeated, so the same pair where values tie too. A filter's resampled
    particles are a few hundred distinct ones with their copies: each distance is computed once."""
    n = len(a)
    nb = min(n, _SELECT_BUCKETS)
    finite = top < np.inf  # else (NaN or inf) quickselect on every copy: one bucket
    scale = nb / top if finite and top > 0.0 else 0.0
    count = np.zeros(nb, dtype=np.int64)
    for i in range(n):
        count[min(max(np.int64(a[i] * scale), 0), nb - 1) if finite else 0] += np.int64(copies[i])
    b_lo, start, b_hi = _bucket_span(count, k)
    kept = 0
    for b in range(b_lo, b_hi + 1):
        kept += count[b]
    c = np.empty(kept)
    m = 0
    for i in range(n):
        b = min(max(np.int64(a[i] * scale), 0), nb - 1) if finite else 0
        if b_lo <= b and b <= b_hi:
            for _ in range(np.int64(copies[i])):
                c[m] = a[i]
                m += 1
    return _select_below(c, k - start)


@jit(inline=True)
def _bucket_span(count, k):
    """(the bucket of rank k - 1 (rank 0 for k = 0), the rank of its first value, the bucket of rank k) of
    values counted in buckets in order."""
    lo_rank = k - 1 if k > 0 else 0
    run, b = 0, 0
    while run + count[b] <= lo_rank:
        run += count[b]
        b += 1
    b_lo, start = b, run
    while run + count[b] <= k:
        run += count[b]
        b += 1
    return b_lo, start, b


@jit(inline=True)
def _select_below(a, k):
    """(the largest of ``a[:k]`` after :func:`select` puts the k-th smallest at ``a[k]``: the (k-1)-th smallest,
    or the k-th for k = 0; the k-th smallest), ``a`` reordered in place."""
    hi = select(a, k)
    lo = hi
    if k > 0:
        lo = a[0]
        for i in range(1, k):
            lo = max(lo, a[i])
    return lo, hi
