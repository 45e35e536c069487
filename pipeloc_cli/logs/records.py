"""MCAP records read strictly, in file order: a file cut short is truncated, never a short record.

Shared by the log reader and the bag reader, so both tell a truncated file
from a corrupt one the same way, on a file or on a stream.
"""

from __future__ import annotations

from mcap.stream_reader import StreamReader


class ShortRead(Exception):
    """The stream ended inside a record."""


class StrictSource:
    """Reads exactly n bytes or raises ShortRead: a cut-off file never parses as short records."""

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
                    raise ShortRead()
                parts.append(more)
                got += len(more)
            data = b"".join(parts)
        self.count += n
        return data


def strict_records(source: StrictSource):
    """The records of an MCAP stream, chunk checksums checked."""
    return StreamReader(source, validate_crcs=True, record_size_limit=2**31).records
