"""The filters, and the registry every command, the sweep and the docs take them from.

Adding a filter is one module (a class following :class:`~pipeloc_cli.filters.base.Filter`,
with its ``Params`` dataclass) and one line below; its defaults go in the bundled
``default.yaml`` under ``filters.<name>``.
"""

from __future__ import annotations

from .base import Estimate, Filter, Measurement
from .continuous import ContinuousFilter
from .grid import GridFilter
from .hybrid import HybridFilter

#: {name: class} of every filter, in the order commands list them.
REGISTRY: dict[str, type] = {cls.name: cls for cls in (HybridFilter, ContinuousFilter, GridFilter)}
NAMES: tuple[str, ...] = tuple(REGISTRY)

__all__ = ["Estimate", "Filter", "Measurement", "NAMES", "REGISTRY", "filter_class"]


def filter_class(name: str) -> type:
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown filter {name!r}; filters are {', '.join(NAMES)}") from None
