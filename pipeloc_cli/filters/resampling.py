r"""Resampling schemes, one signature for all: ``A = scheme(W, M, rng)``.

Given normalised weights ``W`` (shape ``(N,)``, summing to 1) a resampling
scheme draws ``M`` ancestor indices ``A`` so that particle ``n`` is copied
``N_n`` times with ``E[N_n] = M W_n``. The schemes differ in how the
uniforms that invert the cumulative weights are drawn:

- ``multinomial``: ``M`` independent uniforms, placed in order by buckets
  rather than sorted. Plain sequential importance resampling, eq. 17 (the
  continuous filter, paper III-3).
- ``stratified``: one uniform in each stratum ``[m/M, (m+1)/M)``. Lower
  variance than multinomial.
- ``systematic`` (the "low variance" sampler of Thrun et al., Probabilistic
  Robotics, table 4.4): one uniform shifted by ``m/M``.
- ``stratified_systematic``: the hybrid filter's combination of stratified
  and low-variance resampling (paper IV-A-2). The deterministic part of each
  count, ``floor(M W_n)`` copies, is taken as in residual resampling, and the
  residual ``M W_n - floor(M W_n)`` is shared out with stratified uniforms.
  Every particle with ``M W_n >= 1`` survives, as with the low-variance
  sampler, and the remainder has stratified variance.

All run in O(N + M): a walk of sorted uniforms along the cumulative
weights (``searchsorted``) for stratified and systematic resampling, whose
uniforms come sorted, and for multinomial the same ancestors counted from
buckets of its uniforms, which are not sorted (:func:`_multinomial_runs`);
compiled loops. Inputs are weights, not log-weights: use
:func:`normalise_log_weights` first.
"""

from __future__ import annotations

import numpy as np

from .. import draws
from ..draws import fill_uniform
from ..exact import pairwise_sum
from ..jit import jit


def normalise_log_weights(logw: np.ndarray) -> tuple[np.ndarray, float]:
    """exp-normalise log-weights; returns (W, log of the mean unnormalised weight).

    A vector of all ``-inf`` (every particle impossible) returns uniform
    weights and ``-inf``, so the caller can detect the collapse.
    """
    logw = np.asarray(logw, dtype=np.float64)
    m = np.max(logw) if len(logw) else -np.inf
    if not np.isfinite(m):
        return np.full(len(logw), 1.0 / max(len(logw), 1)), -np.inf
    w = np.exp(logw - m)
    s = w.sum()
    return w / s, float(m + np.log(s / len(logw)))


def ess(W: np.ndarray) -> float:
    """Effective sample size 1 / sum W^2."""
    return float(1.0 / np.sum(np.square(W)))


def _inverse_cdf(su: np.ndarray, W: np.ndarray) -> np.ndarray:
    """The ancestor of each of the sorted uniforms ``su``: the first index whose cumulative weight exceeds it."""
    out = np.empty(len(su), dtype=np.int64)
    _walk(np.ascontiguousarray(su, dtype=np.float64), np.ascontiguousarray(W, dtype=np.float64), out)
    return out


@jit
def _walk(su, W, out):
    """``searchsorted(cumsum(W), su, side="right")`` for sorted ``su`` in one merge walk, the cumulative sum
    taken in numpy's (sequential) order and its last entry set to 1: every uniform lands in range."""
    n = len(W)
    j = 0
    run = W[0] if n else 0.0  # sum of W[0..j]
    c = 1.0 if n == 1 else run  # the cumulative weight at j, the last one 1
    for k in range(len(su)):
        while j < n and c <= su[k]:
            j += 1
            if j < n:
                run += W[j]
                c = 1.0 if j == n - 1 else run
        out[k] = j


@jit
def _multinomial_runs(u, W, count, su, a, first, counts, parent):
    """``a[:] = _walk(numpy.sort(u), W)`` without sorting ``u``, and the runs of ``a``: the first index, the
    length and the ancestor of each run of equal ancestors, into ``first``, ``counts``, ``parent`` (room for
    min(len(u), len(W) + 1) runs, at least 1); returns their number.

    The walk's ancestor of a uniform x is the first j whose cumulative weight C_j is not <= x (the last C is 1,
    a NaN is above every x), so the number of uniforms whose ancestor is at most j is the number below the
    running maximum M_j of C_0..C_j. The uniforms are put in m = len(u) buckets by f(x) = floor(x m), which is
    monotone: the count below M_j is the size of the buckets before M_j's and a count within its own, which
    holds one uniform on average. A uniform of a later bucket is above M_j (monotone f), so the bucket's first
    three places are compared whatever they hold (three infinities past the end). The ancestors are then the
    counts' running sum.

    Sorting the uniforms (an insertion sort's branches) and the walk's merge mispredict about once a
    uniform, whatever the order of their work; these loops' branches are few and foreseeable, and the
    answer is the walk's bit for bit (tests/test_resampling.py). ``u``: uniforms in [0, 1), as
    ``rng.random`` draws them; values outside are kept in range of the buckets, not placed as the sort would.
    ``count``: m + 2 integers of scratch; ``su``: m + 3 floats (the uniforms in bucket order)."""
    m, n = len(u), len(W)
    if m == 0:
        return 0
    count[:] = 0
    for i in range(m):
        x = u[i] if u[i] >= 0.0 else 0.0
        count[min(np.int64(min(x, 1.0) * m), m - 1) + 2] += 1
    for b in range(m):
        count[b + 2] += count[b + 1]
    for i in range(m):  # then bucket b is su[count[b]:count[b + 1]]
        x = u[i] if u[i] >= 0.0 else 0.0
        b = min(np.int64(min(x, 1.0) * m), m - 1) + 1
        su[count[b]] = u[i]
        count[b] += 1
    su[m] = su[m + 1] = su[m + 2] = np.inf
    a[:] = 0
    one = np.uint64(1)  # unsigned indices: no test for a negative one
    run, top, prev, k = 0.0, 0.0, 0, 0  # the sum of W, M_j (0: no uniform is below 0), r_(j-1), runs
    for j in range(n):
        if prev == m:  # every uniform has its ancestor
            break
        run += W[j]
        c = 1.0 if j == n - 1 else run
        top = max(top, c) if c == c else np.inf
        b = np.uint64(min(np.int64(min(top, 1.0) * m), m - 1))
        lo, hi = np.uint64(count[b]), count[b + one]
        r = np.int64(lo) + (su[lo] < top) + (su[lo + one] < top) + (su[lo + one + one] < top)  # below top
        if hi - np.int64(lo) > 3:
            for q in range(np.int64(lo) + 3, hi):
                r += su[q] < top
        first[k], counts[k], parent[k] = prev, r - prev, j  # a run if it has any uniform: kept then
        k += r > prev
        if r < m:
            a[r] += 1  # the ancestor is above j from the r-th sorted uniform on
        prev = r
    if prev < m:  # no weights, or uniforms outside [0, 1): the walk's ancestor past the last
        first[k], counts[k], parent[k] = prev, m - prev, n
        k += 1
    acc = 0
    for i in range(m):
        acc += a[i]
        a[i] = acc
    return k


def multinomial(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Sequential importance resampling (eq. 17): M iid draws from W, their ancestors in order (the walk of
    the sorted uniforms, :func:`_multinomial_runs`)."""
    W = np.ascontiguousarray(W, dtype=np.float64)
    a, k = np.empty(M, dtype=np.int64), max(1, min(M, len(W) + 1))
    _multinomial_runs(rng.random(M), W, np.empty(M + 2, dtype=np.int64), np.empty(M + 3), a,
                      np.empty(k, dtype=np.int64), np.empty(k), np.empty(k, dtype=np.int64))
    return a


def stratified(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    return _inverse_cdf((np.arange(M) + rng.random(M)) / M, W)


def systematic(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Low-variance resampling: one uniform, M evenly spaced pointers."""
    return _inverse_cdf((np.arange(M) + rng.random()) / M, W)


def stratified_systematic(W: np.ndarray, M: int, rng: np.random.Generator, gen=None) -> np.ndarray:
    """Deterministic floor(M W) copies, then stratified draws on the residual weights.

    ``gen``: ``rng``'s kernel handle (:func:`pipeloc_cli.draws.handle`), where the caller keeps one."""
    W = np.ascontiguousarray(W, dtype=np.float64)
    a = _stratified_systematic(draws.handle(rng) if gen is None else gen, W, M)
    if len(a) == M:
        return a
    # Rounding left the floors short of M with no residual weight to draw on, or over M: put it right.
    counts = np.empty(len(W), dtype=np.int64)
    rest, _ = _floor_counts(W, M, counts, np.empty(len(W)))
    if rest > 0:  # give the copies left over to the largest weights
        counts += np.bincount(np.argsort(-(M * W), kind="stable")[:rest], minlength=len(counts))
    else:  # cannot happen for normalised W; guard against rounding
        counts[np.argsort(-counts, kind="stable")[: -rest]] -= 1
    return _repeat_indices(counts)


@jit
def _stratified_systematic(gen, W, M):
    """The ancestors, in order, each repeated by its count (:func:`stratified_counts`); empty where the
    rounding needs the caller's repair."""
    counts = np.empty(len(W), dtype=np.int64)
    if not stratified_counts(gen, W, M, counts):
        return np.empty(0, dtype=np.int64)
    return _repeat_indices(counts)


@jit(inline=True)
def stratified_counts(gen, W, M, counts):
    """Each particle's number of copies: floor(M W), plus the residual draws with the uniforms of
    ``rng.random(rest)``. False, with nothing drawn, where the rounding needs the caller's repair (the
    rest is < 0, or > 0 with no residual weight)."""
    r = np.empty(len(W))
    rest, r_sum = _floor_counts(W, M, counts, r)  # counts = floor(M W), r = M W - counts
    if rest < 0 or (rest > 0 and r_sum <= 0):
        return False
    if rest > 0:
        U = np.empty(rest)
        fill_uniform(gen, U)
        _residual_draws(U, r, r_sum, counts)
    return True


@jit(inline=True)
def _floor_counts(W, M, counts, r):
    total = 0
    for i in range(len(W)):
        mw = M * W[i]
        counts[i] = np.int64(mw)  # floor, weights being non-negative
        r[i] = mw - counts[i]
        total += counts[i]
    return M - total, pairwise_sum(r)


@jit(inline=True)
def _residual_draws(U, r, r_sum, counts):
    """counts += the stratified draws (m + U_m) / rest, m < rest, on the cumulative residual weights r / r_sum."""
    hits = np.empty(len(U), dtype=np.int64)
    residual_hits(U, r, r_sum, hits)
    for m in range(len(U)):
        counts[hits[m]] += 1


@jit
def residual_hits(U, r, r_sum, hits):
    """The particle of each stratified draw (m + U_m) / rest, m < rest, on the cumulative residual weights
    r / r_sum, into ``hits`` (in increasing order)."""
    n, rest = len(r), len(U)
    # The uniforms increase with m: one merge along the cumulative weights c_i = sum(r[:i + 1]) / r_sum, each
    # summed as it is reached (numpy's searchsorted, side right, on cumsum finds the same i). The last, c_{n-1},
    # is taken as 1 against rounding: su < 1, so the walk stops there without reading it.
    i = 0
    c = 0.0 + r[0] / r_sum
    for m in range(rest):
        su = (m + U[m]) / rest
        while i < n - 1 and c <= su:
            i += 1
            c += r[i] / r_sum
        hits[m] = i


@jit(inline=True)
def _repeat_indices(counts):
    total = 0
    for i in range(len(counts)):
        total += counts[i]
    out = np.empty(total, dtype=np.int64)
    k = 0
    for i in range(len(counts)):
        for _ in range(counts[i]):
            out[k] = i
            k += 1
    return out[:k]


SCHEMES = {
    "multinomial": multinomial,
    "stratified": stratified,
    "systematic": systematic,
    "stratified_systematic": stratified_systematic,
}


def resample(scheme: str, W: np.ndarray, M: int, rng: np.random.Generator, gen=None) -> np.ndarray:
    """``scheme(W, M, rng)``; ``gen``, ``rng``'s kernel handle, for the scheme that draws in a kernel."""
    try:
        fn = SCHEMES[scheme]
    except KeyError:
        raise ValueError(f"unknown resampling scheme {scheme!r}; one of {', '.join(SCHEMES)}") from None
    return fn(W, M, rng, gen) if fn is stratified_systematic else fn(W, M, rng)
