"""Hostile logs: decompression bombs, concatenated logs, missing steps (docs/log-format.md, "Bad logs").

Every one is one line and exit 2, found before memory or time is spent on
what a record merely claims.
"""

from __future__ import annotations

import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest
import zstandard

from pipeloc_cli.errors import InputError
from pipeloc_cli.logs.reader import open_log
from pipeloc_cli.logs.writer import LogWriter

from conftest import cli, ok, one_line_error

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "maps" / "tiny.map"
CHUNK = 0x06


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    ok("simulate", "--map", TINY, "--seed", 2, "--steps", 40, "-o", d / "run.mcap")
    ok("localize", d / "run.mcap", "-n", 20, "-o", d / "run.est.mcap")
    return d


def records(data: bytes):
    """(offset, opcode, length) of each top-level record after the magic."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, n = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((pos, op, n))
        if op == 0x02:  # footer: the closing magic follows
            break
        pos += 9 + n
    return out


def with_bomb_chunk(log: bytes, declared: int, content: bytes | None = None, crc: int | None = None) -> bytes:
    """The log up to its first chunk, then a chunk that declares ``declared`` bytes and holds ``content``."""
    pos = next(p for p, op, _ in records(log) if op == CHUNK)
    content = bytes(declared) if content is None else content
    comp = zstandard.ZstdCompressor(level=19).compress(content)
    crc = zlib.crc32(content) if crc is None else crc
    body = struct.pack("<QQQI", 1, 2, declared, crc) + struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", len(comp)) + comp
    return log[:pos] + bytes([CHUNK]) + struct.pack("<Q", len(body)) + body


def read_all(source):
    return sum(1 for _ in open_log(source).steps())


# ------------------------------------------------------------------ bombs
def test_a_chunk_that_claims_too_much_is_refused_before_decompressing(logs, tmp_path):
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(with_bomb_chunk((logs / "run.mcap").read_bytes(), 2**40, content=b"", crc=0))
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="a chunk declares 1099511627776 bytes, more than"):
        read_all(bomb)
    assert time.perf_counter() - t0 < 5
    for cmd in (["info", bomb], ["localize", bomb, "-o", tmp_path / "o.mcap"], ["score", bomb]):
        assert str(bomb) in one_line_error(cli(*cmd))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bomb.mcap"]


def test_a_real_decompression_bomb_costs_neither_time_nor_memory(logs, tmp_path):
    """256 MiB of zeros in a few kB, with the right checksum: refused at its first record, memory flat."""
    bomb = tmp_path / "bomb.mcap"
    size = 2**28
    bomb.write_bytes(with_bomb_chunk((logs / "run.mcap").read_bytes(), size))
    assert bomb.stat().st_size < 200_000
    code = ("import resource, sys; from pipeloc_cli.logs.reader import open_log; from pipeloc_cli.errors import InputError\n"
            "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "try:\n    sum(1 for _ in open_log(sys.argv[1]).steps())\nexcept InputError as e:\n    print(e)\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base)")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, str(bomb)], capture_output=True, text=True, timeout=120)
    elapsed = time.perf_counter() - t0
    message, grown_kb = p.stdout.strip().splitlines()
    assert "opcode 0x00" in message, p.stdout + p.stderr
    assert int(grown_kb) < 64 * 1024 if sys.platform == "linux" else True  # kB on Linux: far below the 256 MiB
    assert elapsed < 30


def test_a_chunk_that_holds_more_or_less_than_it_declares_is_refused(logs, tmp_path):
    log = (logs / "run.mcap").read_bytes()
    blob = bytes(2**20)
    schema = bytes([0x03]) + struct.pack("<Q", 14 + len(blob)) + struct.pack("<HIII", 1, 0, 0, len(blob)) + blob
    k = 9  # 9 schemas of 1 MiB: a chunk large enough to be streamed
    for declared, content, what in [(k * len(schema), schema * (k + 1), "more than it declares"),
                                    ((k + 1) * len(schema), schema * k, "less than it declares")]:
        p = tmp_path / "c.mcap"
        p.write_bytes(with_bomb_chunk(log, declared, content, crc=zlib.crc32(content)))
        with pytest.raises(InputError, match=what):
            read_all(p)


def test_a_chunk_of_unknown_records_is_refused(logs, tmp_path):
    p = tmp_path / "u.mcap"
    junk = (bytes([0x80]) + struct.pack("<Q", 0)) * 1000
    p.write_bytes(with_bomb_chunk((logs / "run.mcap").read_bytes(), len(junk), junk))
    with pytest.raises(InputError, match="opcode 0x80"):
        read_all(p)


# ------------------------------------------------------------ concatenated
def test_two_logs_on_one_stream_are_refused_not_read_as_one(logs, tmp_path):
    one = (logs / "run.est.mcap").read_bytes()
    both = tmp_path / "both.mcap"
    both.write_bytes(one + one)
    msg = one_line_error(cli("score", "-", input=one + one))
    assert "data after the end of the log" in msg and "concatenated" in msg
    for cmd in (["info", both], ["score", both], ["localize", both, "-o", tmp_path / "o.mcap"]):
        assert "data after the end of the log" in one_line_error(cli(*cmd))
    garbage = tmp_path / "tail.mcap"
    garbage.write_bytes(one + b"\n")
    assert "data after the end of the log" in one_line_error(cli("score", garbage))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["both.mcap", "tail.mcap"]
    assert ok("score", "-", "--json", input=one).exit_code == 0


# ------------------------------------------------------------ missing steps
def rewrite(src, dst, keep):
    r = open_log(src)
    with open(dst, "wb") as f, LogWriter(f, r.metadata, r.true_map_bytes, r.believed_map_bytes) as w:
        for s in r.steps():
            if keep(s.step):
                m, t = dict(s.measurement), s.truth
                w.write_step(m, t)
                w.copy_raw(s.raw)


@pytest.mark.parametrize("keep, missing, follows", [
    (lambda t: t != 7, 7, "step 8 follows step 6"),
    (lambda t: t > 1, 1, "the first step is 2"),
    (lambda t: t < 20 or t > 22, 20, "step 23 follows step 19"),
])
def test_a_missing_step_is_refused_naming_it(logs, tmp_path, keep, missing, follows):
    p = tmp_path / "gap.mcap"
    rewrite(logs / "run.est.mcap", p, keep)
    with pytest.raises(InputError, match=f"step {missing} is missing \\({follows}\\)"):
        read_all(p)
    for cmd in (["localize", p, "-o", tmp_path / "o.mcap"], ["score", p], ["info", p], ["plot", p, "-o", tmp_path / "f.png"]):
        msg = one_line_error(cli(*cmd))
        assert str(p) in msg and f"step {missing} is missing" in msg
    assert sorted(x.name for x in tmp_path.iterdir()) == ["gap.mcap"]


@pytest.mark.parametrize("compression", ["LZ4", "ZSTD", "NONE"])
def test_every_mcap_chunk_compression_reads_back_record_for_record(compression):
    """A ROS 2 recorder may write lz4 chunks: the bounded reader expands lz4, zstd and uncompressed chunks, small
    (in memory) and large (streamed), to exactly the messages written."""
    import io

    from mcap.writer import CompressionType, Writer

    from pipeloc_cli.logs.records import IN_MEMORY, MSG_DATA, Msg, StrictSource, records

    payloads = [bytes([i % 251]) * (1 + (i * 7919) % 3000) for i in range(400)]
    payloads.append(b"x" * (IN_MEMORY + 1024))  # one chunk beyond the in-memory size: the streamed path
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=1 << 16, compression=getattr(CompressionType, compression))
    w.start()
    sid = w.register_schema("s", "jsonschema", b"{}")
    cid = w.register_channel("/t", "json", sid)
    for i, p in enumerate(payloads):
        w.add_message(cid, log_time=i, data=p, publish_time=i)
    w.finish()
    buf.seek(0)
    got = [r[MSG_DATA] for r in records(StrictSource(buf)) if isinstance(r, Msg)]
    assert got == payloads


def test_messages_outside_chunks_read_back_with_all_their_fields():
    """MCAP allows messages outside chunks (another writer's log): they come as the chunked ones do."""
    import io

    from mcap.writer import Writer

    from pipeloc_cli.logs.records import Msg, StrictSource, records

    buf = io.BytesIO()
    w = Writer(buf, use_chunking=False)
    w.start()
    cid = w.register_channel("/t", "json", w.register_schema("s", "jsonschema", b"{}"))
    sent = [(cid, i, 10 * i, 10 * i + 1, bytes([i]) * i) for i in range(1, 30)]
    for c, seq, t, pub, data in sent:
        w.add_message(c, log_time=t, data=data, publish_time=pub, sequence=seq)
    w.finish()
    buf.seek(0)
    got = [r for r in records(StrictSource(buf)) if isinstance(r, Msg)]  # (channel, sequence, times, data)
    assert got == sent
