"""zeta of eq. 7: the nearest node and nearest link distances equal brute force.

Random maps of random polylines (dense clusters, degenerate short segments,
zero-length links), queried at random points near and far, on vertices and
on segments. Both paths of the query are exercised: the candidate grid
(points on or near the map) and the KD-tree indexes of network/geometry.py
for points off the grid (far away), whose ball-query fallback the dense
clusters trigger.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.network import candidates as spatial
from pipeloc_cli.network.candidates import CandidateGrid, MapDistance, nearest_link_distance, nearest_node_distance
from pipeloc_cli.network.model import HybridMap
from pipeloc_cli.filters.mode import _pose_on as _compiled_pose_on


def brute_segments(p, a, b):
    """(P, S) distances from points to segments, straightforwardly."""
    p = p[:, None, :]
    ab = (b - a)[None]
    ap = p - a[None]
    den = np.sum(ab * ab, axis=-1)
    t = np.where(den > 0, np.sum(ap * ab, axis=-1) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a[None] + ab * t[..., None]
    return np.linalg.norm(p - q, axis=-1)


def segments_of(hmap):
    starts = set(hmap.geom_ptr[:-1].tolist())
    ends = np.array([v for v in range(len(hmap.geom_xy)) if v not in starts], dtype=np.int64)
    return hmap.geom_xy[ends - 1], hmap.geom_xy[ends], ends


@st.composite
def maps_and_points(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    scale = draw(st.sampled_from([1.0, 50.0, 2000.0]))
    n_nodes = draw(st.integers(1, 25))
    xy = rng.uniform(0, scale, (n_nodes, 2))
    if draw(st.booleans()):  # a dense cluster: many nodes within a tiny region
        k = max(1, n_nodes // 2)
        xy[:k] = xy[0] + rng.normal(0, scale * 1e-4, (k, 2))
    n_links = draw(st.integers(1, 30))
    u = rng.integers(0, n_nodes, n_links)
    v = rng.integers(0, n_nodes, n_links)
    geoms = []
    for l in range(n_links):
        kind = rng.integers(0, 4)
        a, b = xy[u[l]], xy[v[l]]
        if kind == 0:
            g = None  # straight
        elif kind == 1:  # a wiggly polyline
            n_in = rng.integers(1, 6)
            mid = a + (b - a) * np.sort(rng.random(n_in))[:, None] + rng.normal(0, scale * 0.05, (n_in, 2))
            g = np.vstack([a, mid, b])
        elif kind == 2:  # degenerate short segments
            eps = scale * 10.0 ** rng.uniform(-9, -5)
            g = np.vstack([a, a + eps, a + 2 * eps, b])
        else:  # a long detour
            g = np.vstack([a, rng.uniform(-scale, 2 * scale, 2), b])
        geoms.append(g)
    hmap = HybridMap.from_parts(xy, u, v, geometries=geoms)
    a, b, _ = segments_of(hmap)
    # Query points: near, far, on vertices, on segments, at nodes.
    n_q = 40
    pts = [
        rng.uniform(-0.2 * scale, 1.2 * scale, (n_q, 2)),
        rng.uniform(-50 * scale, 50 * scale, (8, 2)),
        hmap.geom_xy[rng.integers(0, len(hmap.geom_xy), 8)],
        xy[rng.integers(0, n_nodes, 4)] + rng.normal(0, scale * 1e-4, (4, 2)),
    ]
    s = rng.integers(0, len(a), 10)
    pts.append(a[s] + (b[s] - a[s]) * rng.random(10)[:, None])
    cell = draw(st.sampled_from([None, None, scale / 7.0, scale * 3.0]))
    return hmap, np.vstack(pts), cell


@contextmanager
def small_blocks(on: bool):
    """Build the grid in tiny chunks and gather through the candidate index (the large-map layout)."""
    saved = spatial._BUILD_CHUNK, spatial._DIRECT_MAX
    if on:
        spatial._BUILD_CHUNK, spatial._DIRECT_MAX = 5, 0
    try:
        yield
    finally:
        spatial._BUILD_CHUNK, spatial._DIRECT_MAX = saved


@settings(max_examples=60, deadline=None, derandomize=True)
@given(maps_and_points(), st.booleans())
def test_distances_equal_brute_force(case, large_layout):
    hmap, pts, cell = case
    with small_blocks(large_layout):
        md = MapDistance(hmap, cell_nodes=cell, cell_links=cell)
    assert md.links._direct != large_layout
    a, b, _ = segments_of(hmap)
    scale = max(1.0, float(np.abs(pts).max()))
    tol = 1e-9 * scale
    np.testing.assert_allclose(md.link(pts), brute_segments(pts, a, b).min(axis=1), rtol=0, atol=tol)
    node_bf = np.linalg.norm(pts[:, None, :] - hmap.node_xy[None], axis=-1).min(axis=1)
    np.testing.assert_allclose(md.node(pts), node_bf, rtol=0, atol=tol)
    np.testing.assert_allclose(md.link_sq(pts), md.link(pts) ** 2, rtol=1e-12, atol=tol * tol)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(maps_and_points(), st.booleans())
def test_locate_is_a_nearest_point(case, large_layout):
    hmap, pts, cell = case
    with small_blocks(large_layout):
        md = MapDistance(hmap, cell_links=cell)
    link, x, dist, seg = md.locate(pts)
    one = [md.locate_point(float(px), float(py)) for px, py in pts]
    np.testing.assert_allclose([o[2] for o in one], dist, rtol=0, atol=1e-9 * max(1.0, float(np.abs(pts).max())))
    for (px, py), o in zip(pts, one):  # a point's own locate: the same element, so the same link, x and segment
        l1, x1, d1, s1 = md.locate(np.array([[px, py]]))
        assert (o[0], o[1], o[3]) == (int(l1[0]), float(x1[0]), int(s1[0]))
    a, b, _ = segments_of(hmap)
    scale = max(1.0, float(np.abs(pts).max()))
    np.testing.assert_allclose(dist, brute_segments(pts, a, b).min(axis=1), rtol=0, atol=1e-9 * scale)
    assert np.all(hmap.seg_link[seg] == link)
    assert np.all((x >= 0) & (x <= hmap.link_length[link] + 1e-9 * scale))
    # The located hybrid position is a point of the link at the reported distance (eq. 2 round trip).
    q = hmap.to_global(np.zeros(len(pts), bool), link, x, np.ones(len(pts), np.int64))[:, :2]
    np.testing.assert_allclose(np.linalg.norm(q - pts, axis=1), dist, rtol=0, atol=1e-7 * scale)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(maps_and_points())
def test_network_segment_index_equals_brute_force(case):
    """The KD-tree path used for points off the grid is exact on its own too."""
    hmap, pts, _ = case
    seg, t, d = hmap.segment_index.nearest(pts)
    a, b, ends = segments_of(hmap)
    scale = max(1.0, float(np.abs(pts).max()))
    np.testing.assert_allclose(d, brute_segments(pts, a, b).min(axis=1), rtol=0, atol=1e-9 * scale)
    assert np.isin(seg, ends).all()


def test_grid_candidates_are_few_and_points_off_grid_are_answered():
    rng = np.random.default_rng(3)
    # A 20 x 20 street grid of 10 m blocks, and one pipe 3 km away: a wide empty region inside the box.
    ij = np.array([(i, j) for i in range(20) for j in range(20)])
    node_xy = np.vstack([ij * 10.0, [[3000.0, 3000.0], [3010.0, 3000.0]]])
    idx = {tuple(p): k for k, p in enumerate(ij.tolist())}
    u, v = [400], [401]
    for (i, j), k in idx.items():
        if (i + 1, j) in idx:
            u.append(k), v.append(idx[(i + 1, j)])
        if (i, j + 1) in idx:
            u.append(k), v.append(idx[(i, j + 1)])
    hmap = HybridMap.from_parts(node_xy, u, v)
    md = MapDistance(hmap)
    # A point on the network scores a handful of segments, not all 761.
    link = rng.integers(0, hmap.n_links, 500)
    on, _ = hmap.point_on_link(link, rng.random(500) * hmap.link_length[link])
    cells = md.links.cell_of(on + rng.normal(0, 1.0, on.shape))
    assert np.mean(np.diff(md.links.ptr)[cells]) < 8
    assert md.links.n_far > 0
    far = np.vstack([rng.uniform(-5000, 5000, (50, 2)), rng.uniform(500, 2500, (50, 2))])
    assert np.any(md.links.cell_of(far[:50]) < 0)
    assert np.all(md.links.cell_of(far[50:]) < 0)  # inside the box, far from every pipe: no list
    a, b, _ = segments_of(hmap)
    np.testing.assert_allclose(md.link(far), brute_segments(far, a, b).min(axis=1), atol=1e-8)
    np.testing.assert_allclose(nearest_link_distance(hmap, far), md.link(far))
    np.testing.assert_allclose(
        nearest_node_distance(hmap, far), np.linalg.norm(far[:, None] - node_xy[None], axis=-1).min(axis=1), atol=1e-8
    )


def test_single_point_map_and_empty_queries():
    grid = CandidateGrid(np.array([[3.0, 4.0]]), np.array([[3.0, 4.0]]), cell=1.0)
    assert grid.distance_sq(np.array([[3.5, 4.5]]))[0] == pytest.approx(0.5)
    with pytest.raises(ValueError):
        grid.distance_sq(np.array([[0.0, 0.0]]))  # off the grid: MapDistance answers those
    hmap = HybridMap.from_parts([[0.0, 0.0], [10.0, 0.0]], [0], [1])
    md = MapDistance(hmap)
    assert md.link(np.zeros((0, 2))).shape == (0,)
    assert md.node([[5.0, 0.0]])[0] == pytest.approx(5.0)
    assert md.link([[5.0, 2.0]])[0] == pytest.approx(2.0)


def test_points_located_from_several_threads_at_once_are_located_right():
    """locate_point's kernel drops the GIL: threads sharing a map's index each get their own point's answer."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(11)
    ij = np.array([(i, j) for i in range(12) for j in range(12)], dtype=float) * 25.0
    idx = {tuple(p): k for k, p in enumerate(ij.tolist())}
    u = [idx[(a, b)] for (a, b) in idx if (a + 25.0, b) in idx]
    v = [idx[(a + 25.0, b)] for (a, b) in idx if (a + 25.0, b) in idx]
    hmap = HybridMap.from_parts(ij, u, v)
    md = MapDistance(hmap)
    pts = rng.uniform(0, 275, (4, 2000, 2))
    expected = [[md.locate_point(float(x), float(y)) for x, y in p] for p in pts]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda p: [md.locate_point(float(x), float(y)) for x, y in p], pts))
    assert got == expected


@settings(max_examples=40, deadline=None, derandomize=True)
@given(maps_and_points(), st.integers(0, 2**31))
def test_pose_at_is_eq_2_of_to_global_bit_for_bit(case, seed):
    """The scalar fast path for one pose gives to_global's numbers: at every node for every direction index
    (invalid ones give heading 0) bit for bit, and along links in both directions within rounding (its
    reversed heading adds 2 pi where to_global adds pi twice). The same code compiled on the map's arrays
    (the hybrid filter's estimate kernel) gives pose_at's numbers bit for bit."""
    hmap = case[0]
    rng = np.random.default_rng(seed)
    tables = hmap.pose_tables()
    for n in range(hmap.n_nodes):
        deg = int(hmap.degree[n])
        for d in range(-deg - 1, deg + 2):
            g = hmap.to_global(np.array([True]), np.array([n]), np.array([0.0]), np.array([d]))[0]
            assert hmap.pose_at(True, n, 0.0, d) == tuple(g) == _compiled_pose_on(*tables, True, n, 0.0, d)
    link = rng.integers(0, hmap.n_links, 30)
    x = rng.random(30) * hmap.link_length[link]
    x[:3] = 0.0, hmap.link_length[link[1]], hmap.link_length[link[2]] * 2  # the ends, and beyond (clipped)
    d = rng.choice([-1, 1], 30)
    g = hmap.to_global(np.zeros(30, dtype=bool), link, x, d)
    for i in range(30):
        np.testing.assert_allclose(hmap.pose_at(False, link[i], x[i], d[i]), g[i], rtol=1e-15, atol=1e-12)
        assert hmap.pose_at(False, link[i], x[i], d[i]) == _compiled_pose_on(*tables, False, int(link[i]),
                                                                             float(x[i]), int(d[i]))
