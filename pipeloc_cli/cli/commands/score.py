"""``pipeloc score``: the paper's error rate over logs, for people and for CI."""

from __future__ import annotations

import csv
import json
import sys

import click

from ...flows.score import score_logs
from ...scoring import BASELINE, CONFIDENT, DEFAULT_THRESHOLD
from .. import options
from ..render import calibration_table, console, per_log_table, score_table


@click.command("score")
@click.argument("logs", nargs=-1, required=True)
@click.option("--threshold", type=options.Real(lo=0.0), default=DEFAULT_THRESHOLD, show_default=True,
              help="Error threshold in metres.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document (docs/scoring.md).")
@click.option("--csv", "as_csv", is_flag=True, help="Print one CSV row per log and filter.")
@click.option("--baseline", is_flag=True, help="Also score dead reckoning (odometry and turns, no map).")
@click.option("--fail-above", type=options.Real(0.0, 1.0), default=None, metavar="RATE",
              help="Exit with status 1 when a filter's mean error rate is above RATE (for CI gates).")
@click.option("--confident", "level", type=options.Real(0.0, 1.0), default=CONFIDENT, show_default=True, metavar="LEVEL",
              help="Confidence at which an estimate is trusted: the calibration's confident and flagged steps.")
def score(logs, threshold, as_json, as_csv, baseline, fail_above, level):
    """Score the estimates of each LOG against its ground truth.

    \b
      pipeloc score run.est.mcap
      pipeloc score estimates/ --json
      pipeloc simulate --seed 1 -o - | pipeloc localize - -o - | pipeloc score - --fail-above 0.1
    """
    if as_json and as_csv:
        raise click.UsageError("--json and --csv exclude each other")
    doc = score_logs(logs, threshold, baseline, level)
    if as_json:
        click.echo(json.dumps(doc, indent=2))
    elif as_csv:
        w = csv.writer(sys.stdout, lineterminator="\n")
        cal_cols = ("brier", "auroc", "confident_steps", "flagged_steps", "error_rate_confident")
        w.writerow(["path", "filter", "steps", "error_rate", "rmse_m", "median_m", "mean_m", "max_m", "first_over_step",
                    *cal_cols])
        for r in doc["per_log"]:
            for name, s in r["filters"].items():
                cal = s.get("calibration") or {}
                w.writerow([r["path"], name, s["steps"], s["error_rate"], s["rmse_m"], s["median_m"], s["mean_m"], s["max_m"],
                            "" if s["first_over_step"] is None else s["first_over_step"],
                            *("" if cal.get(k) is None else cal[k] for k in cal_cols)])
    else:
        con = console()
        if len(doc["per_log"]) <= 10:
            con.print(per_log_table(doc))
        con.print(score_table(doc))
        if any("calibration" in f for f in doc["filters"].values()):
            con.print(calibration_table(doc))
    if fail_above is not None:
        bad = [n for n, f in doc["filters"].items() if n != BASELINE and f["error_rate_mean"] > fail_above]
        if bad:
            click.echo(f"error rate above {fail_above:g}: {', '.join(bad)}", err=True)
            sys.exit(1)


COMMANDS = [score]
