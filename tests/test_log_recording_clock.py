"""Logs on a recording's clock (format version 2): exact round trips, pass-through by localize, bad order.

A version 2 log keeps the recording's times: each step at its own log time,
the recording's own messages between the steps. Reading it back must give
every step at its time with the messages that led into it, and every other
message once, in time order, through localize too.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from pipeloc_cli.errors import InputError
from pipeloc_cli.flows.localize import LocalizeSpec, localize_log
from pipeloc_cli.logs import schema as S
from pipeloc_cli.logs.reader import RawMessage, open_log
from pipeloc_cli.logs.writer import LogWriter

from test_logs import BELIEVED_BYTES, META, TRUE_BYTES

ORIGIN = 1_700_000_000 * 10**9
REC_META = {**META, "time_base": "recording", "time_origin_ns": ORIGIN}


def raw(topic, t, payload=b"x"):
    return RawMessage(topic, "my_msgs/msg/Thing", "ros2msg", b"int32 a\n", "cdr", t, payload + str(t).encode())


def recording(gaps, extras):
    """Steps at ORIGIN + cumulative gaps (ns) and, before each, ``extras[k]`` recorded messages at times in between."""
    times = ORIGIN + np.cumsum(gaps)
    steps, leading = [], []
    prev = ORIGIN
    for k, (t, n_extra) in enumerate(zip(times.tolist(), extras), start=1):
        # In (prev, t]: what is logged at the origin itself is the preamble, as time 0 is on the step clock.
        lead = [raw("/sensor", int(prev + max(1, (t - prev) * (i + 1) // (n_extra + 1)))) for i in range(n_extra)]
        m = {"step": k, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"}
        tr = {"step": k, "element": "link", "index": 0, "x": 1.0, "d": 1, "gx": float(k), "gy": 0.0, "theta": 0.0,
              "event": "none", "distance": 5.0}
        steps.append((int(t), m, tr))
        leading.append(lead)
        prev = t
    return steps, leading


def write(steps, leading, trailer=()):
    buf = io.BytesIO()
    with LogWriter(buf, REC_META, TRUE_BYTES, BELIEVED_BYTES) as w:
        for (t, m, tr), lead in zip(steps, leading):
            w.copy_raw(lead)
            w.write_step(m, tr, t)
        w.copy_raw(list(trailer))
    return buf.getvalue()


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 10**10), st.integers(0, 3)), min_size=1, max_size=12))
def test_round_trip_keeps_times_and_the_messages_between_steps(spec):
    gaps, extras = zip(*spec)
    steps, leading = recording(gaps, extras)
    trailer = [raw("/sensor", steps[-1][0] + 5)]
    r = open_log(io.BytesIO(write(steps, leading, trailer)))
    assert r.metadata["format_version"] == S.LOG_FORMAT_VERSION_RECORDING and r.time_origin == ORIGIN
    got = list(r.steps())
    assert [(s.time_ns, s.measurement, s.truth) for s in got] == [(t, m, tr) for t, m, tr in steps]
    assert [s.leading for s in got] == leading
    assert r.trailer == trailer


def test_localize_passes_the_recording_through_at_its_times():
    steps, leading = recording([10**9 + 7, 3 * 10**9, 5], [2, 0, 1])
    trailer = [raw("/sensor", steps[-1][0] + 9)]
    out = io.BytesIO()
    localize_log(io.BytesIO(write(steps, leading, trailer)), out, LocalizeSpec(filters=("hybrid",)))
    r = open_log(io.BytesIO(out.getvalue()))
    got = list(r.steps())
    assert [s.time_ns for s in got] == [t for t, _, _ in steps]
    assert [s.leading for s in got] == leading and r.trailer == trailer
    assert all(set(s.estimates) == {"hybrid"} for s in got)
    # Every message of a step is at the step's time, Foxglove stamps included; the file is in time order.
    messages = list(make_reader(io.BytesIO(out.getvalue())).iter_messages(log_time_order=False))
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times) and times[0] == ORIGIN
    for s in got:
        assert all(m.log_time == s.time_ns for m in s.raw)
    stamped = 0
    for _, ch, m in messages:
        if ch.message_encoding == "json" and ch.topic not in (S.TOPIC_MAP_TRUE, S.TOPIC_MAP_BELIEVED):
            stamp = json.loads(m.data).get("timestamp")
            if stamp is not None:
                assert stamp == {"sec": m.log_time // 10**9, "nsec": m.log_time % 10**9}
                stamped += 1
    assert stamped == 2 * len(steps)  # the truth's pose and the estimate's pose of every step


def test_step_clock_logs_are_unchanged_by_the_recording_clock():
    """A version 1 log still reads with step-derived times and no leading messages."""
    buf = io.BytesIO()
    with LogWriter(buf, META, TRUE_BYTES, BELIEVED_BYTES) as w:
        for k in (1, 2, 3):
            w.write_step({"step": k, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"})
    r = open_log(io.BytesIO(buf.getvalue()))
    got = list(r.steps())
    assert r.metadata["format_version"] == S.LOG_FORMAT_VERSION and r.time_origin is None
    assert [(s.step, s.time_ns, s.leading) for s in got] == [(k, k * S.NS_PER_STEP, []) for k in (1, 2, 3)]


def test_the_writer_refuses_what_the_reader_could_not_order():
    buf = io.BytesIO()
    w = LogWriter(buf, REC_META, TRUE_BYTES, BELIEVED_BYTES)
    with pytest.raises(ValueError, match="needs each step's time_ns"):
        w.write_step({"step": 1, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"})
    w.write_step({"step": 1, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"}, None, ORIGIN + 10)
    with pytest.raises(ValueError, match="step times must increase"):
        w.write_step({"step": 2, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"}, None, ORIGIN + 10)


def test_a_measurement_out_of_time_order_is_one_line():
    from mcap.writer import Writer

    from pipeloc_cli.logs.writer import log_metadata

    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    w.add_metadata("pipeloc", {"json": S.dumps(log_metadata(REC_META, TRUE_BYTES, BELIEVED_BYTES))})
    w.add_attachment(0, 0, "true.map", "application/json", TRUE_BYTES)
    w.add_attachment(0, 0, "believed.map", "application/json", BELIEVED_BYTES)
    sid = w.register_schema("pipeloc.Measurement", "jsonschema", b"{}")
    cid = w.register_channel(S.TOPIC_MEASUREMENT, "json", sid)
    for k, t in ((1, ORIGIN + 20), (2, ORIGIN + 10)):
        w.add_message(cid, t, S.dumps({"step": k, "dx": 5.0, "bend": 0.0, "turn": None, "z": "link"}).encode(), t)
    w.finish()
    with pytest.raises(InputError, match="out of order"):
        list(open_log(io.BytesIO(buf.getvalue())).steps())
