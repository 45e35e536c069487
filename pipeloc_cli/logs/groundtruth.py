"""Ground truth of rebuilt steps from a recorded pose stream (``import-log --truth``; docs/ros2.md).

A simulator's true pose, a survey or a motion-capture track, in the map's
frame, gives each step a pipeloc.Truth (docs/log-format.md):

- ``gx``, ``gy``, ``theta``: the pose at the step's time, interpolated
  between the two nearest samples; ``distance``: the path length of the
  samples over the step.
- The nodes the robot passed: a *visit* is a run of samples within
  ``NODE_RADIUS`` of one node. A step that ends with a detection (z = N)
  inside a visit is ``event: node`` at that node (``d`` the incidence whose
  heading is nearest the heading on leaving the visit); a detection outside
  any visit is a ``false_positive``. Every other visit, but the one the
  recording starts in, is a node passed undetected (``missed``), counted in
  the step of its closest approach.
- Otherwise the pose is placed on the nearest link (``index``, ``x``;
  ``d`` from the heading against the link's direction there).

Steps outside the pose stream's time span get no truth.
"""

from __future__ import annotations

import numpy as np

from ..network.geometry import NodeIndex
from ..network.model import HybridMap, wrap_angle

NODE_RADIUS = 1.0  # m: a true pose this close to a node is at it
NS = 1_000_000_000


def _visits(t, near, dist):
    """Runs of samples within NODE_RADIUS of one node: (node, first, last, closest) sample indices."""
    inside = dist <= NODE_RADIUS
    key = np.where(inside, near, -1)
    edges = np.flatnonzero(np.diff(key) != 0) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [len(key)]]) - 1
    out = []
    for a, b in zip(starts.tolist(), stops.tolist()):
        if key[a] >= 0:
            c = a + int(np.argmin(dist[a : b + 1]))
            out.append((int(key[a]), a, b, c))
    return out


def _leaving_d(hmap: HybridMap, node: int, heading: float) -> int:
    """The incidence +k of ``node`` whose leaving heading is nearest ``heading``."""
    first, last = int(hmap.adj_ptr[node]), int(hmap.adj_ptr[node + 1])
    if last == first:
        return 0
    diff = np.abs(wrap_angle(hmap.adj_heading_out[first:last] - heading))
    return int(np.argmin(diff)) + 1


def truth_of_steps(hmap: HybridMap, start_ns: int, step_ns, z_node, truth_t, truth_xy, truth_yaw) -> list:
    """One pipeloc.Truth dict (without ``step``) or None per step; ``start_ns`` is when step 1 began."""
    step_ns = np.asarray(step_ns, dtype=np.int64)
    t = (np.asarray(truth_t, dtype=np.int64) - int(start_ns)) / NS
    xy = np.asarray(truth_xy, dtype=np.float64).reshape(-1, 2)
    yaw = np.unwrap(np.asarray(truth_yaw, dtype=np.float64))
    ts = (step_ns - int(start_ns)) / NS
    gx, gy, th = np.interp(ts, t, xy[:, 0]), np.interp(ts, t, xy[:, 1]), wrap_angle(np.interp(ts, t, yaw))
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    at = np.interp(np.concatenate([[0.0], ts]), t, travelled)
    distance = np.diff(at)
    near, dist = NodeIndex(hmap.node_xy).nearest(xy)
    near, dist = np.asarray(near), np.asarray(dist)

    visits = _visits(t, near, dist)
    detected = {}  # step index -> (node, visit index)
    for k in np.flatnonzero(np.asarray(z_node, dtype=bool)).tolist():
        i = int(np.argmin(np.abs(t - ts[k])))
        for v, (node, a, b, _) in enumerate(visits):
            if a <= i <= b:
                detected[k] = (node, v)
                break
    consumed = {v for _, v in detected.values()}
    missed = np.zeros(len(ts), dtype=np.int64)
    for v, (node, a, b, c) in enumerate(visits):
        if v in consumed or t[a] <= 0.0:  # detected, or where the recording starts
            continue
        k = int(np.searchsorted(ts, t[c], side="left"))
        if k < len(ts):
            missed[k] += 1

    link, x, _ = hmap.locate(np.column_stack([gx, gy]))
    _, tangent = hmap.point_on_link(link, x)
    out = []
    for k in range(len(ts)):
        if not (t[0] <= ts[k] <= t[-1]):
            out.append(None)
            continue
        common = {"gx": float(gx[k]), "gy": float(gy[k]), "theta": float(th[k]),
                  "distance": max(float(distance[k]), 0.0), "missed": int(missed[k])}
        if k in detected:
            node, v = detected[k]
            leave = min(visits[v][2] + 1, len(yaw) - 1)
            d = _leaving_d(hmap, node, float(yaw[leave]))
            out.append({"element": "node", "index": node, "x": 0.0, "d": d, "event": "node", **common})
            continue
        event = "false_positive" if z_node[k] else ("missed_node" if missed[k] else "none")
        d = 1 if np.cos(th[k] - tangent[k]) >= 0 else -1
        out.append({"element": "link", "index": int(link[k]), "x": float(x[k]), "d": d, "event": event, **common})
    return out
