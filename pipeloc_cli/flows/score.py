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
    """One filter's positions, confidences and the truth at the same steps, as packed arrays (8 bytes a number)."""

    def __init__(self):
        self.step, self.x, self.y, self.tx, self.ty = array("q"), array("d"), array("d"), array("d"), array("d")
        self.conf = array("d")

    def add(self, t: int, x: float, y: float, truth: dict, confidence=None) -> None:
        self.step.append(t)
        self.x.append(x)
        self.y.append(y)
        self.tx.append(truth["gx"])
        self.ty.append(truth["gy"])
        self.conf.append(math.nan if confidence is None else float(confidence))

    def errors(self) -> np.ndarray:
        return step_errors(np.frombuffer(self.x), np.frombuffer(self.y), np.frombuffer(self.tx), np.frombuffer(self.ty))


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
    errors = {f: s.errors() for f, s in series.items()}
    return {
        "path": where,
        "steps": n,
        "filters": {f: score_errors(errors[f], np.frombuffer(s.step, dtype=np.int64), threshold) for f, s in series.items()},
        "series": {f: (np.frombuffer(s.conf), errors[f]) for f, s in series.items() if np.isfinite(np.frombuffer(s.conf)).any()},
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
