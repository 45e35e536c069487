"""Import: a robot's recording (a ROS 2 bag, or a CSV) and a map in, a pipeloc log on the recording's clock out.

The raw streams are cut into the paper's steps (logs/segment.py), each step
at its time in the recording; with ``--truth`` a recorded true pose gives
every step its ground truth (logs/groundtruth.py). The log is format
version 2 (docs/log-format.md, "Time base"): ``localize``, ``score``,
``plot`` and ``info`` read it like any other; with ``keep_topics`` it also
holds every message of the bag, at its own time, so one file has the
recording and, after ``localize``, the estimates.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import atomic_output, open_input
from ..logs import bag as bags
from ..logs.csvrun import read_csv_run
from ..logs.groundtruth import truth_of_steps
from ..logs.writer import LogWriter
from ..network.mapfile import read_map
from ..scenario import default_scenario
from ..values import did_you_mean

OFF_MAP_M = 25.0  # a start given as x, y farther than this from every pipe is off the map (the error threshold, D8)


@dataclass(frozen=True)
class ImportSpec:
    """What to read and how to cut it (docs/ros2.md): topics, detector field, start, dx, debounce."""

    map_path: str
    odom: str | None = None
    detections: str | None = None
    imu: str | None = None
    truth: str | None = None
    detection_field: str = "data"
    start: str | None = None
    dx: float = 5.0
    debounce: float = 1.0
    keep_topics: bool = False


def start_pose_of(text: str, hmap, map_name: str) -> dict:
    """``LINK:X:D`` (a link id, metres from its start node, direction) or ``X,Y[,THETA]`` (snapped to the nearest
    link; THETA, the heading in rad, picks the direction, +1 without it) -> the log's start_pose."""
    where = "--start"
    if ":" in text:
        parts = text.rsplit(":", 2)  # a link id may itself hold ':'
        if len(parts) != 3:
            raise InputError(f"{text!r} is neither LINK:X:D nor X,Y[,THETA]", where)
        link_id, x_text, d_text = parts
        try:
            link = hmap.link_id.index(link_id)
        except ValueError:
            raise InputError(f"no link {link_id!r} in {map_name}{did_you_mean(link_id, hmap.link_id)}", where) from None
        x, d = _finite(x_text, "X", text), d_text.strip()
        if d not in ("1", "+1", "-1"):
            raise InputError(f"D must be 1 or -1 in {text!r}", where)
        length = float(hmap.link_length[link])
        if not 0.0 <= x <= length:
            raise InputError(f"x = {x:g} m is off link {link_id!r}, which is {length:g} m long ({map_name})", where)
        return {"element": "link", "index": link, "link_id": link_id, "x": x, "d": int(d)}
    parts = text.split(",")
    if len(parts) not in (2, 3):
        raise InputError(f"{text!r} is neither LINK:X:D nor X,Y[,THETA]", where)
    x, y = _finite(parts[0], "X", text), _finite(parts[1], "Y", text)
    link, along, dist = (v[0] for v in hmap.locate([[x, y]]))
    if dist > OFF_MAP_M:
        raise InputError(f"({x:g}, {y:g}) is {dist:.1f} m from the nearest pipe of {map_name}: off the map", where)
    d = 1
    if len(parts) == 3:
        theta = _finite(parts[2], "THETA", text)
        _, tangent = hmap.point_on_link(np.array([link]), np.array([along]))
        d = 1 if math.cos(theta - float(tangent[0])) >= 0 else -1
    link = int(link)
    return {"element": "link", "index": link, "link_id": hmap.link_id[link], "x": float(along), "d": d}


def _finite(text: str, name: str, whole: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{name} = {text.strip()!r} is not a number in {whole!r}", "--start") from None
    if not math.isfinite(v):
        raise InputError(f"{name} = {text.strip()!r} is not a finite number in {whole!r}", "--start")
    return v


def _is_bag(path) -> bool:
    with open_input(path, "recording") as f:
        return f.read(len(bags.MCAP_MAGIC)) == bags.MCAP_MAGIC


def read_recording(source, spec: ImportSpec):
    """The recording's streams and what they came from (for the log's metadata)."""
    if _is_bag(source):
        for option, value in (("--odom", spec.odom), ("--detections", spec.detections)):
            if value is None:
                raise InputError(f"a ROS 2 bag needs {option} TOPIC", source)
        b = bags.read_bag(source, spec.odom, spec.detections, spec.imu, spec.truth, spec.detection_field)
        topics = {"odom": spec.odom, "imu": spec.imu, "detections": spec.detections, "truth": spec.truth}
        what = {"kind": "ros2-bag", "topics": {k: v for k, v in topics.items() if v is not None},
                "detection_field": spec.detection_field}
        return bags.recording_of(b), what
    if Path(source).suffix.lower() != ".csv":
        raise InputError("neither an MCAP file (a ROS 2 bag) nor a .csv run", source)
    given = [o for o, v in (("--odom", spec.odom), ("--imu", spec.imu), ("--detections", spec.detections),
                            ("--truth", spec.truth), ("--keep-topics", spec.keep_topics)) if v]
    if given:
        raise InputError(f"{given[0]} is for ROS 2 bags; a CSV run names its columns (docs/ros2.md)", source)
    return read_csv_run(source), {"kind": "csv"}


def import_log(source, out_stream, spec: ImportSpec) -> dict:
    """Read the recording and the map, cut the steps, write the log to ``out_stream``; returns a summary."""
    map_name = os.fspath(spec.map_path)
    hmap = read_map(spec.map_path)
    map_bytes = Path(spec.map_path).read_bytes()
    start = None if spec.start is None else start_pose_of(spec.start, hmap, map_name)
    rec, what = read_recording(source, spec)
    segs = rec.steps(spec.dx, spec.debounce)
    if not segs:
        travelled = float(rec.odo_s[-1] - rec.odo_s[0]) if len(rec.odo_s) else 0.0
        raise InputError(f"no steps: the odometry covers {travelled:.2f} m and the detector never fires "
                         f"(a step is --dx {spec.dx:g} m or ends at a detection)", source)
    times = [s.time_ns for s in segs]
    truths = [None] * len(segs)
    if rec.truth_t is not None:
        truths = truth_of_steps(hmap, int(rec.odo_t[0]), times, [s.z_node for s in segs],
                                rec.truth_t, rec.truth_xy, rec.truth_yaw)
    scenario = default_scenario()
    scenario["robot"]["dx"] = float(spec.dx)
    scenario["steps"] = len(segs)
    if start is not None:
        scenario["start"] = {"link": start["link_id"], "x": start["x"], "d": start["d"]}
    metadata = {
        "generator": "pipeloc import-log",
        "source": {"file": Path(source).name, **what, "heading": rec.heading_source, "dx": float(spec.dx),
                   "debounce": float(spec.debounce)},
        "scenario": scenario, "seed": 0, "trajectory": 0, "steps": len(segs),
        "time_base": "recording", "time_origin_ns": int(min(rec.start_ns, times[0])),
    }  # fmt: skip
    if start is not None:
        metadata["start_pose"] = start
    kept = bags.iter_raw(source) if spec.keep_topics else iter(())
    pending = next(kept, None)
    n_truth = 0
    with LogWriter(out_stream, metadata, map_bytes, map_bytes) as w:
        for k, (seg, truth) in enumerate(zip(segs, truths), 1):
            lead = []
            while pending is not None and pending.log_time <= seg.time_ns:
                lead.append(pending)
                pending = next(kept, None)
            w.copy_raw(lead)
            if truth is not None:
                truth = {"step": k, **truth}
                n_truth += 1
            w.write_step(seg.measurement(k), truth, seg.time_ns)
        while pending is not None:
            w.copy_raw([pending])
            pending = next(kept, None)
    return {"steps": len(segs), "nodes": sum(s.z_node for s in segs), "truth_steps": n_truth,
            "duration_s": (times[-1] - int(rec.odo_t[0])) / 1e9, "start_pose": start}


def import_log_to(source, output, spec: ImportSpec, force: bool = False) -> dict:
    """Into a file (atomically) or ``-`` for stdout."""
    if output == "-":
        out = sys.stdout.buffer
        if out.isatty():
            raise InputError("refusing to write a binary log to a terminal; redirect stdout or give a file", "-o -")
        summary = import_log(source, out, spec)
        out.flush()
        return summary
    with atomic_output(output, force) as f:
        return import_log(source, f, spec)
