"""ROS 2 messages: their ``ros2msg`` schemas, builders of the messages pipeloc writes, a CDR bag writer.

pipeloc reads and writes ROS 2 bags with ``mcap-ros2-support`` (the
``pipeloc[ros2]`` extra; docs/ros2.md says why): it encodes and decodes CDR
from the ``ros2msg`` schema text each channel carries, so a bag needs no
message packages installed. The schemas below are the ROS 2 definitions
(Humble; the same fields through Jazzy), written out with their
dependencies the way ``ros2 bag record`` stores them: the message's own
fields, then one ``MSG: pkg/Type`` section per type it uses.

Messages are plain dicts in the shape of the ROS message; poses are planar,
a heading ``theta`` being the rotation about +z.
"""

from __future__ import annotations

import math
import re

from ..errors import PipelocError

NS = 1_000_000_000
FRAME = "map"

# The fields of each type, as its .msg file gives them (comments and constants left out).
_FIELDS = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/msg/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/msg/Bool": "bool data",
    "std_msgs/msg/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/msg/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/msg/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "geometry_msgs/msg/PoseWithCovarianceStamped": "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose",
    "geometry_msgs/msg/PoseArray": "std_msgs/Header header\ngeometry_msgs/Pose[] poses",
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/msg/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance",
    "nav_msgs/msg/Odometry": "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
    "nav_msgs/msg/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses",
    "sensor_msgs/msg/Imu": "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance",
    "sensor_msgs/msg/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data",
    "visualization_msgs/msg/UVCoordinate": "float32 u\nfloat32 v",
    "visualization_msgs/msg/MeshFile": "string filename\nuint8[] data",
    "visualization_msgs/msg/Marker": "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
    "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
    "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n"
    "std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n"
    "visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n"
    "visualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials",
    "visualization_msgs/msg/MarkerArray": "visualization_msgs/Marker[] markers",
}
_SEPARATOR = "=" * 80
_REF = re.compile(r"^([a-z][a-z0-9_]*)/([A-Za-z][A-Za-z0-9]*)(\[\d*\])? ")

MARKER_LINE_LIST = 5  # visualization_msgs/msg/Marker type
MARKER_ADD = 0


def full_name(short: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``."""
    pkg, name = short.split("/")
    return f"{pkg}/msg/{name}"


def msgdef(type_name: str) -> str:
    """The ``ros2msg`` schema of a type: its fields, then each type it uses once, depth first."""
    order, seen = [], {type_name}

    def visit(name):
        for line in _FIELDS[name].splitlines():
            m = _REF.match(line)
            if m:
                dep = full_name(f"{m.group(1)}/{m.group(2)}")
                if dep not in seen:
                    seen.add(dep)
                    order.append(dep)
                    visit(dep)

    visit(type_name)
    parts = [_FIELDS[type_name]]
    for dep in order:
        pkg, _, name = dep.split("/")
        parts.append(f"{_SEPARATOR}\nMSG: {pkg}/{name}\n{_FIELDS[dep]}")
    return "\n".join(parts) + "\n"


def require():
    """The mcap_ros2 package, or the one-line error that names the extra to install."""
    try:
        import mcap_ros2.decoder
        import mcap_ros2.writer
    except ImportError:
        raise PipelocError("ROS 2 bags need the ros2 extra: pip install 'pipeloc[ros2]'") from None
    return mcap_ros2


# ----------------------------------------------------------------- messages
def stamp(ns: int) -> dict:
    ns = int(ns)
    return {"sec": ns // NS, "nanosec": ns % NS}


def header(ns: int, frame_id: str = FRAME) -> dict:
    return {"stamp": stamp(ns), "frame_id": frame_id}


def quaternion_z(theta: float) -> dict:
    """The rotation by theta about +z (the map is planar)."""
    h = 0.5 * float(theta)
    return {"x": 0.0, "y": 0.0, "z": math.sin(h), "w": math.cos(h)}


def yaw_of(q) -> float:
    """Heading (rotation about +z) of a quaternion with fields x, y, z, w."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose(x: float, y: float, theta: float) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": 0.0}, "orientation": quaternion_z(theta)}


def pose_stamped(ns: int, x: float, y: float, theta: float, frame_id: str = FRAME) -> dict:
    return {"header": header(ns, frame_id), "pose": pose(x, y, theta)}


def pose_array(ns: int, xyt, frame_id: str = FRAME) -> dict:
    return {"header": header(ns, frame_id), "poses": [pose(x, y, t) for x, y, t in xyt]}


def path(ns: int, stamped: list, frame_id: str = FRAME) -> dict:
    """A nav_msgs/Path of (ns, x, y, theta) poses."""
    return {"header": header(ns, frame_id), "poses": [pose_stamped(t, x, y, h, frame_id) for t, x, y, h in stamped]}


def odometry(ns: int, x: float, y: float, yaw: float, speed: float, yaw_rate: float,
             frame_id: str = "odom", child_frame_id: str = "base_link") -> dict:
    twist = {"linear": {"x": float(speed), "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": float(yaw_rate)}}
    return {
        "header": header(ns, frame_id),
        "child_frame_id": child_frame_id,
        "pose": {"pose": pose(x, y, yaw), "covariance": [0.0] * 36},
        "twist": {"twist": twist, "covariance": [0.0] * 36},
    }


GRAVITY = 9.80665


def imu(ns: int, yaw_rate: float, frame_id: str = "imu_link") -> dict:
    """A gyro and accelerometer without orientation (covariance[0] = -1, the ROS convention)."""
    unknown = [-1.0] + [0.0] * 8
    return {
        "header": header(ns, frame_id),
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        "orientation_covariance": unknown,
        "angular_velocity": {"x": 0.0, "y": 0.0, "z": float(yaw_rate)},
        "angular_velocity_covariance": [0.0] * 9,
        "linear_acceleration": {"x": 0.0, "y": 0.0, "z": GRAVITY},
        "linear_acceleration_covariance": [0.0] * 9,
    }


def line_marker(ns: int, name: str, xy_pairs, color: tuple, width: float, frame_id: str = FRAME) -> dict:
    """A LINE_LIST marker: ``xy_pairs`` is a flat sequence of (x, y), two per segment."""
    r, g, b, a = (float(c) for c in color)
    return {
        "header": header(ns, frame_id), "ns": name, "id": 0, "type": MARKER_LINE_LIST, "action": MARKER_ADD,
        "pose": pose(0.0, 0.0, 0.0), "scale": {"x": float(width), "y": 0.0, "z": 0.0},
        "color": {"r": r, "g": g, "b": b, "a": a}, "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False,
        "points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in xy_pairs], "colors": [],
        "texture_resource": "", "texture": {"header": header(0, ""), "format": "", "data": b""},
        "uv_coordinates": [], "text": "", "mesh_resource": "", "mesh_file": {"filename": "", "data": b""},
        "mesh_use_embedded_materials": False,
    }  # fmt: skip


# ------------------------------------------------------------------ writing
class BagWriter:
    """A ROS 2 bag in one MCAP file: CDR messages with ``ros2msg`` schemas, in time order.

    Deterministic: the times are the caller's, never the clock's. Call
    :meth:`finish` when done; an unfinished bag has no footer and reads as
    truncated.
    """

    def __init__(self, stream, chunk_size: int = 1024 * 1024):
        from mcap.writer import CompressionType

        self._w = require().writer.Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        # Its chunks at pipeloc's zstd level, as a log's (writer._Chunks; the library's own where its layout
        # is another).
        from .writer import _Chunks

        self._chunks = _Chunks(getattr(self._w, "_writer", None))
        self._schemas: dict = {}
        self._seq: dict = {}
        self._last = 0

    def write(self, topic: str, type_name: str, message: dict, log_time: int) -> None:
        t = int(log_time)
        if t < self._last:
            raise ValueError(f"{topic}: message at {t} ns written after {self._last} ns")
        self._last = t
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._w.register_msgdef(type_name, msgdef(type_name))
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        self._w.write_message(topic, schema, message, log_time=t, publish_time=t, sequence=seq & 0xFFFFFFFF)

    def add_metadata(self, name: str, data: dict) -> None:
        self._w.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def finish(self) -> None:
        self._w.finish()


def map_marker(hmap, ns_name: str, stamp_ns: int, color: tuple, width: float = 1.0) -> dict:
    """A map's link polylines as one LINE_LIST marker (two points per segment), frame ``map``."""
    import numpy as np

    xy = np.asarray(hmap.geom_xy, dtype=np.float64)
    ptr = np.asarray(hmap.geom_ptr)
    first = np.ones(len(xy), dtype=bool)
    if len(xy):
        first[ptr[1:] - 1] = False  # a segment starts at every vertex but a link's last
    starts = np.flatnonzero(first)
    pairs = np.stack([xy[starts], xy[starts + 1]], axis=1).reshape(-1, 2) if len(starts) else np.zeros((0, 2))
    return line_marker(stamp_ns, ns_name, pairs.tolist(), color, width)
