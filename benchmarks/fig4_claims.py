"""The figures docs/results.md quotes for the paper's five claims, from a Fig. 4 sweep directory.

For every condition and particle count: each filter's median and mean error
rate over the trajectories, and the paired comparison of the two filters on
the same trajectories (on how many the hybrid filter's error rate is below,
equal to, above the continuous filter's). Also each filter's gain in mean
error rate from 100 to 200 and from 200 to 400 particles (claim 5).

    pipeloc sweep scenarios/fig4.yaml -o fig4-new/
    python benchmarks/fig4_claims.py fig4-new/                # a table per panel
    python benchmarks/fig4_claims.py fig4-new/ --json out.json

A second directory (``--same-as OTHER``) is compared row by row: the runs
both hold, and how many have the same error rate, RMSE and median error
(the check that a change made for speed kept the results).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeloc_cli.flows.sweep.results import read_results  # noqa: E402


def cells(rows):
    out = {}
    for r in rows:
        out.setdefault((r["panel"], r["condition"]), {}).setdefault((r["filter"], int(r["particles"])), {})[
            int(r["trajectory"])] = float(r["error_rate"])
    return out


def summarize(rows) -> list[dict]:
    table = []
    for (panel, cond), runs in cells(rows).items():
        counts = sorted({m for _, m in runs})
        entry = {"panel": panel, "condition": cond, "by": {}}
        for (f, m), traj in sorted(runs.items()):
            v = np.array([traj[j] for j in sorted(traj)])
            entry["by"][f"{f} {m}"] = {"n": len(v), "median": float(np.median(v)), "mean": float(v.mean())}
        for m in counts:
            h, c = runs.get(("hybrid", m)), runs.get(("continuous", m))
            if h and c:
                common = sorted(set(h) & set(c))
                a, b = np.array([h[j] for j in common]), np.array([c[j] for j in common])
                entry["by"][f"paired {m}"] = {"n": len(common), "hybrid_lower": int((a < b).sum()),
                                              "equal": int((a == b).sum()), "hybrid_higher": int((a > b).sum())}
        table.append(entry)
    return table


def same_rows(a_rows, b_rows) -> dict:
    key = lambda r: (r["panel"], r["condition"], r["filter"], int(r["particles"]), int(r["trajectory"]))  # noqa: E731
    a = {key(r): r for r in a_rows}
    b = {key(r): r for r in b_rows}
    common = sorted(set(a) & set(b))
    res = {"common_runs": len(common)}
    for col in ("error_rate", "rmse_m", "median_m"):
        res[f"same_{col}"] = sum(float(a[k][col]) == float(b[k][col]) for k in common)
    by_filter = {}
    for k in common:
        d = by_filter.setdefault(k[2], [0, 0])
        d[0] += 1
        d[1] += float(a[k]["error_rate"]) == float(b[k]["error_rate"])
    res["same_error_rate_by_filter"] = {f: f"{s} of {n}" for f, (n, s) in by_filter.items()}
    diff = [abs(float(a[k]["error_rate"]) - float(b[k]["error_rate"])) for k in common]
    res["largest_error_rate_difference"] = max(diff) if diff else 0.0
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep_dir")
    ap.add_argument("--same-as", help="another sweep directory of the same sweep file: compare the runs")
    ap.add_argument("--json", help="write the figures here too")
    a = ap.parse_args(argv)
    rows = read_results(Path(a.sweep_dir))
    table = summarize(rows)
    for e in table:
        print(f"{e['panel']} | {e['condition']}")
        for k, v in e["by"].items():
            if k.startswith("paired"):
                print(f"    {k:16s} n={v['n']:3d}  hybrid lower on {v['hybrid_lower']}, equal {v['equal']}, "
                      f"higher {v['hybrid_higher']}")
            else:
                print(f"    {k:16s} n={v['n']:3d}  median {100 * v['median']:5.1f} %  mean {100 * v['mean']:5.1f} %")
    doc = {"sweep": a.sweep_dir, "cells": table}
    if a.same_as:
        doc["same_as"] = {"other": a.same_as, **same_rows(rows, read_results(Path(a.same_as)))}
        print(json.dumps(doc["same_as"], indent=2))
    if a.json:
        Path(a.json).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
