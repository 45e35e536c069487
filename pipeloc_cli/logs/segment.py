"""Cutting a robot's raw streams into pipeloc steps (paper II-B, II-C; D7, D9; docs/ros2.md, "How steps are made").

The inputs are three timed streams: the odometry's distance travelled
``s(t)`` (cumulative metres), the heading ``psi(t)`` (radians, unwrapped:
the gyro's yaw rate integrated, or the odometry's own heading) and the node
detector's true/false samples. The rules:

1. **Detection** (z = N, II-C): a rising edge of the detector (false, then
   true). Debounced: a rising edge counts only when the detector has read
   false over at least ``debounce`` metres of odometry since its last true
   sample, so a detector that flickers while the robot stands at a node, or
   bumps as it passes one, gives one detection. A detector already true at
   its first sample, and edges outside the odometry's time span, are none.
2. **A step** ends at a detection, or once the odometry since the end of the
   last step reaches ``dx``, whichever comes first (D7); its ``dx`` is that
   odometry (eq. 3's Δx). A detection within 1 µm beyond ``dx`` still ends
   the step, at the node.
3. **The turn at a node** (eq. 5's Δθ): the heading change between arriving
   and leaving, taken over a window of ``debounce / 2`` metres of odometry on
   each side of the detection: from where the robot was that far before the
   node to where it is that far past it. A turn in place, a turn while
   rolling through the junction, and a detector that fires a little early or
   late all fall inside it. The change is the one the gyro integrated, not
   wrapped: a dead end's U-turn is about +pi or -pi as the robot turned.
4. **The bend** (D9): the step's other heading change, from the end of the
   previous step (past its node window) to the start of this step's node
   window, or to its end.
5. **Time**: a step that ends at a detection has the detector message's log
   time; one that ends at ``dx`` the time the odometry reached it
   (interpolated between odometry messages). Step times strictly increase.
6. What the robot drove after its last step is no step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NS = 1_000_000_000
EPS = 1e-6  # m: distances this close are equal


@dataclass(frozen=True)
class Segment:
    """One rebuilt step: a pipeloc.Measurement plus its time on the recording's clock."""

    time_ns: int
    dx: float
    bend: float
    turn: float | None
    z_node: bool

    def measurement(self, step: int) -> dict:
        return {"step": int(step), "dx": self.dx, "bend": self.bend, "turn": self.turn,
                "z": "node" if self.z_node else "link"}


@dataclass(frozen=True)
class Recording:
    """A robot's raw streams, from a bag or a CSV: what the steps are cut from. Times int64 ns."""

    odo_t: np.ndarray
    odo_s: np.ndarray  # cumulative odometry distance, m
    head_t: np.ndarray
    head_psi: np.ndarray  # heading, rad, unwrapped
    det_t: np.ndarray
    det_on: np.ndarray  # bool
    start_ns: int  # the recording's first time
    truth_t: np.ndarray | None = None  # a true pose stream in the map, when there is one
    truth_xy: np.ndarray | None = None
    truth_yaw: np.ndarray | None = None
    heading_source: str = ""  # what the heading was taken from, for the log's metadata

    def steps(self, dx: float, debounce: float) -> list["Segment"]:
        return segment(self.odo_t, self.odo_s, self.head_t, self.head_psi, self.det_t, self.det_on, dx, debounce)


def odometry_distance(xyz) -> np.ndarray:
    """Cumulative path length of odometry positions (n, 2 or 3), m: what the wheels (or the camera) report."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if len(xyz) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))])


def heading_from_rates(t_ns, wz) -> np.ndarray:
    """The gyro's yaw rate integrated (trapezoid rule) at its own sample times: psi(t) - psi(t_0)."""
    t = (np.asarray(t_ns, dtype=np.int64) - int(t_ns[0])) / NS
    w = np.asarray(wz, dtype=np.float64)
    return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])


def heading_from_yaw(yaw) -> np.ndarray:
    """A heading stream in (-pi, pi] made continuous."""
    return np.unwrap(np.asarray(yaw, dtype=np.float64))


class _Odometry:
    """s(t), non-decreasing, with the times it first reaches and last stays below a distance."""

    def __init__(self, t: np.ndarray, s: np.ndarray):
        self.t, self.s = t, np.maximum.accumulate(s)

    def at(self, t):
        return np.interp(t, self.t, self.s)

    def first_reaching(self, target: float) -> float | None:
        i = int(np.searchsorted(self.s, target - EPS, side="left"))
        if i >= len(self.s):
            return None
        if i == 0:
            return float(self.t[0])
        s0, s1 = self.s[i - 1], self.s[i]
        f = min(max((target - s0) / (s1 - s0), 0.0), 1.0) if s1 > s0 else 1.0
        return float(self.t[i - 1] + f * (self.t[i] - self.t[i - 1]))

    def last_below(self, target: float) -> float:
        j = int(np.searchsorted(self.s, target, side="right"))
        if j == 0:
            return float(self.t[0])
        if j >= len(self.s):
            return float(self.t[-1])
        s0, s1 = self.s[j - 1], self.s[j]
        f = (target - s0) / (s1 - s0) if s1 > s0 else 0.0
        return float(self.t[j - 1] + f * (self.t[j] - self.t[j - 1]))


def detections(det_t, det_on, odo: _Odometry, origin: int, debounce: float) -> list[int]:
    """Rule 1: the log times (ns) of the detector's debounced rising edges."""
    on = np.asarray(det_on, dtype=bool)
    t = np.asarray(det_t, dtype=np.int64)
    if len(on) < 2:
        return []
    rises = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    last_true = np.maximum.accumulate(np.where(on, np.arange(len(on)), -1))
    rel = (t - origin) / NS
    out = []
    for r in rises.tolist():
        if not (odo.t[0] <= rel[r] <= odo.t[-1]):
            continue
        before = int(last_true[r - 1])  # the detector's last true sample before this edge, -1: none
        if before < 0 or float(odo.at(rel[r]) - odo.at(rel[before])) >= debounce - EPS:
            out.append(int(t[r]))
    return out


def segment(odo_t, odo_s, head_t, head_psi, det_t, det_on, dx: float, debounce: float) -> list[Segment]:
    """The steps of a recording (module docstring), in time order."""
    if not (dx > 0 and math.isfinite(dx)) or not (debounce >= 0 and math.isfinite(debounce)):
        raise ValueError("dx must be > 0 and debounce >= 0")
    odo_t = np.asarray(odo_t, dtype=np.int64)
    if len(odo_t) == 0:
        return []
    origin = int(odo_t[0])
    odo = _Odometry((odo_t - origin) / NS, np.asarray(odo_s, dtype=np.float64))
    head_rel = (np.asarray(head_t, dtype=np.int64) - origin) / NS
    head_psi = np.asarray(head_psi, dtype=np.float64)

    def psi(t):
        return float(np.interp(t, head_rel, head_psi))

    # Rules 1, 2: the step ends, (time s, distance, detection ns or None).
    ends = []
    s_last = float(odo.s[0])

    def full_steps(until: float, strict: bool):
        nonlocal s_last
        while (until - s_last > dx + EPS) if strict else (until - s_last >= dx - EPS):
            s_last += dx
            ends.append((odo.first_reaching(s_last), s_last, None))

    for t_ns in detections(det_t, det_on, odo, origin, debounce):
        t = (t_ns - origin) / NS
        s_a = float(odo.at(t))
        full_steps(s_a, strict=True)
        ends.append((t, s_a, t_ns))
        s_last = s_a
    full_steps(float(odo.s[-1]), strict=False)

    # Rule 3, 4: where each step's heading is read (window in, window out), clipped to the neighbours.
    w = debounce / 2.0
    spans = []
    prev_out = float(odo.t[0])
    for k, (t, s, det) in enumerate(ends):
        if det is None:
            t_in = t_out = t
        else:
            t_in = min(max(odo.last_below(s - w), prev_out), t)
            after = odo.first_reaching(s + w)
            t_out = max(float(odo.t[-1]) if after is None else after, t)
            if k + 1 < len(ends):
                t_out = min(t_out, ends[k + 1][0])
        spans.append((t_in, t_out))
        prev_out = t_out

    out, s_prev, start, last_ns = [], float(odo.s[0]), float(odo.t[0]), None
    for (t, s, det), (t_in, t_out) in zip(ends, spans):
        bend = psi(t_in) - psi(start)
        turn = psi(t_out) - psi(t_in) if det is not None else None
        ns = det if det is not None else origin + int(round(t * NS))
        if last_ns is not None and ns <= last_ns:
            ns = last_ns + 1  # two ends at one instant (an odometry jump): keep the order
        out.append(Segment(ns, s - s_prev, bend, turn, det is not None))
        s_prev, start, last_ns = s, t_out, ns
    return out
