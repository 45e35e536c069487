"""Export: a pipeloc log in, its results as ROS 2 messages out (``pipeloc export --ros2``; docs/ros2.md).

Everything in frame ``map`` (the map's own coordinates), CDR with ``ros2msg``
schemas, stamped and logged at each step's time (the recording's clock for
an imported log, one second per step otherwise):

- ``/pipeloc/map``: visualization_msgs/MarkerArray, once at the start: the
  believed map (namespace ``believed``, the map the estimates are in) and,
  when it differs, the true map (``true``), as LINE_LIST markers;
- ``/pipeloc/truth/pose`` and ``/pipeloc/<filter>/pose``: geometry_msgs/PoseStamped per step;
- ``/pipeloc/truth/path`` and ``/pipeloc/<filter>/path``: nav_msgs/Path, the
  whole track, once, at the last step;
- ``/pipeloc/<filter>/particles``: geometry_msgs/PoseArray per step, when
  the log holds particles (``localize --particles-topic N``).
"""

from __future__ import annotations

import json
import math

from ..io import atomic_output
from ..logs import ros2
from ..logs import schema as S
from ..logs.reader import open_log

POSE = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
PARTICLES = "geometry_msgs/msg/PoseArray"
MARKERS = "visualization_msgs/msg/MarkerArray"
TOPIC_MAP = "/pipeloc/map"
COLORS = {"true": (0.25, 0.55, 0.95, 1.0), "believed": (1.0, 0.6, 0.1, 1.0)}


def topic(track: str, what: str) -> str:
    return f"/pipeloc/{track}/{what}"


def _particles(message: dict) -> list:
    """(x, y, theta) of each pose of a foxglove.PosesInFrame."""
    out = []
    for p in message.get("poses", []):
        q = p["orientation"]
        out.append((p["position"]["x"], p["position"]["y"], 2.0 * math.atan2(q["z"], q["w"])))
    return out


def export_ros2(source, out_stream, name: str | None = None) -> dict:
    """Write the log's truth, estimates, particles and maps as a ROS 2 bag; returns what was written."""
    ros2.require()
    reader = open_log(source, name)
    origin = reader.time_origin or 0
    w = ros2.BagWriter(out_stream)
    w.add_metadata("pipeloc", {"generator": "pipeloc export --ros2", "source": reader.path,
                               "format_version": reader.metadata.get("format_version")})
    markers = [ros2.map_marker(reader.believed_map, "believed", origin, COLORS["believed"])]
    if reader.true_map_bytes != reader.believed_map_bytes:
        markers.append(ros2.map_marker(reader.true_map, "true", origin, COLORS["true"]))
    w.write(TOPIC_MAP, MARKERS, {"markers": markers}, origin)
    tracks: dict[str, list] = {}
    particle_topics = {}
    last = origin
    counts = {}

    def put(t, type_name, msg, ns):
        w.write(t, type_name, msg, ns)
        counts[t] = counts.get(t, 0) + 1

    for st in reader.steps():
        ns = last = st.time_ns
        poses = ([("truth", st.truth)] if st.truth is not None else []) + sorted(st.estimates.items())
        for track, p in poses:
            put(topic(track, "pose"), POSE, ros2.pose_stamped(ns, p["gx"], p["gy"], p["theta"]), ns)
            tracks.setdefault(track, []).append((ns, p["gx"], p["gy"], p["theta"]))
        for r in st.raw:
            f = particle_topics.get(r.topic)
            if f is None and r.topic.startswith("/estimate/") and r.topic.endswith("/particles"):
                f = particle_topics[r.topic] = r.topic[len("/estimate/") : -len("/particles")]
            if f is not None and r.message_encoding == S.MESSAGE_ENCODING:
                put(topic(f, "particles"), PARTICLES, ros2.pose_array(ns, _particles(json.loads(r.data))), ns)
    for track, stamped in tracks.items():
        put(topic(track, "path"), PATH, ros2.path(last, stamped), last)
    w.finish()
    return {"topics": dict(sorted(counts.items())), "map_markers": len(markers)}


def export_to(source, output, force: bool = False, name: str | None = None) -> dict:
    with atomic_output(output, force) as f:
        return export_ros2(source, f, name)
