r"""Knowing when the hybrid filter has lost the robot, and helping it back.

*Detection* (:class:`LostDetector`) watches the filter's own signals: the
likelihood of each step's measurement under its prediction (the predicted
particles' mean weight), as AMCL does, a short-term and a long-term
exponential average (``w_fast``, ``w_slow``, rates ``alpha_fast >
alpha_slow``); and the confidence of its last estimate. The filter is
*lost* while ``w_fast < ratio * w_slow`` (the recent measurements are much
less likely than the filter is used to) or its confidence is below
``min_confidence`` (its belief is spread far from its estimate). Events:
``lost`` when it starts, ``recovered`` when it ends.

*Recovery* (:func:`informed_nodes`) injects, at a node detection while lost,
a share ``max(0, 1 - w_fast / w_slow)`` (AMCL's rule, at most ``max_share``)
of the particles where the recent measurements are likely, not uniformly:
at the end node of each directed link, leaving by each exit, with a weight
that multiplies

- the link's length against the odometry since the previous detection
  (a Gaussian of the motion noise accumulated over those steps),
- how well the turn at the previous detection fits leaving the link's start
  node by it (eq. 23's kernel, the best over the arrivals there), and
- how well the turn just measured fits arriving by the link and leaving by
  the exit (eq. 22-23).

The particles are drawn in proportion to it, so a robot kidnapped onto a
link of the right length between two nodes of the right shape is found
after its second detection.
"""

from __future__ import annotations

import math

import numpy as np

from ..network.model import wrap_angle
from .groups import ragged_arange


class LostDetector:
    """AMCL's w_slow / w_fast on the step likelihood (module docstring)."""

    def __init__(self, alpha_slow: float, alpha_fast: float, ratio: float, min_confidence: float = 0.0):
        self.alpha_slow, self.alpha_fast, self.ratio = float(alpha_slow), float(alpha_fast), float(ratio)
        self.min_confidence = float(min_confidence)
        self.w_slow = self.w_fast = None
        self.lost = False

    def update(self, log_likelihood: float, confidence: float | None = None) -> str | None:
        """Take a step's log-likelihood (and the last confidence); "lost" or "recovered" when the state changes."""
        like = math.exp(max(log_likelihood, -700.0))
        if self.w_slow is None:
            self.w_slow = self.w_fast = like
            return None
        self.w_slow += self.alpha_slow * (like - self.w_slow)
        self.w_fast += self.alpha_fast * (like - self.w_fast)
        lost = self.w_fast < self.ratio * self.w_slow or (confidence is not None and confidence < self.min_confidence)
        event = None if lost == self.lost else ("lost" if lost else "recovered")
        self.lost = lost
        return event

    def inject_share(self, max_share: float) -> float:
        """AMCL's share, 1 - w_fast / w_slow, at most ``max_share``; the most while lost on confidence alone."""
        if not self.lost or not self.w_slow:
            return 0.0
        share = max(0.0, 1.0 - self.w_fast / self.w_slow)
        return min(share if share > 0 else max_share, max_share)


def _turn_kernel(hout, arr_rows, exit_rows, turn, rho):
    """Eq. 23's kernel of leaving by ``exit_rows`` after arriving by ``arr_rows`` with the measured turn."""
    delta = wrap_angle(hout[exit_rows] - (hout[arr_rows] + math.pi + turn))  # eq. 22
    return np.exp(-0.5 * np.square(delta / rho))


def informed_nodes(hmap, distance: float, distance_std: float, turn_prev, rho_prev: float, turn: float, rho: float,
                   false_rate: float = 0.0):
    """(node state rows, probabilities): where to inject (module docstring). ``turn_prev`` None: no previous
    detection (only the turn just measured then counts, and every link's length fits). ``false_rate``: the
    detector's beta_p; the previous detection is then a false one with that probability, and its two terms
    are mixed with a uniform term in that proportion."""
    m = hmap
    L = m.n_links
    slot = m.link_end_slot
    hout, ptr, deg = m.adj_heading_out, m.adj_ptr, m.degree
    row_node = np.repeat(np.arange(m.n_nodes), deg)
    # directed links: (start row, end row, length)
    start = np.concatenate([slot[:, 0], slot[:, 1]])
    end = np.concatenate([slot[:, 1], slot[:, 0]])
    length = np.concatenate([m.link_length, m.link_length])
    score = np.exp(-0.5 * np.square((length - distance) / max(distance_std, 1e-6))) if turn_prev is not None \
        else np.ones(2 * L)
    if turn_prev is not None:
        # the previous turn: the best arrival at the start node for leaving by the link's start row
        n0 = row_node[start]
        d0 = deg[n0]
        arr = np.repeat(ptr[n0], d0) + ragged_arange(d0)
        owner = np.repeat(np.arange(2 * L), d0)
        ok = (arr != start[owner]) | (d0[owner] == 1)
        k = np.zeros(len(arr))
        k[ok] = _turn_kernel(hout, arr[ok], start[owner][ok], turn_prev, rho_prev)
        best = np.zeros(2 * L)
        np.maximum.at(best, owner, k)
        score = (1.0 - false_rate) * score * best + false_rate
    # the turn just measured: arriving by the end row, leaving by each other row of the end node
    n1 = row_node[end]
    d1 = deg[n1]
    exits = np.repeat(ptr[n1], d1) + ragged_arange(d1)
    owner = np.repeat(np.arange(2 * L), d1)
    ok = (exits != end[owner]) | (d1[owner] == 1)
    exits, owner = exits[ok], owner[ok]
    w = score[owner] * _turn_kernel(hout, end[owner], exits, turn, rho) / np.maximum(d1[owner] - 1, 1)
    tot = w.sum()
    if not tot > 0:
        return exits, np.full(len(exits), 1.0 / max(len(exits), 1))
    return exits, w / tot
