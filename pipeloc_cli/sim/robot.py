"""The simulated robot and its sensors (paper II-B, II-C; docs/decisions.md D1, D5-D7, D9).

One time step is one commanded move of ``dx`` along the pipe, or the
shorter move that ends at a detected node (D7).

Motion along a link, eq. 3: the true distance of a step is ``s = dx + v_t``
and the odometry reports ``dx``. ``v_t`` is either Gaussian with variance
``sigma_x * dx`` (eq. 3; a standard deviation with ``noise_reading: std``)
or the integrated uniform noise of eq. 4, ``v_t = k_v v_{t-1} + (1 - k_v) u``
with ``u ~ U[-u_x, u_x]`` and ``v_0 = 0``: a slowly changing bias. The robot
cannot turn round inside a pipe, so ``s`` is clipped at 0.

A step that arrives at a detected node stops there: the true distance is
``r``, what remained to the node, and the odometry reports ``r - v`` with the
noise scaled to the shorter move (Gaussian: a fresh ``v ~ N(0, sigma_x r)``;
uniform: the current bias times ``r / dx``), clipped at 0.

At a node the robot turns onto one of the other incidences, chosen
uniformly (a self-loop's other end counts); back the same way only at a dead
end, ``dtheta = pi`` (D5). The gyro measures the turn, eq. 5:
``dtheta + w``, ``w ~ N(0, sigma_theta |dtheta|)``. Links keep their polylines
(D9): every change of heading at a vertex passed during the step is
measured with the same model, each bend its own noise, summed into ``bend``.

Detection z (II-C): a node arrival is missed with probability ``beta_n``; the
robot then passes through without stopping, picks its next link as above,
measures nothing of that turn and carries on with the rest of the step
(possibly past several nodes). A step that reaches no node reports z = node
with probability ``beta_p`` (a false positive, turn 0.0, no stop).

:func:`run` is a generator: random numbers are drawn in fixed-size blocks and
the map is read from plain Python lists, so a million steps take constant
memory and a step costs a few microseconds.
"""

from __future__ import annotations

import math
import weakref
from bisect import bisect_right
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from .. import noise
from ..errors import ScenarioError
from ..network.model import HybridMap, HybridPose

PI = math.pi
TWO_PI = 2.0 * math.pi
_BLOCK = 4096  # random numbers drawn per block
_MAX_NODES_PER_STEP = 1_000_000  # a guard against zero-length cycles with beta_n = 1


def _wrap(a):
    """Angle to [-pi, pi), as HybridMap.wrap_angle."""
    return (a + PI) % TWO_PI - PI


class _Geometry:
    """A map as plain Python lists (HybridMap.lists), plus each link's vertices along the pipe and bends."""

    def __init__(self, m: HybridMap):
        ml = m.lists
        self.length = ml.link_length
        self.link_u = ml.link_u
        self.link_v = ml.link_v
        self.node_x = ml.node_x
        self.node_y = ml.node_y
        self.adj_ptr = ml.adj_ptr
        self.adj_link = ml.adj_link
        self.adj_end = ml.adj_end
        self.heading_out = ml.adj_heading_out
        self.end_slot = ml.link_end_slot
        ptr = ml.geom_ptr
        poly = ml.poly_length
        gs = m.geom_s
        gx, gy = m.geom_xy[:, 0], m.geom_xy[:, 1]
        sh = m.seg_heading
        self.vx, self.px, self.py, self.hd, self.hd_rev, self.bend = [], [], [], [], [], []
        for l in range(m.n_links):
            a, b = ptr[l], ptr[l + 1]
            L = self.length[l]
            ratio = L / poly[l] if poly[l] > 0 else 0.0
            vx = (gs[a:b] * ratio).tolist()  # along-pipe position of each vertex
            vx[0], vx[-1] = 0.0, L
            h = sh[a + 1 : b].tolist()  # heading of each segment for d = +1
            self.vx.append(vx)
            self.px.append(gx[a:b].tolist())
            self.py.append(gy[a:b].tolist())
            self.hd.append(h)
            self.hd_rev.append([_wrap(x + PI) for x in h])
            # Heading change at each interior vertex for d = +1 (negated for d = -1).
            self.bend.append([_wrap(h[k] - h[k - 1]) for k in range(1, len(h))])

    def pose(self, l, x, d):
        """Global pose (x, y, theta) at along-pipe x in link l with direction d (eq. 2)."""
        vx = self.vx[l]
        k = bisect_right(vx, x) - 1
        last = len(vx) - 2
        if k > last:
            k = last
        elif k < 0:
            k = 0
        span = vx[k + 1] - vx[k]
        f = (x - vx[k]) / span if span > 0 else 0.0
        f = 0.0 if f < 0 else (1.0 if f > 1 else f)
        px, py = self.px[l], self.py[l]
        gx = px[k] + (px[k + 1] - px[k]) * f
        gy = py[k] + (py[k + 1] - py[k]) * f
        return gx, gy, (self.hd[l][k] if d > 0 else self.hd_rev[l][k])


_GEOMETRY = weakref.WeakKeyDictionary()


def _geometry(m: HybridMap) -> _Geometry:
    g = _GEOMETRY.get(m)
    if g is None:
        g = _GEOMETRY[m] = _Geometry(m)
    return g


def _pool(draw):
    """Endless stream of Python floats drawn in blocks: one numpy call per _BLOCK numbers."""
    while True:
        yield from draw(_BLOCK).tolist()


# ---------------------------------------------------------------- start pose
def draw_start(true_map: HybridMap, scenario: dict, rng: np.random.Generator) -> HybridPose:
    """The start pose: drawn uniformly over the network's length (d = +-1 equally), or the given one.

    A given ``start: {link, x, d}`` is checked against the map: an unknown
    link id or an ``x`` beyond the link's length is a ScenarioError.
    """
    start = scenario["start"]
    if start == "random":
        total = true_map.total_length
        if not total > 0:
            raise ScenarioError("start: random needs a map with links of non-zero length")
        cum = np.cumsum(true_map.link_length)
        u = float(rng.random()) * total
        l = int(min(np.searchsorted(cum, u, side="right"), true_map.n_links - 1))
        while true_map.link_length[l] == 0:  # only when u lands exactly on a boundary
            l -= 1
        x = min(max(u - (float(cum[l]) - float(true_map.link_length[l])), 0.0), float(true_map.link_length[l]))
        d = 1 if rng.random() < 0.5 else -1
        return HybridPose(False, l, x, d)
    link_id = str(start["link"])
    try:
        l = true_map.link_id.index(link_id)
    except ValueError:
        import difflib

        close = difflib.get_close_matches(link_id, true_map.link_id, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ScenarioError(f"start.link: no link '{link_id}' in the map{hint}") from None
    length = float(true_map.link_length[l])
    x = float(start["x"])
    if x > length:
        raise ScenarioError(f"start.x: {x:g} m is beyond the end of link '{link_id}' ({length:g} m long)")
    return HybridPose(False, l, x, int(start["d"]))


# ---------------------------------------------------------------------- run
def run(
    true_map: HybridMap, scenario: dict, rng: np.random.Generator, steps: int, start: HybridPose,
    trace: bool = False,
) -> Iterator[tuple[dict, dict]]:
    """Simulate ``steps`` time steps from ``start`` -> iterator of (measurement, truth), t = 1..steps.

    See docs/log-format.md for the two dicts. ``start`` may be in a link
    (d = +-1) or at a node leaving by incidence d = +k.

    With ``trace`` each step also yields a :class:`Trace`, the path of the
    step in detail, from which raw sensor streams are made (sim/sensors.py).
    Tracing draws no random number: the measurements and truths are the same.
    """
    g = _geometry(true_map)
    if start.is_node:
        n, k = int(start.index), int(start.d)
        if not (0 <= n < true_map.n_nodes) or not (1 <= k <= g.adj_ptr[n + 1] - g.adj_ptr[n]):
            raise ValueError(f"start at node {n} must leave by an incidence d = +1..{true_map.degree[n]}")
        slot = g.adj_ptr[n] + k - 1
        l = g.adj_link[slot]
        x, d = (0.0, 1) if g.adj_end[slot] == 0 else (g.length[l], -1)
    else:
        l, x, d = int(start.index), float(start.x), int(start.d)
        if not (0 <= l < true_map.n_links) or d not in (1, -1) or not (0.0 <= x <= g.length[l]):
            raise ValueError(f"start pose {start} is not in the map")
    p = dict(scenario["robot"], noise_reading=scenario["noise_reading"])
    return _steps(g, p, rng, int(steps), l, x, d, bool(trace))


class Trace(NamedTuple):
    """One step's path in detail: what the step's measurement and truth sum up.

    ``pieces``: the stretches of link driven, in order, ``(link, x_from, x_to, d)``.
    ``headings``: every change of heading passed while moving, in order,
    ``(s, kind, dtheta)``: ``s`` the true distance from the step's start,
    ``kind`` ``"bend"`` (a polyline vertex; ``dtheta`` as the gyro measured
    it, eq. 5, the terms of the step's ``bend``) or ``"missed"`` (a node
    passed undetected; ``dtheta`` the true turn there, which the log does not
    measure, D6). The turn at a detected node is the measurement's ``turn``.
    """

    pieces: list
    headings: list


def _steps(g: _Geometry, p: dict, rng, steps, l, x, d, trace=False):
    dx = float(p["dx"])
    gaussian = p["motion_noise"] == "gaussian"
    as_std = noise.is_std(p["noise_reading"])
    sigma_x, u_x, k_v = float(p["sigma_x"]), float(p["u_x"]), float(p["k_v"])
    sigma_theta = float(p["sigma_theta"])
    beta_p, beta_n = float(p["beta_p"]), float(p["beta_n"])
    step_std = noise.std(sigma_x, dx, as_std)  # eq. 3, read as D1 says

    nrm = _pool(rng.standard_normal).__next__
    unf = _pool(rng.random).__next__

    std, drift = noise.std, noise.drift_step

    def gyro(angle):
        """Eq. 5: a heading change measured with noise sigma_theta*|angle| (D1)."""
        return angle + nrm() * std(sigma_theta, abs(angle), as_std)

    length, link_u, link_v = g.length, g.link_u, g.link_v
    adj_ptr, adj_link, adj_end, heading_out, end_slot = g.adj_ptr, g.adj_link, g.adj_end, g.heading_out, g.end_slot
    vxs, bends, hd, hd_rev = g.vx, g.bend, g.hd, g.hd_rev
    node_x, node_y, pose = g.node_x, g.node_y, g.pose

    bias = 0.0  # v_{t-1} of eq. 4
    for t in range(1, steps + 1):
        # ---- eq. 3 / eq. 4: the true distance of a full step
        if gaussian:
            v = nrm() * step_std
        else:
            bias = drift(bias, k_v, u_x, unf())  # eq. 4
            v = bias
        s = dx + v
        if s < 0.0:
            s = 0.0  # no reversing inside a pipe
        u_fp = unf()  # drawn every step so beta_p does not shift the other draws
        remaining = s
        bend = 0.0
        passed = 0  # nodes passed undetected
        stop = -1  # CSR slot the robot leaves a detected node by
        if trace:
            pieces, headings = [], []
        while True:
            L = length[l]
            r = L - x if d > 0 else x
            end = remaining < r
            x1 = (x + remaining if d > 0 else x - remaining) if end else (L if d > 0 else 0.0)
            if trace:
                pieces.append((l, x, x1, d))
                done = s - remaining
            vx = vxs[l]
            if len(vx) > 2:  # polyline vertices passed: each bend measured (D9)
                lo, hi = (x, x1) if d > 0 else (x1, x)
                a = bisect_right(vx, lo)
                b = min(bisect_right(vx, hi), len(vx) - 1)
                bl = bends[l]
                for k in range(a, b):
                    measured = gyro(bl[k - 1] if d > 0 else -bl[k - 1])
                    bend += measured
                    if trace:
                        headings.append((done + abs(vx[k] - x), "bend", measured))
            if end:
                x = x1
                break
            # ---- arrival at a node
            remaining -= r
            if d > 0:
                arrive, n, h_arr = end_slot[l][1], link_v[l], hd[l][-1]
            else:
                arrive, n, h_arr = end_slot[l][0], link_u[l], hd_rev[l][0]
            detected = unf() >= beta_n
            u_choice = unf()
            first = adj_ptr[n]
            deg = adj_ptr[n + 1] - first
            if deg == 1:
                new = arrive  # dead end: back the way it came
            else:
                j = int(u_choice * (deg - 1))
                if j >= deg - 1:
                    j = deg - 2
                new = first + j
                if new >= arrive:
                    new += 1  # uniform over the other incidences
            l = adj_link[new]
            if adj_end[new] == 0:
                x, d = 0.0, 1
            else:
                x, d = length[l], -1
            if detected:
                stop = new
                break
            passed += 1
            if trace:
                true_turn = PI if new == arrive else _wrap(heading_out[new] - h_arr)
                headings.append((s - remaining, "missed", true_turn))
            if passed > _MAX_NODES_PER_STEP:
                raise RuntimeError("robot passed too many nodes in one step (zero-length cycle with beta_n = 1?)")

        if stop >= 0:
            # ---- stopped at a detected node: shorter step (D7), turn measured (eq. 5)
            dist = s - remaining
            if gaussian:
                odo = dist - nrm() * std(sigma_x, dist, as_std)
            else:
                odo = dist - bias * dist / dx
            if odo < 0.0:
                odo = 0.0
            h_out = heading_out[stop]
            dtheta = PI if stop == arrive else _wrap(h_out - h_arr)
            meas = {"step": t, "dx": odo, "bend": bend, "turn": gyro(dtheta), "z": "node"}
            truth = {
                "step": t, "element": "node", "index": n, "x": 0.0, "d": stop - first + 1,
                "gx": node_x[n], "gy": node_y[n], "theta": h_out, "event": "node", "distance": dist,
                "missed": passed,
            }  # fmt: skip
        else:
            if passed:
                z, turn, event = "link", None, "missed_node"
            elif u_fp < beta_p:
                z, turn, event = "node", 0.0, "false_positive"
            else:
                z, turn, event = "link", None, "none"
            gx, gy, theta = pose(l, x, d)
            meas = {"step": t, "dx": dx, "bend": bend, "turn": turn, "z": z}
            truth = {
                "step": t, "element": "link", "index": l, "x": x, "d": d,
                "gx": gx, "gy": gy, "theta": theta, "event": event, "distance": s,
                "missed": passed,
            }  # fmt: skip
        if trace:
            yield meas, truth, Trace(pieces, headings)
        else:
            yield meas, truth
