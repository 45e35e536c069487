r"""Smoothing: estimates given the whole log (or a fixed lag of it), for the grid and the particle filters.

A smoother rides along a filter: after each of the filter's steps,
``record(t, m)`` keeps what it needs and returns the smoothed estimates that
are final by then; ``finish()`` returns the rest. Each estimate comes as
``(kind, t, Estimate)``, ``kind`` being ``"smoothed"`` (the marginal mode
given the measurements) or ``"viterbi"`` (the single most likely path).

*Grid filter, exact (GridSmoother).* Forward-backward on the grid filter's
own (pruned) model: with ``alpha_t`` the filtered belief and ``A_t`` step
t's linear operator (:mod:`.gridstep`), ``beta_T = 1``, ``beta_{t-1} =
A_t^T beta_t``, and the smoothed marginal is ``alpha_t beta_t``,
normalized. The forward beliefs are not all kept: a checkpoint every
``checkpoint`` steps, and each segment is computed again from its checkpoint
in the backward pass (the filter draws nothing, so the recomputation is
exact): memory grows with the log's length over the checkpoint interval,
time is about three forward passes. Viterbi is the same scheme in the
max-product semiring, with backtracking through ``A_t^T`` of the one state
on the path. With ``lag`` N, the smoother keeps a window of beliefs and,
every N steps, runs the backward pass over the last 2N to finalize the
oldest N: each estimate then uses at least N steps of the future, in
constant memory (Viterbi needs the whole log and is not made).

*Particle filters (LineageSmoother).* The genealogical smoother (Kitagawa,
1996): the particles of the last population and their ancestors form
samples of the joint smoothing distribution; the marginal at step t is the
set of time-t ancestors of the final particles, whose mode (D13) is the
smoothed estimate. A particle proposed by mixture sampling (eq. 24) takes
as ancestor the particle that gave its node the most eq. 28 mass. The
lineages coalesce going back (path degeneracy): far from the end the
marginal is one path, the surviving one. With ``lag`` N, the population at
t + N gives step t's estimate (blocks of N as for the grid).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .base import Measurement
from .gridstep import Belief

# A segment's operators are kept for its backward pass where their motion buffer is at most this long (a
# localized belief: some tens of MB for a segment at most); a wider belief's are built again.
_KEEP_OPERATOR = 32_768


def _normalize(b: Belief) -> Belief:
    top = max(float(b.p.max()) if len(b.p) else 0.0, float(b.q.max()) if len(b.q) else 0.0)
    return b if top <= 0 else b.scaled(1.0 / top)


def _product(a: Belief, beta: tuple[np.ndarray, np.ndarray]) -> Belief:
    p, q = a.p * beta[0], a.q * beta[1]
    tot = float(p.sum() + q.sum())
    return Belief(a.cells, p / tot, a.rows, q / tot) if tot > 0 else a


class GridSmoother:
    """Forward-backward (and Viterbi) for a :class:`~pipeloc_cli.filters.grid.GridFilter` (module docstring).

    Steps are numbered from 0; the belief after step t is ``A[t + 1]``, the start's ``A[0]``.
    """

    def __init__(self, f, lag: int | None = None, viterbi: bool = False, checkpoint: int = 64):
        self.f, self.lag, self.C = f, lag, int(checkpoint)
        self.viterbi = bool(viterbi) and lag is None
        self.kinds = ("smoothed", "viterbi") if self.viterbi else ("smoothed",)
        self.meas: list[Measurement] = []
        self.kept: set[int] = set()  # steps the model could not explain: the filter kept its belief
        self.checkpoints = {0: f.belief}  # k -> A[k]
        self.window: deque = deque()  # lag mode: (t, A[t], A[t + 1], m_t)
        self._before = f.belief
        self.path = None

    # ---------------------------------------------------------------- record
    def record(self, t: int, m: Measurement) -> list:
        after = self.f.belief
        kept = self.f.last_log_likelihood == -np.inf
        if self.lag is not None:
            self.window.append((t, self._before, after, m, kept))
            self._before = after
            return self._flush(self.lag) if len(self.window) >= 2 * self.lag else []
        self.meas.append(m)
        if kept:
            self.kept.add(t)
        if (t + 1) % self.C == 0:
            self.checkpoints[t + 1] = after
        return []

    def finish(self) -> list:
        if self.lag is not None:
            return self._flush(len(self.window)) if self.window else []
        if not self.meas:
            return []
        out = self._smooth_all()
        if self.viterbi:
            out += self._viterbi()
        return out

    def _back(self, before: Belief, after: Belief, m: Measurement, kept: bool, beta, op=None):
        """beta on A[t + 1] -> beta on A[t], through step t's operator (``op`` where kept from the forward pass;
        the identity for a kept step)."""
        if kept:
            return beta
        b_next = _normalize(Belief(after.cells, beta[0], after.rows, beta[1]))
        return (self.f.operator(before, m) if op is None else op).adjoint(b_next)

    # --------------------------------------------------------- fixed lag
    def _flush(self, n_emit: int) -> list:
        """Backward over the window, finalize its oldest ``n_emit`` steps and drop them."""
        items = list(self.window)
        last = items[-1][2]
        beta = (np.ones(len(last.cells)), np.ones(len(last.rows)))
        out = []
        for k in range(len(items) - 1, -1, -1):
            t, before, after, m, kept = items[k]
            if k < n_emit:
                out.append(("smoothed", t, self.f.estimate(_product(after, beta))))
            beta = self._back(before, after, m, kept, beta)
        for _ in range(n_emit):
            self.window.popleft()
        out.reverse()
        return out

    # ------------------------------------------------------- whole log
    def _segment(self, a: int, b: int) -> tuple[list[Belief], list]:
        """A[a] .. A[b], from the checkpoint at a, exactly as the forward pass had them, and the operators of the
        steps a .. b - 1 for the backward pass, those of small supports (None for the others: built again)."""
        out, ops = [self.checkpoints[a]], []
        for t in range(a, b):
            op = None
            if t in self.kept:
                out.append(out[-1])
            else:
                op = self.f.operator(out[-1], self.meas[t])
                out.append(self.f.advance(out[-1], self.meas[t], op)[0])
            ops.append(op if op is not None and op.n_buf <= _KEEP_OPERATOR else None)
        return out, ops

    def _smooth_all(self) -> list:
        T = len(self.meas)
        out = [None] * T
        beta = None
        for a in sorted((k for k in self.checkpoints if k < T), reverse=True):
            b = min(a + self.C, T)
            alphas, ops = self._segment(a, b)
            for t in range(b - 1, a - 1, -1):
                after, before = alphas[t + 1 - a], alphas[t - a]
                if beta is None:
                    beta = (np.ones(len(after.cells)), np.ones(len(after.rows)))
                out[t] = ("smoothed", t, self.f.estimate(_product(after, beta)))
                beta = self._back(before, after, self.meas[t], t in self.kept, beta, ops[t - a])
                ops[t - a] = None
        return out

    def _viterbi(self) -> list:
        """The most likely path: max-product forward with checkpoints, backtracking through A_t^T."""
        f, T = self.f, len(self.meas)
        thr = float(f.params.prune)
        kept = set()

        def vstep(delta: Belief, t: int) -> Belief:
            out = f.operator(delta, self.meas[t]).forward_max(delta.p, delta.q)
            top = max(float(out.p.max()) if len(out.p) else 0.0, float(out.q.max()) if len(out.q) else 0.0)
            if not top > 0:
                kept.add(t)
                return delta
            kc, kr = out.p > thr * top, out.q > thr * top
            return Belief(out.cells[kc], out.p[kc] / top, out.rows[kr], out.q[kr] / top)

        checks = {0: self.checkpoints[0]}
        delta = checks[0]
        for t in range(T):
            delta = vstep(delta, t)
            if (t + 1) % self.C == 0 and t + 1 < T:
                checks[t + 1] = delta
        path = [None] * T
        path[T - 1] = _argmax(delta)
        for a in sorted(checks, reverse=True):
            b = min(a + self.C, T)
            deltas = [checks[a]]
            for t in range(a, b):
                deltas.append(vstep(deltas[-1], t))
            for t in range(min(b - 1, T - 2), a - 1, -1):  # the state after step t, given the one after t + 1
                if t + 1 in kept:
                    path[t] = path[t + 1]
                    continue
                here = deltas[t + 1 - a]
                w = f.operator(here, self.meas[t + 1]).adjoint(_one_hot(path[t + 1]))
                cand = Belief(here.cells, here.p * w[0], here.rows, here.q * w[1])
                path[t] = _argmax(cand if cand.total > 0 else here)
        self.path = path  # the states: ("cell", global cell id) or ("row", node-state row), for pipeloc tune
        return [("viterbi", t, f.estimate(_one_hot(state))) for t, state in enumerate(path)]


def _argmax(b: Belief):
    pc = float(b.p.max()) if len(b.p) else -1.0
    pr = float(b.q.max()) if len(b.q) else -1.0
    if pc >= pr:
        return "cell", int(b.cells[int(np.argmax(b.p))])
    return "row", int(b.rows[int(np.argmax(b.q))])


def _one_hot(state) -> Belief:
    kind, idx = state
    z = np.zeros(0, dtype=np.int64)
    if kind == "cell":
        return Belief(np.array([idx]), np.ones(1), z, np.zeros(0))
    return Belief(z, np.zeros(0), np.array([idx]), np.ones(1))


class LineageSmoother:
    """The genealogical smoother of a particle filter (module docstring).

    The filter provides ``snapshot()`` (its particles after the step, as a
    tuple of arrays), ``last_parents`` (each particle's index at the previous
    step) and ``estimate_of_counts(snapshot, counts)``, the estimate of the snapshot's particles with
    ``counts`` copies of each (0: not in the set).
    """

    kinds = ("smoothed",)

    def __init__(self, f, lag: int | None = None):
        self.f, self.lag = f, lag
        self.items: deque = deque()  # (t, snapshot, parents)

    def record(self, t: int, m: Measurement) -> list:
        self.items.append((t, self.f.snapshot(), self.f.last_parents))
        if self.lag is not None and len(self.items) >= 2 * self.lag:
            return self._flush(self.lag)
        return []

    def finish(self) -> list:
        return self._flush(len(self.items))

    def _flush(self, n_emit: int) -> list:
        items = list(self.items)
        n = len(items[-1][1][0])
        lineage = np.arange(n)  # the last population, traced back
        ests = [None] * n_emit
        for k in range(len(items) - 1, -1, -1):
            t, snap, parents = items[k]
            if k < n_emit:  # the copies of each particle of step t among the ancestors
                ests[k] = ("smoothed", t, self.f.estimate_of_counts(snap, np.bincount(lineage)))
            lineage = parents[lineage]
        for _ in range(n_emit):
            self.items.popleft()
        return ests
