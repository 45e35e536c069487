"""Raw sensor streams of the paper's robot, as a ROS 2 robot records them (``pipeloc simulate --ros2``).

The robot is the one of :mod:`pipeloc_cli.sim.robot`: its steps, traced
(:class:`~pipeloc_cli.sim.robot.Trace`), are laid out in time and sampled
like real sensors, so the steps ``pipeloc import-log`` rebuilds from the
streams are the robot's own (docs/ros2.md, "The simulated bag"):

- The robot drives at a constant odometry speed (``speed``, m/s): a step
  whose odometry reports ``dx`` (eq. 3, 4) takes ``dx / speed`` seconds,
  while the true distance of the step is covered in the same time.
- At a detected node, and at a false positive (the robot believes it is at a
  node, II-C), it stops: a pause, the turn in place at ``TURN_RATE``, a pause.
  The detector reads true while it stands there.
- A bend of the pipe (D9) and a node passed undetected (D6) change the
  heading while the robot moves, spread over ``RAMP`` metres of its travel
  (a vertex is a point: the shorter, the fewer bends straddle two steps).
- The gyro integrates to the headings the robot measured: each bend and the
  turn at a node as eq. 5 measured it (the values of the step's ``bend`` and
  ``turn``), so the gyro carries the scenario's noise and nothing else. A
  node passed undetected has no measurement in the log (D6), but a real
  gyro sees the turn: it gets eq. 5 noise from the separate ``rng``.

Each IMU sample is the mean yaw rate since the previous sample (what a
gyro's output filter reports), so integrating the samples recovers the
measured headings. The odometry integrates its distance along that heading.
Times are nanoseconds on the bag's clock, starting at ``t0_ns``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import noise
from ..network.model import HybridMap

SPEED = 0.5  # m/s, the default: a 5 m step takes 10 s
ODOM_HZ = 20.0
IMU_HZ = 100.0
DETECTOR_HZ = 10.0
TURN_RATE = 0.5  # rad/s, turning in place at a node
PAUSE = 0.5  # s, standing still before and after the turn at a node
DETECT_DELAY = 0.1  # s, the detector reads true this long after the robot stopped, until this long before it leaves
RAMP = 0.1  # m of travel, a bend or an undetected node's turn is spread over this much
LEAD = 1.0  # s, standing still before the first step and after the last
NS = 1_000_000_000


@dataclass(frozen=True)
class Streams:
    """The sampled sensors, as arrays; times in ns on the bag's clock (int64)."""

    odom_t: np.ndarray
    odom_xy: np.ndarray  # (n, 2) odometry position in its own frame, m
    odom_yaw: np.ndarray  # heading the odometry reports, rad (unwrapped)
    odom_speed: np.ndarray  # mean speed since the previous sample, m/s
    odom_rate: np.ndarray  # mean yaw rate since the previous sample, rad/s
    imu_t: np.ndarray
    imu_wz: np.ndarray  # mean yaw rate since the previous sample, rad/s
    det_t: np.ndarray
    det_on: np.ndarray  # bool
    truth_t: np.ndarray
    truth_xy: np.ndarray  # (n, 2) true position in the map, m
    truth_yaw: np.ndarray
    step_t: np.ndarray  # when each of the robot's steps ends, as the streams show it (int64 ns)


class _Ramps:
    """A heading as a sum of linear ramps ``(start, end, change)``: exact at any time."""

    def __init__(self):
        self.a, self.b, self.v = [], [], []

    def add(self, a: float, b: float, change: float) -> None:
        self.a.append(a)
        self.b.append(b)
        self.v.append(change)

    def knots(self):
        a, b, v = np.array(self.a), np.array(self.b), np.array(self.v)
        t = np.concatenate([[0.0], a, b])
        rate = np.concatenate([[0.0], v / (b - a), -v / (b - a)])
        order = np.argsort(t, kind="stable")
        t, slope = t[order], np.cumsum(rate[order])
        psi = np.concatenate([[0.0], np.cumsum(slope[:-1] * np.diff(t))])
        return t, psi


def _grid(hz: float, end_s: float, t0_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample times up to end_s: (seconds from the start, ns on the bag's clock)."""
    period_ns = round(NS / hz)
    n = int(end_s * NS // period_ns) + 1
    ns = np.arange(n, dtype=np.int64) * period_ns
    return ns / NS, ns + np.int64(t0_ns)


def _path_pose(true_map: HybridMap, pieces: list, u: np.ndarray):
    """True pose at cumulative true distance u along the driven pieces (eq. 2)."""
    pieces = [p for p in pieces if p[2] != p[1]]
    if not pieces:
        return np.zeros((len(u), 2)), np.zeros(len(u))
    link, x0, x1, d = (np.array(c) for c in zip(*pieces))
    length = np.abs(x1 - x0)
    ends = np.cumsum(length)
    j = np.minimum(np.searchsorted(ends, u, side="left"), len(pieces) - 1)
    x = x0[j] + d[j] * np.clip(u - (ends[j] - length[j]), 0.0, length[j])
    g = true_map.to_global(np.zeros(len(u), bool), link[j], x, d[j])
    return g[:, :2], g[:, 2]


def streams(true_map: HybridMap, run: list, scenario: dict, rng: np.random.Generator, speed: float = SPEED,
            t0_ns: int = 0) -> Streams:
    """Lay the traced steps ``run`` [(measurement, truth, trace)] out in time and sample them."""
    if not (speed > 0 and math.isfinite(speed)):
        raise ValueError("speed must be a positive number")
    as_std = noise.is_std(scenario["noise_reading"])
    sigma_theta = float(scenario["robot"]["sigma_theta"])
    heading = _Ramps()
    t_knot, o_knot, u_knot = [0.0, LEAD], [0.0, 0.0], [0.0, 0.0]
    stops, step_end, pieces = [], [], []
    tau, odo, true = LEAD, 0.0, 0.0
    ramp = RAMP / speed  # s
    for meas, truth, trace in run:
        o, s = float(meas["dx"]), float(truth["distance"])
        T = max(o / speed, ramp)
        for s_e, kind, dtheta in trace.headings:
            if kind == "missed":  # a real gyro sees the turn the log does not measure (D6): eq. 5 noise
                dtheta = dtheta + rng.standard_normal() * noise.std(sigma_theta, abs(dtheta), as_std)
            c = tau + (T * s_e / s if s > 0 else 0.0)
            c = min(max(c, tau + ramp / 2), tau + T - ramp / 2)
            heading.add(c - ramp / 2, c + ramp / 2, float(dtheta))
        pieces.extend(trace.pieces)
        tau, odo, true = tau + T, odo + o, true + s
        t_knot.append(tau), o_knot.append(odo), u_knot.append(true)
        if meas["z"] == "node":
            turn = float(meas["turn"] or 0.0)
            turning = abs(turn) / TURN_RATE
            heading.add(tau + PAUSE, tau + PAUSE + max(turning, 1e-9), turn)
            on, leave = tau + DETECT_DELAY, tau + 2 * PAUSE + turning
            stops.append((on, leave - DETECT_DELAY))
            step_end.append(math.ceil(on * DETECTOR_HZ - 1e-9) / DETECTOR_HZ)  # the detector's first true sample
            tau = leave
            t_knot.append(tau), o_knot.append(odo), u_knot.append(true)
        else:
            step_end.append(t_knot[-1])
    end = tau + LEAD
    t_knot.append(end), o_knot.append(odo), u_knot.append(true)
    t_knot, o_knot, u_knot = np.array(t_knot), np.array(o_knot), np.array(u_knot)
    h_t, h_psi = heading.knots()

    ot, odom_t = _grid(ODOM_HZ, end, t0_ns)
    o_s = np.interp(ot, t_knot, o_knot)
    psi = np.interp(ot, h_t, h_psi)
    d_o = np.diff(o_s, prepend=0.0)
    mid = np.concatenate([[psi[0]], 0.5 * (psi[1:] + psi[:-1])])
    xy = np.cumsum(np.column_stack([d_o * np.cos(mid), d_o * np.sin(mid)]), axis=0)
    dt_o = 1.0 / ODOM_HZ
    truth_xy, truth_yaw = _path_pose(true_map, pieces, np.interp(ot, t_knot, u_knot))

    it, imu_t = _grid(IMU_HZ, end, t0_ns)
    ipsi = np.interp(it, h_t, h_psi)
    wz = np.diff(ipsi, prepend=ipsi[0]) * IMU_HZ

    dts, det_t = _grid(DETECTOR_HZ, end, t0_ns)
    on = np.zeros(len(dts), bool)
    if stops:
        a = np.array([s[0] for s in stops]) - 1e-9
        b = np.array([s[1] for s in stops]) + 1e-9
        k = np.searchsorted(a, dts, side="right") - 1
        on = (k >= 0) & (dts <= b[np.maximum(k, 0)])
    step_t = np.int64(t0_ns) + np.round(np.array(step_end) * NS).astype(np.int64)
    return Streams(
        odom_t=odom_t, odom_xy=xy, odom_yaw=psi, odom_speed=d_o / dt_o, odom_rate=np.diff(psi, prepend=psi[0]) / dt_o,
        imu_t=imu_t, imu_wz=wz, det_t=det_t, det_on=on,
        truth_t=odom_t, truth_xy=truth_xy, truth_yaw=truth_yaw, step_t=step_t,
    )
