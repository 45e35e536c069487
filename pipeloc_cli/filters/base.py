"""What every filter shares: the estimate record and the step interface.

A filter sees a map, its parameters, a random generator and one step of
measurements at a time; it never reads logs, ground truth or the simulator,
so it runs the same on a log, on a live robot or inside a sweep.

Each step's measurements (see docs/log-format.md):

- ``dx``: odometry distance of the step (m), eq. 3 / 18 / 14;
- ``bend``: gyro heading change while moving along the pipe (rad), decision 9;
- ``turn``: gyro heading change of the turn at a detected node (rad), eq. 5,
  or None when no turn was measured (z = L, or a missed node);
- ``z_node``: the binary detection, True for z = N, False for z = L.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StartPose:
    """A hybrid pose in the filter's map: element kind, index, distance, direction (eq. 1)."""

    is_node: bool
    index: int
    x: float
    d: int


@dataclass(frozen=True)
class Estimate:
    """One step's estimate: hybrid pose (eq. 1), global pose (eq. 2), spread (m).

    ``spread`` is how concentrated the particles are around the estimate: the
    weighted median distance of the particles to it, in metres. Small when
    the filter is confident; used later for error detection.
    """

    is_node: bool
    index: int
    x: float
    d: int
    gx: float
    gy: float
    theta: float
    spread: float

    def to_message(self, step: int) -> dict:
        return {
            "step": step,
            "element": "node" if self.is_node else "link",
            "index": int(self.index),
            "x": float(self.x),
            "d": int(self.d),
            "gx": float(self.gx),
            "gy": float(self.gy),
            "theta": float(self.theta),
            "spread": float(self.spread),
        }
