"""Writing a pipeloc log (MCAP, JSON messages; docs/log-format.md).

The writer puts the metadata record and the two map attachments first, then
the maps as Foxglove scenes at time 0, then the time steps in order, so a
reader on a pipe has everything it needs before the first step. Messages go
into zstd-compressed chunks: memory stays constant however long the log.

Bytes are deterministic: no wall clock (attachment times are 0), JSON with
sorted keys and ``repr`` floats, the same chunking for the same messages.

Metadata ``time_base: recording`` (with ``time_origin_ns``) writes a log on
a recording's clock, format version 2: the maps at the origin, each step at
the time the caller gives (docs/log-format.md, "Time base").
"""

from __future__ import annotations

import io
import struct
import sys
import weakref
import zlib
from array import array
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from .. import __version__
from ..jsonio import dumps_flat
from ..network.mapfile import map_hash
from . import schema as S
from .foxglove import pose_in_frame_json, poses_in_frame_json, scene_bytes

CHUNK_SIZE = 512 * 1024  # bytes of uncompressed messages per chunk
_HELD_MESSAGES = 1024  # messages held back before they go into the chunk's buffer
_OP_MESSAGE = int(Opcode.MESSAGE)  # a plain int: an enum member's lookup costs as much as the record's packing
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # a Message record's opcode, length, channel, sequence, log and publish times
_MESSAGE_HEAD_DTYPE = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                                ("log_time", "<u8"), ("publish_time", "<u8")])  # the same, packed: 31 bytes
_HEAD_BYTES = np.dtype(f"V{_MESSAGE_HEAD_DTYPE.itemsize}")  # a head as 31 plain bytes (tolist(): bytes objects)
# zstd level of the chunks: on a log's chunks level 1 compresses in half the time of the library's level 3
# and 9 % smaller; with a hash table of 2^12 entries (level 1's has 2^14), whose 16 KiB stay in the
# processor's first cache, a tenth faster again and 1-3 % smaller (docs/benchmarks.md, "Log I/O").
ZSTD_LEVEL = 1
ZSTD_HASH_LOG = 12
_BIG_ENDIAN = sys.byteorder == "big"


def zstd_compressor() -> zstandard.ZstdCompressor:
    """The compressor of a log's chunks: zstd at ZSTD_LEVEL with a hash table of 2^ZSTD_HASH_LOG entries."""
    return zstandard.ZstdCompressor(
        compression_params=zstandard.ZstdCompressionParameters.from_level(ZSTD_LEVEL, hash_log=ZSTD_HASH_LOG))


class _FlatIndex(MessageIndex):
    """A chunk's message index for one channel, its entries a flat array of 64-bit words (time, offset, time,
    offset, ...): MessageIndex.write's bytes, which it writes as two calls per message, in one write of the
    array's own bytes (appending two words costs a third of a tuple's append and its later pack)."""

    def __init__(self, channel_id: int):
        super().__init__(channel_id=channel_id, records=array("Q"))

    def write(self, stream) -> None:
        words = self.records
        if _BIG_ENDIAN:  # MCAP is little-endian
            words = array("Q", words)
            words.byteswap()
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(words) * 8)
        stream.write(words.tobytes())
        stream.finish_record()


class _Messages:
    """Appends Message records to the mcap Writer's open chunk: the bytes its ``add_message`` writes.

    ``add_message`` builds a record object and writes it field by field, some 15 Python calls a message.
    This holds the messages back, a thousand or so at a time or a chunk's worth of bytes (and no longer
    than until anything else is written into the chunk: :meth:`sync`), then writes them together: their sequence numbers, record heads,
    index entries and chunk boundaries computed over arrays, their records put into the chunk's buffer in
    one write a chunk, with the statistics and index the library keeps. It reaches into the writer's
    private state, so it checks that state first and, if the library's layout is not the one known here,
    leaves every message to ``add_message`` (tests/test_logs.py compares the bytes).
    """

    def __init__(self, w: Writer):
        self._w = w
        self._seqs: dict[int, int] = {}  # each channel's messages so far, where add_message writes them
        try:
            self._stats = w._Writer__statistics
            self._chunk = w._Writer__chunk_builder
            self._finalize = w._Writer__maybe_finalize_chunk
            self._chunk_size = int(w._Writer__chunk_size)
            ok = (isinstance(self._chunk.message_indices, dict) and hasattr(self._stats, "channel_message_counts")
                  and self._chunk.count == self._chunk.record_writer._buffer.tell())
        except (AttributeError, TypeError):
            ok = False
        self.fast = ok
        self._cids: list = []  # the channels of the messages not yet in the chunk, in order
        self._datas: list = []  # their data
        self._times: list = []  # their times: (t, how many of them) for each call of add
        self._held_bytes = 0  # the size of their data

    def add(self, t: int, cids: list, datas: list) -> None:
        """add_message(channel_id=cid, log_time=t, publish_time=t, data=data, sequence=n) for each cid and data
        of ``cids`` and ``datas`` in order, n counting the channel's messages from 0: messages in time order
        (LogWriter checks)."""
        if not self.fast:
            seqs = self._seqs
            for cid, data in zip(cids, datas):
                seq = seqs.get(cid, 0)
                seqs[cid] = seq + 1
                self._w.add_message(channel_id=cid, log_time=t, data=data, publish_time=t, sequence=seq & 0xFFFFFFFF)
            return
        if not cids:
            return
        self._cids += cids
        self._datas += datas
        self._times.append((t, len(cids)))
        self._held_bytes += sum(map(len, datas))
        # At most a chunk's worth of bytes held (large messages: a chunk ends at each), or _HELD_MESSAGES
        if len(self._cids) >= _HELD_MESSAGES or self._held_bytes > self._chunk_size:
            self.sync()

    def sync(self) -> None:
        """Write the messages held back into the chunk, before the library writes into it."""
        datas = self._datas
        if not datas:
            return
        n = len(datas)
        cids = np.array(self._cids, np.uint16)  # MCAP's channel ids: 16 bits, which numpy sorts by radix
        sizes = np.fromiter(map(len, datas), np.int64, n)
        ts, ks = zip(*self._times)
        times = np.array(ts, np.uint64).repeat(ks)
        self._cids, self._datas, self._times, self._held_bytes = [], [], [], 0
        st, cb = self._stats, self._chunk
        if st.message_count == 0:
            st.message_start_time = ts[0]
        st.message_end_time = ts[-1]
        st.message_count += n
        # Each channel's messages in order (a stable sort), its sequence numbers counting on from the library's.
        order = cids.argsort(kind="stable")
        by_channel = cids[order]
        cuts = [0, *(np.flatnonzero(by_channel[1:] != by_channel[:-1]) + 1).tolist(), n]
        seqs = np.empty(n, np.int64)
        counts = st.channel_message_counts
        groups = []
        for a, b in zip(cuts[:-1], cuts[1:]):
            cid = int(by_channel[a])
            seq0 = counts[cid]
            counts[cid] = seq0 + (b - a)
            seqs[order[a:b]] = np.arange(seq0, seq0 + (b - a))
            groups.append((cid, order[a:b]))
        heads = np.empty(n, _MESSAGE_HEAD_DTYPE)
        heads["opcode"] = _OP_MESSAGE
        heads["length"] = sizes + (_MESSAGE_HEAD.size - 9)
        heads["channel"] = cids
        heads["sequence"] = seqs & 0xFFFFFFFF
        heads["log_time"] = times
        heads["publish_time"] = times
        step = _MESSAGE_HEAD.size
        pieces = [b""] * (2 * n)
        pieces[0::2] = heads.view(_HEAD_BYTES).tolist()  # each head as bytes, in one call
        pieces[1::2] = datas
        # Each message's place in its chunk; a chunk ends after the message that takes it past its size.
        ends = (sizes + step).cumsum()
        limit, i = self._chunk_size, 0
        while i < n:
            buffer = cb.record_writer._buffer  # a new one after each chunk
            pos0 = buffer.tell()
            before = int(ends[i - 1]) if i else 0
            j = i + int(ends[i:].searchsorted(limit - pos0 + before, side="right"))  # the chunk's last
            last = min(j, n - 1)
            buffer.write(b"".join(pieces[2 * i : 2 * last + 2]))
            if cb.num_messages == 0:
                cb.message_start_time = int(times[i])
            cb.message_end_time = int(times[last])
            cb.num_messages += last - i + 1
            offsets = (ends - (sizes + step)) + (pos0 - before)  # the records' offsets in this chunk
            indices, here = cb.message_indices, []
            for cid, at in groups:
                at = at[(at >= i) & (at <= last)]
                if len(at):
                    here.append((int(at[0]), cid, at))
            for _, cid, at in sorted(here):  # a chunk's indices in the order of their channels' first messages
                words = np.empty(2 * len(at), np.uint64)
                words[0::2] = times[at]
                words[1::2] = offsets[at]
                index = indices.get(cid)
                if index is None:
                    index = indices[cid] = _FlatIndex(cid)
                index.records.frombytes(words.tobytes())
            if j <= last:  # the library's test of the chunk's size after every message
                self._finalize()
            i = last + 1


class _Chunks:
    """Finalizes the mcap Writer's chunks as its own ``__finalize_chunk`` does, compressing them with ``compress``.

    The library compresses a chunk with ``zstandard.compress`` at zstd's default level 3 and has no setting
    for it. This is its finalize step line for line with another compressor (tests/test_logs.py holds it to
    the library's bytes given the library's compressor). Like :class:`_Messages` it reaches into the
    writer's private state: where that state is not the layout known here it leaves the library's own.
    """

    def __init__(self, w: Writer, compress=None):
        """``compress``: :func:`zstd_compressor`'s unless given."""
        self.installed = False
        try:
            self._cb = w._Writer__chunk_builder
            self._stats = w._Writer__statistics
            self._crcs = bool(w._Writer__enable_crcs)
            self._writer = weakref.ref(w)  # the writer holds this object's finalize: no cycle to keep both alive
            self._stream = w._Writer__stream
            self._rb = w._Writer__record_builder
            self._indices = w._Writer__chunk_indices
            self._message_index = bool(w._Writer__index_types & IndexType.MESSAGE)
            ok = (w._Writer__compression == CompressionType.ZSTD and callable(w._Writer__finalize_chunk)
                  and callable(w._Writer__flush) and isinstance(self._indices, list) and hasattr(self._rb, "count")
                  and all(hasattr(self._cb, a) for a in ("end", "reset", "num_messages", "message_indices",
                                                          "message_start_time", "message_end_time"))
                  and hasattr(self._stats, "chunk_count"))
        except (AttributeError, TypeError):
            ok = False
        if ok:
            self._compress = compress or zstd_compressor().compress
            w._Writer__finalize_chunk = self.finalize  # the writer calls self.__finalize_chunk(): this, first
            self.installed = True

    def finalize(self) -> None:
        cb = self._cb
        if not cb or cb.num_messages == 0:
            return
        self._stats.chunk_count += 1
        chunk_data = cb.end()
        compressed = self._compress(chunk_data)
        chunk = Chunk(compression="zstd", data=compressed, message_start_time=cb.message_start_time,
                      message_end_time=cb.message_end_time,
                      uncompressed_crc=zlib.crc32(chunk_data) if self._crcs else 0, uncompressed_size=len(chunk_data))
        rb, flush = self._rb, self._writer()._Writer__flush
        flush()
        chunk_start_offset = self._stream.tell()
        chunk.write(rb)
        index = ChunkIndex(message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
                           chunk_start_offset=chunk_start_offset, chunk_length=rb.count, message_index_offsets={},
                           message_index_length=0, compression=chunk.compression, compressed_size=len(compressed),
                           uncompressed_size=chunk.uncompressed_size)
        flush()
        message_index_start_offset = self._stream.tell()
        if self._message_index:
            for cid, mi in cb.message_indices.items():
                index.message_index_offsets[cid] = message_index_start_offset + rb.count
                mi.write(rb)
        index.message_index_length = rb.count
        flush()
        self._indices.append(index)
        cb.reset()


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


def recording_origin(metadata: dict) -> int | None:
    """The origin (ns) of a log on a recording's clock, None for the step clock."""
    if metadata.get("time_base") != S.TIME_BASE_RECORDING:
        return None
    origin = metadata.get("time_origin_ns")
    if isinstance(origin, bool) or not isinstance(origin, int) or origin < 0:
        raise ValueError(f"time_origin_ns must be a non-negative integer, got {origin!r}")
    return origin


def log_metadata(metadata: dict, true_map_bytes: bytes, believed_map_bytes: bytes) -> dict:
    """The metadata document of a log: the caller's keys plus format, version and map hashes."""
    doc = dict(metadata)
    doc["format"] = S.LOG_FORMAT
    recording = recording_origin(doc) is not None
    doc["format_version"] = S.LOG_FORMAT_VERSION_RECORDING if recording else S.LOG_FORMAT_VERSION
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
        self._chunks = _Chunks(self._w)
        self._messages = _Messages(self._w)
        self.metadata = log_metadata(metadata, true_map_bytes, believed_map_bytes)
        self._origin = recording_origin(self.metadata)  # None: the step clock
        self._stamp = self._origin is not None  # Foxglove stamps from the recording's times
        origin = self._origin or 0
        self._w.add_metadata(S.METADATA_NAME, {S.METADATA_KEY: S.dumps(self.metadata)})
        for name, data in ((S.TRUE_MAP_NAME, true_map_bytes), (S.BELIEVED_MAP_NAME, believed_map_bytes)):
            self._w.add_attachment(create_time=0, log_time=origin, name=name, media_type=S.MAP_MEDIA_TYPE,
                                   data=bytes(data))
        self._schemas: dict[tuple, int] = {}
        self._channels: dict[tuple, int] = {}
        self._topics: dict[str, int] = {}  # the channel of each of pipeloc's own topics
        self._estimate_topics: dict[str, tuple] = {}
        self._pending_cids: list = []  # the channels of the messages at time _last_time not yet written
        self._pending_data: list = []  # their data
        self._last_time = 0
        self._last_step = 0
        self._step_ns = 0
        self._finished = False
        self._add(S.TOPIC_MAP_TRUE, origin, scene_bytes(bytes(true_map_bytes), "true", origin))
        self._add(S.TOPIC_MAP_BELIEVED, origin, scene_bytes(bytes(believed_map_bytes), "believed", origin))

    # ------------------------------------------------------------ plumbing
    def _channel(self, topic, schema_name, schema_encoding=S.SCHEMA_ENCODING, schema_data=None, message_encoding=S.MESSAGE_ENCODING):
        key = (topic, schema_name, schema_encoding, message_encoding, schema_data)
        cid = self._channels.get(key)
        if cid is None:
            self._flush()  # a new schema's and channel's records go after the messages before them
            self._messages.sync()
            data = S.schema_bytes(schema_name) if schema_data is None else schema_data
            skey = (schema_name, schema_encoding, data)
            sid = self._schemas.get(skey)
            if sid is None:
                sid = self._schemas[skey] = self._w.register_schema(schema_name, schema_encoding, data)
            cid = self._channels[key] = self._w.register_channel(topic, message_encoding, sid)
        return cid

    def _at(self, log_time: int) -> None:
        """Messages at ``log_time`` follow: the messages of the time before are written (together)."""
        if log_time != self._last_time:
            if log_time < self._last_time:
                raise ValueError(f"log_time {log_time} before {self._last_time}: messages must be written in time order")
            self._flush()
            self._last_time = log_time

    def _topic(self, topic: str) -> int:
        """The channel of one of pipeloc's own topics, registered at its first message."""
        cid = self._topics.get(topic)
        if cid is None:
            cid = self._topics[topic] = self._channel(topic, S.topic_schema(topic))
        return cid

    def _add(self, topic: str, log_time: int, data: bytes, cid: int | None = None) -> None:
        """Queue a message; the messages of one time are written together when a later time begins."""
        self._at(log_time)
        cid = self._topic(topic) if cid is None else cid  # first: registering a channel writes what is pending
        self._pending_cids.append(cid)
        self._pending_data.append(data)

    def _flush(self) -> None:
        if self._pending_cids:
            self._messages.add(self._last_time, self._pending_cids, self._pending_data)
            self._pending_cids.clear()  # the same lists: a caller may hold their appends
            self._pending_data.clear()

    # ------------------------------------------------------------- public
    def write_step(self, measurement: dict, truth: dict | None = None, time_ns: int | None = None,
                   encoded: tuple = (None, None, None)) -> None:
        """One time step: the measurement, and the ground truth (and its Foxglove pose) when known.

        ``time_ns`` is the step's time on a recording's clock (required
        there, increasing); on the step clock it is ``step * NS_PER_STEP``.
        ``encoded``: the measurement's, the truth's and the truth's Foxglove
        pose's messages as bytes, where the caller has them (a log read,
        Step.encoded; None where not), written as they are.
        """
        t = int(measurement["step"])
        if t <= self._last_step:
            raise ValueError(f"step {t} written after step {self._last_step}")
        if self._origin is None:
            ns = t * S.NS_PER_STEP
            if time_ns is not None and int(time_ns) != ns:
                raise ValueError(f"step {t} is at {ns} ns on the step clock, not {time_ns}")
        else:
            if time_ns is None:
                raise ValueError("a log on a recording's clock needs each step's time_ns")
            ns = int(time_ns)
            if ns < self._origin or (self._last_step and ns <= self._step_ns):
                raise ValueError(f"step {t} at {ns} ns: step times must increase from time_origin_ns")
        m_bytes, t_bytes, p_bytes = encoded if len(encoded) == 3 else (*encoded, None)
        if truth is not None:
            if int(truth["step"]) != t:
                raise ValueError(f"truth of step {truth['step']} written with measurement of step {t}")
            if t_bytes is None:
                t_bytes = dumps_flat(truth)
            if p_bytes is None:
                p_bytes = pose_in_frame_json(t, truth["gx"], truth["gy"], truth["theta"], ns if self._stamp else None)
        self._last_step, self._step_ns = t, ns
        self._at(ns)
        # Each channel found before its message is queued: registering one writes what is pending.
        topics, cids, datas = self._topics, self._pending_cids, self._pending_data  # a channel id is never 0
        cids.append(topics.get(S.TOPIC_MEASUREMENT) or self._topic(S.TOPIC_MEASUREMENT))
        datas.append(dumps_flat(measurement) if m_bytes is None else m_bytes)
        if truth is not None:
            cids.append(topics.get(S.TOPIC_TRUTH) or self._topic(S.TOPIC_TRUTH))
            datas.append(t_bytes)
            cids.append(topics.get(S.TOPIC_TRUTH_POSE) or self._topic(S.TOPIC_TRUTH_POSE))
            datas.append(p_bytes)

    def _time_of(self, step, what: str) -> int:
        """The log time of something about step ``step``: on a recording's clock, the last step's."""
        if self._origin is None:
            return int(step) * S.NS_PER_STEP
        if int(step) == self._last_step:
            return self._step_ns
        raise ValueError(f"{what} of step {step} written after step {self._last_step}")

    def write_estimate(self, filter_name: str, step: int, estimate_msg: dict, particles_xyt: np.ndarray | None = None) -> None:
        """A filter's estimate of step ``step`` (Estimate.to_message), its pose, and optionally its particles.

        On a recording's clock the step must be the one written last (its time is that step's).
        """
        self.write_estimate_json(filter_name, step, dumps_flat(estimate_msg), estimate_msg["gx"], estimate_msg["gy"],
                                 estimate_msg["theta"], particles_xyt)

    def write_estimate_json(self, filter_name: str, step: int, data: bytes, gx: float, gy: float, theta: float,
                            particles_xyt: np.ndarray | None = None) -> None:
        """write_estimate of the message already encoded (``data``, Estimate.to_json) with its global pose."""
        ns = step * S.NS_PER_STEP if self._origin is None and type(step) is int else self._time_of(step, "estimate")
        stamp = ns if self._stamp else None
        names = self._estimate_topics.get(filter_name)
        if names is None:  # the names checked once per filter
            names = self._estimate_topics[filter_name] = (S.estimate_topic(filter_name), S.estimate_pose_topic(filter_name))
        pose = pose_in_frame_json(step, gx, gy, theta, stamp)
        if ns != self._last_time:  # _at's own test first: an estimate is at its step's time, so no call
            self._at(ns)
        topics, cids, datas = self._topics, self._pending_cids, self._pending_data  # a channel id is never 0
        cids.append(topics.get(names[0]) or self._topic(names[0]))
        datas.append(data)
        cids.append(topics.get(names[1]) or self._topic(names[1]))
        datas.append(pose)
        if particles_xyt is not None:
            cids.append(self._topic(S.estimate_particles_topic(filter_name)))
            datas.append(poses_in_frame_json(step, particles_xyt, stamp))

    def write_event(self, filter_name: str, step: int, kind: str, detail: dict) -> None:
        """A filter's event (pipeloc.Event), and the same as a foxglove.Log line for Foxglove's log panel."""
        ns = self._time_of(step, "event")
        self._add(S.events_topic(filter_name), ns,
                  S.dumps({"step": int(step), "filter": filter_name, "event": kind, "detail": detail}).encode())
        level = 3 if kind == "lost" else 2  # WARNING, INFO
        text = f"{filter_name}: {kind}" + "".join(f" {k}={v:.3g}" if isinstance(v, float) else f" {k}={v}"
                                                  for k, v in sorted(detail.items()))
        log = {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}, "level": level, "message": text, "name": "pipeloc",
               "file": "", "line": 0}
        self._add(S.events_log_topic(filter_name), ns, S.dumps(log).encode())

    def copy_raw(self, raw) -> None:
        """Pass messages of an input log through unchanged (Step.raw, LogReader.preamble)."""
        for r in raw:
            cid = self._channel(r.topic, r.schema_name, r.schema_encoding, r.schema_data, r.message_encoding)
            self._add(r.topic, r.log_time, r.data, cid)

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._flush()
            self._messages.sync()
            self._w.finish()
            self._sink.flush()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.finish()
        return False
