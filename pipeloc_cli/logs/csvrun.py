"""A robot run as a plain CSV, for robots that do not run ROS (docs/ros2.md, "Without ROS").

One row per sample, comma-separated, a header naming the columns:

- ``time``: seconds on any clock (since the start, or Unix time), non-decreasing;
- ``odometry``: the distance travelled so far, m (cumulative, as wheels count it);
- ``yaw``: the heading, rad (the gyro integrated; any origin, wrapped or not);
- ``node``: the node detector, ``1``/``0`` or ``true``/``false``;
- optional, all three or none: ``true_x``, ``true_y`` (m, in the map), ``true_yaw``
  (rad): the true pose, for scoring.

Every mistake is one line naming the file, the line and the column.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from ..errors import InputError
from ..io import open_input
from .segment import Recording, heading_from_yaw

COLUMNS = ("time", "odometry", "yaw", "node")
TRUTH_COLUMNS = ("true_x", "true_y", "true_yaw")
_FLAGS = {"1": True, "0": False, "true": True, "false": False}
NS = 1_000_000_000


def _number(text: str, column: str, where, line: int) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{column}: {text.strip()!r} is not a number", where, line) from None
    if not math.isfinite(v):
        raise InputError(f"{column}: {text.strip()!r} is not a finite number", where, line)
    return v


def read_csv_run(path) -> Recording:
    """The CSV's streams, checked (module docstring)."""
    where = str(path)
    with open_input(path, "CSV file") as f:
        data = f.read()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not a text (UTF-8) file", where) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        rows = [(reader.line_num, r) for r in reader if any(c.strip() for c in r)]
    except csv.Error as e:
        raise InputError(f"not a readable CSV file ({e})", where, reader.line_num) from None
    if not rows:
        raise InputError("file is empty", where)
    header = [h.strip().lower() for h in rows[0][1]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"no column {missing[0]!r}; a run CSV has columns {', '.join(COLUMNS)} "
                         f"(and optionally {', '.join(TRUTH_COLUMNS)}); this one has: {', '.join(header)}", where, 1)
    has_truth = [c in header for c in TRUTH_COLUMNS]
    if any(has_truth) and not all(has_truth):
        raise InputError(f"the true pose needs all of {', '.join(TRUTH_COLUMNS)}", where, 1)
    wanted = COLUMNS + (TRUTH_COLUMNS if all(has_truth) else ())
    col = {c: header.index(c) for c in wanted}
    values = {c: [] for c in wanted}
    last = -math.inf
    for line, r in rows[1:]:
        if len(r) < len(header):
            raise InputError(f"{len(r)} fields, the header has {len(header)}", where, line)
        for c in wanted:
            cell = r[col[c]].strip()
            if c == "node":
                flag = _FLAGS.get(cell.lower())
                if flag is None:
                    raise InputError(f"node: {cell!r} is not 1, 0, true or false", where, line)
                values[c].append(flag)
            else:
                values[c].append(_number(cell, c, where, line))
        t = values["time"][-1]
        if t < last:
            raise InputError(f"time {t:g} s is before the row above ({last:g} s): rows must be in time order", where, line)
        last = t
    if len(values["time"]) < 2:
        raise InputError("needs at least two rows of samples", where)
    t_ns = np.round(np.array(values["time"]) * NS).astype(np.int64)
    odo = np.array(values["odometry"])
    if np.any(np.diff(odo) < 0):
        k = int(np.flatnonzero(np.diff(odo) < 0)[0]) + 1
        raise InputError("odometry decreases: it is the distance travelled so far, never less", where, rows[k + 1][0])
    truth = {}
    if all(has_truth):
        truth = {"truth_t": t_ns, "truth_xy": np.column_stack([values["true_x"], values["true_y"]]),
                 "truth_yaw": np.array(values["true_yaw"])}
    return Recording(t_ns, odo, t_ns, heading_from_yaw(values["yaw"]), t_ns, np.array(values["node"], dtype=bool),
                     int(t_ns[0]), heading_source="csv yaw", **truth)
