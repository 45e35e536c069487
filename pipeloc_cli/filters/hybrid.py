r"""The particle filter in hybrid metric-topological space (paper section IV).

Each particle is a hybrid pose (eq. 1): an element (link or node) index, a
distance along it and a discrete direction. One call of :meth:`HybridFilter.step`
runs, for one time step's measurements (``dx``, ``turn``, ``z``):

1. Prediction (eq. 18). Particles at nodes enter the link of their leaving
   direction; every particle moves ``dx + psi`` along its direction,
   ``psi ~ N(0, sigma_psi dx)`` read as D1 says. Under the robot's eq. 4
   (``motion: auto`` with ``robot.motion_noise: uniform``, or ``motion:
   drift``) each particle instead carries a drift ``b`` that follows eq. 4
   with the filter's ``u_psi`` and ``k_psi`` and moves ``dx (1 + b / Delta x)``
   (the robot's bias scales with the step, D17); the drift is carried through
   resampling. A particle that runs past the end of its link passes the
   node there onto another incident link chosen uniformly (back only at a
   dead end), as many times as the step requires (short links).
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
   ``exp(-delta^2 / 2 rho^2)``, delta the angle between that prediction
   and the link it leaves by; a backward particle gets 1/2 (eq. 23). The
   kernel's std ``rho`` follows the gyro (``turn_weight: gyro``, D18): the
   eq. 5 model of the measured turn, ``sigma_rho |dtheta|`` read as D1 says,
   plus ``sigma_rho_min``; or Table II's fixed ``rho = sigma_rho``
   (``turn_weight: fixed``, and under map error, section V).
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
   node. A proposal's drift is the mean drift of the particles that gave its
   node mass, weighted as they did. The proposals and the predicted
   particles are combined before resampling.
5. Resampling of the combined set back to M particles with the
   stratified/low-variance combination (``resampling.stratified_systematic``).
6. Estimate: the mode of the particle distribution on the network (see
   :meth:`HybridFilter.estimate` and docs/algorithms.md).

Parameters: :class:`HybridParams` (Table II; docs/decisions.md D1, D3, D4, D17, D18).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import draws, noise
from ..network.model import HybridMap, HybridPose
from ..values import Flag, Integer, Number, OneOf, bounded
from .base import Estimate, Measurement, from_scenario, param
from .groups import group_sum
from . import hybridstep
from .mode import _NO_WEIGHTS, PoseSpread, mode_cells
from .recovery import LostDetector, informed_nodes
from .resampling import ess, resample

_MAX_PASSES = 10_000  # cycles of zero-length links cannot trap a particle forever
_NO_ROWS = np.empty(0, dtype=np.int64)


MOTIONS = ("auto", "gaussian", "drift")
TURN_WEIGHTS = ("gyro", "fixed")


@dataclass(frozen=True)
class HybridParams:
    """The hybrid filter's parameters (Table II, "1D"); defaults in the bundled default.yaml."""

    particles: int = param(Integer(1), "M, the number of particles", expression=False)
    motion: str = param(OneOf(*MOTIONS), "eq. 18 noise: auto (as the robot moves), gaussian, drift (eq. 4)",
                        expression=False)
    sigma_psi: float = param(bounded("filter_sigma"), "σ_ψ, eq. 18 Gaussian motion noise per metre (D1); matched: D17",
                             keywords={"matched": noise.matched_sigma_psi})
    u_psi: float = param(bounded("filter_noise_m"), "u of the filter's eq. 4 drift (m)")
    k_psi: float = param(Number(lo=0.0, hi=1.0, hi_open=True), "k of the filter's eq. 4 drift")
    sigma_n: float = param(bounded("std_m"), "σ_n, eq. 19 node transition std (m)")
    turn_weight: str = param(OneOf(*TURN_WEIGHTS), "eq. 23 kernel std: gyro (the measured turn's eq. 5 model) or "
                             "fixed (sigma_rho itself, Table II)", expression=False)
    sigma_rho: float = param(bounded("std_rad"), "σ_ρ, eq. 23: per radian turned (gyro) or the std (fixed), D3")
    sigma_rho_min: float = param(bounded("filter_sigma"), "eq. 23 kernel std floor under turn_weight: gyro (rad)")
    sigma_g: float = param(bounded("std_m"), "σ_g, eq. 27 kernel std (m), D4")
    epsilon_alpha: float = param(Number(lo=0.0, hi=1.0), "ε_α, eq. 20-21 weight floor")
    mixture: bool = param(Flag(), "mixture distribution sampling, section IV-B (eq. 24-28)", expression=False)
    mixture_weight: float = param(bounded("scale"), "scale of the proposals' weights against the predicted set's")
    mixture_when: str = param(OneOf("always", "lost"), "propose at every detection (the paper), or only while the "
                              "lost detector says the filter is lost (filters/recovery.py)", expression=False)
    resample: str = param(OneOf("always", "ess"), "resample every step with new weights, or only when the "
                          "effective sample size falls below ess_threshold M", expression=False)
    ess_threshold: float = param(Number(lo=0.0, hi=1.0), "share of M the effective sample size must stay above")
    adaptive: str = param(OneOf("off", "kld"), "a fixed M, or KLD sampling between particles_min and particles_max",
                          expression=False)
    particles_min: int = param(Integer(1), "fewest particles under adaptive: kld", expression=False)
    particles_max: int = param(Integer(1), "most particles under adaptive: kld", expression=False)
    kld_epsilon: float = param(Number(lo=0.0, lo_open=True, hi=1.0), "KLD sampling's bound on the K-L divergence")
    kld_delta: float = param(Number(lo=0.0, lo_open=True, hi=0.5), "KLD sampling's probability of exceeding it")
    recovery: str = param(OneOf("off", "inject"), "when lost, inject particles where the recent measurements "
                          "are likely (filters/recovery.py)", expression=False)
    recovery_slow: float = param(Number(lo=0.0, lo_open=True, hi=1.0), "rate of the long-term likelihood average")
    recovery_fast: float = param(Number(lo=0.0, lo_open=True, hi=1.0), "rate of the short-term likelihood average")
    recovery_ratio: float = param(Number(lo=0.0, lo_open=True, hi=1.0), "lost while fast < ratio x slow")
    recovery_confidence: float = param(Number(lo=0.0, hi=1.0), "lost, too, while the confidence is below this")
    recovery_max: float = param(Number(lo=0.0, hi=1.0), "largest share of the particles injected at a detection")
    beta_p: float = from_scenario("robot.beta_p", "β_p, the detector's false-positive rate (eq. 20)")
    beta_n: float = from_scenario("robot.beta_n", "β_n, the detector's false-negative rate (eq. 21)")
    noise_reading: str = from_scenario("noise_reading", "how sigma * magnitude is read (D1)")
    radius: float = from_scenario("threshold", "the confidence's radius: the error threshold (m)")
    robot_motion: str = from_scenario("robot.motion_noise", "the robot's motion model (eq. 3 or 4), for motion: auto")
    step_dx: float = from_scenario("robot.dx", "the commanded step Δx, which eq. 4's drift is relative to (m)")

    def uses_drift(self) -> bool:
        return self.motion == "drift" or (self.motion == "auto" and self.robot_motion == "uniform")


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
        self._gen = draws.Handles()  # the kernels' handle on self.rng (pipeloc_cli.draws)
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
        self.mixture_when_lost = p.mixture_when == "lost"
        self.std_reading = noise.is_std(p.noise_reading)
        self.drift = p.uses_drift()
        self.u_psi, self.k_psi, self.step_dx = float(p.u_psi), float(p.k_psi), float(p.step_dx)
        self.gyro_turns = p.turn_weight == "gyro"
        self.sigma_rho_min = float(p.sigma_rho_min)
        self.n_recoveries = 0  # steps whose weights all vanished (reset to equal weights)
        self.last_n_proposals = 0  # eq. 24 proposals of the last node detection
        self._det = ()  # scratch of the node detection's kernels, made with the particles
        self.last_w_reg = None  # eq. 20-23 weights of the last step's predicted particles (None: all equal)
        self.resample_ess = p.resample == "ess"
        # Every step resampled by the default scheme: the step without a detection can be one kernel call.
        self._resample_each_step = (not self.resample_ess and p.adaptive != "kld"
                                    and self.resampling == "stratified_systematic")
        self.ess_threshold = float(p.ess_threshold)
        self.recovery_max = float(p.recovery_max)
        self.kld = p.adaptive == "kld"
        if self.kld:
            if not 1 <= p.particles_min <= p.particles_max:
                raise ValueError("particles_min must be at least 1 and at most particles_max")
            M = self.n_particles = int(p.particles_max)  # start with the most; KLD sampling trims
        self.w = None  # particle weights carried between steps under resample: ess (None: equal)
        self.detector = LostDetector(p.recovery_slow, p.recovery_fast, p.recovery_ratio, p.recovery_confidence)
        self.recover = p.recovery == "inject"
        self.events: list = []  # (kind, detail) of the last step: lost, recovered, injected
        self._last_detection = None  # (odometry since the previous detection, steps, turn) for recovery
        self._odometry = 0.0
        self._since = 0
        self._last_confidence = 1.0
        self.track_parents = False  # set by a smoother: keep each particle's parent of the last step
        self.last_parents = None  # each particle's index before the last step (smoothing.LineageSmoother)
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
        self._net = hybridstep.pack_net(m)
        self._passed = self._arr_row = _NO_ROWS
        self._psi = _NO_WEIGHTS  # eq. 18's normals of a step: scratch, made with _passed
        # Node of each incidence row, and the row's index k (1-based) at its node.
        self._row_node = np.repeat(np.arange(m.n_nodes), self._deg)
        self._row_k = np.arange(len(self._alink)) - self._ptr[self._row_node] + 1
        self._cells_of = mode_cells(m, self.cell_length)  # cells of the mode estimate (D13)
        self._fine = mode_cells(m, 1.0)  # 1 m cells: the particles' positions for the confidence, to half a metre
        self._pose_spread = PoseSpread(m, self._cells_of, self._fine)
        self._spread_rows = (0, _NO_ROWS)  # (M, the <= 1024 particles the spread reads; empty: all of them)
        self.radius = float(p.radius)
        self._link_p = self._L / self._L.sum() if self._L.sum() > 0 else np.full(m.n_links, 1.0 / m.n_links)

        self.is_node = np.zeros(M, dtype=bool)
        self.idx = np.zeros(M, dtype=np.int64)
        self.x = np.zeros(M)
        self.d = np.ones(M, dtype=np.int64)
        self.b = np.zeros(M)  # eq. 4 drift of each particle (zero and unused under Gaussian motion)

    # ------------------------------------------------------------ initialisation
    def init_known(self, start: HybridPose) -> None:
        """All particles at the known start pose (``--init known``)."""
        self.is_node[:] = bool(start.is_node)
        self.idx[:] = int(start.index)
        self.x[:] = 0.0 if start.is_node else float(start.x)
        self.d[:] = int(start.d)
        self.b[:] = 0.0  # the robot's drift starts at v_0 = 0 (eq. 4)
        self._any_node = bool(start.is_node)

    def init_global(self) -> None:
        """Particles uniform over the network by length, either direction (``--init global``)."""
        rng = self.rng
        self.is_node[:] = False
        self.idx[:] = rng.choice(self.map.n_links, size=self.n_particles, p=self._link_p)
        self.x[:] = rng.random(self.n_particles) * self._L[self.idx]
        self.d[:] = np.where(rng.random(self.n_particles) < 0.5, 1, -1)
        self.b[:] = 0.0
        self._any_node = False

    # ------------------------------------------------------------------ helpers
    def _other_link(self, node: np.ndarray, arr_row: np.ndarray) -> np.ndarray:
        """A uniformly chosen incidence of ``node`` other than ``arr_row`` (itself at a dead end).

        ``arr_row`` -1 means no arrival: any incidence, uniformly.
        """
        out = np.empty(len(node), dtype=np.int64)
        hybridstep.other_rows(node, arr_row, self.rng.random(len(node)), self._deg, self._ptr, out)
        return out

    def _leave_nodes(self) -> None:
        """Particles at nodes enter the link of their leaving direction d = +k."""
        j = self.is_node.nonzero()[0]
        if len(j) == 0:
            return
        n = self.idx[j]
        d = self.d[j]
        # A node pose without a leaving direction (d <= 0): leave by another link, uniformly.
        undecided = d <= 0
        if undecided.any():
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

    def _predict(self, dx: float, rows: bool = True):
        """Eq. 18 and the passage through nodes.

        Returns (nodes passed per particle, row of its last node arrival), or
        (None, None) when no particle reached the end of its link. With
        ``rows`` False the rows are None: only a node detection reads them.
        """
        M = self.n_particles
        if len(self._passed) != M:
            self._passed, self._arr_row = np.empty(M, dtype=np.int64), np.empty(M, dtype=np.int64)
            self._psi = np.empty(M)
        passed, arr_row = self._passed, self._arr_row  # scratch: read only within the step
        gen = self._gen.of(self.rng)
        if self.drift:  # eq. 4 per particle; the bias of a full step, scaled to this step's odometry
            self.b = noise.drift_step(self.b, self.k_psi, self.u_psi, self.rng.random(M))
            u, scale = self.b, dx / self.step_dx
        else:  # eq. 18's standard normals, before any pass through a node draws (a kernel of its own)
            u, scale = self._psi, noise.std(self.sigma_psi, abs(dx), self.std_reading)
            draws.fill_normal(gen, u)
        if hybridstep.predict(gen, u, scale, dx, self.x, self.d, self.idx, rows, self._net, self._L,
                              passed, arr_row, _MAX_PASSES) == 0:
            return None, None
        return passed, (arr_row if rows else None)

    def turn_kernel_std(self, turn: float) -> float:
        """Eq. 23's rho for a measured turn: the gyro's eq. 5 std of it plus a floor (D18), or fixed (Table II)."""
        if not self.gyro_turns:
            return self.sigma_rho
        return float(noise.heading_std(self.sigma_rho, self.sigma_rho_min, (turn,), self.std_reading))

    def _turn_weights(self, arr_row: np.ndarray, turn: float | None):
        """Eq. 22-23 for forward arrivals by ``arr_row``: (weight, chosen leaving row).

        The leaving row is drawn among the node's other incidences in proportion
        to ``exp(-delta^2 / 2 rho^2)``; the weight is that kernel's mean over
        them (D11). Without a turn measurement the choice is uniform and the weight 1.
        The kernel depends only on the arrival row: it is computed once per
        distinct row and shared by the particles that arrived by it.
        """
        if turn is None:
            return np.ones(len(arr_row)), self._other_link(self._row_node[arr_row], arr_row)
        n, K = len(arr_row), max(self._maxdeg, 1)
        inv, leave = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        rows, valid = np.empty((n, K), dtype=np.int64), np.empty((n, K), dtype=np.bool_)
        arg, alpha = np.empty((n, K)), np.empty(n)
        n_u = hybridstep.turn_exponents(np.ascontiguousarray(arr_row, dtype=np.int64), float(turn),
                                        self.turn_kernel_std(turn), self._row_node, self._deg, self._ptr, self._hout,
                                        inv, rows, valid, arg)
        lik = np.exp(arg[:n_u])  # numpy's exp, outside the kernels (pipeloc_cli.jit)
        hybridstep.turn_draws(self._gen.of(self.rng), lik, valid, rows, inv, alpha, leave)
        return alpha, leave

    # -------------------------------------------------------------------- step
    def step(self, m: Measurement) -> Estimate:
        """One time step: predict, transition, weight, mix, resample, estimate.

        ``m.bend`` (the gyro's heading change along curved pipes) carries no
        information in hybrid space, where a particle follows its link's
        geometry by construction.
        """
        dx, turn, z_node = m.dx, m.turn, m.z_node
        self.events = []
        if self._any_node:
            self._leave_nodes()
        passed, cross_arr = self._predict(float(dx), bool(z_node))
        M = self.n_particles
        if passed is None and not z_node:
            # Eq. 21 with nobody past a node: every weight is 1 - beta_n; the particles stay as they are.
            self.last_w_reg = None
            self._any_node = False
            if self.track_parents:
                self.last_parents = np.arange(M)
            ll = math.log(1.0 - self.beta_n) if self.beta_n < 1 else -math.inf
            self._watch(1.0 - self.beta_n, m)
            return self._estimate_step(ll)
        if not z_node and self._resample_each_step and not self.track_parents:
            # Some particle passed a node: eq. 21, resampling and the survivors in one kernel call.
            w_reg, n_b = np.empty(M), (np.empty(M) if self.drift else _NO_WEIGHTS)
            new = np.empty(M, dtype=bool), np.empty(M, dtype=np.int64), np.empty(M), np.empty(M, dtype=np.int64)
            mean_w, done = hybridstep.missed_resample(self._gen.of(self.rng), passed, self.beta_n + self.epsilon_alpha,
                                                      1.0 - self.beta_n, self.is_node, self.idx, self.x, self.d, self.b,
                                                      self._any_node, w_reg, *new, n_b)
            if done:
                self.last_w_reg = w_reg
                self.n_recoveries += not 0.0 < mean_w < math.inf
                self.is_node, self.idx, self.x, self.d = new
                if self.drift:
                    self.b = n_b
                self._any_node = False
                self._watch(mean_w, m)
                return self._estimate_step(self._log_likelihood(mean_w, None))
        if passed is None:
            passed = np.zeros(M, dtype=np.int64)
            cross_arr = _filled(M, -1, np.int64)
        if z_node:
            mass = _filled(M, 1.0 / M, np.float64) if self.w is None else self.w  # each particle's share of the belief
            w_reg, prop = self._node_detection(passed, cross_arr, turn, mass)
            self.last_w_reg = w_reg  # eq. 20-23 weights of the predicted particles, for inspection
            # Equal shares multiply as the scalar 1/M: the same products as by an array of it, without building one.
            w = w_reg * (1.0 / M) if self.w is None else w_reg * self.w
            mean_w = float(w.sum())  # the predicted particles' weighted mean weight: P(z_t | z_1..t-1) but for the turn's scale
            normalised = False
        else:
            # Eq. 21: a particle that passed a node the robot did not detect disagrees.
            w_reg, w = np.empty(M), np.empty(M)
            mean_w = hybridstep.missed_nodes(passed, self.beta_n + self.epsilon_alpha, 1.0 - self.beta_n,
                                             _NO_WEIGHTS if self.w is None else self.w, 1.0 / M, w_reg, w)
            normalised = True  # w is w / mean_w, where that is finite and positive
            self.last_w_reg = w_reg
            prop = None
        ll = self._log_likelihood(mean_w, turn if z_node else None)
        state = [self.is_node, self.idx, self.x, self.d, self.b]
        parents = np.arange(M) if self.track_parents else None
        tot = mean_w
        if prop is not None:
            p_node, p_d, p_w, p_b, p_parent = prop
            n = M + len(p_w)
            w_all = np.empty(n)
            state = [np.empty(n, dtype=bool), np.empty(n, dtype=np.int64), np.empty(n), np.empty(n, dtype=np.int64),
                     np.empty(n) if self.drift else self.b]
            hybridstep.with_proposals(w, p_w, self.is_node, self.idx, self.x, self.d, self.b, p_node, p_d,
                                      _NO_WEIGHTS if p_b is None else p_b, w_all, *state[:4],
                                      state[4] if self.drift else _NO_WEIGHTS)
            w = w_all
            tot = w.sum()  # numpy's, not jit.pairwise_sum in the kernel: the same sum, and less to compile
            if self.track_parents:
                parents = np.concatenate([parents, p_parent])
        if not math.isfinite(tot) or tot <= 0:
            # Every hypothesis was ruled out: keep them all, equally weighted.
            self.n_recoveries += 1
            W = np.full(len(w), 1.0 / len(w))
        else:
            W = w if normalised else w / tot
        inject = self._watch(mean_w, m)
        if prop is None and self.resample_ess and ess(W) >= self.ess_threshold * M and inject == 0.0:
            self.w = W  # enough effective particles: carry the weights, no resampling
            a = np.arange(M)
        else:
            a = self._draw(W, state[1], state[0])
            self.w = None
        self._take(state, a, z_node)
        if self.track_parents:
            self.last_parents = parents[a]
        if inject > 0.0:
            self._inject(inject, turn)
        return self._estimate_step(ll)

    def _sub(self, m: int) -> np.ndarray:
        """_strided(m, 1024) as indices, empty for all; kept while M is."""
        if self._spread_rows[0] != m:
            s = _strided(m, 1024)
            self._spread_rows = (m, _NO_ROWS if isinstance(s, slice) else s)
        return self._spread_rows[1]

    def _estimate_step(self, ll: float) -> Estimate:
        # The likelihood goes into the one Estimate built: dataclasses.replace on a frozen record costs as
        # much as a numpy pass over 100 particles.
        e = self.estimate_of((self.is_node, self.idx, self.x, self.d), self.w, self._any_node, float(ll))
        self._last_confidence = e.confidence
        return e

    def _draw(self, W, idx, is_node) -> np.ndarray:
        """Ancestors of the next population: M of them, or as many as KLD sampling needs (Fox, 2003)."""
        if not self.kld:
            return resample(self.resampling, W, self.n_particles, self.rng, self._gen.of(self.rng))
        top = int(self.params.particles_max)
        a = self.rng.permutation(resample(self.resampling, W, top, self.rng, self._gen.of(self.rng)))  # random order: every prefix a sample
        bins = np.where(is_node[a], -1 - idx[a], idx[a])  # one bin per link and per node
        _, first = np.unique(bins, return_index=True)
        k = np.zeros(top, dtype=np.int64)
        np.add.at(k, first, 1)
        k = np.cumsum(k)  # occupied bins among the first n + 1 draws
        need = _kld_size(k, self.params.kld_epsilon, self.params.kld_delta)
        n = np.arange(1, top + 1)
        ok = (n >= need) & (n >= int(self.params.particles_min))
        size = int(n[np.argmax(ok)]) if ok.any() else top
        return a[:size]

    def _take(self, state, a, z_node) -> None:
        is_node, idx, x, d, b = state
        n = len(a)
        self.is_node, self.idx, self.x, self.d = (np.empty(n, dtype=bool), np.empty(n, dtype=np.int64), np.empty(n),
                                                  np.empty(n, dtype=np.int64))
        hybridstep.take(a, is_node, idx, x, d, bool(z_node or self._any_node), self.is_node, self.idx, self.x, self.d)
        if self.drift:
            self.b = b[a]
        elif len(self.b) != len(a):
            self.b = np.zeros(len(a))
        self.n_particles = len(a)
        self._any_node = bool(z_node)

    def _watch(self, mean_weight: float, m: Measurement) -> float:
        """The lost detector on this step's mean weight; the share of particles to inject now (0: none)."""
        self._odometry += float(m.dx)
        self._since += 1
        event = self.detector.update(math.log(mean_weight) if mean_weight > 0 else -math.inf, self._last_confidence)
        if event is not None:
            self.events.append((event, {"w_fast": self.detector.w_fast, "w_slow": self.detector.w_slow}))
        share = self.detector.inject_share(self.recovery_max) if (self.recover and m.z_node and m.turn is not None) else 0.0
        if m.z_node and m.turn is not None:
            self._recent = (self._last_detection, self._odometry, self._since)
            self._last_detection = m.turn
            self._odometry, self._since = 0.0, 0
        return share

    def _inject(self, share: float, turn: float) -> None:
        """Replace a share of the particles by node states where the recent detections are likely."""
        prev_turn, distance, steps = self._recent
        step_std = noise.std(self.sigma_psi, self.step_dx, self.std_reading)
        rows, prob = informed_nodes(self.map, distance, step_std * math.sqrt(max(steps, 1)) + 1.0,
                                    prev_turn, self.turn_kernel_std(prev_turn) if prev_turn is not None else 1.0,
                                    turn, self.turn_kernel_std(turn), self.beta_p)
        n = int(round(share * self.n_particles))
        if n == 0 or len(rows) == 0:
            return
        who = self.rng.choice(self.n_particles, size=n, replace=False)
        pick = rows[np.minimum(np.searchsorted(np.cumsum(prob), self.rng.random(n) * prob.sum()), len(rows) - 1)]
        self.is_node[who] = True
        self.idx[who] = self._row_node[pick]
        self.x[who] = 0.0
        self.d[who] = self._row_k[pick]
        if self.drift:
            self.b[who] = float(np.mean(self.b))
        self._any_node = True
        self.events.append(("injected", {"particles": n}))

    def _log_likelihood(self, mean: float, turn) -> float:
        """log p(z_t | z_1..t-1) estimated by the predicted particles' weighted mean weight; a measured turn's
        weights read as densities of scale rho (eq. 23's kernel over rho sqrt(2 pi))."""
        if not mean > 0:
            return -math.inf
        ll = math.log(mean)
        if turn is not None:
            ll -= math.log(self.turn_kernel_std(turn) * math.sqrt(2.0 * math.pi))
        return ll

    def _node_detection(self, passed, cross_arr, turn, mass):
        """z = N: eq. 19 transitions, eq. 20 and 23 weights, and the eq. 24-28 proposals."""
        M = self.n_particles
        idx, x, d = self.idx, self.x, self.d
        L, to_v, arg = np.empty(M), np.empty(M, dtype=np.bool_), np.empty(M)
        hybridstep.detection_exponents(idx, x, self._L, self.sigma_n, L, to_v, arg)  # eq. 9
        # Proposals forget how the robot arrived (D12): on a grid of alike junctions they seed every block that
        # fits the turn. Under mixture_when: lost they are drawn only when the filter needs them to relocalize.
        propose = self.mixture and (not self.mixture_when_lost or self.detector.lost)
        proposals = self._proposals(idx, x, L, turn, mass) if propose else None
        if not self._det or len(self._det[0]) != M:
            self._det = tuple(np.empty(M, dtype=t) for t in (np.int64, np.int64, np.int64, np.bool_, np.int64))
        j, node, new_d, fwd, arr_fwd = self._det  # scratch: read only within the step
        w = np.empty(M)
        # eq. 19's transition by numpy's exp (outside the kernels, pipeloc_cli.jit), eq. 20's weights
        n_j, n_f = hybridstep.detection_transitions(self._gen.of(self.rng), np.exp(arg), to_v, idx, d, passed,
                                                    cross_arr, 1.0 - self.beta_p, self.beta_p + self.epsilon_alpha,
                                                    self._slot, self._row_node, self._row_k, w, j, node, new_d, fwd,
                                                    arr_fwd)
        if n_j:
            alpha, leave = self._turn_weights(arr_fwd[:n_f], turn) if n_f else (_NO_WEIGHTS, _NO_ROWS)
            hybridstep.detection_arrivals(j, n_j, node, new_d, fwd, alpha, leave, turn is not None, self._row_k, w,
                                          self.is_node, idx, x, d)
        return w, proposals

    def _proposals(self, idx, x, L, turn, mass=None):
        """Eq. 24-28: particles at the nodes adjacent to occupied links, in every direction.

        ``mass``: each particle's share of the predicted belief (1/M each after resampling).
        """
        s2 = self.sigma_n**2 + self.sigma_g**2
        c0 = self.sigma_n / np.sqrt(s2)  # eq. 28's integral of eq. 19 against the eq. 27 kernel
        n = len(idx)
        if mass is None:
            mass = np.full(n, 1.0 / n)
        arg, keys, kernel = np.empty((2, n)), np.empty(2 * n, dtype=np.int64), np.empty(2 * n)
        kb = np.empty(2 * n if self.drift else 0)
        hybridstep.proposal_exponents(np.ascontiguousarray(idx), np.ascontiguousarray(x), np.ascontiguousarray(L),
                                      float(s2), self._u, self._v, arg, keys)
        # numpy's exp, outside the kernels (pipeloc_cli.jit)
        hybridstep.proposal_kernel(np.exp(arg).reshape(-1), float(c0), np.ascontiguousarray(mass, dtype=np.float64),
                                   self.b, kernel, kb)
        nodes, node_mass = group_sum(keys, kernel)
        # each node's proposals carry the drift of the particles that gave it mass, as they gave it
        drift_sum = group_sum(keys, kb)[1] if self.drift else _NO_WEIGHTS
        rows, share, drift, parent = hybridstep.proposal_rows(nodes, node_mass, drift_sum, keys, kernel,
                                                              self.track_parents, self.n_particles, self.beta_p,
                                                              self._deg, self._ptr)
        # One proposal per discrete direction: -k (arrived by k) and +k (leaving by k).
        alpha, leave = self._turn_weights(rows, turn)
        P = len(rows)
        p_node, p_d, p_w = np.empty(2 * P, dtype=np.int64), np.empty(2 * P, dtype=np.int64), np.empty(2 * P)
        p_b = np.empty(2 * P) if self.drift else None
        p_parent = np.empty(2 * P, dtype=np.int64) if self.track_parents else None
        back = 0.5 if turn is not None else 1.0  # eq. 23, d > 0
        hybridstep.proposal_poses(rows, leave, share, alpha, back, float(self.mixture_weight), drift, parent,
                                  self._row_node, self._row_k, p_node, p_d, p_w,
                                  _NO_WEIGHTS if p_b is None else p_b, _NO_ROWS if p_parent is None else p_parent)
        self.last_n_proposals = len(p_node)
        return p_node, p_d, p_w, p_b, p_parent

    # ---------------------------------------------------------------- estimate
    def estimate(self) -> Estimate:
        """The mode of the particle distribution on the network (D13, :mod:`.mode`), and its spread."""
        return self.estimate_of((self.is_node, self.idx, self.x, self.d), self.w, self._any_node)

    def estimate_of(self, particles, counts=None, any_node: bool = True, log_likelihood=None) -> Estimate:
        """The estimate of particles ``(is_node, idx, x, d)`` with multiplicities ``counts`` (None: one each)."""
        is_node, idx, x, d = particles
        w = None if counts is None else np.asarray(counts, dtype=np.float64)
        # Spread and confidence: the (weighted) median distance of (at most 1024) particles to the estimate and
        # their share within the radius, each particle at the centre of its 1 m cell.
        if w is None:
            return Estimate(*self._pose_spread(is_node, idx, x, d, bool(any_node), self._sub(len(idx)), self.radius),
                            log_likelihood=log_likelihood)
        return Estimate(*self._pose_spread.weighted(is_node, idx, x, d, w, any_node, self.radius),
                        log_likelihood=log_likelihood)

    def estimate_of_counts(self, particles, counts) -> Estimate:
        """estimate_of the particles of non-zero ``counts`` (a smoother's copies of each particle of a snapshot)."""
        is_node, idx, x, d = particles
        return Estimate(*self._pose_spread.weighted(is_node, idx, x, d, np.asarray(counts, dtype=np.float64), True,
                                                    self.radius, drop_zeros=True))

    def snapshot(self) -> tuple:
        """The particles after the last step (for the smoother): copies of (is_node, idx, x, d)."""
        return self.is_node.copy(), self.idx.astype(np.int32), self.x.copy(), self.d.astype(np.int16)

    def smoother(self, lag: int | None = None, viterbi: bool = False):
        from .smoothing import LineageSmoother

        self.track_parents = True
        return LineageSmoother(self, lag)

    def _subsample(self, n: int):
        return _strided(self.n_particles, n)

    def particles_xyt(self, n: int | None = None) -> np.ndarray:
        """Global poses (x, y, theta) of the particles, or of a strided subsample of at most n."""
        s = self._subsample(n) if n else slice(None)
        return self.map.to_global(self.is_node[s], self.idx[s], self.x[s], self.d[s])


def _kld_size(k: np.ndarray, epsilon: float, delta: float) -> np.ndarray:
    """Fox (2003): particles needed so that, with probability 1 - delta, the K-L divergence between the sample
    and the true posterior over k occupied bins stays below epsilon (the Wilson-Hilferty chi-square quantile)."""
    from scipy.special import ndtri

    z = float(ndtri(1.0 - delta))
    k1 = np.maximum(k - 1, 1).astype(np.float64)
    a = 2.0 / (9.0 * k1)
    n = k1 / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3
    return np.where(k > 1, np.ceil(n), 1.0)


def _filled(n: int, value, dtype) -> np.ndarray:
    """np.full without its Python wrapper, which costs as much as the fill at a hundred particles."""
    a = np.empty(n, dtype=dtype)
    a.fill(value)
    return a


def _strided(m: int, n: int):
    """All of m items, or n of them evenly strided."""
    return slice(None) if m <= n else np.linspace(0, m - 1, n).astype(np.int64)
