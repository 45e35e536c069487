"""The one filtering loop: start filters and step them over measurements, in lockstep.

``pipeloc localize`` (over a log), the sweep (over a trajectory in memory)
and the demo all run filters through :func:`start` and :func:`track`, so the
start choice and the order of calls are the same everywhere.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import TypeVar

import numpy as np

from ..network.model import HybridMap, HybridPose
from . import filter_class
from .base import Estimate, Filter, Measurement

INITS = ("known", "global")

T = TypeVar("T")


def make(name: str, hmap: HybridMap, params, rng: np.random.Generator) -> Filter:
    """A filter of the registry, built on ``hmap`` with its typed ``params``."""
    return filter_class(name)(hmap, params, rng)


def start(f: Filter, init: str, pose: HybridPose | None = None) -> Filter:
    """``known``: all belief at ``pose`` (the log's start pose); ``global``: uniform over the network."""
    if init == "known":
        if pose is None:
            raise ValueError("a known start needs a start pose")
        f.init_known(pose)
    elif init == "global":
        f.init_global()
    else:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    return f


def track(
    filters: Mapping[str, Filter], items: Iterable[T], measurement: Callable[[T], Measurement]
) -> Iterator[tuple[T, dict[str, Estimate]]]:
    """Step every filter on each item's measurement; yield (item, {filter name: estimate}) per step."""
    if len(filters) == 1:  # the usual case: one filter, without a comprehension's call a step
        (name, f), = filters.items()
        for item in items:
            yield item, {name: f.step(measurement(item))}
        return
    for item in items:
        m = measurement(item)
        yield item, {name: f.step(m) for name, f in filters.items()}


END = object()  # the item track_smoothed gives with the smoothers' last estimates


def track_smoothed(filters: Mapping[str, Filter], items: Iterable[T], measurement: Callable[[T], Measurement],
                   smoothers: Mapping[str, object]):
    """:func:`track` with a smoother riding along some filters (:mod:`.smoothing`).

    Yields ``(item, {filter: estimate}, ready)`` per step, ``ready`` the smoothed
    estimates final by then as ``(filter, kind, step index, Estimate)``; then
    once ``(END, {}, ready)`` with the rest.
    """
    for t, item in enumerate(items):
        m = measurement(item)
        est = {name: f.step(m) for name, f in filters.items()}
        ready = [(name, kind, i, e) for name, sm in smoothers.items() for kind, i, e in sm.record(t, m)]
        yield item, est, ready
    yield END, {}, [(name, kind, i, e) for name, sm in smoothers.items() for kind, i, e in sm.finish()]
