r"""The particle filter in hybrid metric-topological space (paper section IV).

Each particle is a hybrid pose (eq. 1): an element (link or node) index, a
distance along it and a discrete direction. One call of :meth:`HybridFilter.step`
runs, for one time step's measurements (``dx``, ``turn``, ``z``):

1. Prediction (eq. 18). Particles at nodes enter the link of their leaving
   direction; every particle moves ``dx + psi`` along its direction,
   ``psi ~ N(0, sigma_psi dx)``. A particle that runs past the end of its link
   passes the node there onto another incident link chosen uniformly (back
   only at a dead end), as many times as the step requires (short links).
2. Node transition when z = N (eq. 9, 19): a particle moves into its nearest
   node with probability ``exp(-xi^2 / 2 sigma_n^2)``. It arrives *forwards*
   (direction ``-k``: it came by incidence k) when the node lies ahead of it,
   or is the node it passed during this step, and *backwards* (``+k``: it is
   leaving by the link it is in) when the node lies behind it.
3. Weighting (eq. 20, 21): ``1 - beta`` where the particle agrees with the
   detection, ``beta + epsilon_alpha`` where it does not; for z = L a
   particle disagrees when it passed a node during the step.
   Turn weighting (eq. 22, 23) when a turn was measured: a forward particle
   predicts its heading ``theta_arrival + dtheta`` (eq. 22) and is weighted by
   ``exp(-delta^2 / 2 sigma_rho^2)``, delta the angle between that prediction
   and the link it leaves by; a backward particle gets 1/2 (eq. 23).
   The leaving link is drawn in proportion to that weight among the node's
   other links and the particle's weight is the mean of the weight over
   them: the expectation of eq. 23 under the robot's uniform choice of link,
   computed exactly instead of sampled (Rao-Blackwellised), so fewer
   particles are lost to the random choice of a wrong exit.
4. Mixture sampling (section IV-B, eq. 24-28) at every node detection:
   new particles are proposed at the nodes at the ends of links that hold
   particles, one in each discrete direction (eq. 24), weighted by the
   predicted belief of that node (eq. 26-28): the sum over particles in the
   adjacent links of the integral of the eq. 19 transition probability
   against a Gaussian kernel of width ``sigma_g`` around the particle
   (eq. 27), which is analytic:
   ``sigma_n / sqrt(sigma_n^2 + sigma_g^2) * exp(-xi^2 / 2 (sigma_n^2 + sigma_g^2))``.
   Eq. 28 does not depend on the direction; the node's predicted mass is
   shared equally among its 2 D^n discrete directions, and each proposal
   is then weighted by the detection and the turn like any particle at a
   node. The proposals and the predicted particles are combined before
   resampling.
5. Resampling of the combined set back to M particles with the
   stratified/low-variance combination (``resampling.stratified_systematic``).
6. Estimate: the mode of the particle distribution on the network (see
   :meth:`HybridFilter.estimate` and docs/algorithms.md).

Parameters: :class:`HybridParams` (Table II; docs/decisions.md D1, D3, D4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import noise
from ..network.model import HybridMap, HybridPose, wrap_angle
from ..values import Flag, Integer, Number, bounded
from .base import Estimate, Measurement, from_scenario, param
from .groups import dense_unique, group_sum, ragged_arange
from .resampling import resample

_MAX_PASSES = 10_000  # cycles of zero-length links cannot trap a particle forever


@dataclass(frozen=True)
class HybridParams:
    """The hybrid filter's parameters (Table II, "1D"); defaults in the bundled default.yaml."""

    particles: int = param(Integer(1), "M, the number of particles", expression=False)
    sigma_psi: float = param(bounded("filter_sigma"), "σ_ψ, eq. 18 motion model noise: sigma_psi*dx read as D1 says")
    sigma_n: float = param(bounded("std_m"), "σ_n, eq. 19 node transition std (m)")
    sigma_rho: float = param(bounded("std_rad"), "σ_ρ, eq. 23 angular weight std (rad), D3")
    sigma_g: float = param(bounded("std_m"), "σ_g, eq. 27 kernel std (m), D4")
    epsilon_alpha: float = param(Number(lo=0.0, hi=1.0), "ε_α, eq. 20-21 weight floor")
    mixture: bool = param(Flag(), "mixture distribution sampling, section IV-B (eq. 24-28)", expression=False)
    mixture_weight: float = param(bounded("scale"), "scale of the proposals' weights against the predicted set's")
    beta_p: float = from_scenario("robot.beta_p", "β_p, the detector's false-positive rate (eq. 20)")
    beta_n: float = from_scenario("robot.beta_n", "β_n, the detector's false-negative rate (eq. 21)")
    noise_reading: str = from_scenario("noise_reading", "how sigma * magnitude is read (D1)")


class HybridFilter:
    """The particle filter in hybrid metric-topological space (module docstring)."""

    name = "hybrid"
    Params = HybridParams
    bytes_per_particle = 200  # peak memory per particle, measured (docs/scenarios.md, "Bounds")
    resampling = "stratified_systematic"  # paper IV-A-2
    cell_length = 10.0  # m, cells of the mode estimate

    def __init__(self, hmap: HybridMap, params: HybridParams, rng: np.random.Generator):
        if hmap.n_links == 0:
            raise ValueError("map has no links")
        p = params
        if int(p.particles) < 1:
            raise ValueError("particles must be at least 1")
        if p.sigma_psi < 0 or min(p.sigma_n, p.sigma_rho, p.sigma_g) <= 0:
            raise ValueError("sigma_psi must be >= 0 and sigma_n, sigma_rho, sigma_g > 0")
        self.map = hmap
        self.params = p
        self.rng = rng
        self.n_particles = M = int(p.particles)
        self.sigma_psi = float(p.sigma_psi)
        self.sigma_n = float(p.sigma_n)
        self.sigma_rho = float(p.sigma_rho)
        self.sigma_g = float(p.sigma_g)
        self.epsilon_alpha = float(p.epsilon_alpha)
        self.beta_p = float(p.beta_p)
        self.beta_n = float(p.beta_n)
        self.mixture = bool(p.mixture)
        self.mixture_weight = float(p.mixture_weight)
        self.std_reading = noise.is_std(p.noise_reading)
        self.n_recoveries = 0  # steps whose weights all vanished (reset to equal weights)
        self.last_n_proposals = 0  # eq. 24 proposals of the last node detection
        self.last_w_reg = None  # eq. 20-23 weights of the last step's predicted particles (None: all equal)
        self._any_node = False  # some particle is at a node

        m = hmap
        self._L = m.link_length
        self._u = m.link_u
        self._v = m.link_v
        self._slot = m.link_end_slot
        self._ptr = m.adj_ptr
        self._deg = m.degree
        self._alink = m.adj_link
        self._aend = m.adj_end
        self._hout = m.adj_heading_out
        self._maxdeg = int(self._deg.max()) if m.n_nodes else 0
        # Node of each incidence row, and the row's index k (1-based) at its node.
        self._row_node = np.repeat(np.arange(m.n_nodes), self._deg)
        self._row_k = np.arange(len(self._alink)) - self._ptr[self._row_node] + 1
        # Cells of the mode estimate: links cut into cells of about cell_length.

        n_cells = np.maximum(1, np.ceil(self._L / self.cell_length).astype(np.int64))
        self._cell_off = np.concatenate([[0], np.cumsum(n_cells)])
        self._cell_h = np.where(self._L > 0, self._L / n_cells, 1.0)
        self._n_link_cells = int(self._cell_off[-1])
        self._cell_link = np.repeat(np.arange(m.n_links), n_cells)
        self._cell_last = self._cell_off[1:] - 1
        self._inv_h = 1.0 / self._cell_h
        self._has_next = np.zeros(self._n_link_cells + m.n_nodes, dtype=bool)  # cell c+1 is in the same link
        self._has_next[: self._n_link_cells] = True
        self._has_next[self._cell_last] = False
        # Cell centres in global coordinates (nodes after the link cells), for the spread.
        ci = np.arange(self._n_link_cells) - self._cell_off[self._cell_link]
        cxy, _ = m.point_on_link(self._cell_link, (ci + 0.5) * self._cell_h[self._cell_link])
        cell_xy = np.concatenate([cxy.reshape(-1, 2), m.node_xy])
        self._cell_x, self._cell_y = cell_xy[:, 0].copy(), cell_xy[:, 1].copy()
        self._link_p = self._L / self._L.sum() if self._L.sum() > 0 else np.full(m.n_links, 1.0 / m.n_links)

        self.is_node = np.zeros(M, dtype=bool)
        self.idx = np.zeros(M, dtype=np.int64)
        self.x = np.zeros(M)
        self.d = np.ones(M, dtype=np.int64)

    # ------------------------------------------------------------ initialisation
    def init_known(self, start: HybridPose) -> None:
        """All particles at the known start pose (``--init known``)."""
        self.is_node[:] = bool(start.is_node)
        self.idx[:] = int(start.index)
        self.x[:] = 0.0 if start.is_node else float(start.x)
        self.d[:] = int(start.d)
        self._any_node = bool(start.is_node)

    def init_global(self) -> None:
        """Particles uniform over the network by length, either direction (``--init global``)."""
        rng = self.rng
        self.is_node[:] = False
        self.idx[:] = rng.choice(self.map.n_links, size=self.n_particles, p=self._link_p)
        self.x[:] = rng.random(self.n_particles) * self._L[self.idx]
        self.d[:] = np.where(rng.random(self.n_particles) < 0.5, 1, -1)
        self._any_node = False

    # ------------------------------------------------------------------ helpers
    def _other_link(self, node: np.ndarray, arr_row: np.ndarray) -> np.ndarray:
        """A uniformly chosen incidence of ``node`` other than ``arr_row`` (itself at a dead end).

        ``arr_row`` -1 means no arrival: any incidence, uniformly.
        """
        deg = self._deg[node]
        skip = (arr_row >= 0) & (deg > 1)
        r = (self.rng.random(len(node)) * (deg - skip)).astype(np.int64)
        row = self._ptr[node] + r
        row = row + (skip & (row >= arr_row))
        return np.where((arr_row >= 0) & (deg == 1), arr_row, row)

    def _leave_nodes(self) -> None:
        """Particles at nodes enter the link of their leaving direction d = +k."""
        j = np.flatnonzero(self.is_node)
        if len(j) == 0:
            return
        n = self.idx[j]
        d = self.d[j]
        # A node pose without a leaving direction (d <= 0): leave by another link, uniformly.
        undecided = d <= 0
        if np.any(undecided):
            arr = np.where(d < 0, self._ptr[n] - d - 1, -1)
            row_u = self._other_link(n[undecided], arr[undecided])
            d = d.copy()
            d[undecided] = self._row_k[row_u]
        row = self._ptr[n] + d - 1
        link = self._alink[row]
        at_start = self._aend[row] == 0
        self.is_node[j] = False
        self.idx[j] = link
        self.x[j] = np.where(at_start, 0.0, self._L[link])
        self.d[j] = np.where(at_start, 1, -1)

    def _predict(self, dx: float):
        """Eq. 18 and the passage through nodes.

        Returns (nodes passed per particle, row of the last node arrival), or
        (None, None) when no particle reached the end of its link.
        """
        M = self.n_particles
        psi = self.rng.standard_normal(M) * noise.std(self.sigma_psi, abs(dx), self.std_reading)  # eq. 18
        s = np.maximum(dx + psi, 0.0)  # the robot cannot turn round in a pipe
        x = self.x
        x += self.d * s
        idx, d = self.idx, self.d
        over = d * x - (d > 0) * self._L[idx]  # distance beyond the end ahead (eq. 18 overshoot)
        j = np.flatnonzero(over > 0)
        if len(j) == 0:
            return None, None
        passed = np.zeros(M, dtype=np.int64)
        arr_row = np.full(M, -1, dtype=np.int64)
        for _ in range(_MAX_PASSES):
            if len(j) == 0:
                break
            l = idx[j]
            fwd = d[j] > 0
            a = self._slot[l, fwd.astype(np.int64)]  # incidence by which the particle arrives
            node = np.where(fwd, self._v[l], self._u[l])
            row = self._other_link(node, a)
            nl = self._alink[row]
            start = self._aend[row] == 0
            rem = over[j]
            idx[j] = nl
            d[j] = np.where(start, 1, -1)
            x[j] = np.where(start, rem, self._L[nl] - rem)
            passed[j] += 1
            arr_row[j] = a
            o = rem - self._L[nl]  # what remains beyond the new link's far end
            over[j] = o
            j = j[o > 0]
        else:  # pragma: no cover - only a cycle of zero-length links gets here
            x[j] = np.clip(x[j], 0.0, self._L[idx[j]])
        return passed, arr_row

    def _turn_weights(self, arr_row: np.ndarray, turn: float | None):
        """Eq. 22-23 for forward arrivals by ``arr_row``: (weight, chosen leaving row).

        The leaving row is drawn among the node's other incidences in proportion
        to ``exp(-delta^2 / 2 sigma_rho^2)``; the weight is that kernel's mean over
        them. Without a turn measurement the choice is uniform and the weight 1.
        The kernel depends only on the arrival row: it is computed once per
        distinct row and shared by the particles that arrived by it.
        """
        if turn is None:
            return np.ones(len(arr_row)), self._other_link(self._row_node[arr_row], arr_row)
        rows_u, inv = dense_unique(arr_row)
        n = self._row_node[rows_u]
        deg = self._deg[n]
        K = max(self._maxdeg, 1)
        cols = np.arange(K)
        rows = self._ptr[n][:, None] + cols
        valid = (cols < deg[:, None]) & ((rows != rows_u[:, None]) | (deg[:, None] == 1))
        rows = np.where(valid, rows, 0)
        theta_pred = self._hout[rows_u] + np.pi + turn  # eq. 22: arrival heading + measured turn
        delta = wrap_angle(self._hout[rows] - theta_pred[:, None])
        lik = np.where(valid, np.exp(-0.5 * np.square(delta / self.sigma_rho)), 0.0)
        tot = lik.sum(axis=1)
        alpha = tot / valid.sum(axis=1)
        # Draw a column with probability lik / tot (uniform among valid where all underflow).
        pick = np.where(tot[:, None] > 0, lik, valid.astype(float))
        cum = np.cumsum(pick, axis=1)
        cum /= cum[:, -1:]
        u = self.rng.random(len(arr_row))
        col = np.minimum((cum[inv] <= u[:, None]).sum(axis=1), K - 1)
        return alpha[inv], rows[inv, col]

    # -------------------------------------------------------------------- step
    def step(self, m: Measurement) -> Estimate:
        """One time step: predict, transition, weight, mix, resample, estimate.

        ``m.bend`` (the gyro's heading change along curved pipes) carries no
        information in hybrid space, where a particle follows its link's
        geometry by construction.
        """
        dx, turn, z_node = m.dx, m.turn, m.z_node
        if self._any_node:
            self._leave_nodes()
        passed, cross_arr = self._predict(float(dx))
        M = self.n_particles
        idx, x, d = self.idx, self.x, self.d
        if passed is None and not z_node:
            # Equal weights (eq. 21, nobody passed a node): resampling would return every particle once.
            self.last_w_reg = None
            self._any_node = False
            return self.estimate()
        if passed is None:
            passed = np.zeros(M, dtype=np.int64)
            cross_arr = np.full(M, -1, dtype=np.int64)
        if z_node:
            w_reg, prop = self._node_detection(passed, cross_arr, turn)
        else:
            # Eq. 21: a particle that passed a node the robot did not detect disagrees.
            w_reg = np.where(passed > 0, self.beta_n + self.epsilon_alpha, 1.0 - self.beta_n)
            prop = None
        self.last_w_reg = w_reg  # eq. 20-23 weights of the predicted particles, for inspection
        w = w_reg / M  # each predicted particle carries 1/M of the predicted belief
        if prop is not None:
            p_node, p_d, p_w = prop
            all_w = np.concatenate([w, p_w])
            all_node = np.concatenate([self.is_node, np.ones(len(p_node), dtype=bool)])
            all_idx = np.concatenate([idx, p_node])
            all_x = np.concatenate([x, np.zeros(len(p_node))])
            all_d = np.concatenate([d, p_d])
        else:
            all_w, all_node, all_idx, all_x, all_d = w, self.is_node, idx, x, d
        tot = all_w.sum()
        if not np.isfinite(tot) or tot <= 0:
            # Every hypothesis was ruled out: keep them all, equally weighted.
            self.n_recoveries += 1
            W = np.full(len(all_w), 1.0 / len(all_w))
        else:
            W = all_w / tot
        a = resample(self.resampling, W, M, self.rng)
        self.is_node = all_node[a] if (z_node or self._any_node) else np.zeros(M, dtype=bool)
        self.idx = all_idx[a]
        self.x = all_x[a]
        self.d = all_d[a]
        self._any_node = bool(z_node)
        return self.estimate()

    def _node_detection(self, passed, cross_arr, turn):
        """z = N: eq. 19 transitions, eq. 20 and 23 weights, and the eq. 24-28 proposals."""
        M = self.n_particles
        idx, x, d = self.idx, self.x, self.d
        L = self._L[idx]
        to_v = x > L - x  # nearest node is the link's end node
        xi = np.where(to_v, L - x, x)  # eq. 9
        proposals = self._proposals(idx, x, L, turn) if self.mixture else None
        trans = self.rng.random(M) < np.exp(-0.5 * np.square(xi / self.sigma_n))  # eq. 19
        w = np.where(trans, 1.0 - self.beta_p, self.beta_p + self.epsilon_alpha)  # eq. 20
        j = np.flatnonzero(trans)
        if len(j):
            lj, tv, dj = idx[j], to_v[j], d[j]
            slot = self._slot[lj, tv.astype(np.int64)]  # this link's incidence at the node
            node = self._row_node[slot]
            ahead = (dj > 0) == tv
            # The node behind is the one passed during this step: that is a forward arrival too.
            behind_passed = ~ahead & (passed[j] > 0)
            arr = np.where(ahead, slot, np.where(behind_passed, cross_arr[j], -1))
            fwd = arr >= 0
            new_d = self._row_k[slot].copy()  # backward: leaving by the link it is in (+k)
            if np.any(fwd):
                alpha, leave = self._turn_weights(arr[fwd], turn)
                w[j[fwd]] *= alpha
                new_d[fwd] = self._row_k[leave]
            if turn is not None:
                w[j[~fwd]] *= 0.5  # eq. 23, d > 0
            self.is_node[j] = True
            idx[j] = node
            x[j] = 0.0
            d[j] = new_d
        return w, proposals

    def _proposals(self, idx, x, L, turn):
        """Eq. 24-28: particles at the nodes adjacent to occupied links, in every direction."""
        s2 = self.sigma_n**2 + self.sigma_g**2
        c0 = self.sigma_n / np.sqrt(s2)  # eq. 28's integral of eq. 19 against the eq. 27 kernel
        k_u = c0 * np.exp(-0.5 * np.square(x) / s2)
        k_v = c0 * np.exp(-0.5 * np.square(L - x) / s2)
        keys = np.concatenate([self._u[idx], self._v[idx]])
        nodes, mass = group_sum(keys, np.concatenate([k_u, k_v]))
        keep = mass > 1e-9 * mass.max() if len(mass) else mass > 0
        nodes, mass = nodes[keep], mass[keep] / self.n_particles
        deg = self._deg[nodes]
        # One proposal per discrete direction: -k (arrived by k) and +k (leaving by k).
        rows = np.repeat(self._ptr[nodes], deg) + ragged_arange(deg)
        share = np.repeat(mass / (2 * deg), deg) * (1.0 - self.beta_p)
        alpha, leave = self._turn_weights(rows, turn)
        back = 0.5 if turn is not None else 1.0
        p_node = np.concatenate([self._row_node[rows], self._row_node[rows]])
        p_d = np.concatenate([self._row_k[leave], self._row_k[rows]])
        p_w = np.concatenate([share * alpha, share * back]) * self.mixture_weight
        self.last_n_proposals = len(p_node)
        return p_node, p_d, p_w

    # ---------------------------------------------------------------- estimate
    def estimate(self) -> Estimate:
        """The mode of the particle distribution on the network.

        Particles are counted in cells: each node is a cell, each link is cut
        into cells of about ``cell_length`` metres. A cell's score is its count
        plus half its neighbours' in the same link; the best cell wins (ties:
        the lowest cell), and the estimate is the mean distance of the
        particles in it and its neighbours, in the direction most of them
        share. Far-apart modes are never averaged.
        """
        cell = self._cells()
        keys, counts = group_sum(cell, None)
        score = counts.astype(np.float64)
        if len(keys) > 1:
            # Neighbouring cells of one link: consecutive ids, not across a link's last cell.
            nb = (keys[1:] == keys[:-1] + 1) & self._has_next[keys[:-1]]
            half = 0.5 * nb
            score[1:] += half * counts[:-1]
            score[:-1] += half * counts[1:]
        best = int(keys[int(np.argmax(score))])
        if best >= self._n_link_cells:
            node = best - self._n_link_cells
            sel = cell == best
            K = self._maxdeg
            dd = int(np.argmax(np.bincount(self.d[sel] + K, minlength=2 * K + 1))) - K
            est = (True, node, 0.0, dd) + self.map.pose_at(True, node, 0.0, dd)
        else:
            link = int(self._cell_link[best])
            lo = max(best - 1, int(self._cell_off[link]))
            hi = min(best + 1, int(self._cell_last[link]))
            sel = (cell >= lo) & (cell <= hi)
            xs = self.x[sel]
            xm = float(xs.sum()) / len(xs)
            dd = 1 if self.d[sel].sum() >= 0 else -1
            est = (False, link, xm, dd) + self.map.pose_at(False, link, xm, dd)
        # Spread: median distance of (at most 256) particles' cells to the estimate, to half a cell.
        c = cell[self._subsample(256)]
        r = np.sort(np.hypot(self._cell_x[c] - est[4], self._cell_y[c] - est[5]))
        return Estimate(*est, spread=float(r[len(r) // 2]))

    def _cells(self) -> np.ndarray:
        if not self._any_node:
            idx = self.idx
            return np.minimum(self._cell_off[idx] + (self.x * self._inv_h[idx]).astype(np.int64), self._cell_last[idx])
        nd = self.is_node
        idx = np.where(nd, 0, self.idx)
        c = np.minimum(self._cell_off[idx] + (self.x * self._inv_h[idx]).astype(np.int64), self._cell_last[idx])
        return np.where(nd, self._n_link_cells + self.idx, c)

    def _subsample(self, n: int) -> np.ndarray:
        if self.n_particles <= n:
            return slice(None)
        return np.linspace(0, self.n_particles - 1, n).astype(np.int64)

    def particles_xyt(self, n: int | None = None) -> np.ndarray:
        """Global poses (x, y, theta) of the particles, or of a strided subsample of at most n."""
        s = self._subsample(n) if n else slice(None)
        return self.map.to_global(self.is_node[s], self.idx[s], self.x[s], self.d[s])
