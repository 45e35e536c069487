"""Checking and showing the values a user writes: one validation layer for every reader.

Scenario keys, filter parameters and sweep files are all checked by the
leaf checkers here (:class:`Number`, :class:`Integer`, :class:`Flag`,
:class:`OneOf`, :class:`Exactly`, :class:`Expression`). A checker's
``check(value)`` returns the normalised value or raises ``ValueError`` with
what is wrong, in words; the caller adds where (``FILE: section.key:``).
Numbers must be finite: NaN and infinity are refused everywhere.

A filter parameter may be a number, ``"SYMBOL"`` or ``"FACTOR * SYMBOL"``
(Table II writes ``1.2 sigma_x``, ``10 sigma_theta``, ``dx``), SYMBOL a key of
the scenario's robot section; :func:`parse_expression` reads it with a
regular expression, never as Python.
"""

from __future__ import annotations

import difflib
import math
import re

# ------------------------------------------------------------------ showing
def show_value(value) -> str:
    """A value as the user wrote it in YAML, for error messages."""
    if value is None:
        return "null (nothing)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return str(value)


def fmt_g(v) -> str:
    """A number in the shortest general form (0.2, 1e-06, 25); other values as text."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return f"{v:g}"
    return str(v)


def did_you_mean(word: str, candidates) -> str:
    """" (did you mean 'x'?)" for the closest candidate, or ""."""
    close = difflib.get_close_matches(str(word), [str(c) for c in candidates], n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def get_dotted(doc, dotted: str, default=None):
    """``doc["a"]["b"]`` for ``"a.b"``; ``default`` where a key is missing."""
    node = doc
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            return default
        node = node[key]
    return node


# ------------------------------------------------------------------ numbers
_NUM = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_SYM = r"[A-Za-z_][A-Za-z0-9_]*"
_NUM_RE = re.compile(rf"^\s*{_NUM}\s*$")
_EXPR_RES = (
    re.compile(rf"^\s*(?P<f>{_NUM})\s*\*\s*(?P<s>{_SYM})\s*$"),
    re.compile(rf"^\s*(?P<s>{_SYM})\s*\*\s*(?P<f>{_NUM})\s*$"),
    re.compile(rf"^\s*(?P<s>{_SYM})\s*$"),
)


def as_number(value):
    """A float from an int, float or numeric string (YAML 1.1 reads 1e-3 as a string), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str) and _NUM_RE.match(value):
        return float(value)
    return None


def parse_expression(text: str, symbols) -> tuple[float, str]:
    """"FACTOR * SYMBOL", "SYMBOL * FACTOR" or "SYMBOL" -> (factor, symbol); ValueError if not."""
    for rx in _EXPR_RES:
        m = rx.match(text)
        if m:
            factor = float(m.group("f")) if "f" in rx.groupindex else 1.0
            sym = m.group("s")
            if sym not in symbols:
                raise ValueError(
                    f"unknown symbol '{sym}' in {text!r}{did_you_mean(sym, symbols)}; symbols are robot keys: "
                    + ", ".join(symbols)
                )
            if not math.isfinite(factor):
                raise ValueError(f"the factor in {text!r} must be a finite number")
            return factor, sym
    raise ValueError(f"must be a number, 'SYMBOL' or 'FACTOR * SYMBOL' (e.g. '1.2 * sigma_x'), got {text!r}")


# ----------------------------------------------------------------- checkers
class Check:
    """One value's rule: ``check(value)`` -> normalised value, or ValueError(what is wrong)."""

    def check(self, value):
        raise NotImplementedError


class Number(Check):
    """A finite number, optionally in a range (open or closed at either end)."""

    def __init__(self, lo=None, hi=None, lo_open=False, hi_open=False):
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open

    def range_text(self) -> str:
        if self.hi is None:
            return f"must be {'>' if self.lo_open else '>='} {fmt_g(self.lo)}"
        if self.lo is None:
            return f"must be {'<' if self.hi_open else '<='} {fmt_g(self.hi)}"
        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        return f"must be in {left}{fmt_g(self.lo)}, {fmt_g(self.hi)}{right}"

    def in_range(self, v: float) -> bool:
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return False
        if self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)):
            return False
        return True

    def check(self, value):
        v = as_number(value)
        if v is None:
            raise ValueError(f"must be a number, got {show_value(value)}")
        if not math.isfinite(v):
            raise ValueError(f"must be a finite number, got {show_value(value)}")
        if not self.in_range(v):
            raise ValueError(f"{self.range_text()}, got {show_value(value)}")
        return v


class Integer(Check):
    def __init__(self, lo: int):
        self.lo = lo

    def check(self, value):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"must be an integer, got {show_value(value)}")
        if value < self.lo:
            raise ValueError(f"must be >= {self.lo}, got {value}")
        return int(value)


class Flag(Check):
    def check(self, value):
        if not isinstance(value, bool):
            raise ValueError(f"must be true or false, got {show_value(value)}")
        return value


class OneOf(Check):
    def __init__(self, *choices):
        self.choices = choices

    def check(self, value):
        if not isinstance(value, str) or value not in self.choices:
            names = ", ".join(f"'{c}'" for c in self.choices)
            raise ValueError(f"must be one of {names}, got {show_value(value)}")
        return value


class Exactly(Check):
    """One allowed value, such as a file's format tag (``what`` names it in the message)."""

    def __init__(self, value, what: str = "format"):
        self.value, self.what = value, what

    def check(self, value):
        if value != self.value:
            raise ValueError(f"unsupported {self.what} {show_value(value)}, expected '{self.value}'")
        return value


class Expression(Number):
    """A filter parameter: a number, "FACTOR * SYMBOL" or a keyword; the range applies to the resolved value.

    ``symbols`` are the names an expression may use (the robot's keys); the
    expression is kept as text, so an override of the symbol carries through.
    ``keywords`` are words the value may be instead (``matched``), resolved by
    the scenario against the whole scenario.
    """

    def __init__(self, symbols=(), keywords=(), **kw):
        super().__init__(**kw)
        self.symbols = tuple(symbols)
        self.keywords = tuple(keywords)

    @classmethod
    def over(cls, rng: Number, symbols, keywords=()) -> "Expression":
        """An expression over ``symbols`` whose resolved value must satisfy ``rng``'s range."""
        return cls(symbols, keywords, lo=rng.lo, hi=rng.hi, lo_open=rng.lo_open, hi_open=rng.hi_open)

    def check(self, value):
        if isinstance(value, str) and value.strip() in self.keywords:
            return value.strip()
        if isinstance(value, str) and as_number(value) is None:
            try:
                parse_expression(value, self.symbols)
            except ValueError as e:
                if self.keywords and " " not in value.strip() and "*" not in value:
                    words = ", ".join(f"'{k}'" for k in self.keywords)
                    raise ValueError(f"{e}; or one of {words}") from None
                raise
            return value.strip()
        return super().check(value)

    def evaluate(self, value, robot: dict) -> float:
        """The parameter's value: a number as is, an expression against the robot section."""
        if isinstance(value, str):
            n = as_number(value)
            if n is not None:
                return n
            factor, sym = parse_expression(value, self.symbols)
            return factor * float(robot[sym])
        return float(value)
