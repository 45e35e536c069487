"""What every filter shares: the measurement and estimate records, typed parameters, the Filter protocol.

A filter sees a map, its typed parameters, a random generator and one step
of measurements at a time; it never reads logs, ground truth or the
simulator, so it runs the same on a log, on a live robot or inside a sweep.

One step's measurements (docs/log-format.md), :class:`Measurement`:

- ``dx``: odometry distance of the step (m), eq. 3 / 18 / 14;
- ``bend``: gyro heading change while moving along the pipe (rad), D9 of docs/decisions.md;
- ``turn``: gyro heading change of the turn at a detected node (rad), eq. 5,
  or None when no turn was measured (z = L, or a missed node);
- ``z_node``: the binary detection, True for z = N, False for z = L.

Parameters are a frozen dataclass per filter (``Filter.Params``). Each field
is either a key of the filter's section of the scenario (:func:`param`, with
the rule its value must satisfy; the default lives in the bundled
``default.yaml`` only) or a value the filter takes from elsewhere in the
scenario (:func:`from_scenario`, e.g. the detector's ``beta_p`` that eq. 20
weighs with). :mod:`pipeloc_cli.scenario` builds the scenario schema and the
parameter objects from these declarations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from .. import jsonio
from ..network.model import HybridMap, HybridPose
from ..values import Check


_INF = math.inf


@dataclass(slots=True)  # not frozen, like Estimate: a frozen record's __init__ costs three times as much
class Measurement:
    """What the robot senses in one time step."""

    dx: float
    bend: float = 0.0
    turn: float | None = None
    z_node: bool = False


@dataclass(slots=True)  # not frozen: a frozen record's __init__ costs a quarter of a filter step at 100 particles
class Estimate:
    """One step's estimate: hybrid pose (eq. 1), global pose (eq. 2), spread (m), confidence, likelihood.

    ``spread`` is how concentrated the belief is around the estimate: the
    weighted median distance of the particles (or of the grid's mass) to it,
    in metres. ``confidence`` is the belief's probability that the robot is
    within the error threshold (25 m) of the estimate. ``log_likelihood`` is
    the log of the step's measurement's likelihood under the filter's
    prediction (None where it has none: a smoothed estimate).
    """

    is_node: bool
    index: int
    x: float
    d: int
    gx: float
    gy: float
    theta: float
    spread: float
    confidence: float | None = None
    log_likelihood: float | None = None

    def to_message(self, step: int) -> dict:
        """The pipeloc.Estimate message of this estimate at ``step`` (docs/log-format.md)."""
        msg = {
            "step": step,
            "element": "node" if self.is_node else "link",
            "index": int(self.index),
            "x": float(self.x),
            "d": int(self.d),
            "gx": float(self.gx),
            "gy": float(self.gy),
            "theta": float(self.theta),
            "spread": float(self.spread),
        }
        if self.confidence is not None:
            msg["confidence"] = float(self.confidence)
        if self.log_likelihood is not None and math.isfinite(self.log_likelihood):
            msg["log_likelihood"] = float(self.log_likelihood)
        return msg

    def to_json(self, step: int) -> bytes:
        """The JSON of :meth:`to_message` as the log writes it: the bytes of ``dumps`` (sorted keys, floats
        by repr, no NaN), several times faster, for the message localize writes every step."""
        x, gx, gy, theta, spread = float(self.x), float(self.gx), float(self.gy), float(self.theta), float(self.spread)
        c, ll = self.confidence, self.log_likelihood
        el, d, index, step = "node" if self.is_node else "link", int(self.d), int(self.index), int(step)
        if c is not None:
            c = float(c)
        if ll is not None:
            ll = float(ll) if math.isfinite(ll) else None  # to_message leaves a NaN or an infinity out
        # orjson where every float is jsonio.repr_like (written out: this runs every step), each message's
        # dict built at once with its keys in sorted order, as dumps writes them.
        if ((1e-4 <= abs(x) < _INF or x == 0.0) and (1e-4 <= abs(gx) < _INF or gx == 0.0)
                and (1e-4 <= abs(gy) < _INF or gy == 0.0) and (1e-4 <= abs(theta) < _INF or theta == 0.0)
                and (1e-4 <= abs(spread) < _INF or spread == 0.0)
                and (c is None or 1e-4 <= abs(c) < _INF or c == 0.0) and (ll is None or 1e-4 <= abs(ll) or ll == 0.0)):
            if c is not None and ll is not None:
                msg = {"confidence": c, "d": d, "element": el, "gx": gx, "gy": gy, "index": index,
                       "log_likelihood": ll, "spread": spread, "step": step, "theta": theta, "x": x}
            elif c is not None:
                msg = {"confidence": c, "d": d, "element": el, "gx": gx, "gy": gy, "index": index,
                       "spread": spread, "step": step, "theta": theta, "x": x}
            elif ll is not None:
                msg = {"d": d, "element": el, "gx": gx, "gy": gy, "index": index, "log_likelihood": ll,
                       "spread": spread, "step": step, "theta": theta, "x": x}
            else:
                msg = {"d": d, "element": el, "gx": gx, "gy": gy, "index": index, "spread": spread, "step": step,
                       "theta": theta, "x": x}
            b = jsonio.dumps_sorted(msg)
            if b is not None:
                return b
        # raises ValueError for NaN and infinities, as dumps(to_message()) does
        return jsonio.dumps(self.to_message(step)).encode()


def with_likelihood(e: Estimate, log_likelihood: float) -> Estimate:
    return replace(e, log_likelihood=float(log_likelihood))


def share_within(dist, radius: float, weights=None) -> float:
    """The (weighted) share of distances at most ``radius``: the belief's mass near the estimate."""
    near = np.asarray(dist) <= radius
    if weights is None:
        return float(near.mean()) if len(near) else 0.0
    w = np.asarray(weights, dtype=np.float64)
    tot = w.sum()
    return float(w[near].sum() / tot) if tot > 0 else 0.0


# ------------------------------------------------------------ typed parameters
def param(check: Check, doc: str, *, expression: bool = True, keywords: dict | None = None):
    """A field that is a key of the filter's scenario section, checked by ``check``.

    ``expression``: the value may be written "FACTOR * SYMBOL" over the robot's keys.
    ``keywords``: {word: resolver(scenario) -> value}, words the value may be
    instead, resolved against the whole scenario (``sigma_psi: matched``).
    """
    return field(metadata={"check": check, "doc": doc, "expression": expression, "keywords": keywords or {}})


def from_scenario(key: str, doc: str):
    """A field the filter takes from another scenario key (dotted, e.g. ``robot.beta_p``)."""
    return field(metadata={"from": key, "doc": doc})


def same_as(filter_name: str, key: str, doc: str):
    """A field that is another filter's parameter, as resolved for that filter (the grid takes the hybrid's)."""
    return field(metadata={"same_as": (filter_name, key), "doc": doc})


def scenario_keys(params_cls) -> dict:
    """{key: dataclass field} of the keys a Params class reads from its scenario section."""
    return {f.name: f for f in fields(params_cls) if "check" in f.metadata}


# ---------------------------------------------------------------- the protocol
@runtime_checkable
class Filter(Protocol):
    """A localization filter over a :class:`~pipeloc_cli.network.model.HybridMap`.

    Construction: ``cls(hmap, params, rng)`` with ``params`` an instance of
    ``cls.Params``. Then one of :meth:`init_known` / :meth:`init_global`, and
    :meth:`step` once per time step. Counters are plain attributes set in
    ``__init__`` and read by the filtering loop: ``n_recoveries`` (steps whose
    weights all vanished and were reset) and ``events`` (what the last step
    detected, for the log's events topic).
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    params: object
    n_recoveries: int
    events: list  # (kind, detail) of the last step: "lost", "recovered", "injected" (docs/log-format.md)

    def __init__(self, hmap: HybridMap, params, rng: np.random.Generator) -> None: ...

    def init_known(self, pose: HybridPose) -> None:
        """All the belief at a known pose of the map."""

    def init_global(self) -> None:
        """Belief uniform over the network (unknown start)."""

    def step(self, m: Measurement) -> Estimate:
        """One time step: predict with ``m.dx``/``m.bend``/``m.turn``, update with ``m.z_node``, estimate."""

    def particles_xyt(self, n: int | None = None) -> np.ndarray:
        """(K, 3) global poses of the particles (or of at most ``n`` of them), for Foxglove."""
