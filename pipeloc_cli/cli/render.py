"""Every table pipeloc prints, in one place (rich tables; the commands print them).

A table is built from the plain data a flow returned (an import report, a
map or log summary, a score document, a sweep's rows), never from the files.
Tables go to stdout at the terminal's width, or 120 columns in a pipe or a
CI log; ``wide_console`` never wraps (a sweep's table in a file).
"""

from __future__ import annotations

import sys
from pathlib import Path

from rich.table import Table

from ..network.lengths import agreement_text


def console():
    """stdout for tables: the terminal's width, or 120 columns in a pipe or a CI log."""
    from rich.console import Console

    return Console(highlight=False) if sys.stdout.isatty() else Console(width=120, highlight=False)


def wide_console():
    """stdout at the terminal's width, or as wide as the content in a file or a pipe (never wrapped)."""
    from rich.console import Console

    out = Console(highlight=False)
    return out if out.is_terminal else Console(width=1000, highlight=False)


def stderr_console():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def duration(s: float) -> str:
    h, rest = divmod(int(round(s)), 3600)
    return f"{h} h {rest // 60:02d} min" if h else f"{rest // 60} min {rest % 60:02d} s" if rest >= 60 else f"{s:.1f} s"


def utc(ns: int) -> str:
    import datetime

    return datetime.datetime.fromtimestamp(ns / 1e9, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def import_summary(d: dict, source: str, output: str) -> str:
    """One line on what import-log made."""
    truth = f", {d['truth_steps']:,} with ground truth" if d["truth_steps"] else ", no ground truth"
    return (f"import-log: {source} -> {output}: {d['steps']:,} steps ({d['nodes']:,} at detected nodes){truth}, "
            f"{duration(d['duration_s'])} of recording")


def length(m: float) -> str:
    return f"{m / 1000:,.2f} km" if m >= 1000 else f"{m:,.1f} m"


# ------------------------------------------------------------------- maps
def report_table(rep):
    """A rich table of what the import did."""
    t = Table(title="import-map", show_header=True, header_style="bold")
    t.add_column("")
    t.add_column("before", justify="right")
    t.add_column("after", justify="right")
    before_nodes = f"{rep.nodes_before:,}" + (" ends" if rep.form == "wkt" else "")
    t.add_row("nodes", before_nodes, f"{rep.nodes_after:,}")
    t.add_row("links", f"{rep.links_before:,}", f"{rep.links_after:,}")
    t.add_row("total length", "", length(rep.total_length_m))
    t.add_section()
    if rep.form == "wkt":
        t.add_row(f"pipe ends snapped (within {rep.snap_m:g} m)", "", f"{rep.ends_snapped:,}")
        t.add_row("pipe ends on another pipe's middle (not joined)", "", f"{rep.ends_on_pipe_middle:,}")
    t.add_row("zero-length links collapsed", "", f"{rep.zero_length_collapsed:,}")
    t.add_row(f"joints merged (turn < {rep.corner_angle_deg:g}°)", "", f"{rep.joints_merged:,}")
    t.add_row("corners kept (degree 2)", "", f"{rep.corners_kept:,}")
    t.add_row("nodes without links dropped", "", f"{rep.isolated_nodes_dropped:,}")
    agree = getattr(rep, "length_agreement", None)
    if agree:
        src = "column" if rep.lengths == "column" else "geometry (column ignored)"
        t.add_row(f"lengths from the {src}: off their polyline by > {agree['tolerance']:.0%}", "",
                  f"{agree['disagree']:,} of {agree['links']:,}")
    dropped = rep.components_dropped
    if dropped:
        sizes = ", ".join(f"{c['nodes']}n/{c['links']}l" for c in dropped[:5]) + (" ..." if len(dropped) > 5 else "")
        lost = sum(c["length_m"] for c in dropped)
        t.add_row("components dropped", "", f"{len(dropped):,} ({sizes}; {length(lost)})")
    else:
        t.add_row("components dropped", "", "0")
    t.caption = "; ".join([f"{rep.form} input, units {rep.units}"] + rep.notes)
    return t


def map_info_table(d: dict, name: str):
    t = Table(title=name, show_header=False)
    t.add_column("", style="bold")
    t.add_column("")
    t.add_row("nodes", f"{d['nodes']:,}")
    t.add_row("links", f"{d['links']:,}")
    t.add_row("total length", length(d["total_length_m"]))
    t.add_row("degree histogram", "  ".join(f"{k}: {v}" for k, v in d["degree_histogram"].items()))
    e = d["extent"]
    t.add_row("extent", f"x {e['xmin']:.1f} .. {e['xmax']:.1f}, y {e['ymin']:.1f} .. {e['ymax']:.1f} ({length(e['width_m'])} x {length(e['height_m'])})")
    sizes = d["component_sizes"]
    t.add_row("components", f"{d['components']}" + (f" (nodes: {', '.join(map(str, sizes[:10]))}{' ...' if len(sizes) > 10 else ''})" if d["components"] > 1 else ""))
    t.add_row("self-loops", str(d["self_loops"]))
    if "length_agreement" in d:
        t.add_row("lengths vs polylines", agreement_text(d["length_agreement"]))
    if "hash" in d:
        t.add_row("hash", d["hash"])
    return t


# ------------------------------------------------------------------- logs
def log_summary_table(d: dict):
    """A rich table of a summarize_log dict."""
    def num(v, fmt="{:,}"):
        return "-" if v is None else fmt.format(v)

    t = Table(title=f"log {d.get('path', '')}", show_header=False, box=None, pad_edge=False)
    t.add_column(style="bold")
    t.add_column()
    t.add_row("format", f"{d.get('format')} v{d.get('format_version')} (pipeloc {d.get('pipeloc_version')})")
    t.add_row("seed / trajectory", f"{num(d.get('seed'), '{}')} / {num(d.get('trajectory'), '{}')}")
    t.add_row("steps", num(d["steps"]))
    if d.get("time_base") == "recording" and d.get("duration_s") is not None:
        t.add_row("time", f"the recording's clock: {duration(d['duration_s'])} from {utc(d['start_time_ns'])}")
    t.add_row("distance (true)", num(d["distance_m"], "{:,.1f} m"))
    t.add_row("odometry", num(d["odometry_m"], "{:,.1f} m"))
    t.add_row("nodes passed", num(d["nodes_passed"]))
    t.add_row("detections (z = node)", num(d["detections"]))
    t.add_row("false positives", num(d["false_positives"]))
    t.add_row("false negatives", num(d["false_negatives"]))
    sp = d.get("start_pose")
    if sp:
        t.add_row("start (believed map)", f"{sp.get('element')} {sp.get('link_id', sp.get('index'))} x={sp.get('x', 0.0):.2f} m d={sp.get('d')}")
    t.add_row("filters", ", ".join(d["filters"]) or "-")
    if d.get("events"):
        t.add_row("events", ", ".join(f"{k} {v:,}" for k, v in d["events"].items()))
    for key in ("true", "believed"):
        m = d["maps"][key]
        t.add_row(
            f"{key} map",
            f"{m['nodes']:,} nodes, {m['links']:,} links, {m['total_length_m'] / 1000:,.2f} km, {m['hash'][:19] if m['hash'] else '-'}",
        )
    if not d["maps"]["distorted"]:
        t.add_row("", "believed map = true map")
    return t


# ------------------------------------------------------------------ scores
def score_table(doc: dict):
    t = Table(title=f"error rate: share of steps with error > {doc['threshold_m']:g} m", title_justify="left")
    for col in ("filter", "logs", "mean", "95% CI of mean", "median", "quartiles", "RMSE (mean)", "median error (mean)"):
        t.add_column(col, justify="left" if col == "filter" else "right")
    for name, f in doc["filters"].items():
        lo, hi = f["error_rate_ci95"]
        t.add_row(
            name,
            str(f["logs"]),
            pct(f["error_rate_mean"]),
            f"{pct(lo)} .. {pct(hi)}",
            pct(f["error_rate_median"]),
            f"{pct(f['error_rate_q1'])} .. {pct(f['error_rate_q3'])}",
            f"{f['rmse_m_mean']:.1f} m",
            f"{f['median_m_mean']:.1f} m",
        )
    return t


def calibration_table(doc: dict):
    """How well each filter's confidence predicts its error (scoring.calibration)."""
    level = doc.get("confident_level", 0.9)
    t = Table(title=f"confidence: the belief's P(error <= {doc['threshold_m']:g} m); trusted at >= {level:g}",
              title_justify="left")
    for col in ("filter", "steps", "Brier", "AUROC", "confident", "error rate when confident", "flagged", "reliability"):
        t.add_column(col, justify="left" if col in ("filter", "reliability") else "right")
    for name, f in doc["filters"].items():
        cal = f.get("calibration")
        if not cal:
            continue
        rel = " ".join(f"{b['lo']:.1f}:{100 * b['within_share']:.0f}%" for b in cal["reliability"] if b["steps"])
        erc = cal["error_rate_confident"]
        t.add_row(name, f"{cal['steps']:,}", f"{cal['brier']:.3f}", "-" if cal["auroc"] is None else f"{cal['auroc']:.3f}",
                  f"{cal['confident_steps']:,}", "-" if erc is None else pct(erc), f"{cal['flagged_steps']:,}", rel)
    return t


def _short(path: str) -> str:
    """The last two parts of a path: enough to tell logs apart in a table."""
    parts = Path(path).parts
    return str(Path(*parts[-2:])) if len(parts) > 2 else path


def per_log_table(doc: dict):
    t = Table(title="per log", title_justify="left")
    for col in ("log", "filter", "steps", "error rate", "RMSE", "median", "max", "first > threshold"):
        t.add_column(col, justify="left" if col in ("log", "filter") else "right")
    for r in doc["per_log"]:
        for name, s in r["filters"].items():
            first = "-" if s["first_over_step"] is None else f"step {s['first_over_step']}"
            t.add_row(_short(r["path"]), name, str(s["steps"]), pct(s["error_rate"]), f"{s['rmse_m']:.1f} m",
                      f"{s['median_m']:.1f} m", f"{s['max_m']:.1f} m", first)
    return t


# ------------------------------------------------------------------ sweeps
def sweep_medians_table(sweep, rows):
    """A rich table: one line per panel and condition, one column per filter and particle count."""
    from ..flows.sweep.summary import median_table

    cells = {(e["panel"], e["condition"], e["filter"], e["particles"]): e for e in median_table(sweep, rows)}
    n = sorted({e["n"] for e in cells.values()})
    n_text = "no runs" if not n else (f"{n[0]}" if len(n) == 1 else f"{n[0]}-{n[-1]}")
    t = Table(
        title=f"median error rate (share of steps with error > {sweep.threshold_m:g} m) over {n_text} trajectories",
        title_justify="left",
    )
    t.add_column("panel")
    t.add_column("condition")
    for f in sweep.filters:
        for m in sweep.particles:
            t.add_column(f"{f} {m}", justify="right")
    for pname, conds in sweep.panels:
        for i, c in enumerate(conds):
            vals = []
            for f in sweep.filters:
                for m in sweep.particles:
                    e = cells.get((pname, c.label, f, m))
                    vals.append("-" if e is None else pct(e["median"]))
            t.add_row(pname if i == 0 else "", c.label, *vals, end_section=i == len(conds) - 1)
    return t


def tune_table(history: list, names, tuned: dict, filter_name: str, params: dict, seconds: float):
    """Each round of Viterbi training (flows.tune), then what was tuned and the filter's parameters with it."""
    t = Table(title=f"tune: Viterbi training, {len(history)} round(s), {seconds:.0f} s", title_justify="left")
    for col in ("round", *names, "path log-lik.", "links", "turns", "passages", "ambiguous", "moved"):
        t.add_column(col, justify="right")
    for row in history:
        t.add_row(str(row["round"]), *(f"{row[k]:.4g}" for k in names), f"{row['path_log_likelihood']:,.1f}",
                  f"{row['links']:,}", f"{row['turns']:,}", f"{row['passages']:,}", f"{row['ambiguous']:,}",
                  pct(row["moved"]))
    t.add_row("tuned", *(f"{tuned[k]:.4g}" for k in names), "", "", "", "", "", "", style="bold")
    shown = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
    t.caption = f"{filter_name} filter with it: {shown}"
    t.caption_justify = "left"
    return t
