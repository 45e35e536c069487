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


# ------------------------------------------------------------------ calibration
CONFIDENT = 0.9  # the confidence an operator trusts an estimate at, by default
BINS = 10  # reliability table: bins of confidence of width 1 / BINS


def auroc(score: np.ndarray, positive: np.ndarray) -> float | None:
    """Area under the ROC curve of ``score`` as a detector of ``positive`` (Mann-Whitney, ties count half).

    None when one class is empty (undefined).
    """
    score = np.asarray(score, dtype=np.float64)
    positive = np.asarray(positive, dtype=bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(score, kind="mergesort")
    s = score[order]
    ranks = np.empty(len(s))
    # average ranks of tied scores (1-based)
    first = np.flatnonzero(np.concatenate([[True], s[1:] != s[:-1]]))
    ends = np.append(first[1:], len(s))
    avg = (first + ends + 1) / 2.0
    ranks[order] = np.repeat(avg, ends - first)
    u = ranks[positive].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def calibration(confidence: np.ndarray, error: np.ndarray, threshold: float, level: float = CONFIDENT) -> dict | None:
    """How well ``confidence`` (the belief's P(error <= threshold)) predicts the truth, over steps that have one.

    brier: mean (confidence - [error <= threshold])^2; auroc: of 1 - confidence as a detector of error over the
    threshold; reliability: per bin of confidence, its steps, mean confidence and observed share within;
    confident_steps / flagged_steps: steps at or above ``level`` and below it; error_rate_confident: the error
    rate over the confident steps only (what an operator who trusts only those sees).
    """
    c = np.asarray(confidence, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    have = np.isfinite(c)
    c, e = c[have], e[have]
    if len(c) == 0:
        return None
    within = e <= threshold
    b = np.minimum((c * BINS).astype(np.int64), BINS - 1)
    table = []
    for k in range(BINS):
        sel = b == k
        n = int(sel.sum())
        table.append({"lo": k / BINS, "hi": (k + 1) / BINS, "steps": n,
                      "confidence_mean": float(c[sel].mean()) if n else None,
                      "within_share": float(within[sel].mean()) if n else None})
    confident = c >= level
    return {
        "steps": int(len(c)),
        "brier": float(np.mean(np.square(c - within))),
        "auroc": auroc(1.0 - c, ~within),
        "reliability": table,
        "level": float(level),
        "confident_steps": int(confident.sum()),
        "flagged_steps": int((~confident).sum()),
        "error_rate_confident": float(np.mean(~within[confident])) if confident.any() else None,
    }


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


def summarize(per_log: list[dict], threshold: float, level: float = CONFIDENT) -> dict:
    """The JSON document of ``pipeloc score --json`` (documented in docs/scoring.md).

    A per-log entry may carry ``series`` {filter: (confidence, error)}: each filter's calibration is then
    computed over the steps of every log together, and per log.
    """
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
        pairs = [r["series"][f] for r in per_log if f in r.get("series", {})]
        if pairs:
            filters[f]["calibration"] = calibration(np.concatenate([p[0] for p in pairs]),
                                                    np.concatenate([p[1] for p in pairs]), threshold, level)

    def log_entry(r):
        out = {}
        for f, sc in r["filters"].items():
            out[f] = sc.to_dict()
            ser = r.get("series", {}).get(f)
            if ser is not None:
                cal = calibration(ser[0], ser[1], threshold, level)
                out[f]["calibration"] = None if cal is None else {k: v for k, v in cal.items() if k != "reliability"}
        return {"path": r["path"], "steps": r["steps"], "filters": out}

    return {"threshold_m": float(threshold), "confident_level": float(level), "filters": filters,
            "per_log": [log_entry(r) for r in per_log]}
