"""The paper's metric: error per step and error rate over a threshold (section V; docs/decisions.md D8).

The error of a step is the Euclidean distance between the estimated global
position, read in the map the filter was given (the believed map), and the
true global position in the true map (:func:`step_errors`). The error rate
of a log is the share of its steps whose error is strictly greater than the
threshold (25 m). Arrays in, numbers out: reading logs is the flows' job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_THRESHOLD = 25.0
BASELINE = "dead-reckoning"


@dataclass(frozen=True)
class LogScore:
    """One filter on one log."""

    steps: int
    error_rate: float
    rmse_m: float
    median_m: float
    mean_m: float
    max_m: float
    first_over_step: int | None  # first step whose error exceeds the threshold

    def to_dict(self) -> dict:
        return {
            "steps": self.steps,
            "error_rate": self.error_rate,
            "rmse_m": self.rmse_m,
            "median_m": self.median_m,
            "mean_m": self.mean_m,
            "max_m": self.max_m,
            "first_over_step": self.first_over_step,
        }


def step_errors(est_x, est_y, true_x, true_y) -> np.ndarray:
    """Error of each step (D8): Euclidean distance between estimated and true global positions."""
    return np.hypot(np.asarray(est_x, dtype=np.float64) - true_x, np.asarray(est_y, dtype=np.float64) - true_y)


def score_errors(errors: np.ndarray, steps: np.ndarray, threshold: float) -> LogScore:
    """Summaries of one error series; ``steps`` holds the step numbers of the errors."""
    e = np.asarray(errors, dtype=np.float64)
    if len(e) == 0:
        raise ValueError("no steps to score")
    over = e > threshold
    first = int(steps[int(np.argmax(over))]) if over.any() else None
    return LogScore(
        steps=len(e),
        error_rate=float(over.mean()),
        rmse_m=float(np.sqrt(np.mean(np.square(e)))),
        median_m=float(np.median(e)),
        mean_m=float(e.mean()),
        max_m=float(e.max()),
        first_over_step=first,
    )


class DeadReckoning:
    """Odometry and gyro integrated from the start pose, no map: the baseline for scale.

    The same integration as the continuous filter's eq. 14 without noise:
    move ``dx cos(bend / 2)`` along the heading at mid-bend (the chord of a
    bend taken half-way through the step), then turn by bend + turn.
    """

    def __init__(self, x: float, y: float, theta: float):
        self.x, self.y, self.theta = x, y, theta

    def step(self, dx: float, bend: float, turn: float | None) -> tuple[float, float]:
        h = self.theta + 0.5 * bend
        chord = dx * math.cos(0.5 * bend)
        self.x += chord * math.cos(h)
        self.y += chord * math.sin(h)
        self.theta += bend + (turn or 0.0)
        return self.x, self.y


def bootstrap_ci(values: np.ndarray, level: float = 0.95, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (deterministic: fixed seed)."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 1:
        return float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(axis=1)
    a = (1 - level) / 2
    lo, hi = np.quantile(means, [a, 1 - a])
    return float(lo), float(hi)


def summarize(per_log: list[dict], threshold: float) -> dict:
    """The JSON document of ``pipeloc score --json`` (documented in docs/scoring.md)."""
    names: list[str] = []
    for r in per_log:
        for f in r["filters"]:
            if f not in names:
                names.append(f)
    filters = {}
    for f in names:
        rates = np.array([r["filters"][f].error_rate for r in per_log if f in r["filters"]])
        q1, med, q3 = np.quantile(rates, [0.25, 0.5, 0.75])
        lo, hi = bootstrap_ci(rates)
        filters[f] = {
            "logs": int(len(rates)),
            "error_rate_mean": float(rates.mean()),
            "error_rate_median": float(med),
            "error_rate_q1": float(q1),
            "error_rate_q3": float(q3),
            "error_rate_ci95": [lo, hi],
            "rmse_m_mean": float(np.mean([r["filters"][f].rmse_m for r in per_log if f in r["filters"]])),
            "median_m_mean": float(np.mean([r["filters"][f].median_m for r in per_log if f in r["filters"]])),
        }
    return {
        "threshold_m": float(threshold),
        "filters": filters,
        "per_log": [
            {"path": r["path"], "steps": r["steps"], "filters": {f: s.to_dict() for f, s in r["filters"].items()}}
            for r in per_log
        ],
    }
