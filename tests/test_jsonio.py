"""pipeloc_cli/jsonio.py: orjson's answers where they are the standard library's, the library's elsewhere.

Writing must give the bytes of ``dumps`` (the encoder every log was written
with) and reading the values of ``json.loads``, over generated messages:
the floats where orjson's text is not repr's, integers beyond 64 bits, text
that is not JSON, NaN, non-ASCII strings and keys.
"""

import json
import math

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli import jsonio

_small = st.sampled_from([5e-5, -1e-5, 9.99e-5, 1e-4, 2e-7, -1e-310, 5e-324, 0.0, -0.0, 1e16, 1.5e22, 123456.789e-9])
_floats = st.floats() | _small  # NaN and infinities included: dumps refuses them, so must dumps_flat
_ints = st.integers() | st.sampled_from([2**63 - 1, 2**63, 2**64 - 1, 2**64, -(2**63), -(2**63) - 1, 10**30])
_text = st.text() | st.sampled_from(["node", "link", "map", "\x7f", "\x00", "é", "\ud800", "a\"b\\c", "\n\t"])
_scalars = st.none() | st.booleans() | _ints | _floats | _text
_flat = st.dictionaries(_text, _scalars, max_size=8)


def same(a, b) -> bool:
    """Equal values of equal types all the way down (-0.0 is not 0.0, an int is not a float, NaN is NaN)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def outcome(fn, *args):
    try:
        return "ok", fn(*args)
    except (ValueError, TypeError, RecursionError) as e:
        return "error", type(e)


@settings(max_examples=800, deadline=None)
@given(_flat)
def test_dumps_flat_writes_the_bytes_of_dumps(doc):
    want = outcome(lambda d: jsonio.dumps(d).encode(), doc)
    got = outcome(jsonio.dumps_flat, doc)
    assert got[0] == want[0]
    if want[0] == "ok":
        assert got[1] == want[1]
    else:
        assert issubclass(got[1], ValueError) == issubclass(want[1], ValueError)


@settings(max_examples=2000, deadline=None)
@given(st.floats() | _small)
def test_orjson_writes_a_repr_like_float_as_repr_does(x):
    if jsonio.repr_like(x):
        assert orjson.dumps(x) == repr(x).encode()
    else:
        assert not (math.isfinite(x) and (x == 0 or abs(x) >= 1e-4))


_ascii = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E))


@settings(max_examples=500, deadline=None)
@given(st.recursive(st.none() | st.booleans() | _ints | _floats | _ascii,
                    lambda c: st.lists(c, max_size=4) | st.dictionaries(_ascii, c, max_size=4), max_leaves=12))
def test_dumps_sorted_writes_the_bytes_of_dumps(doc):
    """What its callers give it (floats repr_like, keys sorted, printable ASCII), it writes as dumps does."""

    def sort(v):
        if isinstance(v, dict):
            return {k: sort(v[k]) for k in sorted(v)}
        return [sort(x) for x in v] if isinstance(v, list) else v

    def floats(v):
        if isinstance(v, float):
            yield v
        for x in v.values() if isinstance(v, dict) else v if isinstance(v, list) else ():
            yield from floats(x)

    if not all(jsonio.repr_like(x) for x in floats(doc)):
        return
    doc = sort(doc)
    got = jsonio.dumps_sorted(doc)
    if got is None:  # an integer beyond 64 bits
        with pytest.raises(orjson.JSONEncodeError):
            orjson.dumps(doc)
    else:
        assert got == jsonio.dumps(doc).encode()


def test_dumps_flat_takes_orjsons_path_and_the_standard_one():
    """Both paths are taken (the test above would pass with the standard library alone)."""
    plain = {"dx": 5.0, "step": 3, "z": "link", "turn": None, "bend": 0.25}
    assert jsonio.dumps_flat(plain) == orjson.dumps(plain, option=orjson.OPT_SORT_KEYS)
    tiny = {"dx": 5e-5}
    assert orjson.dumps(tiny) != json.dumps(tiny, separators=(",", ":")).encode()  # orjson writes 0.00005
    assert jsonio.dumps_flat(tiny) == b'{"dx":5e-05}'
    with pytest.raises(ValueError):
        jsonio.dumps_flat({"dx": float("nan")})  # orjson would write null


def _json_texts():
    values = st.recursive(_scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(_text, c, max_size=4),
                          max_leaves=10)
    encoded = values.map(lambda v: json.dumps(v, ensure_ascii=False).encode("utf-8", "surrogatepass"))
    ascii_ = values.map(lambda v: json.dumps(v).encode())
    pieces = st.sampled_from([b"{", b"}", b"[", b"]", b",", b":", b'"a"', b'"step"', b"1", b"-0", b"1e400", b"NaN",
                              b"Infinity", b"123456789012345678901234", b"18446744073709551616", b"9223372036854775808",
                              b"0.1", b"1E5", b" ", b"\n", b"\x0c", b"\xef\xbb\xbf", b"\xff", b'"\\ud800"', b"true",
                              b"null", b"\x00", b'"\x01"'])
    return encoded | ascii_ | st.lists(pieces, max_size=10).map(b"".join) | st.binary(max_size=40)


@settings(max_examples=1500, deadline=None)
@given(_json_texts())
def test_loads_reads_what_json_loads_reads(data):
    def standard(b):
        return json.loads(b.decode())  # as the reader always read a message: UTF-8, then json

    want, got = outcome(standard, data), outcome(jsonio.loads, data)
    assert got[0] == want[0], data
    if want[0] == "ok":
        assert same(got[1], want[1]), data


def test_loads_takes_orjsons_path_and_the_standard_one(monkeypatch):
    """orjson reads what it writes back to the same bytes (nested too); json reads the rest."""
    assert math.isnan(jsonio.loads(b'{"dx":NaN}')["dx"])
    assert jsonio.loads(b'{"step":18446744073709551616}')["step"] == 2**64  # an int, as json reads it

    class NoStandard:
        def raw_decode(self, text):
            raise AssertionError("read by json")

        decode = raw_decode

    monkeypatch.setattr(jsonio, "_JSON", NoStandard())
    assert jsonio.loads(b'{"step":3,"dx":5.0,"a":{"b":[1,null]}}') == {"step": 3, "dx": 5.0, "a": {"b": [1, None]}}
    for standard_only in (b'{"step":18446744073709551616}', b'{"dx":NaN}', b'{"dx":5e-05}', b'{"a": 1}',
                          b'{"a":"\\ud800"}', b'{"a":1,"a":2}'):
        with pytest.raises(AssertionError, match="read by json"):
            jsonio.loads(standard_only)


def test_numpy_scalars_are_written_as_dumps_writes_them():
    doc = {"a": np.float64(0.1), "b": np.int64(7), "c": 1.5}
    assert jsonio.dumps_flat(doc) == jsonio.dumps(doc).encode() == b'{"a":0.1,"b":7,"c":1.5}'
