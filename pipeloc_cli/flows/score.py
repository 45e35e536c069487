"""Score: logs with estimates and truth in, the error rate of every filter out (docs/scoring.md)."""

from __future__ import annotations

import math
import sys
from array import array
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..logs.reader import open_log
from ..scoring import BASELINE, CONFIDENT, DEFAULT_THRESHOLD, DeadReckoning, score_errors, step_errors, summarize


class _Series:
    """One filter's offsets from the truth: 16 bytes a step, 24 with confidence (docs/scoring.md, "Memory").

    The exact median and the mean, RMSE and maximum as numpy computes them
    over the whole series need every error, so the series is kept, packed:
    the x and y offsets (estimate - truth, the same subtraction step_errors
    does) and, only if the filter skips a step, the step numbers.
    """

    def __init__(self):
        self.dx, self.dy = array("d"), array("d")
        self.first = None  # the first step; the others follow it one by one unless ``step`` is kept
        self.step: array | None = None
        self.conf: array | None = None  # kept from the first step that carries a confidence

    def add(self, t: int, x: float, y: float, truth: dict, confidence=None) -> None:
        n = len(self.dx)
        if confidence is not None and self.conf is None:
            self.conf = array("d", [math.nan]) * n
        if self.conf is not None:
            self.conf.append(math.nan if confidence is None else float(confidence))
        if self.first is None:
            self.first = t
        elif self.step is None and t != self.first + n:
            self.step = array("q", range(self.first, self.first + n))
        if self.step is not None:
            self.step.append(t)
        self.dx.append(float(x) - float(truth["gx"]))
        self.dy.append(float(y) - float(truth["gy"]))

    def score(self, threshold: float):
        """(LogScore, errors, confidences or None); the offsets' memory is released as it goes."""
        dx, dy = np.frombuffer(self.dx), np.frombuffer(self.dy)
        errors = step_errors(dx, dy, 0.0, 0.0)  # hypot(est - truth): what step_errors computes from positions
        del dx, dy
        self.dx = self.dy = None
        n = len(errors)
        steps = np.frombuffer(self.step, dtype=np.int64) if self.step is not None else np.arange(self.first, self.first + n)
        conf = np.frombuffer(self.conf) if self.conf is not None else None
        return score_errors(errors, steps, threshold), errors, conf


def score_log(source, threshold: float = DEFAULT_THRESHOLD, baseline: bool = False, name: str | None = None) -> dict:
    """Score every filter of one log: {"path", "steps", "filters": {name: LogScore}}."""
    reader = open_log(source, name)
    where = reader.path or "-"
    series: dict[str, _Series] = {}
    dr = None
    if baseline:
        sp = reader.start_pose(needed_by="--baseline")
        dr = DeadReckoning(*reader.believed_map.pose_at(sp.is_node, sp.index, sp.x, sp.d))
    n = 0
    for st in reader.steps():
        t = st.truth
        if t is None:
            raise InputError(f"step {st.step} has no ground truth (/pipeloc/truth): cannot score", where)
        for f, e in st.estimates.items():
            s = series.get(f)
            if s is None:
                s = series[f] = _Series()
            s.add(st.step, e["gx"], e["gy"], t, e.get("confidence"))
        if dr is not None:
            m = st.measurement
            x, y = dr.step(float(m["dx"]), float(m.get("bend", 0.0)), m.get("turn"))
            series.setdefault(BASELINE, _Series()).add(st.step, x, y, t)
        n += 1
    if n == 0:
        raise InputError("log has no steps", where)
    if not any(f != BASELINE for f in series):
        raise InputError("log has no estimates: run pipeloc localize on it first", where)
    scored = {f: s.score(threshold) for f, s in series.items()}
    return {
        "path": where,
        "steps": n,
        "filters": {f: r[0] for f, r in scored.items()},
        "series": {f: (r[2], r[1]) for f, r in scored.items() if r[2] is not None and np.isfinite(r[2]).any()},
    }


def expand_logs(logs) -> list[str]:
    """LOG arguments: files, - for stdin, or directories (their *.mcap, sorted)."""
    out = []
    for p in logs:
        if p != "-" and Path(p).is_dir():
            found = sorted(str(q) for q in Path(p).glob("*.mcap"))
            if not found:
                raise InputError("directory holds no .mcap logs", p)
            out.extend(found)
        else:
            out.append(p)
    if out.count("-") > 1:
        raise InputError("- (stdin) can be given once")
    return out


def score_logs(logs, threshold: float = DEFAULT_THRESHOLD, baseline: bool = False, level: float = CONFIDENT) -> dict:
    """The score document (scoring.summarize) of LOG arguments: files, directories or -."""
    per_log = []
    for p in expand_logs(logs):
        if p != "-" and not Path(p).exists():
            raise InputError("no such file", p)
        per_log.append(score_log(sys.stdin.buffer if p == "-" else p, threshold, baseline, name=p))
    return summarize(per_log, threshold, level)
