"""What a sweep's rows say: the median and mean error rate per cell, and a sweep directory read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import InputError
from .results import RESULTS, SWEEP_COPY, read_results, read_sweep_copy
from .spec import FORMAT, Sweep

def median_table(sweep: Sweep, rows: list[dict]) -> list[dict]:
    """Median error rate per (panel, condition, filter, particles), in the sweep's order.

    Each entry: panel, condition, filter, particles, n (trajectories), median, mean.
    """
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["panel"], r["condition"], r["filter"], r["particles"]), []).append(r["error_rate"])
    out = []
    for pname, conds in sweep.panels:
        for c in conds:
            for f in sweep.filters:
                for m in sweep.particles:
                    v = groups.get((pname, c.label, f, m))
                    if not v:
                        continue
                    a = np.asarray(v)
                    out.append(
                        {
                            "panel": pname,
                            "condition": c.label,
                            "filter": f,
                            "particles": m,
                            "n": len(a),
                            "median": float(np.median(a)),
                            "mean": float(a.mean()),
                        }
                    )
    return out


def load_sweep_dir(sweep_dir) -> tuple[dict, list[dict]]:
    """(resolved sweep of DIR/sweep.yaml, rows of DIR/results.csv): what plots need.

    A copy or a table that is not one of ours is an InputError naming the file.
    """
    d = Path(sweep_dir)
    p = d / SWEEP_COPY
    if not p.exists():
        raise InputError(f"not a sweep directory: no {SWEEP_COPY} (run pipeloc sweep -o DIR first)", d)
    resolved = read_sweep_copy(p)
    if resolved.get("format") != FORMAT or _shape_error(resolved):
        raise InputError(f"is not a pipeloc sweep copy{_shape_error(resolved) or ''}", p)
    if not (d / RESULTS).exists():
        return resolved, []
    return resolved, read_results(d)


def _shape_error(doc: dict) -> str | None:
    """What a plot needs of the copy and it lacks (" (panels[1].conditions: ...)"), or None."""
    def texts(v):
        return isinstance(v, list) and all(isinstance(x, str) for x in v)

    if not texts(doc.get("filters")):
        return " (filters: not a list of names)"
    parts = doc.get("particles")
    if not (isinstance(parts, list) and all(isinstance(m, int) and not isinstance(m, bool) for m in parts)):
        return " (particles: not a list of counts)"
    if not isinstance(doc.get("steps"), int) or not isinstance(doc.get("scenario", {}), dict):
        return " (steps or scenario)"
    thr = doc.get("threshold_m", 25)
    if isinstance(thr, bool) or not isinstance(thr, (int, float)):
        return " (threshold_m: not a number)"
    panels = doc.get("panels")
    if not isinstance(panels, list):
        return " (panels: not a list)"
    for i, pan in enumerate(panels):
        if not (isinstance(pan, dict) and isinstance(pan.get("name"), str) and isinstance(pan.get("conditions"), list)):
            return f" (panels[{i}])"
        for k, c in enumerate(pan["conditions"]):
            if not (isinstance(c, dict) and isinstance(c.get("label"), str) and isinstance(c.get("set"), dict)):
                return f" (panels[{i}].conditions[{k}])"
    return None
