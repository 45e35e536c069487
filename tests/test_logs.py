"""Log format: exact round trips on files, in memory and through an OS pipe; truncation; bad input."""

from __future__ import annotations

import io
import json
import os
import threading

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from pipeloc_cli.errors import InputError, TruncatedLogError
from pipeloc_cli.logs import schema as S
from pipeloc_cli.logs.reader import RawMessage, open_log
from pipeloc_cli.logs.writer import LogWriter
from pipeloc_cli.logs.summary import summarize_log
from pipeloc_cli.network.mapfile import map_hash, map_to_bytes
from pipeloc_cli.network.model import HybridMap


# ------------------------------------------------------------------ fixtures
def small_map(shift=0.0):
    node_xy = [[0, 0], [100, 0], [100, 60], [0 + shift, 60]]
    curve = np.array([[100, 0], [118, 20], [121, 40], [100, 60]], float)
    return HybridMap.from_parts(node_xy, [0, 1, 2, 3], [1, 2, 3, 0], geometries=[None, curve, None, None],
                                node_id=["a", "b", "c", "d"], link_id=["p1", "p2", "p3", "p4"])


TRUE_BYTES = map_to_bytes(small_map(), {"source": "test"})
BELIEVED_BYTES = map_to_bytes(small_map(shift=1.5), {"source": "test, distorted"})
META = {"seed": 7, "trajectory": 3, "steps": 0, "scenario": {"robot": {"dx": 5.0}},
        "start_pose": {"element": "link", "index": 0, "link_id": "p1", "x": 1.25, "d": 1}}


def make_steps(n, rng, with_truth=True, filters=("hybrid",)):
    """Hand-made measurements/truths/estimates: arbitrary values of the right types."""
    out = []
    events = ["none", "node", "missed_node", "false_positive"]
    for t in range(1, n + 1):
        z = "node" if rng.random() < 0.3 else "link"
        m = {"step": t, "dx": float(rng.normal(5, 1)), "bend": float(rng.normal(0, 0.1)),
             "turn": float(rng.normal(0, 1)) if z == "node" and rng.random() < 0.8 else None, "z": z}
        tr = None
        if with_truth:
            tr = {"step": t, "element": "link" if rng.random() < 0.7 else "node", "index": int(rng.integers(0, 4)),
                  "x": float(rng.uniform(0, 100)), "d": int(rng.choice([-1, 1, 2])), "gx": float(rng.normal(0, 100)),
                  "gy": float(rng.normal(0, 100)), "theta": float(rng.uniform(-np.pi, np.pi)),
                  "event": events[int(rng.integers(0, 4))], "distance": float(rng.uniform(0, 5))}
        est = {}
        for f in filters:
            est[f] = ({"step": t, "element": "link", "index": int(rng.integers(0, 4)), "x": float(rng.uniform(0, 100)),
                       "d": 1, "gx": float(rng.normal()), "gy": float(rng.normal()), "theta": float(rng.normal()),
                       "spread": float(rng.uniform(0, 10))}, rng.normal(size=(5, 3)))
        out.append((m, tr, est))
    return out


def write_log(stream, steps, meta=META, true_bytes=TRUE_BYTES, believed_bytes=BELIEVED_BYTES, **kw):
    with LogWriter(stream, meta, true_bytes, believed_bytes, **kw) as w:
        for m, tr, est in steps:
            w.write_step(m, tr)
            for name, (e, particles) in est.items():
                w.write_estimate(name, m["step"], e, particles)


def log_bytes(steps, **kw):
    buf = io.BytesIO()
    write_log(buf, steps, **kw)
    return buf.getvalue()


def check_same(read_steps, steps):
    assert len(read_steps) == len(steps)
    for s, (m, tr, est) in zip(read_steps, steps):
        assert s.step == m["step"]
        assert repr(s.measurement) == repr(dict(sorted(m.items())))  # repr: -0.0 and every float bit
        assert s.truth == tr
        assert s.estimates == {k: v[0] for k, v in est.items()}


# ------------------------------------------------------------------ round trips
def test_round_trip_file(tmp_path):
    steps = make_steps(300, np.random.default_rng(1))
    p = tmp_path / "run.mcap"
    with open(p, "wb") as f:
        write_log(f, steps, chunk_size=4096)  # many chunks
    r = open_log(p)
    assert r.path == str(p)
    for k, v in META.items():
        assert r.metadata[k] == v
    assert r.metadata["format"] == S.LOG_FORMAT and r.metadata["format_version"] == S.LOG_FORMAT_VERSION
    assert r.metadata["maps"] == {"true": {"name": "true.map", "hash": map_hash(TRUE_BYTES)},
                                  "believed": {"name": "believed.map", "hash": map_hash(BELIEVED_BYTES)}}
    assert r.true_map_bytes == TRUE_BYTES and r.believed_map_bytes == BELIEVED_BYTES
    for got, want in ((r.true_map, small_map()), (r.believed_map, small_map(1.5))):
        for a in ("node_xy", "link_u", "link_v", "link_length", "geom_ptr", "geom_xy"):
            assert np.array_equal(getattr(got, a), getattr(want, a))
        assert got.link_id == want.link_id and got.node_id == want.node_id
    check_same(list(r.steps()), steps)
    assert r.complete_steps == 300


def test_particles_round_trip_exact():
    rng = np.random.default_rng(5)
    steps = make_steps(3, rng)
    r = open_log(io.BytesIO(log_bytes(steps)))
    for s, (_, _, est) in zip(r.steps(), steps):
        raw = {m.topic: m for m in s.raw}
        msg = raw["/estimate/hybrid/particles"].decode()
        xyt = est["hybrid"][1]
        got = np.array([[p["position"]["x"], p["position"]["y"]] for p in msg["poses"]])
        assert np.array_equal(got, xyt[:, :2])
        q = np.array([[p["orientation"]["z"], p["orientation"]["w"]] for p in msg["poses"]])
        assert np.allclose(2 * np.arctan2(q[:, 0], q[:, 1]), np.angle(np.exp(1j * xyt[:, 2])), atol=1e-12)


finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def measurement_lists(draw):
    n = draw(st.integers(1, 20))
    out = []
    for t in range(1, n + 1):
        z = draw(st.sampled_from(["node", "link"]))
        out.append(({"step": t, "dx": draw(finite), "bend": draw(finite),
                     "turn": draw(st.none() | finite), "z": z}, None, {}))
    return out


@settings(max_examples=40, deadline=None)
@given(measurement_lists())
def test_round_trip_any_floats(steps):
    r = open_log(io.BytesIO(log_bytes(steps)))
    got = list(r.steps())
    check_same(got, steps)
    assert all(s.truth is None and s.estimates == {} and s.raw == [] for s in got)


def test_round_trip_through_os_pipe():
    steps = make_steps(400, np.random.default_rng(2))
    rfd, wfd = os.pipe()

    def produce():
        with os.fdopen(wfd, "wb") as w:
            write_log(w, steps, chunk_size=2048)

    th = threading.Thread(target=produce)
    th.start()
    with os.fdopen(rfd, "rb") as rf:
        assert not rf.seekable()
        r = open_log(rf)
        assert r.metadata["seed"] == META["seed"]
        got = list(r.steps())
    th.join()
    check_same(got, steps)


def test_steps_without_truth_and_unknown_topics_pass_through():
    steps = make_steps(20, np.random.default_rng(3), with_truth=False, filters=("hybrid", "continuous"))
    extra_schema = b'{"type":"object"}'
    buf = io.BytesIO()
    with LogWriter(buf, META, TRUE_BYTES, TRUE_BYTES) as w:
        w.copy_raw([RawMessage("/robot/note", "x.Note", "jsonschema", extra_schema, "json", 0, b'{"note":"start"}')])
        for m, tr, est in steps:
            w.write_step(m, tr)
            for name, (e, p) in est.items():
                w.write_estimate(name, m["step"], e, p)
            w.copy_raw([RawMessage("/robot/note", "x.Note", "jsonschema", extra_schema, "json",
                                   m["step"] * S.NS_PER_STEP, json.dumps({"t": m["step"]}).encode())])
    r = open_log(io.BytesIO(buf.getvalue()))
    assert r.believed_map is r.true_map  # same bytes, one map
    first = list(r.steps())
    check_same(first, steps)
    assert [m.data for m in r.preamble] == [b'{"note":"start"}']
    topics = {m.topic for m in first[0].raw}
    assert topics == {"/robot/note", "/pipeloc/estimate/hybrid", "/estimate/hybrid/pose", "/estimate/hybrid/particles",
                      "/pipeloc/estimate/continuous", "/estimate/continuous/pose", "/estimate/continuous/particles"}

    # Copy everything through into a second log: the same steps and raw messages come out.
    buf2 = io.BytesIO()
    with LogWriter(buf2, r.metadata, r.true_map_bytes, r.believed_map_bytes) as w:
        w.copy_raw(r.preamble)
        for s in first:
            w.write_step(s.measurement, s.truth)
            w.copy_raw(s.raw)
    r2 = open_log(io.BytesIO(buf2.getvalue()))
    second = list(r2.steps())
    assert [(s.step, s.measurement, s.estimates, s.raw) for s in second] == [(s.step, s.measurement, s.estimates, s.raw) for s in first]
    assert r2.preamble == r.preamble


# ------------------------------------------------------------------ layout
def test_metadata_and_maps_precede_every_message():
    data = log_bytes(make_steps(5, np.random.default_rng(4)))
    kinds = []
    for rec in StreamReader(io.BytesIO(data)).records:
        kinds.append(type(rec).__name__)
        if isinstance(rec, Message):
            break
    assert kinds[:4] == ["Header", "Metadata", "Attachment", "Attachment"]
    assert "Message" not in kinds[:-1]


def test_any_mcap_reader_sees_topics_and_schemas(tmp_path):
    steps = make_steps(10, np.random.default_rng(6))
    p = tmp_path / "a.mcap"
    p.write_bytes(log_bytes(steps))
    counts = {}
    with open(p, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {a.name for a in reader.iter_attachments()} == {"true.map", "believed.map"}
        meta = list(reader.iter_metadata())
        assert [m.name for m in meta] == ["pipeloc"]
        for sch, ch, msg in reader.iter_messages():
            assert sch.encoding == "jsonschema" and ch.message_encoding == "json"
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            doc = json.loads(msg.data)
            if sch.name.startswith("pipeloc."):
                Draft202012Validator(json.loads(sch.data)).validate(doc)
                assert msg.log_time == doc["step"] * S.NS_PER_STEP
    assert counts == {"/map/true": 1, "/map/believed": 1, "/pipeloc/measurement": 10, "/pipeloc/truth": 10,
                      "/truth/pose": 10, "/pipeloc/estimate/hybrid": 10, "/estimate/hybrid/pose": 10,
                      "/estimate/hybrid/particles": 10}
    assert summary.statistics.message_count == sum(counts.values())


def test_deterministic_bytes():
    a = log_bytes(make_steps(50, np.random.default_rng(8)))
    b = log_bytes(make_steps(50, np.random.default_rng(8)))
    assert a == b


def library_messages_only(mp) -> None:
    """Every LogWriter made after this (through ``mp``, a MonkeyPatch) leaves its messages to mcap's own
    Writer.add_message; it checks first that the fast path knows the installed library's layout."""
    from pipeloc_cli.logs import writer as writer_mod

    init = writer_mod._Messages.__init__

    def library_only(self, w):
        init(self, w)
        assert self.fast  # the layout of the installed mcap is the one the fast path knows
        self.fast = False

    mp.setattr(writer_mod._Messages, "__init__", library_only)


def raw_log_bytes(raw, chunk_size: int) -> bytes:
    """A log of the RawMessages ``raw`` passed through, at ``chunk_size``."""
    buf = io.BytesIO()
    with LogWriter(buf, dict(META), TRUE_BYTES, BELIEVED_BYTES, chunk_size=chunk_size) as w:
        w.copy_raw(raw)
    return buf.getvalue()


@pytest.mark.parametrize("chunk_size", [512 * 1024, 2000])  # 2000: a chunk every few steps
def test_message_fast_path_writes_the_mcap_librarys_bytes(monkeypatch, chunk_size):
    """LogWriter appends messages to the chunk itself; the bytes are those of mcap's Writer.add_message."""
    steps = make_steps(300, np.random.default_rng(9))
    fast = log_bytes(steps, chunk_size=chunk_size)
    library_messages_only(monkeypatch)
    assert log_bytes(steps, chunk_size=chunk_size) == fast


@settings(max_examples=60, deadline=None)
@given(cid=st.integers(0, 2**16 - 1),
       entries=st.lists(st.tuples(st.integers(0, 2**64 - 1), st.integers(0, 2**64 - 1)), max_size=40))
def test_a_flat_message_index_writes_the_librarys_bytes(cid, entries):
    """The fast path's message index, its entries a flat array of words, writes MessageIndex.write's bytes."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import MessageIndex

    from pipeloc_cli.logs.writer import _FlatIndex

    flat = _FlatIndex(cid)
    for t, offset in entries:
        flat.records.append(t)
        flat.records.append(offset)
    a, b = RecordBuilder(), RecordBuilder()
    flat.write(a)
    MessageIndex(channel_id=cid, records=list(entries)).write(b)
    assert a.end() == b.end()


def _raw_messages(draw_spec):
    """RawMessages of generated topics, times and sizes, in time order, for the writer's fast path."""
    out, t = [], 0
    for topic, dt, size, fill in draw_spec:
        t += dt
        out.append(RawMessage(f"/other/{topic}", "", "", b"", "json", t, bytes([fill]) * size))
    return out


@settings(max_examples=40, deadline=None)
@given(spec=st.lists(st.tuples(st.integers(0, 5), st.integers(0, 2), st.integers(0, 3000), st.integers(0, 255)),
                     max_size=120),
       chunk_size=st.sampled_from([64, 700, 5000, 512 * 1024]), split=st.integers(0, 120))
def test_held_messages_are_written_as_the_library_writes_them(spec, chunk_size, split):
    """The fast path's messages, held back and written a batch at a time, are the bytes of mcap's
    add_message: any topics (channels registered between messages), times (several messages at one time),
    sizes (a message larger than a chunk, empty ones) and chunk sizes, and with the held messages written
    at any point (``split``: a batch of at most that many)."""
    from pipeloc_cli.logs import writer as writer_mod

    raw = _raw_messages(spec)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(writer_mod, "_HELD_MESSAGES", max(split, 1))
        fast = raw_log_bytes(raw, chunk_size)
        library_messages_only(mp)
        assert raw_log_bytes(raw, chunk_size) == fast


def test_the_writer_holds_back_at_most_a_chunk_of_messages_and_one_more():
    """Large messages are written as they fill a chunk: the writer never holds more than a chunk's size of
    them and the one that took it past (memory stays a chunk's, however large the messages)."""
    raw = _raw_messages([(i % 3, 1, 40_000 + 997 * i, i) for i in range(60)])
    chunk_size, largest = 100_000, max(len(r.data) for r in raw)
    with LogWriter(io.BytesIO(), dict(META), TRUE_BYTES, BELIEVED_BYTES, chunk_size=chunk_size) as w:
        for r in raw:
            w.copy_raw([r])
            held = w._messages._datas + w._pending_data
            assert sum(map(len, held)) <= chunk_size + largest


def test_a_chunk_ends_where_the_library_ends_it_at_every_chunk_size():
    """Messages of one size, at every chunk size over a record's length: one of them ends exactly at the
    chunk's size, which the library does not end the chunk at (only past it)."""
    raw = _raw_messages([(i % 2, 1, 100, i) for i in range(40)])  # records of 131 bytes
    sizes = range(2000, 2000 + 132)
    fast = [raw_log_bytes(raw, c) for c in sizes]
    with pytest.MonkeyPatch.context() as mp:
        library_messages_only(mp)
        assert [raw_log_bytes(raw, c) for c in sizes] == fast


@pytest.mark.parametrize("chunk_size", [512 * 1024, 2000])
def test_chunks_are_finalized_as_the_mcap_library_does(monkeypatch, chunk_size):
    """LogWriter finalizes the chunks itself (to choose zstd's level); given the library's compressor, its
    bytes are those of the library's own finalize."""
    import zstandard

    from pipeloc_cli.logs import writer as writer_mod

    steps = make_steps(300, np.random.default_rng(9))
    init = writer_mod._Chunks.__init__

    def library_compressor(self, w, compress=None):
        init(self, w, zstandard.compress)  # what mcap's Writer compresses a zstd chunk with
        assert self.installed  # the layout of the installed mcap is the one known here

    monkeypatch.setattr(writer_mod._Chunks, "__init__", library_compressor)
    ours = log_bytes(steps, chunk_size=chunk_size)

    def library_finalize(self, w, compress=None):
        self.installed = False

    monkeypatch.setattr(writer_mod._Chunks, "__init__", library_finalize)
    assert log_bytes(steps, chunk_size=chunk_size) == ours


def test_a_finished_writer_is_freed_at_once_with_its_compressor():
    """The mcap Writer holds the chunk finalizer, which must not hold the Writer: no cycle keeps a zstd
    context of each log alive until the garbage collector runs (a sweep writes thousands of logs)."""
    import gc
    import weakref

    was_on = gc.isenabled()
    gc.disable()
    try:
        buf = io.BytesIO()
        w = LogWriter(buf, META, TRUE_BYTES, BELIEVED_BYTES)
        assert w._chunks.installed
        for m, tr, _ in make_steps(5, np.random.default_rng(2)):
            w.write_step(m, tr)
        w.finish()
        refs = weakref.ref(w._w), weakref.ref(w._chunks)
        del w
        assert [r() for r in refs] == [None, None]
    finally:
        if was_on:
            gc.enable()
    assert open_log(io.BytesIO(buf.getvalue())).metadata["seed"] == META["seed"]


def test_chunks_hold_the_same_records_at_the_chosen_zstd_level(monkeypatch):
    """The chunks are zstd_compressor()'s, and hold record for record what the library's level-3 chunks hold."""
    import zstandard
    from mcap.records import Chunk

    from pipeloc_cli.logs import writer as writer_mod

    steps = make_steps(400, np.random.default_rng(11))
    ours = log_bytes(steps, chunk_size=8192)
    monkeypatch.setattr(writer_mod._Chunks, "__init__", lambda self, w, compress=None: setattr(self, "installed", False))
    library = log_bytes(steps, chunk_size=8192)

    def chunks(data):
        recs = StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=True).records
        return [c for c in recs if isinstance(c, Chunk)]

    level = writer_mod.zstd_compressor()
    mine, theirs = chunks(ours), chunks(library)
    assert len(mine) == len(theirs) > 10
    for a, b in zip(mine, theirs):
        raw = zstandard.ZstdDecompressor().decompress(a.data)
        assert raw == zstandard.ZstdDecompressor().decompress(b.data)
        assert a.data == level.compress(raw) and a.compression == "zstd"
        assert (a.uncompressed_crc, a.uncompressed_size, a.message_start_time, a.message_end_time) == (
            b.uncompressed_crc, b.uncompressed_size, b.message_start_time, b.message_end_time)
    if writer_mod.ZSTD_LEVEL != 3:
        assert ours != library
    key = [(s.id, c.topic, m.sequence, m.log_time, m.publish_time, m.data) for s, c, m in make_reader(io.BytesIO(ours)).iter_messages()]
    assert key == [(s.id, c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                   for s, c, m in make_reader(io.BytesIO(library)).iter_messages()]
    assert make_reader(io.BytesIO(ours)).get_summary().statistics == make_reader(io.BytesIO(library)).get_summary().statistics


# ------------------------------------------------------------------ truncation
def expected_complete(full: bytes, cut: int) -> int:
    """Complete steps of a copy cut at byte ``cut``, from the chunk index of the whole file.

    A step is complete when a later step has begun or the data section has ended.
    """
    summ = make_reader(io.BytesIO(full)).get_summary()
    done = [c for c in summ.chunk_indexes if c.chunk_start_offset + c.chunk_length <= cut]
    max_step = max((c.message_end_time // S.NS_PER_STEP for c in done), default=0)
    return max(0, max_step - 1)


@pytest.mark.parametrize("fraction", [0.5, 0.25, 0.8, 0.97])
def test_truncated_log_names_complete_steps(fraction):
    steps = make_steps(600, np.random.default_rng(9))
    full = log_bytes(steps, chunk_size=8192)
    summ = make_reader(io.BytesIO(full)).get_summary()
    last = max(summ.chunk_indexes, key=lambda c: c.chunk_start_offset)
    data_end = last.chunk_start_offset + last.chunk_length + last.message_index_length + 13  # + DataEnd record
    cut = int(len(full) * fraction)
    r = open_log(io.BytesIO(full[:cut]))
    got = []
    with pytest.raises(TruncatedLogError) as e:
        for s in r.steps():
            got.append(s)
    n = e.value.complete_steps
    assert n == len(got)
    assert f"truncated after {n} complete steps" in e.value.message
    check_same(got, steps[:n])
    if cut < data_end:
        assert n == expected_complete(full, cut)
        assert 0 < n < 600
    else:  # cut in the summary: every step is there, only the end of the file is missing
        assert n == 600


def test_truncated_in_head_and_summary(tmp_path):
    full = log_bytes(make_steps(30, np.random.default_rng(10)))
    with pytest.raises(TruncatedLogError, match="truncated after 0 complete steps"):
        open_log(io.BytesIO(full[:40]))
    r = open_log(io.BytesIO(full[:-5]))  # only the closing magic is cut
    with pytest.raises(TruncatedLogError) as e:
        list(r.steps())
    assert e.value.complete_steps == 30
    p = tmp_path / "half.mcap"
    p.write_bytes(full[: len(full) // 2])
    with pytest.raises(TruncatedLogError) as e:
        summarize_log(p)
    assert str(p) in e.value.message


# ------------------------------------------------------------------ bad input
def test_not_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("node,x,y\n1,2,3\n")
    with pytest.raises(InputError, match="not an MCAP file"):
        open_log(p)
    p.write_bytes(b"")
    with pytest.raises(InputError, match="not an MCAP file"):
        open_log(p)
    with pytest.raises(InputError, match="no such file"):
        open_log(tmp_path / "missing.mcap")


def plain_mcap(metadata: dict | None, attach=True) -> bytes:
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    if metadata is not None:
        w.add_metadata("pipeloc", {"json": json.dumps(metadata)})
    if attach:
        w.add_attachment(0, 0, "true.map", "application/json", TRUE_BYTES)
        w.add_attachment(0, 0, "believed.map", "application/json", TRUE_BYTES)
    sid = w.register_schema("x", "jsonschema", b"{}")
    cid = w.register_channel("/x", "json", sid)
    w.add_message(cid, 10**9, b"{}", 10**9)
    w.finish()
    return buf.getvalue()


def test_other_mcap_and_other_version():
    with pytest.raises(InputError, match="not a pipeloc log"):
        open_log(io.BytesIO(plain_mcap(None, attach=False)))
    with pytest.raises(InputError, match="not a pipeloc log"):
        open_log(io.BytesIO(plain_mcap({"format": "something-else"})))
    with pytest.raises(InputError, match="log format version 3 is not supported"):
        open_log(io.BytesIO(plain_mcap({"format": "pipeloc-log", "format_version": 3})))
    # Version 2 is the recording's clock: it says so in its metadata, or it is no pipeloc log.
    with pytest.raises(InputError, match="format version 2 with time_base None"):
        open_log(io.BytesIO(plain_mcap({"format": "pipeloc-log", "format_version": 2})))


def test_corrupt_chunk_is_an_input_error():
    full = bytearray(log_bytes(make_steps(300, np.random.default_rng(11)), chunk_size=8192))
    summ = make_reader(io.BytesIO(bytes(full))).get_summary()
    c = summ.chunk_indexes[1]
    mid = c.chunk_start_offset + c.chunk_length // 2
    full[mid : mid + 8] = bytes(8)
    r = open_log(io.BytesIO(bytes(full)))
    with pytest.raises(InputError, match="corrupt log"):
        list(r.steps())


# Tiny floats are where orjson's text is not repr's (pipeloc_cli/jsonio.py): both paths are exercised.
_floats = st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from([0.0, -0.0, 1e-310, 1e300, 0.1, 5e-5, -3e-7])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(is_node=st.booleans(), index=st.integers(0, 2**40), d=st.sampled_from([-1, 0, 1]), vals=st.tuples(*[_floats] * 5),
       confidence=st.none() | st.floats(0.0, 1.0),
       ll=st.none() | st.floats(allow_nan=True, allow_infinity=True), step=st.integers(1, 2**40),
       numpy_types=st.booleans())
def test_estimate_json_template_is_the_encoders_text(is_node, index, d, vals, confidence, ll, step, numpy_types):
    """Estimate.to_json, written by localize every step, is dumps(to_message()) byte for byte."""
    from pipeloc_cli.filters.base import Estimate

    x, gx, gy, theta, spread = (np.float64(v) for v in vals) if numpy_types else vals
    e = Estimate(is_node, np.int64(index) if numpy_types else index, x, d, gx, gy, theta, spread, confidence, ll)
    assert e.to_json(step) == S.dumps(e.to_message(step)).encode()


@pytest.mark.parametrize("field", ["x", "gx", "gy", "theta", "spread", "confidence"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_estimate_json_refuses_what_the_encoder_refuses(field, bad):
    from dataclasses import replace

    from pipeloc_cli.filters.base import Estimate

    e = replace(Estimate(False, 3, 1.0, 1, 2.0, 3.0, 0.5, 4.0, 0.9, -1.0), **{field: bad})
    with pytest.raises(ValueError):
        S.dumps(e.to_message(1))
    with pytest.raises(ValueError):
        e.to_json(1)


# A field's JSON text, and whether the filters (a measurement) or the scoring (a pose) can read its value.
def _int_text(v: int) -> tuple:
    try:
        float(v)
    except OverflowError:  # beyond the float range: the filters could not read it as a number
        return str(v), False
    return str(v), True


_NUMBER_TEXTS = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False).map(lambda v: (repr(v), True)),
    st.integers(-2**70, 2**70).map(_int_text),
    st.integers(-2**1100, 2**1100).map(_int_text),
    st.sampled_from([("NaN", False), ("Infinity", False), ("-Infinity", False), ("1e400", False), ("true", False),
                     ("false", False), ('"3.0"', False), ("[1.0]", False), ("{}", False), ("-0", True), ("-0.0", True)]),
)


def _field_log(measurement: dict, truth: dict) -> io.BytesIO:
    """A one-step log with the measurement's and the truth's JSON as given (each a dict of field texts)."""
    hmap = HybridMap.from_parts([[0.0, 0.0], [10.0, 0.0]], [0], [1])
    mb = map_to_bytes(hmap)
    text = lambda doc: ("{" + ",".join(f'"{k}":{v}' for k, v in sorted(doc.items())) + "}").encode()
    buf = io.BytesIO()
    with LogWriter(buf, {"steps": 1}, mb, mb) as w:
        w.write_step({"step": 1, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"},
                     {"step": 1, "gx": 0.0, "gy": 0.0, "theta": 0.0}, encoded=(text(measurement), text(truth), None))
    buf.seek(0)
    return buf


def _each_field_unreadable(test):
    """Every field with each kind of value it must refuse, whatever the draws: NaN, infinities, a boolean, a
    string, an integer beyond the float range."""
    for field in ("dx", "bend", "turn", "gx", "gy", "theta"):
        for text in ("NaN", "-Infinity", "1e400", "true", '"3.0"', "1" + "0" * 400):
            test = example(field=field, value=(text, False), z=('"link"', True), optional_null=False)(test)
    return test


@settings(max_examples=150, deadline=None)
@_each_field_unreadable
@given(field=st.sampled_from(["dx", "bend", "turn", "gx", "gy", "theta"]), value=_NUMBER_TEXTS,
       z=st.sampled_from([('"link"', True), ('"node"', True), ('"pipe"', False), ("null", False), ("1", False)]),
       optional_null=st.booleans())
def test_a_field_the_filters_or_the_scoring_cannot_read_is_one_error_naming_it(field, value, z, optional_null):
    """A measurement's dx (bend, turn: or null) and a truth's gx, gy, theta must be finite numbers (not
    booleans), z "link" or "node"; any other value is refused with its key named, every usable one read."""
    text, usable = value
    m = {"step": "1", "dx": "5.0", "bend": "null" if optional_null else "0.5", "turn": "null" if optional_null else "-1.5",
         "z": z[0]}
    tr = {"step": "1", "gx": "1.0", "gy": "2.0", "theta": "0.25"}
    (m if field in m else tr)[field] = text
    reader = open_log(_field_log(m, tr), "x.mcap")
    bad = [k for k, ok in ((field, usable), ("z", z[1])) if not ok]
    if not bad:
        (step,) = list(reader.steps())
        assert step.measurement[field] == json.loads(text) if field in m else step.truth[field] == json.loads(text)
        return
    with pytest.raises(InputError) as e:
        list(reader.steps())
    # the measurement is checked before the truth, its keys in the order dx, bend, turn, z
    first = field if field in m and not usable else ("z" if not z[1] else field)
    assert f": {first} = " in str(e.value) and "is not valid" in str(e.value), str(e.value)


@pytest.mark.parametrize("text, good", [
    (b'{"bend":0.0,"dx":5.0,"step":1,"turn":null,"z":"link"}', True),
    (b' {"bend": 0.0, "dx": 5.0, "step": 1, "turn": null, "z": "link"}\n', True),  # whitespace, as json.loads takes
    (b'{"z":"link","turn":null,"step":1,"dx":5.0,"bend":0.0}', True),  # another writer's key order
    (b'{"bend":0.0,"dx":5.0,"step":1,"turn":null,"z":"link"}x', False),  # trailing bytes
    (b'{"bend":0.0,"dx":5.0,"step":1,"turn":null,"z":"link"}{}', False),  # two documents
    (b'\xff{"bend":0.0}', False),  # not UTF-8
    (b"", False),
])
def test_messages_are_read_as_json_loads_reads_them_and_copied_as_they_are(text, good, tmp_path):
    """The reader takes what json.loads takes of UTF-8 (the encoding of MCAP's json messages); localize copies
    the measurement through byte for byte."""
    hmap = HybridMap.from_parts([[0.0, 0.0], [10.0, 0.0]], [0], [1])
    mb = map_to_bytes(hmap)
    buf = io.BytesIO()
    with LogWriter(buf, {"steps": 1}, mb, mb) as w:
        w.write_step({"step": 1, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"}, encoded=(text, None))
    buf.seek(0)
    reader = open_log(buf, "x.mcap")
    if not good:
        with pytest.raises(InputError, match="not valid JSON"):
            list(reader.steps())
        return
    (step,) = list(reader.steps())
    assert step.measurement == json.loads(text)
    assert step.encoded[0] == text


@pytest.mark.parametrize("chunk_size", [512 * 1024, 2000])
def test_batched_records_are_the_records_one_at_a_time(chunk_size):
    """records(batches=True) hands a chunk's records over as Batch lists of at most BATCH: the same records in
    the same order as one at a time."""
    from pipeloc_cli.logs.records import BATCH, Batch, Msg, StrictSource, records

    data = log_bytes(make_steps(300, np.random.default_rng(12)), chunk_size=chunk_size)
    single = list(records(StrictSource(io.BytesIO(data))))
    batched = list(records(StrictSource(io.BytesIO(data)), batches=True))
    batches = [r for r in batched if type(r) is Batch]
    assert batches and all(0 < len(b) <= BATCH for b in batches)
    flat = [x for r in batched for x in (r if type(r) is Batch else [r])]

    def key(r):
        return tuple(r) if type(r) is Msg else r  # a message: (channel id, sequence, log time, publish time, data)

    assert [key(r) for r in flat] == [key(r) for r in single]
