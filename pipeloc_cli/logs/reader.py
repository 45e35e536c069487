"""Reading a pipeloc log (docs/log-format.md), in file order, on a file or a stream.

The reader walks the records in file order (never seeks), so it works the
same on a file and on a non-seekable stream such as stdin; sizes are checked
before anything is allocated (:mod:`.records`). It groups the messages of
one step (same log_time) and hands over each step when the next one begins;
steps must be 1, 2, 3, ... with none missing. A log that stops early raises
:class:`TruncatedLogError` naming the number of complete steps; bytes after
its end (two logs concatenated) are refused.
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from mcap.exceptions import InvalidMagic, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Metadata, Schema
from mcap.stream_reader import CRCValidationError
from orjson import dumps as _oj_dumps, loads as _oj_loads

from .. import jsonio
from ..errors import InputError, TruncatedLogError
from ..io import open_input
from ..network.mapfile import map_from_bytes, map_hash
from ..network.model import HybridPose
from . import schema as S
from .records import (MSG_CHANNEL, MSG_DATA, MSG_LOG_TIME, RECORD_LIMIT, Batch, Corrupt, Msg, ShortRead, StrictSource,
                      TrailingData, records)

MAX_CHANNELS = 10_000  # channels (topics) of one log
MAX_MESSAGES_PER_STEP = 100_000  # messages of one step: a handful per filter in a pipeloc log


_isfinite = math.isfinite


def _finite(v) -> bool:
    """A number the filters can take as a finite float: not a bool, not NaN or infinite, not an integer
    beyond the float range."""
    t = type(v)
    if t is float:  # the common case first
        return _isfinite(v)
    if not isinstance(v, (int, float)) or t is bool:
        return False
    try:
        return _isfinite(v)
    except OverflowError:  # an integer too large for a float (float() would raise where the filters read it)
        return False


def _bad_measurement(doc: dict) -> str | None:
    """The first key of a measurement message the filters cannot read, or None."""
    g = doc.get
    dx, bend, turn, z = g("dx"), g("bend"), g("turn"), g("z")
    # A step's usual message, tested without a call per field (this runs every step); the rest field by field.
    if (type(dx) is float and (type(bend) is float or bend is None) and (type(turn) is float or turn is None)
            and _isfinite(dx) and (bend is None or _isfinite(bend)) and (turn is None or _isfinite(turn))
            and (z == "link" or z == "node")):
        return None
    if not _finite(dx):
        return "dx"
    if bend is not None and not _finite(bend):
        return "bend"
    if turn is not None and not _finite(turn):
        return "turn"
    if z != "node" and z != "link":
        return "z"
    return None


def _bad_pose(doc: dict) -> str | None:
    """The first key of a truth's or an estimate's global pose that the scoring cannot read, or None."""
    g = doc.get
    gx, gy, theta = g("gx"), g("gy"), g("theta")
    if type(gx) is float and type(gy) is float and type(theta) is float and _isfinite(gx) and _isfinite(gy) \
            and _isfinite(theta):  # the usual message, without a call per field
        return None
    if not _finite(gx):
        return "gx"
    if not _finite(gy):
        return "gy"
    if not _finite(theta):
        return "theta"
    return None


def _usual(data: bytes, t: int, bad_key) -> dict | None:
    """A step's message read in one call where it is the usual one: a dict of step ``t`` whose fields pass
    ``bad_key`` and that orjson writes back to the same bytes (:func:`jsonio.loads` takes orjson's reading
    then). None otherwise: :meth:`LogReader._decode` reads it, or names what is wrong with it."""
    try:
        doc = _oj_loads(data)
    except ValueError:  # orjson's JSONDecodeError is one
        return None
    if type(doc) is dict and doc.get("step") == t and bad_key(doc) is None and _oj_dumps(doc) == data:
        return doc
    return None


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


@dataclass(init=False, slots=True)
class Step:
    """The messages of one time step.

    ``estimates`` maps a filter name to its pipeloc.Estimate message.
    ``raw`` holds every message of the step that write_step does not write
    from the measurement and truth: estimates (also decoded in
    ``estimates``), their Foxglove poses and particles, unknown topics.
    ``time_ns`` is the step's log time; on a recording's clock, ``leading``
    holds the other messages logged after the step before and up to this
    step's time (a recording's own topics), to be written before the step.
    ``encoded`` holds the measurement's, the truth's and the truth's
    Foxglove pose's messages as the log holds them (None where it has
    none), for a writer to copy through (``LogWriter.write_step``) instead
    of encoding them again; it does not follow changes made to the dicts.
    """

    step: int
    measurement: dict | None
    truth: dict | None
    estimates: dict
    raw: list
    time_ns: int  # the step's log_time
    leading: list  # on a recording's clock: messages logged since the step before
    encoded: list  # [measurement, truth, truth pose]: the messages as the log holds them (JSON bytes)

    def __init__(self, step: int, measurement: dict | None = None, truth: dict | None = None, estimates=None,
                 raw=None, time_ns: int = 0, leading=None, encoded=None):
        self.step, self.measurement, self.truth, self.time_ns = step, measurement, truth, time_ns
        self.estimates = {} if estimates is None else estimates
        self.raw = [] if raw is None else raw
        self.leading = [] if leading is None else leading
        self.encoded = [None, None, None] if encoded is None else encoded


_K_SKIP, _K_MEAS, _K_TRUTH, _K_EST, _K_RAW, _K_TRUTH_POSE = range(6)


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
        self._source = StrictSource(stream)
        self._records = records(self._source, batches=True)
        self._complete = 0
        self._iterated = False
        self.time_origin: int | None = None  # the origin of a recording's clock (format version 2); None: step clock
        self.preamble: list[RawMessage] = []  # messages at time 0 (the time origin) other than the maps
        self.trailer: list[RawMessage] = []  # on a recording's clock: messages logged after the last step
        self._cur: Step | None = None
        self._pending: list[RawMessage] = []
        self._last_ns: int | None = None
        self._last_step_no = 0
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
        except ShortRead:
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
        except TrailingData:
            raise InputError(
                "data after the end of the log (two logs concatenated?): give each log as a file of its own", self.path
            ) from None
        except Corrupt as e:
            raise InputError(f"corrupt log after {self._complete} complete steps: {e}", self.path) from None
        except RecordLengthLimitExceeded:
            raise InputError(
                f"corrupt log after {self._complete} complete steps: a record declares more than "
                f"{RECORD_LIMIT >> 20} MiB", self.path) from None
        except Exception as e:  # McapError, zstandard.ZstdError, struct.error, UnicodeDecodeError, ...
            raise InputError(f"corrupt log after {self._complete} complete steps ({type(e).__name__})", self.path) from None

    def _truncated(self):
        return TruncatedLogError(f"truncated after {self._complete} complete steps", self.path, complete_steps=self._complete)

    def _read_head(self):
        rec = self._next(first=True)
        if not isinstance(rec, Header):
            raise InputError("not an MCAP file (no header)", self.path)
        meta, maps = None, {}
        hint = "; it is a ROS 2 bag: pipeloc import-log makes a log of it" if rec.profile == "ros2" else ""
        while meta is None or len(maps) < 2:
            rec = self._next()
            if isinstance(rec, Metadata):
                if rec.name == S.METADATA_NAME and meta is None:
                    meta = self._parse_metadata(rec)
            elif isinstance(rec, Attachment):
                if rec.name in (S.TRUE_MAP_NAME, S.BELIEVED_MAP_NAME):
                    maps.setdefault(rec.name, rec.data)
            elif isinstance(rec, (Schema, Channel, Msg, Chunk, DataEnd, Footer)) or (type(rec) is Batch and rec):
                what = "pipeloc metadata" if meta is None else "map attachments"
                raise InputError(f"not a pipeloc log (no {what} before the first message){hint}", self.path)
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
        except (KeyError, TypeError, ValueError, RecursionError):
            raise InputError("not a pipeloc log (unreadable pipeloc metadata)", self.path) from None
        if not isinstance(doc, dict) or doc.get("format") != S.LOG_FORMAT:
            raise InputError("not a pipeloc log (metadata format is not pipeloc-log)", self.path)
        v = doc.get("format_version")
        if isinstance(v, bool) or v not in S.LOG_FORMAT_VERSIONS:
            versions = " and ".join(str(x) for x in S.LOG_FORMAT_VERSIONS)
            raise InputError(f"log format version {v!r} is not supported (this pipeloc reads versions {versions})",
                             self.path)
        origin = doc.get("time_origin_ns")
        recording = doc.get("time_base") == S.TIME_BASE_RECORDING
        if (v == S.LOG_FORMAT_VERSION_RECORDING) != recording or (
            recording and (isinstance(origin, bool) or not isinstance(origin, int) or origin < 0)
        ):
            raise InputError(f"not a pipeloc log (format version {v} with time_base {doc.get('time_base')!r} "
                             f"and time_origin_ns {origin!r})", self.path)
        self.time_origin = origin if recording else None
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

    def start_pose(self, needed_by: str | None = None) -> HybridPose | None:
        """The start pose of the metadata, a pose of the believed map, or None when the log has none.

        With ``needed_by`` (what needs it, for the message) a missing or
        unusable start pose is an InputError instead of None.
        """
        sp = self.metadata.get("start_pose")
        try:
            pose = HybridPose(sp["element"] == "node", int(sp["index"]), float(sp["x"]), int(sp["d"]))
        except (TypeError, KeyError, ValueError):
            pose = None
        if pose is not None and not self.believed_map.has_pose(pose):
            if needed_by is None:
                return None
            raise InputError(f"start_pose {sp} is not a pose of the believed map", self.path)
        if pose is None and needed_by is not None:
            raise InputError(f"log metadata has no usable start_pose (needed by {needed_by})", self.path)
        return pose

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
        step_clock = self.time_origin is None
        group = self._group_steps if step_clock else self._group_recording
        ended = False
        try:
            while True:
                rec = self._next()
                kind = type(rec)
                if kind is Batch or kind is Msg:  # a chunk's records (looped over here), or a message
                    for r in rec if kind is Batch else (rec,):
                        if type(r) is Msg:
                            ch = channels.get(r[MSG_CHANNEL])
                            if ch is None:
                                raise InputError(f"corrupt log: message on unknown channel {r[MSG_CHANNEL]}", self.path)
                            cur = self._cur
                            if step_clock and cur is not None and r[MSG_LOG_TIME] == cur.time_ns:
                                # the rest of the step being read: nothing to check of its time
                                k = ch[0]
                                # The two messages a step has besides its measurement; neither adds to the step's
                                # raw messages, so MAX_MESSAGES_PER_STEP (_add's) does not count them.
                                if k == _K_TRUTH_POSE:
                                    cur.encoded[2] = r[MSG_DATA]
                                    continue
                                if k == _K_TRUTH:
                                    data = r[MSG_DATA]
                                    doc = _usual(data, cur.step, _bad_pose)
                                    cur.truth = self._decode(r, ch[1], cur.step, _bad_pose) if doc is None else doc
                                    cur.encoded[1] = data
                                    continue
                                if k != _K_MEAS:
                                    self._add(cur, *ch, r)
                                    continue
                            elif step_clock and cur is not None and ch[0] == _K_MEAS and \
                                    r[MSG_LOG_TIME] == cur.time_ns + S.NS_PER_STEP:
                                # The next step's measurement: _group_steps's checks all pass but for the step
                                # before's completeness (_finish_step's) and the message itself (the usual one).
                                t, data = cur.step + 1, r[MSG_DATA]
                                doc = _usual(data, t, _bad_measurement)
                                if doc is not None:
                                    done = self._finish_step(cur)
                                    self._last_step_no = t
                                    self._cur = Step(t, doc, None, None, None, r[MSG_LOG_TIME], None, [data, None, None])
                                    yield done
                                    continue
                            done = group(*ch, r)
                            if done is not None:
                                yield done
                        else:
                            self._declare(r, schemas, channels)
                elif isinstance(rec, (Channel, Schema)):
                    self._declare(rec, schemas, channels)
                elif isinstance(rec, DataEnd):
                    ended = True
                    if self._cur is not None:
                        done, self._cur = self._cur, None
                        yield self._finish_step(done)
                    self.trailer, self._pending = self._pending, []
                elif isinstance(rec, Footer):
                    if not ended:
                        raise InputError("corrupt log: footer without data end", self.path)
                    # The magic after the footer must be there too, and nothing after it.
                    try:
                        next(self._records)
                    except StopIteration:
                        return
                    except (ShortRead, InvalidMagic):
                        raise self._truncated() from None
                    except TrailingData:
                        raise InputError(
                            "data after the end of the log (two logs concatenated?): give each log as a file of its own",
                            self.path,
                        ) from None
                    raise InputError("corrupt log: records after the footer", self.path)
        finally:
            self.close()

    def _declare(self, rec, schemas: dict, channels: dict) -> None:
        """A channel or a schema, kept for the messages that follow."""
        if isinstance(rec, Channel):
            channels[rec.id] = self._classify(rec, schemas.get(rec.schema_id))
            if len(channels) > MAX_CHANNELS:
                raise InputError(f"corrupt log: more than {MAX_CHANNELS} channels", self.path)
        else:
            schemas[rec.id] = rec
            if len(schemas) > MAX_CHANNELS:
                raise InputError(f"corrupt log: more than {MAX_CHANNELS} schemas", self.path)

    def _add(self, cur: Step, kind, topic, arg, rec) -> None:
        if len(cur.raw) >= MAX_MESSAGES_PER_STEP:
            raise InputError(f"corrupt log: step {cur.step} has more than {MAX_MESSAGES_PER_STEP} messages", self.path)
        if kind == _K_TRUTH:
            cur.truth = self._decode(rec, topic, cur.step, _bad_pose)
            cur.encoded[1] = rec[MSG_DATA]
        elif kind == _K_TRUTH_POSE:
            cur.encoded[2] = rec[MSG_DATA]
        elif kind == _K_EST:
            cur.estimates[arg[1]] = self._decode(rec, topic, cur.step, _bad_pose)
            cur.raw.append(self._raw(arg[0], rec))
        elif kind == _K_RAW:
            cur.raw.append(self._raw(arg, rec))

    def _group_steps(self, kind, topic, arg, rec) -> Step | None:
        """The step clock: a message belongs to step log_time / NS_PER_STEP. Returns a finished step."""
        t, rem = divmod(rec[MSG_LOG_TIME], S.NS_PER_STEP)
        if rem:
            raise InputError(f"{topic}: log_time {rec[MSG_LOG_TIME]} ns is not a whole step", self.path)
        cur, done = self._cur, None
        if t == 0:
            if cur is not None:
                raise InputError(f"messages out of order: {topic} at time 0 after step {cur.step}", self.path)
            if kind != _K_SKIP and kind != _K_TRUTH_POSE:
                self.preamble.append(self._raw(arg, rec))
            return None
        if cur is None or t != cur.step:
            if cur is not None:
                if t < cur.step:
                    raise InputError(f"messages out of order: step {t} after step {cur.step}", self.path)
                done = self._finish_step(cur)
            last = self._last_step_no
            if t != last + 1:
                follows = f"step {t} follows step {last}" if last else f"the first step is {t}"
                raise InputError(f"step {last + 1} is missing ({follows})", self.path)
            self._last_step_no = t
            cur = self._cur = Step(t, time_ns=t * S.NS_PER_STEP)
        if kind == _K_MEAS:
            data = rec[MSG_DATA]
            doc = _usual(data, t, _bad_measurement)
            cur.measurement = self._decode(rec, topic, t, _bad_measurement) if doc is None else doc
            cur.encoded[0] = data
        else:
            self._add(cur, kind, topic, arg, rec)
        return done

    def _group_recording(self, kind, topic, arg, rec) -> Step | None:
        """A recording's clock: a step begins with its measurement; the messages logged since the
        step before lead into it (``leading``). Returns a finished step."""
        T, cur, done = rec[MSG_LOG_TIME], self._cur, None
        if cur is not None and T > cur.time_ns:  # nothing more can come at the step's time
            done, cur = self._finish_step(cur), None
            self._cur = None
        last = self._last_ns
        if kind == _K_MEAS:
            if last is not None and T <= last:
                raise InputError(f"messages out of order: a measurement at {T} ns after a step at {last} ns", self.path)
            doc = self._decode(rec, topic, None, _bad_measurement)
            t = doc["step"]
            prev = self._last_step_no
            if isinstance(t, bool) or not isinstance(t, int) or t <= prev:
                raise InputError(f"{topic} at {T} ns: step {t!r} does not follow step {prev}", self.path)
            if t != prev + 1:
                follows = f"step {t} follows step {prev}" if prev else f"the first step is {t}"
                raise InputError(f"step {prev + 1} is missing ({follows})", self.path)
            self._cur = Step(t, measurement=doc, time_ns=T, leading=self._pending, encoded=[rec[MSG_DATA], None, None])
            self._pending, self._last_ns, self._last_step_no = [], T, t
        elif cur is not None:  # at the step's own time
            self._add(cur, kind, topic, arg, rec)
        elif last is None and T <= self.time_origin:
            if kind != _K_SKIP and kind != _K_TRUTH_POSE:
                self.preamble.append(self._raw(arg, rec))
        elif last is not None and T <= last:
            raise InputError(f"messages out of order: {topic} at {T} ns after the step at {last} ns", self.path)
        elif kind in (_K_TRUTH, _K_EST):
            raise InputError(f"{topic} at {T} ns has no measurement at its time", self.path)
        elif kind == _K_RAW:
            if len(self._pending) >= MAX_MESSAGES_PER_STEP:
                raise InputError(f"corrupt log: more than {MAX_MESSAGES_PER_STEP} messages between two steps", self.path)
            self._pending.append(self._raw(arg, rec))
        return done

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
        if topic == S.TOPIC_TRUTH_POSE:  # written again with the truth (Step.encoded)
            return (_K_TRUTH_POSE, topic, chan)
        if topic in (S.TOPIC_MAP_TRUE, S.TOPIC_MAP_BELIEVED):
            return (_K_SKIP, topic, chan)  # made again by the writer from the maps
        if topic.startswith(S.ESTIMATE_PREFIX):
            return (_K_EST, topic, (chan, topic[len(S.ESTIMATE_PREFIX) :]))
        return (_K_RAW, topic, chan)

    @staticmethod
    def _raw(chan, rec: Msg) -> RawMessage:
        topic, sname, senc, sdata, menc = chan
        return RawMessage(topic, sname, senc, sdata, menc, rec[MSG_LOG_TIME], rec[MSG_DATA])

    def _decode(self, rec: Msg, topic: str, t: int | None, bad_key) -> dict:
        """A message of step t (None: the step is the message's own ``step``), its key fields checked
        (``bad_key(doc)``: the first unusable one, or None)."""
        try:
            doc = jsonio.loads(rec[MSG_DATA])
        except (ValueError, RecursionError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            raise InputError(f"step {t}: message on {topic} is not valid JSON", self.path) from None
        if t is None and isinstance(doc, dict):
            t = doc.get("step")
        if not isinstance(doc, dict) or doc.get("step") != t:
            raise InputError(f"step {t}: message on {topic} does not belong to step {t}", self.path)
        # The fields the filters and the scoring read: checked here, so a corrupt log is one line.
        key = bad_key(doc)
        if key is not None:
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
