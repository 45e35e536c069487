"""What a log holds, in numbers: steps, distance, nodes, detections, maps.

``summarize_log`` reads a log once, in order (a file or a stream), and
returns a plain dict for ``pipeloc info LOG --json`` (and, through
:mod:`pipeloc_cli.cli.render`, the table for people).
"""

from __future__ import annotations

import json

from . import schema as S
from .reader import LogReader, open_log


def _map_summary(hmap, h: str) -> dict:
    return {
        "nodes": int(hmap.n_nodes),
        "links": int(hmap.n_links),
        "total_length_m": float(hmap.total_length),
        "hash": h,
    }


def summarize_log(source) -> dict:
    """Summarize a pipeloc log (path, "-", a binary stream, or an open LogReader).

    ``nodes_passed`` counts the nodes the robot reached or passed (detected
    arrivals plus the truth's ``missed`` count); ``detections`` the steps with
    z = node; ``false_positives`` the steps with z = node inside a link;
    ``time_base`` is ``steps`` (one second per step) or ``recording`` (an
    imported log: ``start_time_ns`` its origin, ``duration_s`` to the last step);
    ``false_negatives`` the nodes passed undetected (a step can miss several). Ground-truth counts are None for a
    log without truth. Raises TruncatedLogError (naming the complete steps)
    on a log that stops early.
    """
    reader = source if isinstance(source, LogReader) else open_log(source)
    meta = reader.metadata
    n = 0
    odometry = 0.0
    detections = 0
    with_truth = 0
    distance = 0.0
    events = {"none": 0, "node": 0, "missed_node": 0, "false_positive": 0}
    missed = 0
    filters: set[str] = set()
    events_seen: dict[str, int] = {}  # "filter.event" -> count
    first_step = last_step = None
    last_ns = None
    for st in reader.steps():
        n += 1
        if first_step is None:
            first_step = st.step
        last_step, last_ns = st.step, st.time_ns
        m = st.measurement
        odometry += float(m.get("dx", 0.0))
        if m.get("z") == "node":
            detections += 1
        tr = st.truth
        if tr is not None:
            with_truth += 1
            distance += float(tr.get("distance", 0.0))
            ev = tr.get("event", "none")
            events[ev] = events.get(ev, 0) + 1
            missed += int(tr.get("missed", 1 if ev == "missed_node" else 0))
        filters.update(st.estimates)
        for r in st.raw:
            if r.topic.startswith(S.EVENTS_PREFIX):
                try:
                    ev = json.loads(r.data)
                    key = f"{ev['filter']}.{ev['event']}"
                except (ValueError, KeyError, TypeError):
                    key = f"{r.topic[len(S.EVENTS_PREFIX):]}.unreadable"
                events_seen[key] = events_seen.get(key, 0) + 1
    have_truth = with_truth > 0
    mh = meta.get("maps", {})
    true_hash = (mh.get("true") or {}).get("hash")
    believed_hash = (mh.get("believed") or {}).get("hash")
    return {
        "path": reader.path,
        "format": meta.get("format"),
        "format_version": meta.get("format_version"),
        "pipeloc_version": meta.get("pipeloc_version"),
        "seed": meta.get("seed"),
        "trajectory": meta.get("trajectory"),
        "steps": n,
        "first_step": first_step,
        "last_step": last_step,
        "time_base": "recording" if reader.time_origin is not None else "steps",
        "start_time_ns": reader.time_origin if reader.time_origin is not None else 0,
        "end_time_ns": last_ns,
        "duration_s": None if last_ns is None else (last_ns - (reader.time_origin or 0)) / 1e9,
        "odometry_m": odometry,
        "distance_m": distance if have_truth else None,
        "nodes_passed": events["node"] + missed if have_truth else None,
        "detections": detections,
        "false_positives": events["false_positive"] if have_truth else None,
        "false_negatives": missed if have_truth else None,
        "truth_steps": with_truth,
        "start_pose": meta.get("start_pose"),
        "filters": sorted(filters),
        "events": dict(sorted(events_seen.items())),
        "maps": {
            "true": _map_summary(reader.true_map, true_hash),
            "believed": _map_summary(reader.believed_map, believed_hash),
            "distorted": true_hash != believed_hash,
        },
    }
