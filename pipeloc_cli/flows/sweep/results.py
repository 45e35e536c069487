"""A sweep's directory: ``results.csv`` (one tidy row per run) beside ``sweep.yaml`` (the resolved sweep).

Rows are appended by the parent process as jobs complete and flushed row by
row. A rerun into the same directory skips the runs already there, so an
interrupted sweep loses nothing it finished; a half-written last line is cut
off. ``sweep.yaml`` holds the resolved sweep: a rerun with a different sweep
is refused (only the number of trajectories may change, to extend or shorten
a sweep).

One sweep at a time writes to a directory: :func:`sweep_lock` holds the lock
file ``.pipeloc-sweep.lock`` for the whole run, and nothing is deleted or
written before it is held (``--force`` included). The lock belongs to the
sweep's own process: its workers never hold it, and it is free again the
moment that process ends, however it ends. ``results.csv`` is opened only to
append a job's rows, so no worker inherits it either.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import io
import math
import os
from pathlib import Path

import yaml

from ...errors import InputError
from ...io import atomic_write_bytes, exclusive_lock, load_yaml_text
from .spec import Sweep, _canonical

RESULTS = "results.csv"
SWEEP_COPY = "sweep.yaml"
LOCK = ".pipeloc-sweep.lock"

#: The columns of results.csv around the axis columns (one per scenario key the sweep varies).
HEAD_COLUMNS = ("panel", "condition")
RUN_COLUMNS = ("filter", "particles", "trajectory", "error_rate", "rmse_m", "median_m", "steps", "run_time_s")
INT_COLUMNS = ("particles", "trajectory", "steps")
FLOAT_COLUMNS = ("error_rate", "rmse_m", "median_m", "run_time_s")
#: Every column but run_time_s is a function of the sweep file alone.
TIMING_COLUMNS = ("run_time_s",)


def _cell(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # shortest text that reads back to the same float
    if isinstance(v, (dict, list)):
        return _canonical(v)
    return str(v)


def _parse(col: str, text: str):
    if col in INT_COLUMNS:
        return int(text)
    if col in FLOAT_COLUMNS:
        return float(text)
    if col in HEAD_COLUMNS or col in ("filter",):
        return text
    try:
        return float(text)
    except ValueError:
        return text


def _repair_tail(path: Path) -> int:
    """Cut a half-written last line (a killed sweep) -> bytes removed."""
    with open(path, "rb+") as f:
        data = f.read()
        if not data or data.endswith(b"\n"):
            return 0
        keep = data.rfind(b"\n") + 1
        f.truncate(keep)
        return len(data) - keep


def read_results(sweep_dir, columns: tuple | None = None) -> list[dict]:
    """The rows of DIR/results.csv, typed, sorted by (panel, condition, filter, particles, trajectory).

    A half-written last line is ignored. Duplicate runs keep their first row.
    A file that is not a pipeloc results table (not UTF-8 text, not CSV, other
    columns, text or non-finite numbers where numbers belong) is an InputError
    naming the line.
    """
    path = Path(sweep_dir) / RESULTS
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read the sweep results: {e.strerror or e}", path) from None
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise InputError("not a pipeloc results table: not UTF-8 text", path, row=line) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        if header is None:
            return []
        if columns is not None and tuple(header) != tuple(columns):
            raise InputError(f"columns {_short(header)} are not this sweep's {list(columns)}", path, row=1)
        missing = [c for c in HEAD_COLUMNS + RUN_COLUMNS if c not in header]
        if missing:
            raise InputError(f"not a sweep results table: no column {missing[0]!r}", path, row=1)
        if len(set(header)) != len(header):
            raise InputError("not a sweep results table: a column is named twice", path, row=1)
        rows, seen = [], set()
        for rec in reader:
            n = reader.line_num
            if len(rec) != len(header):
                raise InputError(f"{len(rec)} fields, expected {len(header)}", path, row=n)
            try:
                row = {c: _parse(c, v) for c, v in zip(header, rec)}
            except ValueError:
                raise InputError("a number column holds text", path, row=n) from None
            if not all(math.isfinite(row[c]) for c in FLOAT_COLUMNS):
                raise InputError("a number column holds a non-finite number", path, row=n)
            k = run_key(row)
            if k not in seen:
                seen.add(k)
                rows.append(row)
    except csv.Error as e:
        raise InputError(f"not a readable CSV table ({e})", path, row=reader.line_num) from None
    rows.sort(key=lambda r: (r["panel"], r["condition"], r["filter"], r["particles"], r["trajectory"]))
    return rows


def _short(header: list, limit: int = 200) -> str:
    text = str(header)
    return text if len(text) <= limit else text[:limit] + "...]"


def run_key(row: dict) -> tuple:
    return (row["panel"], row["condition"], row["filter"], int(row["particles"]), int(row["trajectory"]))


def _diff(a, b, prefix=""):
    """The first key where two plain-data documents differ, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return f"{prefix}{k}"
            d = _diff(a[k], b[k], f"{prefix}{k}.")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            d = _diff(x, y, f"{prefix}[{i}].".replace(".[", "["))
            if d:
                return d
        return None
    return None if _canonical(a) == _canonical(b) else prefix.rstrip(".")


def _comparable(resolved: dict) -> dict:
    out = copy.deepcopy(resolved)
    out.pop("trajectories", None)
    out.get("map", {}).pop("path", None)  # the same map bytes anywhere are the same map
    return out


def sweep_lock(out: Path):
    """One sweep at a time per directory (two writers would duplicate runs): hold it for the whole run."""
    return exclusive_lock(out / LOCK, "another pipeloc sweep is writing to this directory", where=out)


def read_sweep_copy(path: Path, hint: str = "") -> dict:
    """DIR/sweep.yaml as a mapping; anything else is an InputError naming it."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        raise InputError(f"cannot read this directory's sweep copy{hint}", path) from None
    try:
        old = load_yaml_text(text, path)
    except InputError:
        raise InputError(f"cannot read this directory's sweep copy{hint}", path) from None
    if not isinstance(old, dict):
        raise InputError(f"is not a sweep copy{hint}", path)
    return old


def prepare_dir(sweep: Sweep, out: Path, force: bool = False, made: list | None = None) -> list[Path]:
    """With the lock held: check or write DIR/sweep.yaml, check and repair results.csv -> the files made now.

    ``made`` (if given) is filled as files are created, so a caller can remove
    them even when this fails half way.

    Refuses a directory that holds a different sweep, or a results.csv that
    is not one of ours, unless ``force`` (which discards them). Nothing is
    changed before every check has passed.
    """
    copy_path, results = out / SWEEP_COPY, out / RESULTS
    resolved = sweep.resolved()
    if force:
        for p in (results, copy_path):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    start_over = "; use --force to start over"
    if copy_path.exists():
        old = read_sweep_copy(copy_path, start_over)
        key = _diff(_comparable(old), _comparable(resolved))
        if key is not None:
            raise InputError(
                f"holds a different sweep (they differ at {key!r}); write to another directory or use --force to start over",
                copy_path,
            )
    elif results.exists():
        raise InputError(f"has no {SWEEP_COPY} beside it: not a pipeloc sweep directory{start_over}", results)
    if results.exists():
        read_results(out, sweep.columns)  # ours, with this sweep's columns: before anything is changed
    made = [] if made is None else made
    made += [p for p in (copy_path, results) if not p.exists()]
    atomic_write_bytes(copy_path, yaml.safe_dump(resolved, sort_keys=False, allow_unicode=True).encode("utf-8"), force=True)
    if results.exists() and results.stat().st_size > 0:
        _repair_tail(results)
    else:
        append_rows(results, [list(sweep.columns)])
    return made


def append_rows(path: Path, rows: list[list]) -> None:
    """Append rows to results.csv and make them durable; the file is open only meanwhile."""
    with open(path, "a", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        for r in rows:
            w.writerow(r)
        f.flush()
        os.fsync(f.fileno())
