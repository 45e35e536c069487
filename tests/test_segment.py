"""Cutting raw streams into steps (logs/segment.py) on hand-made streams with known answers, and its invariants.

Each stream is built from a robot's motion written down by hand: the
odometry's distance and the heading as piecewise-linear functions of time,
the detector as the intervals it reads true. The rules of docs/ros2.md
("How steps are made") then fix every step exactly: where it ends, its dx,
its bend and its turn.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.logs.segment import EPS, heading_from_rates, odometry_distance, segment

NS = 1_000_000_000
T0 = 1_700_000_000 * NS


class Motion:
    """A robot's motion as knots: (time s, odometry m, heading rad), linear in between; detector on-intervals."""

    def __init__(self):
        self.t, self.s, self.h = [0.0], [0.0], [0.0]
        self.on = []

    def drive(self, metres, seconds, turn=0.0):
        self.t.append(self.t[-1] + seconds)
        self.s.append(self.s[-1] + metres)
        self.h.append(self.h[-1] + turn)
        return self

    def detect(self, start, end):
        self.on.append((start, end))
        return self

    def streams(self, odo_hz=20.0, head_hz=100.0, det_hz=10.0):
        def grid(hz):
            n = int(self.t[-1] * hz) + 1
            ns = np.arange(n, dtype=np.int64) * round(NS / hz)
            return ns / NS, ns + T0

        ot, odo_t = grid(odo_hz)
        ht, head_t = grid(head_hz)
        dt, det_t = grid(det_hz)
        on = np.zeros(len(dt), bool)
        for a, b in self.on:
            on |= (dt >= a - 1e-9) & (dt <= b + 1e-9)
        return (odo_t, np.interp(ot, self.t, self.s), head_t, np.interp(ht, self.t, self.h), det_t, on)

    def heading_at_distance(self, s):
        """The heading where the odometry first reads s (the motion's own function)."""
        return float(np.interp(s, self.s, self.h))


def cut(m: Motion, dx=5.0, debounce=1.0, **rates):
    return segment(*m.streams(**rates), dx=dx, debounce=debounce)


def test_a_stop_at_a_node():
    """Drive 7.3 m, stop, turn a quarter left in place while the detector reads true, drive on."""
    m = Motion().drive(7.3, 7.3).drive(0, 1).drive(0, 3, turn=math.pi / 2).drive(0, 1).drive(9.0, 9.0)
    m.detect(7.3 + 0.2, 7.3 + 4.8)
    steps = cut(m)
    assert [s.z_node for s in steps] == [False, True, False]
    assert [s.dx for s in steps] == pytest.approx([5.0, 2.3, 5.0], abs=EPS)
    node = steps[1]
    assert node.turn == pytest.approx(math.pi / 2, abs=1e-9)
    assert node.bend == pytest.approx(0.0, abs=1e-9) and steps[2].bend == pytest.approx(0.0, abs=1e-9)
    # The step ends when the detector first reads true: its first sample at or after 7.5 s.
    assert node.time_ns == T0 + int(7.5 * NS)
    assert steps[0].turn is None and steps[2].turn is None


def test_a_bump_of_the_detector_is_one_detection():
    """The detector flickers (true, false, true) as the robot rolls slowly over a manhole: one node."""
    m = Motion().drive(3.0, 3.0).drive(0.6, 6.0).drive(6.0, 6.0)
    m.detect(3.2, 3.5).detect(3.9, 4.4).detect(5.0, 5.6)  # within 0.25 m of odometry of each other
    steps = cut(m, debounce=1.0)
    assert [s.z_node for s in steps] == [True, False]
    assert steps[0].dx == pytest.approx(3.02, abs=1e-6)  # first true sample at 3.2 s, 0.2 s into the 0.1 m/s roll
    # The detector reads false over 0.04 m before its second edge and 0.06 m before its third.
    assert sum(s.z_node for s in cut(m, debounce=0.05)) == 2
    assert sum(s.z_node for s in cut(m, debounce=0.03)) == 3


def test_a_curve_without_a_node():
    """12 m of a curved pipe, heading changing 0.05 rad per metre, no detection: two steps, the curve in bend."""
    m = Motion().drive(12.0, 12.0, turn=0.6)
    steps = cut(m)
    assert [s.z_node for s in steps] == [False, False]
    assert [s.bend for s in steps] == pytest.approx([0.25, 0.25], abs=1e-9)
    assert all(s.turn is None for s in steps)


def test_a_missed_detection():
    """The robot turns through a junction (1.2 rad over 0.4 m) but the detector misses it: the turn is in bend."""
    m = Motion().drive(6.8, 6.8).drive(0.4, 0.4, turn=1.2).drive(5.0, 5.0)
    steps = cut(m)
    assert [s.z_node for s in steps] == [False, False]
    assert [s.dx for s in steps] == pytest.approx([5.0, 5.0], abs=EPS)
    assert steps[1].bend == pytest.approx(1.2, abs=1e-9) and steps[0].bend == pytest.approx(0.0, abs=1e-9)
    assert all(s.turn is None for s in steps)


def test_a_turn_while_rolling_through_the_junction_and_a_late_detector():
    """No stop: the robot turns over the 0.4 m around the node and the detector fires 0.2 m late; the turn
    window (half the debounce each side) still holds the whole turn."""
    m = Motion().drive(2.8, 2.8).drive(0.4, 0.4, turn=-0.9).drive(7.0, 7.0)
    m.detect(3.2, 3.5)  # the turn is over 2.8 .. 3.2 m, the window 2.7 .. 3.7 m
    steps = cut(m, debounce=1.0)
    assert [s.z_node for s in steps] == [True, False]
    assert steps[0].turn == pytest.approx(-0.9, abs=1e-9)
    assert steps[0].bend == pytest.approx(0.0, abs=1e-9) and steps[1].bend == pytest.approx(0.0, abs=1e-9)
    assert steps[0].dx == pytest.approx(3.2, abs=1e-6)
    # With no window (debounce 0) the turn falls before the detection, into the arriving step's bend.
    short = cut(m, debounce=0.0)
    assert short[0].bend == pytest.approx(-0.9, abs=1e-9) and short[0].turn == pytest.approx(0.0, abs=1e-9)


def test_a_false_positive_at_the_end_of_a_full_step_ends_that_step():
    """The robot stops exactly dx after the last step and the detector fires: one node step of dx (D6)."""
    m = Motion().drive(5.0, 5.0).drive(0.0, 2.0).drive(5.0, 5.0).detect(5.2, 6.8)
    steps = cut(m)
    assert [(round(s.dx, 6), s.z_node) for s in steps] == [(5.0, True), (5.0, False)]
    assert steps[0].turn == pytest.approx(0.0, abs=1e-12)


def test_a_detector_true_from_the_start_and_the_tail_are_no_steps():
    m = Motion().drive(2.0, 2.0).drive(8.0, 8.0).detect(0.0, 1.0)  # true at its first sample: the start node
    steps = cut(m)
    assert [(round(s.dx, 6), s.z_node) for s in steps] == [(5.0, False), (5.0, False)]
    assert cut(Motion().drive(4.0, 4.0)) == []  # less than one step, no detection


def test_the_gyro_integrated_is_the_heading():
    """Mean yaw rates over each sample period, integrated by the trapezoid rule, give back the heading they
    came from but for half a sample of the rates at the two ends (zero for a robot at rest there)."""
    dt = 0.01
    t = T0 + np.arange(0, 500, dtype=np.int64) * 10_000_000
    psi = np.cumsum(np.r_[0.0, np.sin(np.arange(499) / 30.0) * 0.01])
    rates = np.diff(psi, prepend=psi[0]) / dt
    got = heading_from_rates(t, rates)
    ends = (abs(rates[0]) + abs(rates[-1])) * dt / 2
    assert got[-1] == pytest.approx(psi[-1] - psi[0], abs=ends + 1e-12)
    still = np.r_[rates, np.zeros(5)]  # at rest after the last turn: exact
    t_still = T0 + np.arange(len(still), dtype=np.int64) * 10_000_000
    assert heading_from_rates(t_still, still)[-1] == pytest.approx(psi[-1] - psi[0], abs=1e-12)
    assert odometry_distance([[0, 0, 0], [3, 4, 0], [3, 4, 12]])[-1] == pytest.approx(17.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 9.0), st.floats(0.2, 5.0), st.floats(-1.0, 1.0), st.booleans()),
                min_size=1, max_size=12),
       st.floats(1.0, 7.0), st.floats(0.0, 2.0))
def test_invariants(legs, dx, debounce):
    """Whatever the motion: times increase, link steps are dx long, node steps end at rising edges, and the
    heading is neither lost nor counted twice (bends and turns add up to the heading change)."""
    m = Motion()
    for metres, seconds, turn, stop in legs:
        m.drive(metres, seconds, turn=turn)
        if stop:  # stop at a node and say so
            t = m.t[-1]
            m.drive(0.0, 1.5)
            m.detect(t + 0.3, t + 1.2)
    streams = m.streams()
    steps = segment(*streams, dx=dx, debounce=debounce)
    times = [s.time_ns for s in steps]
    assert times == sorted(set(times))
    det_t, det_on = streams[4], streams[5]
    rises = set(det_t[1:][det_on[1:] & ~det_on[:-1]].tolist())
    for s in steps:
        assert s.dx <= dx + EPS
        if s.z_node:
            assert s.time_ns in rises and s.turn is not None
        else:
            assert s.dx == pytest.approx(dx, abs=1e-6) and s.turn is None
    assert sum(s.dx for s in steps) <= m.s[-1] + 1e-6
    if steps and not steps[-1].z_node:
        # Telescoping: the bends and turns add up to the heading change from the start to the last step's end.
        head_t, head_psi = streams[2], streams[3]
        at_end = float(np.interp((steps[-1].time_ns - T0) / NS, (head_t - T0) / NS, head_psi))
        heading = sum(s.bend for s in steps) + sum(s.turn for s in steps if s.z_node)
        rate = max(abs(b - a) / (u - t) for a, b, t, u in zip(m.h, m.h[1:], m.t, m.t[1:]))
        assert heading == pytest.approx(at_end - head_psi[0], abs=1e-9 + rate * 1e-9)  # step times are whole ns
