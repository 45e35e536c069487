r"""The exact filter on the network (``--filter grid``): the hybrid filter's model, computed on a grid of cells.

The robot lives on a 1-D network, so the posterior of the hybrid filter's
model (eq. 18-23, the same parameters and the same reading of the noise)
can be computed outright on cells of length ``h`` along every link, in both
directions, plus the node states (:mod:`.gridstep`). No particles: nothing
to deplete, and a global start is the uniform belief over every state. It
is the ceiling the particle filters can be measured against.

Each step applies the model's linear operator to the belief, normalizes it
(the normalizer is the step's likelihood), and prunes states whose mass is
below ``prune`` times the total, so that once the robot is localized a step
costs about the posterior's support, not the map's length.

*Pruning bound.* Let ``e_t`` bound the relative L1 distance between the
unnormalized exact belief and the pruned one. Pruning a share ``r_t`` of the
mass at step t, and the step's weights being at most ``w_t`` while its
likelihood is ``l_t``, ``e_t <= (w_t e_{t-1} + r_t l_t) / (l_t (1 - r_t))``
(the operator is positive, the motion conserves mass and the weights are at
most ``w_t``); the total variation distance between the filter's posterior
and the exact one is then at most ``e_t / (1 + e_t)``: ``tv_bound``.
``pruned`` sums the shares pruned.

Estimate: the mode on the network as for the hybrid filter (D13, weighted by
the posterior), with the spread and the confidence of the posterior: exact
over the support up to ``EXACT_SUPPORT`` states, over a systematic sample of
that many states by mass beyond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import noise
from ..exact import pairwise_sum
from ..jit import jit
from ..network.model import HybridMap, HybridPose
from ..values import Number
from .base import Estimate, Measurement, from_scenario, param, same_as, share_within, with_likelihood
from .gridstep import Belief, StepOperator, Weights, cells_of
from .mode import link_cell, mode_cells

EXACT_SUPPORT = 4096  # spread over at most this many states, chosen by mass beyond


def _hybrid(key: str, doc: str):
    return same_as("hybrid", key, doc)


@dataclass(frozen=True)
class GridParams:
    """The grid filter's own keys (cell, prune) and the hybrid filter's model parameters, resolved."""

    cell: float = param(Number(lo=0.1, hi=100.0), "h, the cell length (m)", expression=False)
    prune: float = param(Number(lo=0.0, hi=1e-3), "states below this share of the total mass are dropped",
                         expression=False)
    sigma_psi: float = _hybrid("sigma_psi", "σ_ψ of the hybrid filter (matched: D17; the grid carries no drift)")
    sigma_n: float = _hybrid("sigma_n", "σ_n of the hybrid filter (eq. 19)")
    turn_weight: str = _hybrid("turn_weight", "eq. 23 kernel of the hybrid filter")
    sigma_rho: float = _hybrid("sigma_rho", "σ_ρ of the hybrid filter (eq. 23)")
    sigma_rho_min: float = _hybrid("sigma_rho_min", "eq. 23 kernel floor of the hybrid filter")
    epsilon_alpha: float = _hybrid("epsilon_alpha", "ε_α of the hybrid filter (eq. 20-21)")
    beta_p: float = from_scenario("robot.beta_p", "β_p, the detector's false-positive rate (eq. 20)")
    beta_n: float = from_scenario("robot.beta_n", "β_n, the detector's false-negative rate (eq. 21)")
    noise_reading: str = from_scenario("noise_reading", "how sigma * magnitude is read (D1)")
    radius: float = from_scenario("threshold", "the confidence's radius: the error threshold (m)")

    @property
    def particles(self) -> int:  # the registry's common field: a grid has no particles
        return 0


class GridFilter:
    """The exact Bayes filter of the hybrid model on a grid of cells (module docstring)."""

    name = "grid"
    Params = GridParams

    def __init__(self, hmap: HybridMap, params: GridParams, rng: np.random.Generator):
        if hmap.n_links == 0:
            raise ValueError("map has no links")
        self.map = hmap
        self.params = p = params
        self.rng = rng  # unused: the grid filter draws nothing
        self.cells = cells_of(hmap, float(p.cell))
        self.std_reading = noise.is_std(p.noise_reading)
        self.gyro_turns = p.turn_weight == "gyro"
        self.belief = Belief.empty()
        self.n_particles = 0
        self.events: list = []  # (kind, detail) of the last step (this filter reports none)
        self.n_recoveries = 0  # steps whose likelihood vanished (the belief was kept as it was)
        self.pruned = 0.0  # sum of the shares of mass pruned
        self.tv_bound = 0.0  # bound on the total variation distance to the unpruned posterior
        self._e = 0.0
        self.last_log_likelihood = 0.0  # log p(z_t | z_1..t-1) of the last step under the model
        self._mode = mode_cells(hmap)
        self._weights = Weights.of(self.cells, p.sigma_n, p.beta_p, p.beta_n, p.epsilon_alpha)

    # ------------------------------------------------------------ initialisation
    def init_known(self, start: HybridPose) -> None:
        c = self.cells
        if start.is_node:
            n, d = int(start.index), int(start.d)
            first, deg = int(self.map.adj_ptr[n]), int(self.map.degree[n])
            if d > 0:
                rows = np.array([first + d - 1])
            elif d < 0 and deg > 1:  # arrived by |d|: leaves by another row
                rows = np.array([first + r for r in range(deg) if r != -d - 1])
            else:
                rows = np.arange(first, first + deg)
            self.belief = Belief(np.zeros(0, dtype=np.int64), np.zeros(0), rows, np.full(len(rows), 1.0 / len(rows)))
        else:
            cell = c.cell_at(start.index, start.x, start.d)
            self.belief = Belief(np.array([cell]), np.ones(1), np.zeros(0, dtype=np.int64), np.zeros(0))
        self._reset_bounds()

    def init_global(self) -> None:
        """Uniform over every state: each cell by its length, both directions."""
        c = self.cells
        cells = np.arange(c.n_cells, dtype=np.int64)
        dl = c.dl_of(cells)
        i = cells - c.off[dl]
        length = np.minimum((i + 1) * c.h, c.dl_len[dl]) - i * c.h
        length = np.where(c.dl_len[dl] > 0, length, 0.0)
        tot = length.sum()
        p = length / tot if tot > 0 else np.full(len(cells), 1.0 / len(cells))
        keep = p > 0
        self.belief = Belief(cells[keep], p[keep], np.zeros(0, dtype=np.int64), np.zeros(0))
        self._reset_bounds()

    def _reset_bounds(self):
        self.pruned, self.tv_bound, self._e = 0.0, 0.0, 0.0

    # -------------------------------------------------------------------- step
    def turn_kernel_std(self, turn: float) -> float:
        p = self.params
        if not self.gyro_turns:
            return float(p.sigma_rho)
        return float(noise.heading_std(p.sigma_rho, p.sigma_rho_min, (turn,), self.std_reading))

    def operator(self, support: Belief, m: Measurement) -> StepOperator:
        """The step's linear operator for measurement ``m`` on ``support`` (for the smoother, too)."""
        p = self.params
        return StepOperator(
            self.cells, support, float(m.dx), noise.std(p.sigma_psi, abs(float(m.dx)), self.std_reading), bool(m.z_node),
            m.turn, self.turn_kernel_std(m.turn) if m.turn is not None else 1.0, self._weights,
        )

    def max_weight(self, m: Measurement) -> float:
        """The largest weight the update can give a unit of mass (for the pruning bound)."""
        p = self.params
        return max(1.0 - p.beta_p, p.beta_p + p.epsilon_alpha) if m.z_node else max(1.0 - p.beta_n, p.beta_n + p.epsilon_alpha)

    def advance(self, belief: Belief, m: Measurement, op: StepOperator | None = None) -> tuple[Belief, float, float]:
        """One step from a normalized belief: (normalized, pruned belief, log-likelihood, share pruned); ``op`` the
        step's operator on ``belief`` where the caller has built it."""
        out = (self.operator(belief, m) if op is None else op).forward(belief.p, belief.q)
        tot = out.total
        if not (tot > 0 and math.isfinite(tot)):
            return belief, -math.inf, 0.0
        cells, p, rows, q, share = _normalize_prune(out.cells, out.p, out.rows, out.q, 1.0 / tot,
                                                    float(self.params.prune))
        if len(p) + len(q) == 0:  # spread over more than 1 / prune states, all below it: none is dropped
            cells, p, rows, q, share = _normalize_prune(out.cells, out.p, out.rows, out.q, 1.0 / tot, -1.0)
        return Belief(cells, p, rows, q), math.log(tot), share

    def step(self, m: Measurement) -> Estimate:
        new, ll, share = self.advance(self.belief, m)
        if ll == -math.inf:
            self.n_recoveries += 1  # nothing the model allows explains the measurement: keep the belief
            self.last_log_likelihood = -math.inf
        else:
            like = math.exp(ll)
            self._e = (self.max_weight(m) * self._e + share * like) / (like * (1.0 - share)) if share < 1 else math.inf
            self.tv_bound = self._e / (1.0 + self._e)
            self.pruned += share
            self.belief = new
            self.last_log_likelihood = ll
        if m.z_node and m.turn is not None and ll > -math.inf:  # the turn's weights read as densities of scale rho
            ll -= math.log(self.turn_kernel_std(m.turn) * math.sqrt(2.0 * math.pi))
        return with_likelihood(self.estimate(), ll)

    # ---------------------------------------------------------------- estimate
    def poses(self, belief: Belief):
        """(is_node, index, x, d, mass) of every state the belief holds."""
        link, x, d = self.cells.poses(belief.cells)
        c = self.cells
        is_node = np.concatenate([np.zeros(len(link), dtype=bool), np.ones(len(belief.rows), dtype=bool)])
        idx = np.concatenate([link, c.row_node[belief.rows]])
        xs = np.concatenate([x, np.zeros(len(belief.rows))])
        ds = np.concatenate([d, c.row_k[belief.rows]])
        return is_node, idx, xs, ds, np.concatenate([belief.p, belief.q])

    def estimate(self, belief: Belief | None = None) -> Estimate:
        """The mode of the posterior on the network (D13) and the weighted median distance to it."""
        b = self.belief if belief is None else belief
        mc, c, t = self._mode, self.cells, self.cells._table()
        n = b.size
        cell, x, d, w = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
        _mode_states(b.cells, b.p, b.rows, b.q, t["link"], t["x"], t["d"], c.row_node, c.row_k, mc.off, mc.inv_h,
                     mc.last, mc.n_link_cells, cell, x, d, w)
        est = mc.mode(cell, x, d, w)
        est = est + self.map.pose_at(*est)
        xy, w = self._positions(b, w)
        dist = np.hypot(xy[:, 0] - est[4], xy[:, 1] - est[5])
        order = np.argsort(dist)
        cw = np.cumsum(w[order])
        spread = float(dist[order][min(int(np.searchsorted(cw, 0.5 * cw[-1])), len(cw) - 1)])
        return Estimate(*est, spread=spread, confidence=share_within(dist, float(self.params.radius), w))

    def _positions(self, b: Belief, w: np.ndarray | None = None):
        """Global positions and masses ``w`` of the states (a systematic sample of EXACT_SUPPORT by mass beyond)."""
        w = np.concatenate([b.p, b.q]) if w is None else w
        cells, rows = b.cells, b.rows
        if len(w) > EXACT_SUPPORT:
            u = (np.arange(EXACT_SUPPORT) + 0.5) / EXACT_SUPPORT * w.sum()
            pick = np.minimum(np.searchsorted(np.cumsum(w), u), len(w) - 1)
            nc = len(cells)
            cells, rows, w = cells[pick[pick < nc]], rows[pick[pick >= nc] - nc], np.ones(EXACT_SUPPORT)
        return np.concatenate([self.cells.xy(cells), self.map.node_xy[self.cells.row_node[rows]]]), w

    def smoother(self, lag: int | None = None, viterbi: bool = False):
        from .smoothing import GridSmoother

        return GridSmoother(self, lag, viterbi)

    def particles_xyt(self, n: int | None = None) -> np.ndarray:
        """The states of most mass (at most n), as global poses: what Foxglove can draw of a grid."""
        is_node, idx, x, d, w = self.poses(self.belief)
        top = np.argsort(-w, kind="stable")[: n or len(w)]
        return self.map.to_global(is_node[top], idx[top], x[top], d[top])


@jit
def _mode_states(cells, p, rows, q, cell_link, cell_x, cell_d, row_node, row_k, off, inv_h, last, n_link_cells,
                 cell, x, d, w):
    """Each state of a belief as the mode takes it (GridFilter.poses, then ModeCells.cells) in one pass: its cell
    of the mode, its distance from the link's start node, its direction and its mass; the cells, then the rows."""
    nc = len(cells)
    for i in range(nc):
        k = cells[i]
        link, xk = cell_link[k], cell_x[k]
        cell[i] = link_cell(link, xk, off, inv_h, last)
        x[i], d[i], w[i] = xk, cell_d[k], p[i]
    for j in range(len(rows)):
        r = rows[j]
        cell[nc + j] = n_link_cells + row_node[r]
        x[nc + j], d[nc + j], w[nc + j] = 0.0, row_k[r], q[j]


@jit
def _normalize_prune(cells, p, rows, q, c, thr):
    """The belief scaled by ``c`` (to a total of 1), without its states of mass ``thr`` or less, scaled again to a
    total of 1, and the share dropped: the sums of the states kept and dropped each as numpy's sum of them."""
    n, m = len(p), len(q)
    kc, kp, gone_p = np.empty(n, dtype=np.int64), np.empty(n), np.empty(n)
    kr, kq, gone_q = np.empty(m, dtype=np.int64), np.empty(m), np.empty(m)
    a, g_p = _split(cells, p, c, thr, kc, kp, gone_p)
    b, g_q = _split(rows, q, c, thr, kr, kq, gone_q)
    share = pairwise_sum(gone_p[:g_p]) + pairwise_sum(gone_q[:g_q])
    kept = pairwise_sum(kp[:a]) + pairwise_sum(kq[:b])
    kp[:a] /= kept
    kq[:b] /= kept
    if 2 * a < n:  # most dropped: a copy, so a belief kept by the smoother does not hold the larger array
        return kc[:a].copy(), kp[:a].copy(), kr[:b].copy(), kq[:b].copy(), share
    return kc[:a], kp[:a], kr[:b].copy(), kq[:b].copy(), share


@jit(inline=True)
def _split(ids, mass, c, thr, kept_ids, kept, gone):
    """``mass * c`` into the states kept (above ``thr``, with their ids) and the values dropped, each in order;
    returns how many of each."""
    a = g = 0
    for i in range(len(mass)):
        v = mass[i] * c
        if v > thr:
            kept_ids[a], kept[a] = ids[i], v
            a += 1
        else:
            gone[g] = v
            g += 1
    return a, g
