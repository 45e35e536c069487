"""What a sweep's rows say: the median and mean error rate per cell, and a sweep directory read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from ...errors import InputError
from .results import RESULTS, SWEEP_COPY, read_results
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
    """(resolved sweep of DIR/sweep.yaml, rows of DIR/results.csv): what plots need."""
    d = Path(sweep_dir)
    p = d / SWEEP_COPY
    try:
        resolved = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"not a sweep directory: no {SWEEP_COPY} (run pipeloc sweep -o DIR first)", d) from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        raise InputError("cannot read the sweep copy", p) from None
    if not isinstance(resolved, dict) or resolved.get("format") != FORMAT:
        raise InputError("is not a pipeloc sweep copy", p)
    if not (d / RESULTS).exists():
        return resolved, []
    return resolved, read_results(d)
