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

Numbers are also bounded (:data:`BOUNDS`, docs/scenarios.md "Bounds"):
beyond the bounds the simulator or the filters overflow, underflow or
stall, so a scenario there is refused with the key and the bound. Resources
are checked up front: :func:`check_memory` refuses what cannot fit in this
machine's memory, saying how much it would need.
"""

from __future__ import annotations

import difflib
import math
import os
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


# ------------------------------------------------------------------- bounds
#: The sane range of each kind of scenario number (docs/scenarios.md, "Bounds"). Outside them the
#: simulator or the filters break: squares of 1e-300 underflow to 0 and divide, 1e308 overflows to
#: infinity, a noise of kilometres per step walks particles through thousands of links.
BOUNDS = {
    "step_m": (1e-3, 1e3),  # a commanded step (m): a millimetre to a kilometre
    "noise_m": (0.0, 1e3),  # the robot's uniform motion noise u_x (m)
    "robot_sigma": (0.0, 10.0),  # the robot's sigma per metre or per radian (sigma_x, sigma_theta)
    "filter_sigma": (0.0, 100.0),  # the filters' noise per metre or per radian (sigma_psi, sigma_omega, ...)
    "filter_noise_m": (0.0, 1e4),  # the filters' uniform drift u_psi (m): Table II scales the robot's u_x
    "std_m": (1e-3, 1e5),  # a filter's standard deviation in metres (sigma_n, sigma_l, sigma_g)
    "std_rad": (1e-3, 100.0),  # a filter's angular standard deviation (sigma_rho)
    "distortion_m": (0.0, 1e3),  # eq. 29 magnitude dx_M (m)
    "frequency": (0.0, 10.0),  # eq. 29 spatial frequency k_M (1/m)
    "scale": (0.0, 1e6),  # a factor on weights (mixture_weight)
}
MAX_STEPS = 10**9  # time steps of one trajectory


def bounded(kind: str, lo_open: bool = False) -> "Number":
    """The checker of one kind of number of :data:`BOUNDS` (``lo_open``: the low end excluded)."""
    lo, hi = BOUNDS[kind]
    return Number(lo=lo, hi=hi, lo_open=lo_open)


# ------------------------------------------------------------------ resources
def fmt_bytes(n: float) -> str:
    """A size for people: 512 B, 3.2 MB, 7.5 GB."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} EB"  # pragma: no cover


def available_memory() -> int | None:
    """Bytes of memory this process could still get: MemAvailable on Linux, else physical memory; None if unknown."""
    try:
        with open("/proc/meminfo", "rb") as f:
            for line in f:
                if line.startswith(b"MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


#: Below this a check does not even look at the machine's memory.
_SMALL = 256 * 2**20


def check_memory(n_bytes: int, what: str) -> None:
    """ValueError ``WHAT needs about 12 GB of memory, more than the 8 GB available`` when it cannot fit."""
    if n_bytes <= _SMALL:
        return
    avail = available_memory()
    if avail is not None and n_bytes > avail:
        raise ValueError(f"{what} need about {fmt_bytes(n_bytes)} of memory, more than the {fmt_bytes(avail)} available")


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
            shown = value.strip() if isinstance(value, str) else show_value(value)  # 1e308 read as text by YAML 1.1
            raise ValueError(f"{self.range_text()}, got {shown}")
        return v


class Integer(Check):
    def __init__(self, lo: int, hi: int | None = None):
        self.lo, self.hi = lo, hi

    def check(self, value):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"must be an integer, got {show_value(value)}")
        if value < self.lo:
            raise ValueError(f"must be >= {self.lo}, got {value}")
        if self.hi is not None and value > self.hi:
            raise ValueError(f"must be <= {self.hi:_}".replace("_", " ") + f", got {value}")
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
