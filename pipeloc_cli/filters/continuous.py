r"""The continuous 2-D particle filter (paper section III, eq. 13-17): the benchmark.

Each particle is a global pose ``(x, y, theta)`` (eq. 2). A step is the
paper's four steps, all vectorized over the M particles:

1. Prediction, eq. 13-14. Advance by ``dx + psi`` along the heading and
   turn by ``dtheta + omega``, with ``psi ~ N(0, sigma_psi dx)`` and
   ``omega ~ N(0, sigma_omega |dtheta| + sigma_omega_min)``.

   *Noise reading* (D1, ``params.noise_reading``, the same switch
   as the robot's): with ``"std"`` those expressions are standard
   deviations (``sigma_psi dx`` in m, ...); with ``"variance"`` they are
   variances (``sigma_psi`` in m^2/m, ``sigma_omega`` in rad^2/rad), and
   ``sigma_omega_min``, which Table II gives in rad, enters squared.

   *Drift* (D17). Under the robot's eq. 4 (``motion: auto`` with a uniform
   robot, or ``motion: drift``) each particle carries a drift ``b`` that
   follows eq. 4 with the filter's ``u_psi`` and ``k_psi`` and advances
   ``dx (1 + b / Delta x)`` instead of ``dx + psi``.

   *Curved pipes* (D9). The gyro reports the heading change of the
   step in two parts: ``bend``, while moving along the pipe's geometry, and
   ``turn``, at the detected node where the step ends (None: no turn). The
   filter reads the bend as taken half-way through the move: half the step
   along the old heading, the bend, the other half along the new one, i.e.
   a displacement of ``(dx + psi) cos(bend / 2)`` along ``theta + bend / 2``
   (the midpoint rule, with the chord of the kink), then the heading
   ``theta + bend + turn + omega``. On a straight pipe (bend = 0) this is
   eq. 14 exactly; a polyline vertex crossed mid-step is followed exactly,
   and for one vertex at a uniformly random place in the step it is the
   expected displacement. One ``omega`` per step carries the noise of both
   parts, so ``sigma_omega_min`` is applied once per step: the robot
   measures the bend and the turn with independent noise, so the variance
   reading uses ``sigma_omega (|bend| + |turn|) + sigma_omega_min^2`` and the
   std reading ``sigma_omega sqrt(bend^2 + turn^2) + sigma_omega_min``; both
   are the paper's expression when only one part is non-zero.

2. Weighting, eq. 15-16, with D2: ``z = N`` weighs by the distance
   zeta to the nearest node with ``sigma_n``, ``z = L`` by the distance to
   the nearest link with ``sigma_l`` (eq. 7, exact, see
   :mod:`pipeloc_cli.network.geometry`). Eq. 16 is followed literally,
   ``alpha ∝ exp(-zeta^2 / sigma^2)`` (no factor 2: the width matters, the
   constant ``(sigma sqrt(2 pi))^-1`` cancels in the normalisation), on the
   log scale. ``sigma = 0`` is the limit: weight 1 on the element, 0 off it.

   *Collapse.* When no particle has a likelihood ``exp(-zeta^2/sigma^2)``
   representable in double precision (all are more than about 26.6 sigma
   from the map, or all are impossible), the measurement carries nothing the
   filter can use: the step keeps uniform weights, rather than letting the
   least-far particle take everything, and ``n_recoveries`` counts it.

3. Resampling, eq. 17: sequential importance resampling every step,
   ``pipeloc_cli.filters.resampling.multinomial`` by default.

4. Estimation, section III-4: the median particle, the particle with the
   smallest total distance to all others, computed exactly on the
   resampled set. Resampling makes copies, so the total is taken over the
   distinct ancestors with their copy counts, and the argmin is found by
   :func:`pipeloc_cli.filters.median.median_particle`: exact totals only for
   the few particles that lower bounds do not rule out. The bounds are the
   total's tangent planes (it is convex) at the particles evaluated, best
   first, from those nearest a few Weiszfeld steps' point (4 to 22 totals
   in the filter's clouds, whatever M); where that would take many (ties
   everywhere), 6, 8, 16 or 32 projections (bins and prefix sums each, O(M), or a sort
   where the bins crowd). Exact, with no M x M matrix, and far less than
   O(M^2) time in practice (benchmarks/bench_filters_speed.py times it
   against the blocked brute force).

   The hybrid pose of the estimate is the nearest point of the map
   (``locate``: link, x along it); d = +1 when the median particle's
   heading is within 90 degrees of the link's forward heading there, else
   -1. The estimate is always reported in a link (an end, x = 0 or the
   length, stands for a node). ``spread`` is the median distance of the
   particles to the estimate (the weighted median: after resampling the
   weights are equal).

The filter sees only the map, its parameters, the random generator and the
measurements of each step (``step(Measurement)``); it never reads
ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import draws, noise
from ..network.candidates import map_distance
from ..network.model import TWO_PI, HybridMap, HybridPose, wrap_angle
from ..values import Integer, Number, OneOf, bounded
from .base import Estimate, Measurement, from_scenario, param, share_within
from . import continuousstep as CS
from .continuousstep import LOG_TINY, scratch_views  # kernels as CS.name: numba's dispatcher once compiled
from .hybrid import MOTIONS
from .resampling import SCHEMES, multinomial


@dataclass(frozen=True)
class ContinuousParams:
    """The continuous filter's parameters (Table II, "2D"); defaults in the bundled default.yaml."""

    particles: int = param(Integer(1), "M, the number of particles", expression=False)
    motion: str = param(OneOf(*MOTIONS), "eq. 14 noise: auto (as the robot moves), gaussian, drift (eq. 4)",
                        expression=False)
    sigma_psi: float = param(bounded("filter_sigma"), "σ_ψ, eq. 14 Gaussian motion noise per metre (D1); matched: D17",
                             keywords={"matched": noise.matched_sigma_psi})
    u_psi: float = param(bounded("filter_noise_m"), "u of the filter's eq. 4 drift (m)")
    k_psi: float = param(Number(lo=0.0, hi=1.0, hi_open=True), "k of the filter's eq. 4 drift")
    sigma_omega: float = param(bounded("filter_sigma"), "σ_ω, eq. 14 angular motion noise per radian turned")
    sigma_omega_min: float = param(bounded("filter_sigma"), "σ_ω,min, eq. 14 angular noise floor of every step")
    sigma_l: float = param(bounded("std_m"), "σ_l, eq. 16 link measurement std (m), D2")
    sigma_n: float = param(bounded("std_m"), "σ_n, eq. 16 node measurement std (m), D2")
    noise_reading: str = from_scenario("noise_reading", "how sigma * magnitude is read (D1)")
    radius: float = from_scenario("threshold", "the confidence's radius: the error threshold (m)")
    robot_motion: str = from_scenario("robot.motion_noise", "the robot's motion model (eq. 3 or 4), for motion: auto")
    step_dx: float = from_scenario("robot.dx", "the commanded step Δx, which eq. 4's drift is relative to (m)")

    def uses_drift(self) -> bool:
        return self.motion == "drift" or (self.motion == "auto" and self.robot_motion == "uniform")


class ContinuousFilter:
    """Particle filter in (x, y, theta), paper section III.

    State: ``xy`` (M, 2) and ``theta`` (M,), the particles after the last
    resampling; ``log_weights`` and ``weights``, the eq. 16 log-likelihoods
    and normalised weights of the last step's predicted particles (before
    resampling); ``n_recoveries``, the number of steps whose weights
    collapsed; ``last_estimate``.
    """

    name = "continuous"
    Params = ContinuousParams
    bytes_per_particle = 1000  # peak memory per particle, measured (docs/scenarios.md, "Bounds")
    resampling = "multinomial"  # sequential importance resampling, eq. 17

    def __init__(self, hmap: HybridMap, params: ContinuousParams, rng: np.random.Generator):
        from .median import BRUTE_BELOW, median_particle

        p = params
        for k in ("sigma_psi", "sigma_omega", "sigma_omega_min", "sigma_l", "sigma_n"):
            v = float(getattr(p, k))
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"continuous filter: {k} must be a finite number >= 0, got {v!r}")
        if int(p.particles) < 1:
            raise ValueError("particles must be at least 1")
        if hmap.n_links == 0:
            raise ValueError("continuous filter: the map has no links")
        self.map = hmap
        self.params = p
        self.rng = rng
        self._gen = draws.Handles()  # the kernels' handle on self.rng (pipeloc_cli.draws)
        self.n_particles = int(p.particles)
        self.sigma_psi = float(p.sigma_psi)
        self.sigma_omega = float(p.sigma_omega)
        self.sigma_omega_min = float(p.sigma_omega_min)
        self.sigma_l = float(p.sigma_l)
        self.sigma_n = float(p.sigma_n)
        self.radius = float(p.radius)
        # eq. 16's constant -log(sigma sqrt(2 pi)) of each measurement, for the step's likelihood
        self._norm_link, self._norm_node = (-math.log(sg * math.sqrt(2.0 * math.pi)) if sg > 0 else 0.0
                                            for sg in (self.sigma_l, self.sigma_n))
        self.std_reading = noise.is_std(p.noise_reading)
        self.drift = p.uses_drift()
        # eq. 14's heading noise and cos(bend / 2) of a step without bend or turn (_move_args)
        straight_sd = noise.heading_std(self.sigma_omega, self.sigma_omega_min, (0.0, 0.0), self.std_reading)
        self._straight = (float(straight_sd), math.cos(0.0))
        self.u_psi, self.k_psi, self.step_dx = float(p.u_psi), float(p.k_psi), float(p.step_dx)
        self.b = np.zeros(0)  # eq. 4 drift of each particle (under drift motion)
        self._resample = SCHEMES[self.resampling]
        self._dist = map_distance(hmap)
        self._median = median_particle
        # The kernel's estimate (CS._step_estimate): the link grid with its table (the estimate's nearest point of
        # the links) and when the median computes every total, packed; the confidence's radius.
        self._estimate_args = (*self._dist.links.packed_with([self._dist.link_table.ravel()], [[BRUTE_BELOW]]),
                               self.radius)
        self.xy = np.zeros((0, 2))
        self.theta = np.zeros(0)
        self.log_weights = np.zeros(0)  # eq. 16 log-likelihoods of the last step (before resampling)
        self.weights = np.zeros(0)  # their normalised weights, the eq. 17 resampling distribution
        self._scratch = None  # _step_estimate's buffers (and _predict_weigh's), made with the particles
        self.events: list = []  # (kind, detail) of the last step (this filter reports none)
        self.n_recoveries = 0  # steps whose weights collapsed and were replaced by uniform weights
        self.last_estimate: Estimate | None = None
        self.last_parents = None  # each particle's index before the last resampling (smoothing)

    # ------------------------------------------------------------ initialisation
    def init_known(self, start: HybridPose) -> None:
        """Every particle at the start pose (eq. 2 of the hybrid start pose).

        A start at a node with an unknown direction (d = 0) draws each
        particle's heading uniformly among the node's outgoing directions.
        """
        m = self.n_particles
        pose = self.map.to_global(bool(start.is_node), int(start.index), float(start.x), int(start.d))
        self.xy = np.tile(pose[:2], (m, 1))
        self.theta = np.full(m, pose[2])
        if start.is_node and int(start.d) == 0:
            n = int(start.index)
            deg = int(self.map.degree[n])
            if deg:
                self.theta = self.map.adj_heading_out[self.map.adj_ptr[n] + self.rng.integers(0, deg, m)].copy()
            else:
                self.theta = self.rng.uniform(-np.pi, np.pi, m)
        self._reset_weights()

    def init_global(self) -> None:
        """Particles uniform over the network: uniform in along-pipe length, either direction of the link."""
        h = self.map
        m = self.n_particles
        total = h.total_length
        if not total > 0:
            raise ValueError("continuous filter: the map has no length to spread particles over")
        cum = np.cumsum(h.link_length)
        u = self.rng.random(m) * total
        link = np.minimum(np.searchsorted(cum, u, side="right"), h.n_links - 1)
        x = np.clip(u - (cum[link] - h.link_length[link]), 0.0, h.link_length[link])
        xy, heading = h.point_on_link(link, x)
        back = self.rng.random(m) < 0.5
        self.xy = np.ascontiguousarray(xy)
        self.theta = wrap_angle(np.where(back, heading + np.pi, heading))
        self._reset_weights()

    def init_particles(self, xyt) -> None:
        """Set the particles to an (M, 3) array of global poses (tests, external initialisation)."""
        xyt = np.asarray(xyt, dtype=np.float64).reshape(-1, 3)
        if len(xyt) != self.n_particles:
            raise ValueError(f"expected {self.n_particles} particles, got {len(xyt)}")
        self.xy = np.array(xyt[:, :2], dtype=np.float64, order="C", copy=True)
        self.theta = wrap_angle(xyt[:, 2])
        self._reset_weights()

    def _reset_weights(self):
        m = self.n_particles
        # _step_estimate's scratch, one array of floats and one of ints, and their views (scratch_views);
        # _predict_weigh takes the normals, the nearest element, its t and the cell of each particle from them
        floats, ints = np.empty(10 * m + 3), np.empty(5 * m + 2, dtype=np.int64)
        self._scratch = (floats, ints, *scratch_views(floats, ints, m))
        self.b = np.zeros(m)  # the robot's drift starts at v_0 = 0 (eq. 4)
        self.log_weights = np.zeros(m)
        self.weights = np.full(m, 1.0 / m)
        self.last_estimate = None

    # ------------------------------------------------------------ the four steps
    def predict(self, dx: float, bend: float, turn: float | None) -> None:
        """Eq. 14 with the gyro's bend taken mid-step (module docstring)."""
        m = self.n_particles
        bend = 0.0 if bend is None else float(bend)
        turn = 0.0 if turn is None else float(turn)
        dx = float(dx)
        sd_omega = noise.heading_std(self.sigma_omega, self.sigma_omega_min, (bend, turn), self.std_reading)
        # Always draw both, so the random stream does not depend on the parameter values.
        # rng.standard_normal((2, m)), drawn by a kernel (pipeloc_cli.draws): the same numbers at half the cost.
        normals = np.empty((2, m))
        draws.fill_normal(self._gen.of(self.rng), normals.reshape(-1))
        psi, omega = normals
        if self.drift:  # eq. 4 per particle, the bias of a full step scaled to this step's odometry (D17)
            self.b = noise.drift_step(self.b, self.k_psi, self.u_psi, self.rng.random(m))
            u, scale = self.b, dx / self.step_dx
        else:
            u, scale = psi, noise.std(self.sigma_psi, abs(dx), self.std_reading)
        theta = np.empty(m)
        CS._move(u, scale, dx, math.cos(0.5 * bend), 0.5 * bend, bend + turn, omega, float(sd_omega), self.xy,
                 self.theta, theta)
        self.theta = theta

    def log_likelihood(self, z_node: bool) -> np.ndarray:
        """Eq. 15-16 (D2) on the log scale, without the constant: -zeta^2 / sigma^2."""
        return self._eq16(z_node)[0]

    def _eq16(self, z_node: bool):
        """(log-likelihoods, exp(log-likelihood - top), top, their sum) of the predicted particles."""
        if z_node:
            d2, sigma = self._dist.node_sq(self.xy), self.sigma_n
        else:
            d2, sigma = self._dist.link_sq(self.xy), self.sigma_l
        logw, w = np.empty(len(d2)), np.empty(len(d2))
        top, total = CS._eq16(d2, sigma, logw, w)
        return logw, w, top, total

    def weigh(self, z_node: bool) -> np.ndarray:
        """Normalised weights of the predicted particles (eq. 16), uniform after a collapse."""
        self._weigh(z_node)
        return self.weights

    def _weigh(self, z_node: bool) -> float:
        """weigh(), returning log p(z_t | z_1..t-1) by the predicted particles: the mean of eq. 16's alpha,
        with its constant."""
        return self._normalise(z_node, *self._eq16(z_node))

    def _predict_weigh(self, m: Measurement) -> float:
        """predict() then _weigh() in one kernel call, without drift (whose uniforms numpy draws between)."""
        z_node, grid, sigma, move = self._move_args(m)
        if grid is None or self._scratch is None:  # no such element (_weigh says so), or not yet initialised
            self.predict(m.dx, m.bend, m.turn)
            return self._weigh(z_node)
        n = self.n_particles
        _, _, (normals, t, _, _, _, _, _, _), (elem, cell, _, _, _) = self._scratch
        draws.fill_normal(self._gen.of(self.rng), normals)  # predict()'s, first: a kernel of its own, compiled once
        theta, d2, logw, w = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        top, total, n_off = CS._move_weigh(normals, *move, self.xy, self.theta, theta,
                                           *grid.tables, elem, t, d2, cell, sigma, logw, w)
        self.theta = theta
        if n_off:
            return self._off_grid(z_node, d2, sigma, logw, w)
        return self._normalise(z_node, logw, w, top, total)

    def _move_args(self, m: Measurement):
        """(z_node, the distance grid of the measured element or None, its sigma, the move's scalars for the
        kernels: the std of psi, dx, cos(bend / 2), bend / 2, bend + turn, the std of omega)."""
        bend = 0.0 if m.bend is None else float(m.bend)
        turn = 0.0 if m.turn is None else float(m.turn)
        dx = float(m.dx)
        z_node = bool(m.z_node)
        if bend == 0.0 and turn == 0.0:  # a straight step, most of them: the values of (0, 0), computed once
            sd_omega, cos_half_bend = self._straight
        else:
            sd_omega = float(noise.heading_std(self.sigma_omega, self.sigma_omega_min, (bend, turn), self.std_reading))
            cos_half_bend = math.cos(0.5 * bend)  # libm: numpy's SIMD cos differs by an ulp on some CPUs (D25)
        grid, sigma = (self._dist.nodes, self.sigma_n) if z_node else (self._dist.links, self.sigma_l)
        scale = noise.std(self.sigma_psi, abs(dx), self.std_reading)
        return z_node, grid, sigma, (scale, dx, cos_half_bend, 0.5 * bend, bend + turn, sd_omega)

    def _off_grid(self, z_node: bool, d2, sigma, logw, w) -> float:
        """The predicted particles' weights where some are off the distance grid (``d2`` -1): their exact
        distances from the KD-tree, then eq. 16 again."""
        off = d2 < 0
        d2[off] = (self._dist._far_node_sq if z_node else self._dist._far_link_sq)(self.xy[off])
        return self._normalise(z_node, logw, w, *CS._eq16(d2, sigma, logw, w))

    def _normalise(self, z_node: bool, logw, w, top, total) -> float:
        self.log_weights = logw
        if not top >= LOG_TINY:  # also catches NaN and -inf
            self.n_recoveries += 1
            w = np.full(self.n_particles, 1.0 / self.n_particles)
        else:
            w /= total
        self.weights = w
        return self._likelihood(z_node, top, total)

    def _likelihood(self, z_node: bool, top, total) -> float:
        """log p(z_t | z_1..t-1) of eq. 16's weights ``exp(logw - top)`` with sum ``total``."""
        if not math.isfinite(top):
            return -math.inf
        return top + math.log(total / self.n_particles) + (self._norm_node if z_node else self._norm_link)

    def resample(self) -> np.ndarray:
        """Eq. 17: draw M ancestors from the weights and copy them; returns the ancestor indices."""
        a = self._resample(self.weights, self.n_particles, self.rng)
        self.xy = np.take(self.xy, a, axis=0)  # several times faster than xy[a] for rows
        self.theta = self.theta[a]
        if self.drift:
            self.b = self.b[a]
        return a

    def step(self, m: Measurement) -> Estimate:
        """One time step: prediction, weighting, resampling, estimation (section III, 1-4)."""
        if not self.drift and self._resample is multinomial:
            log_likelihood = self._one_call(m)
            if log_likelihood is None:
                return self.last_estimate
            # predicted and weighed; the resampling below
        elif self.drift:
            self.predict(m.dx, m.bend, m.turn)
            log_likelihood = self._weigh(bool(m.z_node))
        else:
            log_likelihood = self._predict_weigh(m)
        if self._resample is multinomial:
            a, distinct, first, counts = self._resample_runs()
            self.last_parents = a
            self.last_estimate = self._estimate_from(first, counts, log_likelihood, distinct)
            return self.last_estimate
        a = self.resample()
        self.last_parents = a
        self.last_estimate = self._estimate(a, log_likelihood)
        return self.last_estimate

    def _one_call(self, m: Measurement):
        """The whole step in one kernel call (:func:`_step_estimate`): prediction, weighting, multinomial
        resampling and the estimate; returns None. Where some particles are off the distance grid (their
        distances from the KD-tree) or there is no grid: the log-likelihood of the particles predicted and
        weighed, not yet resampled."""
        z_node, grid, sigma, move = self._move_args(m)
        if grid is None or self._scratch is None:
            return self._predict_weigh(m)
        n = self.n_particles
        floats, ints, (_, _, d2, theta, _, _, counts, distinct), (_, _, _, first, _) = self._scratch
        logw, w, a = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
        xy, theta_next = np.empty((n, 2)), np.empty(n)
        top, total, n_off, k, j, spread, near, link, x, heading = CS._step_estimate(
            self._gen.of(self.rng), *move, self.xy, self.theta, *grid.packed, sigma, floats, ints, logw, w, a, xy,
            theta_next, *self._estimate_args)
        if n_off:
            self.theta = theta.copy()  # theta is scratch
            return self._off_grid(z_node, d2, sigma, logw, w)
        self.log_weights, self.weights = logw, w
        if not top >= LOG_TINY:
            self.n_recoveries += 1
        self.xy, self.theta = xy, theta_next
        self.last_parents = a
        log_likelihood = self._likelihood(z_node, top, total)
        if j < 0:  # few distinct particles, or the median's tangent planes gave way: median_particle, without them
            self.last_estimate = self._estimate_from(first[:k], counts[:k], log_likelihood, distinct[:k], cuts=0)
        elif link < 0:  # the median particle is off the link grid
            self.last_estimate = self._pose_estimate(xy[j, 0], xy[j, 1], theta_next[j], spread, near / n,
                                                     log_likelihood)
        else:
            self.last_estimate = self._estimate_at(float(xy[j, 0]), float(xy[j, 1]), float(theta_next[j]), link, x,
                                                   heading, spread, near / n, log_likelihood)
        return None

    def _resample_runs(self):
        """resample() with multinomial's uniforms, and the runs of copies _estimate takes, in one kernel call:
        (ancestors, the distinct particles' positions, the first copy and count of each)."""
        n = self.n_particles
        u = self.rng.random(n)  # multinomial's draws (resampling.multinomial)
        a, first, parent = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        counts = np.empty(n)
        xy, theta, distinct = np.empty((n, 2)), np.empty(n), np.empty((n, 2))
        b = np.empty(n) if self.drift else self.b[:0]
        k = CS._gather_runs(u, self.weights, self.xy, self.theta, self.b, np.empty(n + 2, dtype=np.int64),
                            np.empty(n + 3), a, xy, theta, b, first, counts, parent, distinct)
        self.xy, self.theta = xy, theta
        if self.drift:
            self.b = b
        return a, distinct[:k], first[:k], counts[:k]

    # ------------------------------------------------------------ estimate
    def estimate(self) -> Estimate:
        """The estimate of the current particles (the median particle, section III-4)."""
        _, first, counts = np.unique(np.column_stack([self.xy, self.theta]), axis=0, return_index=True, return_counts=True)
        return self._estimate_from(first, counts)

    def _estimate(self, ancestors: np.ndarray, log_likelihood: float | None = None) -> Estimate:
        # Copies of one ancestor are identical: the total distance runs over distinct ancestors with counts.
        a = np.ascontiguousarray(ancestors, dtype=np.int64)
        first, counts = np.empty(len(a), dtype=np.int64), np.empty(len(a))
        n = CS._runs(a, first, counts)
        if n < 0:  # not sorted (multinomial resampling returns sorted ancestors)
            _, first, counts = np.unique(a, return_index=True, return_counts=True)
        else:
            first, counts = first[:n], counts[:n]
        return self._estimate_from(first, counts, log_likelihood)

    def _estimate_from(self, first: np.ndarray, counts: np.ndarray, log_likelihood: float | None = None,
                       distinct=None, cuts: int | None = None) -> Estimate:
        """The estimate at the median particle of the distinct particles ``first`` with their copy counts;
        ``cuts``: median_particle's (0 where the step's kernel found that its tangent planes give way)."""
        xy = np.take(self.xy, first, axis=0) if distinct is None else distinct
        counts = np.ascontiguousarray(counts, dtype=np.float64)
        i = 0
        if len(first) > 1:
            i = self._median(xy, counts) if cuts is None else self._median(xy, counts, cuts=cuts)
        k = first[i]
        spread, near = CS._spread_near(xy, counts, int(i), self.radius)
        return self._pose_estimate(self.xy[k, 0], self.xy[k, 1], self.theta[k], spread, near / len(self.xy),
                                   log_likelihood)

    def _pose_estimate(self, px, py, theta, spread, confidence, log_likelihood=None) -> Estimate:
        px, py = float(px), float(py)
        link, x, _, seg = self._dist.locate_point(px, py)
        return self._estimate_at(px, py, float(theta), link, x, float(self.map.seg_heading[seg]), spread, confidence,
                                 log_likelihood)

    @staticmethod
    def _estimate_at(px: float, py: float, theta: float, link: int, x: float, heading: float, spread, confidence,
                     log_likelihood) -> Estimate:
        """The estimate of the median particle at (px, py, theta), whose nearest point of the map is ``x`` along
        ``link``, where the link's forward heading is ``heading``."""
        theta = (theta + math.pi) % TWO_PI - math.pi  # wrap_angle's operations, on a float
        # d: the median particle's heading against the link's forward heading at the nearest point.
        d = 1 if math.cos(theta - heading) >= 0.0 else -1
        return Estimate(is_node=False, index=link, x=x, d=d, gx=px, gy=py, theta=theta, spread=spread,
                        confidence=confidence, log_likelihood=None if log_likelihood is None else float(log_likelihood))

    # ------------------------------------------------------------ smoothing
    def snapshot(self) -> tuple:
        """The particles after the last step (for the smoother): copies of (x, y, theta)."""
        return self.xy[:, 0].copy(), self.xy[:, 1].copy(), self.theta.copy()

    def estimate_of(self, particles, counts) -> Estimate:
        """The median particle of distinct particles ``(x, y, theta)`` with multiplicities ``counts``."""
        x, y, theta = particles
        xy = np.column_stack([x, y])
        w = np.asarray(counts, dtype=np.float64)
        k = self._median(xy, w) if len(xy) > 1 else 0
        dist = np.sqrt(np.square(x - x[k]) + np.square(y - y[k]))  # as the step's spread (_spread_near)
        order = np.argsort(dist)
        cw = np.cumsum(w[order])
        spread = float(dist[order][min(int(np.searchsorted(cw, 0.5 * cw[-1])), len(cw) - 1)])
        return self._pose_estimate(x[k], y[k], theta[k], spread, share_within(dist, self.radius, w))

    def estimate_of_counts(self, particles, counts) -> Estimate:
        """estimate_of the particles of non-zero ``counts`` (a smoother's copies of each particle of a snapshot)."""
        rows = np.flatnonzero(counts)
        return self.estimate_of(tuple(a[rows] for a in particles), np.asarray(counts)[rows])

    def smoother(self, lag: int | None = None, viterbi: bool = False):
        from .smoothing import LineageSmoother

        return LineageSmoother(self, lag)

    # ------------------------------------------------------------ outputs
    def particles_xyt(self, n: int | None = None) -> np.ndarray:
        """(M, 3) particle poses x, y, theta, or a strided subsample of at most n (the particles topic)."""
        s = slice(None) if not n or self.n_particles <= n else np.linspace(0, self.n_particles - 1, n).astype(np.int64)
        return np.column_stack([self.xy[s], wrap_angle(self.theta[s])])
