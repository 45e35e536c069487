"""``pipeloc score``: the paper's error rate over logs, for people and for CI."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import click

from ..errors import InputError
from ..scoring import BASELINE, DEFAULT_THRESHOLD, score_log, summarize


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
        raise click.UsageError("- (stdin) can be given once")
    return out


def score_many(logs, threshold: float, baseline: bool) -> dict:
    per_log = []
    for p in expand_logs(logs):
        src = sys.stdin.buffer if p == "-" else p
        if p != "-" and not Path(p).exists():
            raise InputError("no such file", p)
        per_log.append(score_log(src, threshold, baseline, name=p))
    return summarize(per_log, threshold)


def console():
    """stdout for tables: the terminal's width, or 120 columns in a pipe or a CI log."""
    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=120)


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def render_table(doc: dict):
    from rich.table import Table

    t = Table(title=f"error rate: share of steps with error > {doc['threshold_m']:g} m", title_justify="left")
    for col in ("filter", "logs", "mean", "95% CI of mean", "median", "quartiles", "RMSE (mean)", "median error (mean)"):
        t.add_column(col, justify="left" if col == "filter" else "right")
    for name, f in doc["filters"].items():
        lo, hi = f["error_rate_ci95"]
        t.add_row(
            name,
            str(f["logs"]),
            _pct(f["error_rate_mean"]),
            f"{_pct(lo)} .. {_pct(hi)}",
            _pct(f["error_rate_median"]),
            f"{_pct(f['error_rate_q1'])} .. {_pct(f['error_rate_q3'])}",
            f"{f['rmse_m_mean']:.1f} m",
            f"{f['median_m_mean']:.1f} m",
        )
    return t


def _short(path: str) -> str:
    """The last two parts of a path: enough to tell logs apart in a table."""
    parts = Path(path).parts
    return str(Path(*parts[-2:])) if len(parts) > 2 else path


def render_per_log(doc: dict):
    from rich.table import Table

    t = Table(title="per log", title_justify="left")
    for col in ("log", "filter", "steps", "error rate", "RMSE", "median", "max", "first > threshold"):
        t.add_column(col, justify="left" if col in ("log", "filter") else "right")
    for r in doc["per_log"]:
        for name, s in r["filters"].items():
            first = "-" if s["first_over_step"] is None else f"step {s['first_over_step']}"
            t.add_row(_short(r["path"]), name, str(s["steps"]), _pct(s["error_rate"]), f"{s['rmse_m']:.1f} m",
                      f"{s['median_m']:.1f} m", f"{s['max_m']:.1f} m", first)
    return t


@click.command("score")
@click.argument("logs", nargs=-1, required=True)
@click.option("--threshold", type=click.FloatRange(min=0), default=DEFAULT_THRESHOLD, show_default=True,
              help="Error threshold in metres.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document (docs/scoring.md).")
@click.option("--csv", "as_csv", is_flag=True, help="Print one CSV row per log and filter.")
@click.option("--baseline", is_flag=True, help="Also score dead reckoning (odometry and turns, no map).")
@click.option("--fail-above", type=click.FloatRange(0, 1), default=None, metavar="RATE",
              help="Exit with status 1 when a filter's mean error rate is above RATE (for CI gates).")
def score(logs, threshold, as_json, as_csv, baseline, fail_above):
    """Score the estimates of each LOG against its ground truth.

    \b
      pipeloc score run.est.mcap
      pipeloc score estimates/ --json
      pipeloc simulate --seed 1 -o - | pipeloc localize - -o - | pipeloc score - --fail-above 0.1
    """
    if as_json and as_csv:
        raise click.UsageError("--json and --csv exclude each other")
    doc = score_many(logs, threshold, baseline)
    if as_json:
        click.echo(json.dumps(doc, indent=2))
    elif as_csv:
        w = csv.writer(sys.stdout, lineterminator="\n")
        w.writerow(["path", "filter", "steps", "error_rate", "rmse_m", "median_m", "mean_m", "max_m", "first_over_step"])
        for r in doc["per_log"]:
            for name, s in r["filters"].items():
                w.writerow([r["path"], name, s["steps"], s["error_rate"], s["rmse_m"], s["median_m"], s["mean_m"], s["max_m"],
                            "" if s["first_over_step"] is None else s["first_over_step"]])
    else:
        con = console()
        if len(doc["per_log"]) <= 10:
            con.print(render_per_log(doc))
        con.print(render_table(doc))
    if fail_above is not None:
        bad = [n for n, f in doc["filters"].items() if n != BASELINE and f["error_rate_mean"] > fail_above]
        if bad:
            click.echo(f"error rate above {fail_above:g}: {', '.join(bad)}", err=True)
            sys.exit(1)


COMMANDS = [score]
