"""The MCAP records of a log (or a ROS 2 bag) in file order, every declared size checked before anything is allocated.

mcap's :class:`~mcap.stream_reader.StreamReader` reads the top-level records
(the bodies of message indexes skipped: a reader in file order has no use for
them, and the library parses them field by field, two calls for every
message of the log); chunks are expanded here, not by it, because a chunk says how large it is
and a hostile one lies (a 150 KB "decompression bomb" that claims, or really
holds, gigabytes of empty records):

- a top-level record may declare at most :data:`RECORD_LIMIT` bytes, a
  chunk's contents :data:`CHUNK_LIMIT`, a record inside a chunk
  :data:`CHUNK_RECORD_LIMIT`; larger is refused before reading;
- bytes are read and decompressed in pieces, so a lying length costs only
  the bytes that are really there: a small chunk is decompressed in memory
  and its checksum checked before its records are read; a large one is
  streamed, its records read one at a time and its checksum checked at its
  end; it may not hold more or less than it declares;
- a chunk holds schemas, channels and messages only (the MCAP rule), so a
  chunk of empty or unknown records is refused at the first;
- after the footer and the closing magic nothing may follow: two logs
  concatenated on one stream are refused, never read as the first alone.

Every refusal is a :class:`Corrupt` (or :class:`ShortRead` for a source that
ends early); :mod:`.reader` turns them into one-line errors. Messages come as
plain tuples (:data:`Msg`), the fields of mcap's Message at a tenth of its cost to make.
"""

from __future__ import annotations

import io
import struct
import zlib
from typing import Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

RECORD_LIMIT = 2**30  # a top-level record: an attachment (a map file), a chunk as stored
CHUNK_RECORD_LIMIT = 2**28  # one schema, channel or message (the largest: the scene of a map of millions of links)
CHUNK_LIMIT = CHUNK_RECORD_LIMIT + 2**20  # a chunk's contents: pipeloc writes 512 KiB, or one larger message
IN_MEMORY = 2**23  # chunks up to this size are decompressed whole; larger ones are streamed
_PIECE = 2**20  # bytes read from the source, or decompressed, at a time
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size
_OP_MESSAGE = int(Opcode.MESSAGE)  # a plain int: an enum member's lookup costs more than the record's test


# A message record as a plain tuple, (channel id, sequence, log time, publish time, data): mcap's Message
# without the dataclass, made in a third of a slotted object's time (a step of a log reads three).
Msg = tuple
MSG_CHANNEL, MSG_LOG_TIME, MSG_DATA = 0, 2, 4


class _TopLevel(StreamReader):
    """StreamReader without parsing message indexes, and its messages as Msg."""

    def _read_record(self, opcode: int, length: int):
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)  # its bytes still count in the data section's checksum
            return None
        rec = super()._read_record(opcode, length)
        if type(rec) is Message:
            return (rec.channel_id, rec.sequence, rec.log_time, rec.publish_time, rec.data)
        return rec


class ShortRead(Exception):
    """The source ended inside a record."""


class Corrupt(Exception):
    """A record that is not what a pipeloc log holds; ``str(e)`` says what."""


class TrailingData(Exception):
    """Bytes after the closing magic."""


class StrictSource:
    """Reads exactly n bytes or raises ShortRead: a cut-off log never parses as short records.

    Large reads go in pieces, so a length that claims more than the source
    holds never allocates what it claims.
    """

    def __init__(self, stream):
        self._stream = stream
        self.count = 0  # bytes read so far

    def read(self, n: int) -> bytes:
        if n <= _PIECE:
            data = self._stream.read(n) or b""
            if len(data) == n:
                self.count += n
                return data
            parts, got = [data], len(data)
        else:
            parts, got = [], 0
        while got < n:
            more = self._stream.read(min(n - got, _PIECE))
            if not more:
                self.count += got
                raise ShortRead()
            parts.append(more)
            got += len(more)
        self.count += n
        return b"".join(parts)

    def more(self) -> bool:
        """Whether any byte is left (reads one)."""
        return bool(self._stream.read(1))


BATCH = 256  # records of a chunk handed over at a time: few enough to stay in the caches


class Batch(list):
    """Consecutive records of a chunk decompressed in memory, in order (``records(..., batches=True)``).

    A reader loops over them without a generator's resumption for each. Where the chunk turns out
    corrupt, the last batch holds the records before the fault and the fault is raised as the next
    record is asked for: the records before it are read exactly as one at a time.
    """


def records(source: StrictSource, batches: bool = False) -> Iterator:
    """Every record in file order, chunks expanded; TrailingData if bytes follow the closing magic.

    ``batches``: the records of each chunk small enough to decompress in memory come as
    :class:`Batch` lists of :data:`BATCH`.
    """
    reader = _TopLevel(source, emit_chunks=True, validate_crcs=True, record_size_limit=RECORD_LIMIT)
    for rec in reader.records:
        if isinstance(rec, Chunk):
            data = _whole(rec) if batches else None
            if data is None:
                yield from expand_chunk(rec)
            else:
                yield from _batches(rec, data)
        else:
            yield rec
    # StreamReader ends after the footer's closing magic.
    if source.more():
        raise TrailingData()


class _Bounded(io.RawIOBase):
    """A decompressed chunk as a stream that may not yield more, or fewer, bytes than declared."""

    def __init__(self, raw, size: int):
        self._raw, self._left = raw, size
        self.crc = 0  # of the bytes read so far

    def readable(self):
        return True

    def readinto(self, b) -> int:
        want = len(b)
        data = self._raw.read(want if want <= self._left else self._left + 1)
        if len(data) > self._left:
            raise Corrupt("a chunk holds more than it declares")
        if not data and self._left and want:
            raise Corrupt("a chunk holds less than it declares")
        n = len(data)
        b[:n] = data
        self._left -= n
        self.crc = zlib.crc32(data, self.crc)
        return n


def _whole(chunk: Chunk):
    """The contents of a chunk small enough to decompress in memory (its size checked), else None."""
    size = chunk.uncompressed_size
    if size > CHUNK_LIMIT:
        raise Corrupt(f"a chunk declares {size} bytes, more than the {CHUNK_LIMIT >> 20} MiB a log may hold in one")
    if chunk.compression == "zstd":
        import zstandard

        try:
            declared = zstandard.frame_content_size(chunk.data)
        except zstandard.ZstdError:
            raise Corrupt("a chunk is not zstd data") from None
        if declared == size and size <= IN_MEMORY:
            data = zstandard.ZstdDecompressor().decompress(chunk.data)
            if len(data) != size:
                raise Corrupt("a chunk holds less than it declares")
            return data
    elif chunk.compression == "":
        if len(chunk.data) != size:
            raise Corrupt("an uncompressed chunk's size is not what it declares")
        return chunk.data
    return None


def expand_chunk(chunk: Chunk) -> Iterator:
    """The schemas, channels and messages of one chunk, its sizes and checksum checked."""
    data = _whole(chunk)
    if data is not None:
        for batch in _batches(chunk, data):
            yield from batch
        return
    size = chunk.uncompressed_size
    if chunk.compression == "zstd":
        import zstandard

        raw = _Bounded(zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True), size)
    elif chunk.compression == "lz4":  # pipeloc writes zstd; a ROS 2 recorder may have chosen lz4
        import lz4.frame

        raw = _Bounded(lz4.frame.LZ4FrameFile(io.BytesIO(chunk.data)), size)
    else:
        raise Corrupt(f"chunk compression {chunk.compression!r} is not one MCAP defines (zstd, lz4)")
    stream = io.BufferedReader(raw, _PIECE)
    pos = 0
    while pos < size:
        head = stream.read(9)
        if len(head) != 9:
            raise Corrupt("a chunk ends inside a record")
        opcode, length = head[0], int.from_bytes(head[1:], "little")
        _check_length(opcode, length, size - pos - 9)
        body = stream.read(length)
        if len(body) != length:
            raise Corrupt("a chunk ends inside a record")
        pos += 9 + length
        yield _record(opcode, body)
    if stream.read(1):
        raise Corrupt("a chunk holds more than it declares")
    if chunk.uncompressed_crc:
        _check_crc(chunk, raw.crc)


def _batches(chunk: Chunk, data, n: int = BATCH) -> Iterator[Batch]:
    """The records of a chunk's contents ``data``, ``n`` at a time; where it is corrupt, the records before the
    fault and then the fault."""
    if chunk.uncompressed_crc:
        _check_crc(chunk, zlib.crc32(data))
    data = bytes(data)
    view, pos, size = memoryview(data), 0, len(data)
    head, message = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    out = Batch()
    add = out.append
    try:
        while pos < size:
            if size - pos < 9:
                raise Corrupt("a chunk ends inside a record")
            opcode, length = head(data, pos)
            pos += 9
            if opcode == _OP_MESSAGE and _MESSAGE_HEAD_SIZE <= length <= size - pos and length <= CHUNK_RECORD_LIMIT:
                add(message(data, pos) + (data[pos + _MESSAGE_HEAD_SIZE : pos + length],))  # the common case
            else:
                _check_length(opcode, length, size - pos)
                add(_record(opcode, view[pos : pos + length]))
            pos += length
            if len(out) == n:
                yield out
                out = Batch()
                add = out.append
    except Exception:
        if out:
            yield out
        raise
    if out:
        yield out


def _check_crc(chunk: Chunk, crc: int) -> None:
    if crc != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=crc, record=chunk)


def _check_length(opcode: int, length: int, left: int) -> None:
    if opcode not in (Opcode.MESSAGE, Opcode.CHANNEL, Opcode.SCHEMA):
        raise Corrupt(f"a chunk holds a record of opcode 0x{opcode:02x}; MCAP chunks hold schemas, channels and messages")
    if length > left:
        raise Corrupt("a record in a chunk is longer than the chunk")
    if length > CHUNK_RECORD_LIMIT:
        raise Corrupt(f"a record in a chunk declares {length} bytes, more than {CHUNK_RECORD_LIMIT >> 20} MiB")


def _record(opcode: int, body):
    if opcode == Opcode.MESSAGE:
        if len(body) < _MESSAGE_HEAD.size:
            raise Corrupt("a message record is too short")
        return _MESSAGE_HEAD.unpack_from(body) + (bytes(body[_MESSAGE_HEAD.size :]),)
    stream = ReadDataStream(io.BytesIO(body))
    rec = Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream)
    if stream.count > len(body):
        raise Corrupt("a record overruns its length")
    return rec
