"""The JSON of the messages of every step, by orjson where its answer is the standard library's.

A log's messages are written as :func:`dumps` writes them (sorted
keys, no spaces, floats by ``repr``) and read as ``json.loads`` reads them.
orjson does both several times faster (a float's text in a tenth of
``repr``'s time), and for the flat messages of a step (a measurement, a
truth, an estimate, a pose) gives the same answer, except in these cases,
which this module sends to the standard library so that the bytes written
and the values read never depend on which one ran:

- writing, orjson writes a float below 1e-4 in magnitude as ``0.00005`` or
  ``5e-6`` where ``repr`` writes ``5e-05``, ``5e-06`` (the same value, the
  same digits), and every other finite float as ``repr`` does (checked
  over every binary exponent, and by a test); it writes NaN and the
  infinities as ``null``. So orjson writes a message only where each of
  its floats ``x`` is :func:`repr_like` (``1e-4 <= abs(x) < inf`` or
  ``x == 0``), the rest is written by ``dumps``. It writes characters
  beyond ASCII, and DEL, as they are, where ``dumps`` escapes them (the
  other characters it escapes as ``dumps`` does): a message holding any
  goes to ``dumps`` too;
- reading, orjson refuses NaN, Infinity, numbers beyond a double and lone
  surrogates, which ``json.loads`` reads, and it reads an integer beyond 64
  bits as a float. So orjson's reading of a message is taken where orjson
  writes it back to the same bytes (as it does a message that pipeloc
  wrote, floats below 1e-4 aside): then the text is orjson's own writing
  of that value, whose integers are integers and whose floats, strings and
  keys read the same by either library; any other message is read by
  ``json.loads``.

tests/test_jsonio.py holds both directions to the standard library's
answers over generated messages.
"""

from __future__ import annotations

import json
import math

import orjson


def dumps(obj) -> str:
    """Deterministic JSON, the text of every message of a log: sorted keys, no spaces, floats by repr,
    no NaN (the standard library's encoder)."""
    return _ENCODER.encode(obj)


def _default(o):
    # numpy scalars (np.int64 is no int subclass); arrays as lists.
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"cannot write {type(o).__name__} to a log")


_ENCODER = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=False, default=_default)
_INF = math.inf
_SORT = orjson.OPT_SORT_KEYS
_oj_loads, _oj_dumps = orjson.loads, orjson.dumps
_JSON = json.JSONDecoder()


def repr_like(x: float) -> bool:
    """Whether orjson writes the float ``x`` as ``repr`` does, finite (hot callers write the test inline)."""
    return 1e-4 <= abs(x) < _INF or x == 0.0


def dumps_flat(doc: dict) -> bytes:
    """``dumps(doc).encode()`` of a flat message (str keys; None, bool, int, float or str values)."""
    for v in doc.values():
        t = type(v)
        if t is float:
            if not (1e-4 <= abs(v) < _INF or v == 0.0):
                break
        elif not (t is str or t is int or v is None or t is bool):
            break
    else:
        try:
            b = orjson.dumps(doc, option=_SORT)
        except (orjson.JSONEncodeError, TypeError):  # an integer beyond 64 bits, a key that is no str
            b = None
        if b is not None and b.isascii() and b"\x7f" not in b:
            return b
    return dumps(doc).encode()


def dumps_sorted(doc) -> bytes | None:
    """orjson's bytes of ``doc``, for a caller that has checked each of its floats :func:`repr_like`, built
    each dict with its keys in sorted order and written only printable ASCII strings: the bytes of
    ``dumps``. None where orjson cannot write it (an integer beyond 64 bits): the caller uses dumps."""
    try:
        return orjson.dumps(doc)
    except orjson.JSONEncodeError:
        return None


def loads(data: bytes):
    """``json.loads(data)`` of a message's bytes (ValueError or RecursionError where it is not JSON): orjson's
    reading where orjson writes it back to the same bytes (see above), else json's."""
    try:
        doc = _oj_loads(data)
        if _oj_dumps(doc) == data:
            return doc
    except orjson.JSONDecodeError:
        pass
    text = data.decode()  # UTF-8, which json.loads would guess among others
    try:
        doc, end = _JSON.raw_decode(text)
    except ValueError:
        end = -1
    if end != len(text):  # whitespace around it (pipeloc writes none), or not JSON: json.loads's answer
        doc = _JSON.decode(text)
    return doc
