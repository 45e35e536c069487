"""Reading a ROS 2 bag (one MCAP file, CDR messages): the streams pipeloc turns into steps.

The bag is read once, in file order, with the same strict record reader as
pipeloc's own logs, so a bag cut short is reported as truncated and a
corrupt chunk as corrupt. Messages are decoded by ``mcap-ros2-support`` from
the ``ros2msg`` schema each channel carries (any message type, a custom
detector included). Each topic's log times must not go backwards in file
order: a recording whose clock jumped back cannot be cut into steps.

Every problem is an :class:`InputError` naming the bag, and where the user
named a topic, the topics and types the bag has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from mcap.exceptions import InvalidMagic
from mcap.records import Channel, DataEnd, Footer, Schema
from mcap.stream_reader import CRCValidationError

from ..errors import InputError
from ..io import open_input
from . import ros2
from .reader import RawMessage
from .records import MSG_CHANNEL, MSG_DATA, MSG_LOG_TIME, Corrupt, Msg, ShortRead, StrictSource, TrailingData
from .records import records as mcap_records
from .segment import Recording, heading_from_rates, heading_from_yaw, odometry_distance

MCAP_MAGIC = b"\x89MCAP0\r\n"

# The message types each role reads, and how (docs/ros2.md, "Supported messages").
POSE_TYPES = {
    "nav_msgs/msg/Odometry": lambda m: m.pose.pose,
    "geometry_msgs/msg/PoseStamped": lambda m: m.pose,
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda m: m.pose.pose,
}
IMU_TYPES = ("sensor_msgs/msg/Imu",)


@dataclass
class Stream:
    """One topic's samples: times (int64 ns, the bag's log times) and values."""

    topic: str
    type_name: str
    t: list = field(default_factory=list)
    values: list = field(default_factory=list)

    def times(self) -> np.ndarray:
        return np.array(self.t, dtype=np.int64)


@dataclass(frozen=True)
class BagStreams:
    """What the import needs from a bag: odometry, heading, detector and truth streams, and its time span."""

    odom_t: np.ndarray
    odom_xyz: np.ndarray  # (n, 3) positions of the odometry, m
    odom_yaw: np.ndarray  # (n,) headings of the odometry, rad
    imu_t: np.ndarray | None
    imu_wz: np.ndarray | None  # yaw rate, rad/s
    det_t: np.ndarray
    det_on: np.ndarray  # bool
    truth_t: np.ndarray | None
    truth_xy: np.ndarray | None
    truth_yaw: np.ndarray | None
    start_ns: int  # the earliest log time of any message
    topics: dict  # {topic: type} of the whole bag


def _listing(topics: dict) -> str:
    if not topics:
        return "the bag has no topics"
    return "the bag has: " + ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items()))


def _field(msg, dotted: str):
    v = msg
    for part in dotted.split("."):
        if not hasattr(v, part):
            return _MISSING
        v = getattr(v, part)
    return v


_MISSING = object()


def _fields_of(msg) -> str:
    names = getattr(msg, "__slots__", None) or [k for k in vars(msg) if not k.startswith("_")]
    return ", ".join(names) or "none"


class _Roles:
    """The topics the user named, each with its option, the types it accepts and how a message is read."""

    def __init__(self, odom, imu, detections, detection_field, truth):
        self.by_topic: dict[str, list] = {}
        self.streams: dict[str, Stream] = {}
        self._add("--odom", odom, tuple(POSE_TYPES))
        if imu is not None:
            self._add("--imu", imu, IMU_TYPES)
        self._add("--detections", detections, None)
        if truth is not None:
            self._add("--truth", truth, tuple(POSE_TYPES))
        self.detection_field = detection_field

    def _add(self, option, topic, types):
        self.by_topic.setdefault(topic, []).append((option, types))

    def check_type(self, topic, type_name, topics, where):
        for option, types in self.by_topic.get(topic, []):
            if types is not None and type_name not in types:
                raise InputError(f"{option} {topic}: the topic is {type_name}, not {' or '.join(types)}; "
                                 f"{_listing(topics)}", where)

    def read(self, option, type_name, msg, where, topic):
        if option in ("--odom", "--truth"):
            p = POSE_TYPES[type_name](msg)
            return (p.position.x, p.position.y, p.position.z, ros2.yaw_of(p.orientation))
        if option == "--imu":
            return msg.angular_velocity.z
        v = _field(msg, self.detection_field)
        if v is _MISSING:
            raise InputError(f"--detection-field {self.detection_field}: {topic} ({type_name}) has no such field; "
                             f"its fields: {_fields_of(msg)}", where)
        if isinstance(v, (bool, int, float)) and not (isinstance(v, float) and math.isnan(v)):
            return bool(v)
        raise InputError(f"--detection-field {self.detection_field}: {topic} gives {type(v).__name__} values, "
                         "not true/false or a number", where)


def _summary_topics(f) -> dict | None:
    """{topic: type} from the bag's summary, or None when it has none (or is cut short)."""
    from mcap.reader import SeekingReader

    try:
        summary = SeekingReader(f).get_summary()
    except Exception:  # no footer (truncated) or a broken summary: the full read says which
        return None
    finally:
        f.seek(0)
    if summary is None:
        return None
    return {c.topic: (summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "")
            for c in summary.channels.values()}


def read_bag(path, odom: str, detections: str, imu: str | None = None, truth: str | None = None,
             detection_field: str = "data") -> BagStreams:
    """Read the named topics of a ROS 2 bag into arrays (see BagStreams)."""
    mcap_ros2 = ros2.require()
    where = str(path)
    roles = _Roles(odom, imu, detections, detection_field, truth)
    with open_input(path, "bag") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise InputError("not an MCAP file (a ROS 2 bag is read as one .mcap file; "
                             "convert other storage with 'ros2 bag convert')", where)
        f.seek(0)
        topics = _summary_topics(f)
        if topics is not None:
            _check_topics(roles, topics, where)
        seen, start_ns = _read_records(f, roles, mcap_ros2.decoder.DecoderFactory(), where)
    if topics is None:
        _check_topics(roles, seen, where)
    for topic, uses in roles.by_topic.items():
        if not roles.streams.get(topic) or not roles.streams[topic].t:
            raise InputError(f"{uses[0][0]} {topic}: the topic has no messages; {_listing(seen)}", where)
    return _arrays(roles, odom, imu, detections, truth, start_ns, seen, where)


def _check_topics(roles, topics, where):
    for topic in roles.by_topic:
        if topic not in topics:
            option = roles.by_topic[topic][0][0]
            raise InputError(f"{option} {topic}: no such topic; {_listing(topics)}", where)
        roles.check_type(topic, topics[topic], topics, where)


def _read_records(f, roles, factory, where):
    source = StrictSource(f)
    records = mcap_records(source)
    schemas, channels, seen = {}, {}, {}
    n = 0
    start_ns = None
    while True:
        try:
            rec = next(records)
        except StopIteration:
            rec = None
        except (ShortRead, InvalidMagic):
            rec = None
        except CRCValidationError:
            raise InputError(f"corrupt bag: checksum mismatch after {n} messages", where) from None
        except Corrupt as e:
            raise InputError(f"corrupt bag after {n} messages: {e}", where) from None
        except TrailingData:
            raise InputError("data after the end of the bag (two files concatenated?)", where) from None
        except Exception as e:  # McapError, zstandard/lz4 errors, struct.error, ...
            raise InputError(f"corrupt bag after {n} messages ({type(e).__name__})", where) from None
        if rec is None:
            raise InputError(f"truncated bag: it ends after {n} messages without the MCAP footer (a recording "
                             "that was not closed; 'mcap recover' can rebuild a complete file)", where)
        if type(rec) is Msg:
            n += 1
            start_ns = rec[MSG_LOG_TIME] if start_ns is None else min(start_ns, rec[MSG_LOG_TIME])
            ch = channels.get(rec[MSG_CHANNEL])
            if ch is not None:
                _take(roles, ch, rec, n, where)
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            sch = schemas.get(rec.schema_id)
            type_name = sch.name if sch is not None else ""
            seen[rec.topic] = type_name
            if rec.topic in roles.by_topic:
                roles.check_type(rec.topic, type_name, seen, where)
                try:
                    decoder = factory.decoder_for(rec.message_encoding, sch)
                except Exception as e:
                    raise InputError(f"{rec.topic}: cannot read its schema {type_name} ({e})", where) from None
                if decoder is None:
                    enc = sch.encoding if sch is not None else "none"
                    raise InputError(f"{rec.topic}: messages are {rec.message_encoding} with a {enc} schema; pipeloc "
                                     "reads CDR messages with ros2msg schemas", where)
                options = [o for o, _ in roles.by_topic[rec.topic]]
                channels[rec.id] = (rec.topic, type_name, decoder, options)
                roles.streams.setdefault(rec.topic, Stream(rec.topic, type_name))
        elif isinstance(rec, DataEnd):
            pass
        elif isinstance(rec, Footer):
            return seen, (0 if start_ns is None else start_ns)


def _take(roles, ch, rec, n, where):
    topic, type_name, decoder, options = ch
    stream = roles.streams[topic]
    if stream.t and rec[MSG_LOG_TIME] < stream.t[-1]:
        raise InputError(f"{topic}: message {len(stream.t) + 1} is logged at {rec[MSG_LOG_TIME]} ns, before the one "
                         f"before it ({stream.t[-1]} ns): the recording's times go backwards", where)
    try:
        msg = decoder(rec[MSG_DATA])
    except Exception as e:
        raise InputError(f"{topic}: message {len(stream.t) + 1} cannot be decoded as {type_name} "
                         f"({type(e).__name__})", where) from None
    stream.t.append(rec[MSG_LOG_TIME])
    stream.values.append(tuple(roles.read(o, type_name, msg, where, topic) for o in options))


def _arrays(roles, odom, imu, detections, truth, start_ns, seen, where) -> BagStreams:
    def column(topic, option):
        s = roles.streams[topic]
        k = [o for o, _ in roles.by_topic[topic]].index(option)
        values = [v[k] for v in s.values]
        if option != "--detections":
            bad = np.flatnonzero(~np.all(np.isfinite(np.array(values, dtype=np.float64).reshape(len(values), -1)), axis=1))
            if len(bad):
                raise InputError(f"{option} {topic}: message {bad[0] + 1} holds a value that is not a finite number", where)
        return s.times(), values

    ot, ov = column(odom, "--odom")
    ov = np.array(ov, dtype=np.float64).reshape(-1, 4)
    it = iw = None
    if imu is not None:
        it, iv = column(imu, "--imu")
        iw = np.array(iv, dtype=np.float64)
    dt, dv = column(detections, "--detections")
    tt = txy = tyaw = None
    if truth is not None:
        tt, tv = column(truth, "--truth")
        tv = np.array(tv, dtype=np.float64).reshape(-1, 4)
        txy, tyaw = tv[:, :2], tv[:, 3]
    return BagStreams(ot, ov[:, :3], ov[:, 3], it, iw, dt, np.array(dv, dtype=bool), tt, txy, tyaw, int(start_ns),
                      dict(seen))


def iter_raw(path):
    """Every message of a bag in log-time order, as RawMessage (for ``--keep-topics``)."""
    from mcap.reader import make_reader

    with open_input(path, "bag") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            yield RawMessage(
                channel.topic,
                schema.name if schema else "",
                schema.encoding if schema else "",
                bytes(schema.data) if schema else b"",
                channel.message_encoding,
                message.log_time,
                bytes(message.data),
            )


def recording_of(b: BagStreams) -> Recording:
    """The streams steps are cut from: odometry distance, the gyro's heading (or the odometry's), the detector."""
    if b.imu_t is not None:
        head_t, psi, source = b.imu_t, heading_from_rates(b.imu_t, b.imu_wz), "imu"
    else:
        head_t, psi, source = b.odom_t, heading_from_yaw(b.odom_yaw), "odometry"
    return Recording(b.odom_t, odometry_distance(b.odom_xyz), head_t, psi, b.det_t, b.det_on, b.start_ns,
                     b.truth_t, b.truth_xy, b.truth_yaw, source)
