"""Writing and reading pipeloc logs (MCAP, JSON messages; docs/log-format.md).

The writer puts the metadata record and the two map attachments first, then
the maps as Foxglove scenes at time 0, then the time steps in order, so a
reader on a pipe has everything it needs before the first step. Messages go
into zstd-compressed chunks: memory stays constant however long the log.

The reader walks the records in file order (never seeks), so it works the
same on a file and on a non-seekable stream such as stdin. It groups the
messages of one step (same log_time) and hands over each step when the next
one begins. A log that stops early raises :class:`TruncatedLogError` naming
the number of complete steps.

Bytes are deterministic: no wall clock (attachment times are 0), JSON with
sorted keys and ``repr`` floats, the same chunking for the same messages.
"""

from __future__ import annotations

import io
import json
import math
import os
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np
from mcap.exceptions import InvalidMagic
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .. import __version__
from ..errors import InputError, TruncatedLogError
from ..io import open_input
from ..network.mapfile import map_from_bytes, map_hash
from . import schema as S

CHUNK_SIZE = 512 * 1024  # bytes of uncompressed messages per chunk


# ===================================================================== messages
def _stamp(step: int) -> dict:
    return {"sec": int(step), "nsec": 0}


def _quat_z(theta: float) -> dict:
    """Quaternion of a rotation by theta about +z (the map is planar)."""
    h = 0.5 * float(theta)
    return {"x": 0.0, "y": 0.0, "z": math.sin(h), "w": math.cos(h)}


def pose_in_frame(step: int, gx: float, gy: float, theta: float) -> dict:
    """A foxglove.PoseInFrame in frame "map" at step ``step``."""
    return {
        "timestamp": _stamp(step),
        "frame_id": S.FRAME_ID,
        "pose": {"position": {"x": float(gx), "y": float(gy), "z": 0.0}, "orientation": _quat_z(theta)},
    }


def pose_in_frame_json(step: int, gx: float, gy: float, theta: float) -> str:
    """pose_in_frame encoded by a template: the same bytes as dumps(), a quarter of the time.

    Written with every truth and estimate, it is the hottest message of a log.
    """
    x, y, h = float(gx), float(gy), 0.5 * float(theta)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(h)):
        raise ValueError(f"non-finite pose ({gx}, {gy}, {theta})")
    return (
        f'{{"frame_id":"{S.FRAME_ID}","pose":{{"orientation":{{"w":{math.cos(h)!r},"x":0.0,"y":0.0,"z":{math.sin(h)!r}}},'
        f'"position":{{"x":{x!r},"y":{y!r},"z":0.0}}}},"timestamp":{{"nsec":0,"sec":{int(step)}}}}}'
    )


def poses_in_frame_json(step: int, xyt: np.ndarray) -> str:
    """A foxglove.PosesInFrame of particles (M, 3) [x, y, theta], encoded directly.

    Built by a template rather than dicts: it is the one message whose size
    grows with the number of particles. Same number formatting as dumps().
    """
    xyt = np.asarray(xyt, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(xyt)):
        raise ValueError("non-finite particle pose")
    h = 0.5 * xyt[:, 2]
    cols = zip(xyt[:, 0].tolist(), xyt[:, 1].tolist(), np.cos(h).tolist(), np.sin(h).tolist())
    poses = ",".join(
        f'{{"orientation":{{"w":{w!r},"x":0.0,"y":0.0,"z":{z!r}}},"position":{{"x":{x!r},"y":{y!r},"z":0.0}}}}'
        for x, y, w, z in cols
    )
    return f'{{"frame_id":"{S.FRAME_ID}","poses":[{poses}],"timestamp":{{"nsec":0,"sec":{int(step)}}}}}'


_MAP_COLORS = {
    "true": {"r": 0.25, "g": 0.55, "b": 0.95, "a": 1.0},
    "believed": {"r": 1.0, "g": 0.6, "b": 0.1, "a": 1.0},
}


def scene_update(hmap, entity_id: str, map_hash_str: str = "") -> dict:
    """A foxglove.SceneUpdate drawing every link polyline as one LINE_LIST primitive.

    Kept compact: vertices are rounded to the millimetre (the exact map is
    the attachment) and shared between links through ``indices``.
    """
    ptr = hmap.geom_ptr
    xy = np.round(np.asarray(hmap.geom_xy, dtype=np.float64), 3) + 0.0  # + 0.0 turns -0.0 into 0.0
    first = np.ones(len(xy), dtype=bool)
    if len(xy):
        first[ptr[1:] - 1] = False  # a segment starts at every vertex but a link's last
    starts = np.flatnonzero(first)
    uniq, inv = np.unique(xy, axis=0, return_inverse=True) if len(xy) else (np.zeros((0, 2)), np.zeros(0, int))
    inv = np.asarray(inv).reshape(-1)
    idx = np.column_stack([inv[starts], inv[starts + 1]]).reshape(-1)
    points = [{"x": x, "y": y, "z": 0.0} for x, y in uniq.tolist()]
    identity = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    line = {
        "type": 2,  # LINE_LIST
        "pose": identity,
        "thickness": 2.0,
        "scale_invariant": True,
        "points": points,
        "color": _MAP_COLORS.get(entity_id, _MAP_COLORS["true"]),
        "colors": [],
        "indices": idx.tolist(),
    }
    entity = {
        "timestamp": _stamp(0),
        "frame_id": S.FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "map", "value": entity_id}, {"key": "hash", "value": map_hash_str}],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": [line],
        "triangles": [],
        "texts": [],
        "models": [],
    }
    return {"deletions": [], "entities": [entity]}


@lru_cache(maxsize=4)
def _scene_bytes(map_bytes: bytes, entity_id: str) -> bytes:
    # Cached: every trajectory of a simulate run draws the same two maps.
    return S.dumps(scene_update(map_from_bytes(map_bytes, entity_id + ".map"), entity_id, map_hash(map_bytes))).encode()


# ====================================================================== writer
class _CountingSink:
    """Counts the bytes written, so the MCAP writer can ``tell()`` on a pipe."""

    def __init__(self, stream):
        # A raw stream (stdout under PYTHONUNBUFFERED) is written to directly: wrapping it in a
        # BufferedWriter would close it, and with it stdout, when the wrapper is collected.
        self._raw = isinstance(stream, io.RawIOBase)
        self._stream = stream
        self._n = 0

    def write(self, data) -> int:
        n = len(data)
        if self._raw:
            view = memoryview(data)
            while view:
                k = self._stream.write(view)
                view = view[k if k is not None else 0 :]
        else:
            self._stream.write(data)
        self._n += n
        return n

    def tell(self) -> int:
        return self._n

    def flush(self) -> None:
        self._stream.flush()


def log_metadata(metadata: dict, true_map_bytes: bytes, believed_map_bytes: bytes) -> dict:
    """The metadata document of a log: the caller's keys plus format, version and map hashes."""
    doc = dict(metadata)
    doc["format"] = S.LOG_FORMAT
    doc["format_version"] = S.LOG_FORMAT_VERSION
    doc.setdefault("pipeloc_version", __version__)
    doc["maps"] = {
        "true": {"name": S.TRUE_MAP_NAME, "hash": map_hash(true_map_bytes)},
        "believed": {"name": S.BELIEVED_MAP_NAME, "hash": map_hash(believed_map_bytes)},
    }
    return doc


class LogWriter:
    """Writes one pipeloc log to a binary stream (a file, or stdout for a pipe).

    ``metadata`` holds the caller's keys (scenario, seed, trajectory, steps,
    start_pose, ...); format, format_version, pipeloc_version and the map
    hashes are added here. Use as a context manager: the log is finished
    (summary, footer) only when the block ends without an exception, so an
    interrupted log reads as truncated, never as complete.
    """

    def __init__(
        self,
        stream: BinaryIO,
        metadata: dict,
        true_map_bytes: bytes,
        believed_map_bytes: bytes,
        *,
        chunk_size: int = CHUNK_SIZE,
    ):
        self._sink = _CountingSink(stream)
        self._w = Writer(self._sink, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=f"pipeloc/{__version__}; {LIBRARY_IDENTIFIER}")
        self.metadata = log_metadata(metadata, true_map_bytes, believed_map_bytes)
        self._w.add_metadata(S.METADATA_NAME, {S.METADATA_KEY: S.dumps(self.metadata)})
        for name, data in ((S.TRUE_MAP_NAME, true_map_bytes), (S.BELIEVED_MAP_NAME, believed_map_bytes)):
            self._w.add_attachment(create_time=0, log_time=0, name=name, media_type=S.MAP_MEDIA_TYPE, data=bytes(data))
        self._schemas: dict[tuple, int] = {}
        self._channels: dict[tuple, int] = {}
        self._seq: dict[int, int] = {}
        self._last_time = 0
        self._last_step = 0
        self._finished = False
        self._add(S.TOPIC_MAP_TRUE, 0, _scene_bytes(bytes(true_map_bytes), "true"))
        self._add(S.TOPIC_MAP_BELIEVED, 0, _scene_bytes(bytes(believed_map_bytes), "believed"))

    # ------------------------------------------------------------ plumbing
    def _channel(self, topic, schema_name, schema_encoding=S.SCHEMA_ENCODING, schema_data=None, message_encoding=S.MESSAGE_ENCODING):
        key = (topic, schema_name, schema_encoding, message_encoding, schema_data)
        cid = self._channels.get(key)
        if cid is None:
            data = S.schema_bytes(schema_name) if schema_data is None else schema_data
            skey = (schema_name, schema_encoding, data)
            sid = self._schemas.get(skey)
            if sid is None:
                sid = self._schemas[skey] = self._w.register_schema(schema_name, schema_encoding, data)
            cid = self._channels[key] = self._w.register_channel(topic, message_encoding, sid)
            self._seq[cid] = 0
        return cid

    def _add(self, topic: str, log_time: int, data: bytes, cid: int | None = None) -> None:
        if log_time < self._last_time:
            raise ValueError(f"log_time {log_time} before {self._last_time}: messages must be written in time order")
        self._last_time = log_time
        if cid is None:
            cid = self._channel(topic, S.topic_schema(topic))
        seq = self._seq[cid]
        self._seq[cid] = seq + 1
        self._w.add_message(channel_id=cid, log_time=log_time, data=data, publish_time=log_time, sequence=seq & 0xFFFFFFFF)

    # ------------------------------------------------------------- public
    def write_step(self, measurement: dict, truth: dict | None = None) -> None:
        """One time step: the measurement, and the ground truth (and its Foxglove pose) when known."""
        t = int(measurement["step"])
        if t <= self._last_step:
            raise ValueError(f"step {t} written after step {self._last_step}")
        self._last_step = t
        ns = t * S.NS_PER_STEP
        self._add(S.TOPIC_MEASUREMENT, ns, S.dumps(measurement).encode())
        if truth is not None:
            if int(truth["step"]) != t:
                raise ValueError(f"truth of step {truth['step']} written with measurement of step {t}")
            self._add(S.TOPIC_TRUTH, ns, S.dumps(truth).encode())
            self._add(S.TOPIC_TRUTH_POSE, ns, pose_in_frame_json(t, truth["gx"], truth["gy"], truth["theta"]).encode())

    def write_estimate(self, filter_name: str, step: int, estimate_msg: dict, particles_xyt: np.ndarray | None = None) -> None:
        """A filter's estimate of step ``step`` (Estimate.to_message), its pose, and optionally its particles."""
        ns = int(step) * S.NS_PER_STEP
        self._add(S.estimate_topic(filter_name), ns, S.dumps(estimate_msg).encode())
        pose = pose_in_frame_json(step, estimate_msg["gx"], estimate_msg["gy"], estimate_msg["theta"])
        self._add(S.estimate_pose_topic(filter_name), ns, pose.encode())
        if particles_xyt is not None:
            self._add(S.estimate_particles_topic(filter_name), ns, poses_in_frame_json(step, particles_xyt).encode())

    def copy_raw(self, raw) -> None:
        """Pass messages of an input log through unchanged (Step.raw, LogReader.preamble)."""
        for r in raw:
            cid = self._channel(r.topic, r.schema_name, r.schema_encoding, r.schema_data, r.message_encoding)
            self._add(r.topic, r.log_time, r.data, cid)

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._w.finish()
            self._sink.flush()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.finish()
        return False


# ====================================================================== reader
def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


_MEAS_FIELDS = {
    "dx": _finite,
    "bend": lambda v: v is None or _finite(v),
    "turn": lambda v: v is None or _finite(v),
    "z": lambda v: v in ("node", "link"),
}
_POSE_FIELDS = {"gx": _finite, "gy": _finite, "theta": _finite}


@dataclass(frozen=True)
class RawMessage:
    """A message passed through as it is: its channel, schema and bytes."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    log_time: int
    data: bytes

    def decode(self):
        return json.loads(self.data) if self.message_encoding == S.MESSAGE_ENCODING else self.data


@dataclass
class Step:
    """The messages of one time step.

    ``estimates`` maps a filter name to its pipeloc.Estimate message.
    ``raw`` holds every message of the step that write_step does not make
    again from the measurement and truth: estimates (also decoded in
    ``estimates``), their Foxglove poses and particles, unknown topics.
    """

    step: int
    measurement: dict | None = None
    truth: dict | None = None
    estimates: dict = field(default_factory=dict)
    raw: list = field(default_factory=list)


class _ShortRead(Exception):
    pass


class _StrictSource:
    """Reads exactly n bytes or raises _ShortRead: a cut-off log never parses as short records."""

    def __init__(self, stream):
        self._stream = stream
        self.count = 0  # bytes read so far

    def read(self, n: int) -> bytes:
        data = self._stream.read(n) or b""
        if len(data) != n:
            parts, got = [data], len(data)
            while got < n:
                more = self._stream.read(n - got)
                if not more:
                    self.count += got
                    raise _ShortRead()
                parts.append(more)
                got += len(more)
            data = b"".join(parts)
        self.count += n
        return data


_K_SKIP, _K_MEAS, _K_TRUTH, _K_EST, _K_RAW = range(5)


class LogReader:
    """A pipeloc log opened for reading, in file order, on a file or a stream.

    On opening, the metadata record and the map attachments are read (they
    precede every message). ``steps()`` then yields each time step once, in
    order; on a stream it can be iterated only once.
    """

    def __init__(self, source, name: str | None = None):
        self._own = None
        if isinstance(source, (str, os.PathLike)):
            if os.fspath(source) == "-":
                stream, name = sys.stdin.buffer, name or "<stdin>"
            else:
                p = Path(source)
                name = name or os.fspath(p)
                stream = self._own = open_input(p, "log")
        else:
            stream = source
            if name is None:
                name = "<stdin>" if source is getattr(sys.stdin, "buffer", None) else str(getattr(source, "name", "<stream>"))
        self.path = name
        self._source = _StrictSource(stream)
        self._records = StreamReader(self._source, validate_crcs=True, record_size_limit=2**31).records
        self._complete = 0
        self._iterated = False
        self.preamble: list[RawMessage] = []  # messages at time 0 other than the maps
        self._true_map = self._believed_map = None
        try:
            self._read_head()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ records
    def _next(self, first: bool = False):
        try:
            return next(self._records)
        except StopIteration:
            raise self._truncated() from None
        except _ShortRead:
            if first and self._source.count < 8:  # not even the magic
                what = "empty file" if self._source.count == 0 else "too short"
                raise InputError(f"not an MCAP file ({what})", self.path) from None
            raise self._truncated() from None
        except InvalidMagic:
            if first:
                raise InputError("not an MCAP file", self.path) from None
            raise self._truncated() from None
        except CRCValidationError:
            raise InputError(f"corrupt log: checksum mismatch after {self._complete} complete steps", self.path) from None
        except Exception as e:  # McapError, zstandard.ZstdError, struct.error, UnicodeDecodeError, ...
            raise InputError(f"corrupt log after {self._complete} complete steps ({type(e).__name__})", self.path) from None

    def _truncated(self):
        return TruncatedLogError(f"truncated after {self._complete} complete steps", self.path, complete_steps=self._complete)

    def _read_head(self):
        rec = self._next(first=True)
        if not isinstance(rec, Header):
            raise InputError("not an MCAP file (no header)", self.path)
        meta, maps = None, {}
        while meta is None or len(maps) < 2:
            rec = self._next()
            if isinstance(rec, Metadata):
                if rec.name == S.METADATA_NAME and meta is None:
                    meta = self._parse_metadata(rec)
            elif isinstance(rec, Attachment):
                if rec.name in (S.TRUE_MAP_NAME, S.BELIEVED_MAP_NAME):
                    maps.setdefault(rec.name, rec.data)
            elif isinstance(rec, (Schema, Channel, Message, DataEnd, Footer)):
                what = "pipeloc metadata" if meta is None else "map attachments"
                raise InputError(f"not a pipeloc log (no {what} before the first message)", self.path)
        self.metadata = meta
        self.true_map_bytes = maps[S.TRUE_MAP_NAME]
        self.believed_map_bytes = maps[S.BELIEVED_MAP_NAME]
        want = meta.get("maps", {})
        for key, data in (("true", self.true_map_bytes), ("believed", self.believed_map_bytes)):
            h = (want.get(key) or {}).get("hash")
            if h is not None and h != map_hash(data):
                raise InputError(f"corrupt log: attachment {key}.map does not match its hash in the metadata", self.path)

    def _parse_metadata(self, rec) -> dict:
        try:
            doc = json.loads(rec.metadata[S.METADATA_KEY])
        except (KeyError, json.JSONDecodeError, TypeError):
            raise InputError("not a pipeloc log (unreadable pipeloc metadata)", self.path) from None
        if not isinstance(doc, dict) or doc.get("format") != S.LOG_FORMAT:
            raise InputError("not a pipeloc log (metadata format is not pipeloc-log)", self.path)
        v = doc.get("format_version")
        if v != S.LOG_FORMAT_VERSION:
            raise InputError(
                f"log format version {v!r} is not supported (this pipeloc reads version {S.LOG_FORMAT_VERSION})",
                self.path,
            )
        return doc

    # ---------------------------------------------------------------- maps
    @property
    def true_map(self):
        if self._true_map is None:
            self._true_map = map_from_bytes(self.true_map_bytes, f"{self.path}:{S.TRUE_MAP_NAME}")
        return self._true_map

    @property
    def believed_map(self):
        if self._believed_map is None:
            if self.believed_map_bytes == self.true_map_bytes:
                self._believed_map = self.true_map
            else:
                self._believed_map = map_from_bytes(self.believed_map_bytes, f"{self.path}:{S.BELIEVED_MAP_NAME}")
        return self._believed_map

    @property
    def complete_steps(self) -> int:
        """Steps handed over so far."""
        return self._complete

    # --------------------------------------------------------------- steps
    def steps(self) -> Iterator[Step]:
        """Yield the time steps in order; raise TruncatedLogError if the log stops early."""
        if self._iterated:
            raise RuntimeError("a log is read once; open it again to read it again")
        self._iterated = True
        schemas: dict[int, Schema] = {}
        channels: dict[int, tuple] = {}
        cur: Step | None = None
        ended = False
        try:
            while True:
                rec = self._next()
                if isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        raise InputError(f"corrupt log: message on unknown channel {rec.channel_id}", self.path)
                    kind, topic, arg = ch
                    t, rem = divmod(rec.log_time, S.NS_PER_STEP)
                    if rem:
                        raise InputError(f"{topic}: log_time {rec.log_time} ns is not a whole step", self.path)
                    if t == 0:
                        if cur is not None:
                            raise InputError(f"messages out of order: {topic} at time 0 after step {cur.step}", self.path)
                        if kind != _K_SKIP:
                            self.preamble.append(self._raw(arg, rec))
                        continue
                    if cur is None or t != cur.step:
                        if cur is not None:
                            if t < cur.step:
                                raise InputError(f"messages out of order: step {t} after step {cur.step}", self.path)
                            yield self._finish_step(cur)
                        cur = Step(t)
                    if kind == _K_MEAS:
                        cur.measurement = self._decode(rec, topic, t, _MEAS_FIELDS)
                    elif kind == _K_TRUTH:
                        cur.truth = self._decode(rec, topic, t, _POSE_FIELDS)
                    elif kind == _K_EST:
                        cur.estimates[arg[1]] = self._decode(rec, topic, t, _POSE_FIELDS)
                        cur.raw.append(self._raw(arg[0], rec))
                    elif kind == _K_RAW:
                        cur.raw.append(self._raw(arg, rec))
                elif isinstance(rec, Channel):
                    sch = schemas.get(rec.schema_id)
                    channels[rec.id] = self._classify(rec, sch)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, DataEnd):
                    ended = True
                    if cur is not None:
                        yield self._finish_step(cur)
                        cur = None
                elif isinstance(rec, Footer):
                    if not ended:
                        raise InputError("corrupt log: footer without data end", self.path)
                    # The magic after the footer must be there too.
                    try:
                        next(self._records)
                    except StopIteration:
                        pass
                    except (_ShortRead, InvalidMagic):
                        raise self._truncated() from None
                    return
        finally:
            self.close()

    def _classify(self, ch: Channel, sch: Schema | None):
        chan = (
            ch.topic,
            sch.name if sch else "",
            sch.encoding if sch else "",
            sch.data if sch else b"",
            ch.message_encoding,
        )
        topic = ch.topic
        if topic == S.TOPIC_MEASUREMENT:
            return (_K_MEAS, topic, chan)
        if topic == S.TOPIC_TRUTH:
            return (_K_TRUTH, topic, chan)
        if topic in (S.TOPIC_TRUTH_POSE, S.TOPIC_MAP_TRUE, S.TOPIC_MAP_BELIEVED):
            return (_K_SKIP, topic, chan)  # made again by the writer from truth and maps
        if topic.startswith(S.ESTIMATE_PREFIX):
            return (_K_EST, topic, (chan, topic[len(S.ESTIMATE_PREFIX) :]))
        return (_K_RAW, topic, chan)

    @staticmethod
    def _raw(chan, rec: Message) -> RawMessage:
        topic, sname, senc, sdata, menc = chan
        return RawMessage(topic, sname, senc, sdata, menc, rec.log_time, rec.data)

    def _decode(self, rec: Message, topic: str, t: int, fields: dict) -> dict:
        try:
            doc = json.loads(rec.data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise InputError(f"step {t}: message on {topic} is not valid JSON", self.path) from None
        if not isinstance(doc, dict) or doc.get("step") != t:
            raise InputError(f"step {t}: message on {topic} does not belong to step {t}", self.path)
        # The fields the filters and the scoring read: checked here, so a corrupt log is one line.
        for key, check in fields.items():
            if not check(doc.get(key)):
                raise InputError(f"corrupt log: step {t}: {topic}: {key} = {doc.get(key)!r} is not valid", self.path)
        return doc

    def _finish_step(self, step: Step) -> Step:
        if step.measurement is None:
            raise InputError(f"step {step.step} has no {S.TOPIC_MEASUREMENT} message", self.path)
        self._complete += 1
        return step

    # ------------------------------------------------------------- closing
    def close(self) -> None:
        if self._own is not None:
            self._own.close()
            self._own = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def open_log(source, name: str | None = None) -> LogReader:
    """Open a pipeloc log: a path, "-" for stdin, or a binary stream (file, pipe)."""
    return LogReader(source, name)
