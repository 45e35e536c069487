"""Map distortion, eq. 29: delta = dx_M (sin k_M x + sin k_M y), added to both x and y."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.network.distortion import displacement, distort
from pipeloc_cli.network.model import HybridMap

Q = 50 * math.pi  # k_M * Q = pi/2 for k_M = 0.01


def test_displacement_at_points_where_the_sines_are_known():
    # sin(k x) + sin(k y) at k x, k y in {0, pi/2, 3 pi/2}: 0, 1, 2, -1, 0
    pts = np.array([[0, 0], [Q, 0], [Q, Q], [3 * Q, 0], [Q, 3 * Q]])
    expected = 3.0 * np.array([0.0, 1.0, 2.0, -1.0, 0.0])
    np.testing.assert_allclose(displacement(pts, 3.0, 0.01), expected, atol=1e-12)


def test_distort_moves_nodes_and_vertices_by_eq29():
    m = HybridMap.from_parts(
        [[0, 0], [Q, 0], [3 * Q, 0]],
        [0, 1],
        [1, 2],
        geometries=[None, [[Q, 0], [Q, Q], [3 * Q, 0]]],
        node_id=["a", "b", "c"],
        link_id=["p", "q"],
    )
    dm = distort(m, 2.0)
    np.testing.assert_allclose(dm.node_xy, [[0, 0], [Q + 2, 2], [3 * Q - 2, -2]], atol=1e-12)
    np.testing.assert_allclose(dm.link_geometry(1), [[Q + 2, 2], [Q + 4, Q + 4], [3 * Q - 2, -2]], atol=1e-12)
    # same topology, ids, link order
    assert dm.node_id == m.node_id and dm.link_id == m.link_id
    np.testing.assert_array_equal(dm.link_u, m.link_u)
    np.testing.assert_array_equal(dm.link_v, m.link_v)
    np.testing.assert_array_equal(dm.geom_ptr, m.geom_ptr)


def test_link_length_scales_with_the_polyline():
    m = HybridMap.from_parts(
        [[0, 0], [100, 40], [30, 200]],
        [0, 1],
        [1, 2],
        link_length=[300.0, 50.0],  # lengths from a length column, not the polyline
        geometries=[[[0, 0], [60, -20], [100, 40]], None],
    )
    dm = distort(m, 7.0)
    np.testing.assert_allclose(dm.link_length / dm.poly_length, m.link_length / m.poly_length, rtol=1e-12)
    assert not np.allclose(dm.poly_length, m.poly_length)


def test_zero_magnitude_is_the_identity():
    m = HybridMap.from_parts([[0, 0], [10, 5]], [0], [1])
    assert distort(m, 0.0) is m


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    dx_M=st.floats(-20, 20, allow_nan=False),
    k_M=st.floats(0, 0.1, allow_nan=False),
)
def test_every_vertex_follows_eq29(seed, dx_M, k_M):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    xy = rng.uniform(-500, 500, (n, 2))
    u = np.arange(n - 1)
    v = np.arange(1, n)
    geoms = [np.vstack([xy[a], rng.uniform(-500, 500, (int(rng.integers(0, 3)), 2)), xy[b]]) for a, b in zip(u, v)]
    m = HybridMap.from_parts(xy, u, v, geometries=geoms)
    dm = distort(m, dx_M, k_M)
    delta = dx_M * (np.sin(k_M * m.geom_xy[:, 0]) + np.sin(k_M * m.geom_xy[:, 1]))
    if dx_M != 0:
        np.testing.assert_allclose(dm.geom_xy, m.geom_xy + delta[:, None], atol=1e-9)
    delta_n = dx_M * (np.sin(k_M * m.node_xy[:, 0]) + np.sin(k_M * m.node_xy[:, 1]))
    np.testing.assert_allclose(dm.node_xy, m.node_xy + delta_n[:, None], atol=1e-9)
