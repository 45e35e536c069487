"""Length column against drawn geometry: how many links disagree, and by how much (docs/maps.md).

A map's link has an along-pipe length (from the source's length column, or
its polyline) and a polyline. Where they disagree the two filters see two
different networks: the hybrid filter moves along links by length, the
continuous filter integrates odometry in the plane of the polylines. Real
exports disagree often (a length column in feet beside coordinates in
metres, lengths of the pipes as laid against schematic drawings), so the
importer and ``pipeloc info`` report it.
"""

from __future__ import annotations

import numpy as np

#: A link disagrees when its length and its polyline's differ by more than this share.
TOLERANCE = 0.10


def length_agreement(length: np.ndarray, poly: np.ndarray, tolerance: float = TOLERANCE) -> dict:
    """Compare lengths (NaN where a link has none) with polyline lengths.

    Returns ``links`` (links with both, the polyline not of zero length),
    ``disagree`` (of those, how many differ by more than ``tolerance``),
    ``tolerance`` and the ratios length / polyline: ``ratio_min``,
    ``ratio_median``, ``ratio_max`` (None when no link has both).
    """
    length = np.asarray(length, dtype=np.float64)
    poly = np.asarray(poly, dtype=np.float64)
    both = np.isfinite(length) & (poly > 0)
    ratio = length[both] / poly[both]
    out = {"links": int(both.sum()), "disagree": int(np.sum(np.abs(ratio - 1.0) > tolerance)), "tolerance": tolerance}
    if len(ratio):
        out.update(ratio_min=float(ratio.min()), ratio_median=float(np.median(ratio)), ratio_max=float(ratio.max()))
    else:
        out.update(ratio_min=None, ratio_median=None, ratio_max=None)
    return out


def agreement_text(a: dict) -> str:
    """One line: ``9917 of 14831 links (67%) differ from their polyline by more than 10% (length / polyline 0.55-1.5)``."""
    if not a["links"]:
        return "no link has a length of its own (polyline lengths are used)"
    share = a["disagree"] / a["links"]
    text = (f"{a['disagree']:,} of {a['links']:,} links ({share:.0%}) differ from their polyline by more than "
            f"{a['tolerance']:.0%}")
    return text + f" (length / polyline {a['ratio_min']:.3g}-{a['ratio_max']:.3g}, median {a['ratio_median']:.3g})"
