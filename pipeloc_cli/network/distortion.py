"""Smooth map error, eq. 29 (paper section V).

Every point ``(x, y)`` of the map is moved in both x and y by the same
displacement

    delta = dx_M * (sin(k_M * x) + sin(k_M * y))            (eq. 29)

so nearby points move alike and the error is smooth over space, of
magnitude up to ``2 dx_M``. The paper moves the nodes; here the links keep
their polylines (D9 in docs/decisions.md), so every polyline vertex moves by
the same rule, and a pipe's along-pipe length is scaled by how much its
polyline stretched. The robot drives the true map; the filters are given the
distorted one.
"""

from __future__ import annotations

import numpy as np

from .model import HybridMap


def displacement(xy, dx_M, k_M=0.01):
    """Eq. 29 displacement of points ``xy`` (..., 2): the same value for x and y, shape (...,)."""
    xy = np.asarray(xy, dtype=np.float64)
    return dx_M * (np.sin(k_M * xy[..., 0]) + np.sin(k_M * xy[..., 1]))


def distort(hmap: HybridMap, dx_M: float, k_M: float = 0.01) -> HybridMap:
    """The map with eq. 29 applied to every node and polyline vertex.

    Same topology, ids and link order. Each link's length is scaled by its
    new polyline length over its old one (unchanged for a zero-length polyline).
    ``dx_M = 0`` returns the map itself.
    """
    if dx_M == 0:
        return hmap
    node_xy = hmap.node_xy + displacement(hmap.node_xy, dx_M, k_M)[:, None]
    geom_xy = hmap.geom_xy + displacement(hmap.geom_xy, dx_M, k_M)[:, None]
    geometries = np.split(geom_xy, hmap.geom_ptr[1:-1]) if hmap.n_links else []
    seg = np.hypot(*np.diff(geom_xy, axis=0).T) if len(geom_xy) > 1 else np.zeros(0)
    # Polyline length per link: sum of its segments (segments across link boundaries excluded).
    within = np.ones(len(seg), dtype=bool)
    within[hmap.geom_ptr[1:-1] - 1] = False
    cum = np.concatenate([[0.0], np.cumsum(np.where(within, seg, 0.0))])
    new_poly = cum[hmap.geom_ptr[1:] - 1] - cum[hmap.geom_ptr[:-1]]
    old_poly = hmap.poly_length
    scale = np.divide(new_poly, old_poly, out=np.ones_like(old_poly), where=old_poly > 0)
    return HybridMap.from_parts(
        node_xy,
        hmap.link_u,
        hmap.link_v,
        link_length=hmap.link_length * scale,
        geometries=geometries,
        node_id=hmap.node_id,
        link_id=hmap.link_id,
    )
