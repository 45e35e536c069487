"""Simplification of raw networks (paper II-A) and the hybrid map the importer builds (paper II-E)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.network.importers.raw import RawNetwork, _flatten_geometries
from pipeloc_cli.network.mapfile import map_to_bytes
from pipeloc_cli.network.model import wrap_angle
from pipeloc_cli.network.importers import import_network
from pipeloc_cli.network.simplify import simplify

MAPS = Path(__file__).resolve().parent.parent / "maps"


def raw(nodes: dict, links: list, form="csv-pair") -> RawNetwork:
    """nodes {id: (x, y)}; links [(id, a, b, length or None, polyline or None)]."""
    ids = list(nodes)
    idx = {n: i for i, n in enumerate(ids)}
    xy = np.array([nodes[n] for n in ids], dtype=float)
    u = np.array([idx[l[1]] for l in links], dtype=np.int64)
    v = np.array([idx[l[2]] for l in links], dtype=np.int64)
    geoms = [None if l[4] is None else np.asarray(l[4], float) for l in links]
    ptr, gxy = _flatten_geometries(xy, u, v, geoms)
    length = np.array([math.nan if l[3] is None else l[3] for l in links])
    return RawNetwork(form, ["test.csv"], xy, ids, u, v, [l[0] for l in links], length, ptr, gxy)


def run(nodes, links, **kw):
    kw.setdefault("keep_all_components", True)
    return simplify(raw(nodes, links), **kw)


def link_by_id(hmap, lid):
    return hmap.link_id.index(lid)


# ------------------------------------------------------------- joints
def test_straight_chain_is_one_link_with_lengths_summed():
    nodes = {"A": (0, 0), "B": (10, 0), "C": (20, 0), "D": (30, 0)}
    links = [("1", "A", "B", 11.0, None), ("2", "B", "C", 12.0, None), ("3", "C", "D", 13.5, None)]
    hmap, rep = run(nodes, links)
    assert hmap.n_links == 1 and hmap.node_id == ("A", "D")
    assert hmap.link_length[0] == 11.0 + 12.0 + 13.5
    np.testing.assert_array_equal(hmap.link_geometry(0), [[0, 0], [10, 0], [20, 0], [30, 0]])
    assert rep.joints_merged == 2 and rep.links_before == 3 and rep.links_after == 1


def test_chain_without_length_column_keeps_polyline_length():
    nodes = {"A": (0, 0), "B": (3, 4), "C": (6, 8.5)}
    hmap, _ = run(nodes, [("1", "A", "B", None, None), ("2", "B", "C", None, None)])
    assert hmap.n_links == 1
    assert math.isclose(hmap.link_length[0], 5 + math.hypot(3, 4.5))


def test_valve_between_pipes_is_merged():
    nodes = {"A": (0, 0), "B": (50, 0), "B2": (51, 0), "C": (100, 0)}
    links = [("p1", "A", "B", 52.0, None), ("v1", "B", "B2", None, None), ("p2", "B2", "C", None, None)]
    hmap, rep = run(nodes, links)
    assert hmap.link_id == ("p1+v1+p2",)
    assert hmap.link_length[0] == 52.0 + 1.0 + 49.0


def test_chain_orientation_follows_its_first_link_and_order_its_first_member():
    # Links listed out of chain order, some digitised backwards.
    nodes = {"A": (0, 0), "B": (10, 0), "C": (20, 0), "D": (30, 0), "E": (30, 10)}
    links = [
        ("x", "D", "E", None, None),  # D is a corner (90 degrees): stays
        ("m", "C", "B", None, None),  # lowest index of the chain A-B-C-D: the chain runs C -> B, i.e. D -> A
        ("k", "A", "B", None, None),
        ("n", "D", "C", None, None),
    ]
    hmap, _ = run(nodes, links)
    assert hmap.link_id == ("x", "n+m+k")
    l = link_by_id(hmap, "n+m+k")
    assert hmap.node_id[hmap.link_u[l]] == "D" and hmap.node_id[hmap.link_v[l]] == "A"
    np.testing.assert_array_equal(hmap.link_geometry(l), [[30, 0], [20, 0], [10, 0], [0, 0]])


def test_corner_is_kept():
    nodes = {"A": (0, 0), "B": (10, 0), "C": (10, 10)}
    hmap, rep = run(nodes, [("1", "A", "B", None, None), ("2", "B", "C", None, None)])
    assert hmap.n_nodes == 3 and hmap.n_links == 2 and rep.corners_kept == 1 and rep.joints_merged == 0


@settings(max_examples=60, deadline=None, derandomize=True)
@given(turn=st.floats(0.0, 179.0), corner=st.floats(1.0, 179.0), heading=st.floats(-math.pi, math.pi))
def test_degree_two_node_merged_iff_turn_below_corner_angle(turn, corner, heading):
    if abs(turn - corner) < 1e-6:
        return
    h2 = heading + math.radians(turn)
    b = (100.0, 50.0)
    a = (b[0] - 20 * math.cos(heading), b[1] - 20 * math.sin(heading))
    c = (b[0] + 30 * math.cos(h2), b[1] + 30 * math.sin(h2))
    hmap, rep = run({"A": a, "B": b, "C": c}, [("1", "A", "B", None, None), ("2", "B", "C", None, None)], corner_angle_deg=corner)
    assert (hmap.n_links == 1) == (turn < corner)
    assert math.isclose(hmap.total_length, 50.0)


def test_turn_is_measured_between_end_tangents_not_chords():
    # Pipe 2 leaves B straight on (tangent 0 degrees), then bends to C: its chord turns 45 degrees.
    nodes = {"A": (0, 0), "B": (10, 0), "C": (20, 10)}
    links = [("1", "A", "B", None, None), ("2", "B", "C", None, [(10, 0), (19, 0), (20, 10)])]
    hmap, _ = run(nodes, links, corner_angle_deg=20)
    assert hmap.n_links == 1
    np.testing.assert_array_equal(hmap.link_geometry(0), [[0, 0], [10, 0], [19, 0], [20, 10]])
    # And the converse: straight chords, tangents at B 90 degrees apart.
    links = [("1", "A", "B", None, [(0, 0), (10, -10), (10, 0)]), ("2", "B", "C", None, [(10, 0), (20, 0), (20, 10)])]
    hmap, _ = run({"A": (0, 0), "B": (10, 0), "C": (20, 10)}, links)
    assert hmap.n_links == 2


def test_parallel_pipes_are_kept():
    nodes = {"S": (-10, 0), "A": (0, 0), "B": (20, 0), "T": (30, 0)}
    links = [
        ("s", "S", "A", None, None),
        ("p", "A", "B", None, None),
        ("q", "A", "B", None, [(0, 0), (10, 8), (20, 0)]),
        ("t", "B", "T", None, None),
    ]
    hmap, rep = run(nodes, links)
    assert hmap.n_links == 4 and rep.joints_merged == 0
    assert sorted(hmap.degree.tolist()) == [1, 1, 3, 3]


def test_parallel_pair_at_a_smooth_node_becomes_a_self_loop():
    # A has only the two pipes to B, and they meet smoothly at A: A is a joint of one loop through B.
    nodes = {"A": (0, 0), "B": (20, 0), "T": (30, 0)}
    links = [
        ("p", "B", "A", None, [(20, 0), (10, 10), (-5, 5), (0, 0)]),  # arrives at A heading -45 degrees
        ("q", "A", "B", None, [(0, 0), (5, -5), (15, -5), (20, 0)]),  # leaves A heading -45 degrees
        ("t", "B", "T", None, None),
    ]
    hmap, rep = run(nodes, links)
    assert rep.joints_merged == 1
    assert hmap.link_id == ("p+q", "t")
    assert hmap.link_u[0] == hmap.link_v[0]


def test_self_loop_and_dead_end_are_kept():
    nodes = {"A": (0, 0), "F": (10, 0), "K": (50, 50)}
    loop = [(10, 0), (15, 5), (20, 0), (10, 0)]
    links = [("a", "A", "F", None, None), ("f", "F", "F", None, loop), ("k", "K", "K", None, [(50, 50), (60, 50), (55, 55), (50, 50)])]
    hmap, rep = run(nodes, links)
    # F: degree 3; K: degree 2, but both incidences are its own self-loop, so it stays.
    assert hmap.n_nodes == 3 and hmap.n_links == 3 and rep.joints_merged == 0
    assert hmap.degree.tolist() == [1, 3, 2]
    assert math.isclose(hmap.link_length[1], 10 + 2 * math.hypot(5, 5))


def test_ring_of_joints_becomes_one_self_loop():
    k = 36  # a regular 36-gon: every node turns by 10 degrees
    pts = [(100 * math.cos(2 * math.pi * i / k), 100 * math.sin(2 * math.pi * i / k)) for i in range(k)]
    nodes = {f"n{i}": p for i, p in enumerate(pts)}
    links = [(f"l{i}", f"n{i}", f"n{(i + 1) % k}", None, None) for i in range(k)]
    hmap, rep = run(nodes, links)
    assert hmap.n_nodes == 1 and hmap.n_links == 1 and hmap.link_u[0] == hmap.link_v[0] == 0
    assert rep.joints_merged == k - 1
    assert math.isclose(hmap.link_length[0], k * 2 * 100 * math.sin(math.pi / k))


# ------------------------------------------------------ snapping, zero length
def test_snapping_distance():
    rows = [[(0, 0), (10, 0)], [(10.4, 0), (10.4, 10)]]
    ends = np.array([p for r in rows for p in (r[0], r[-1])], float)
    for snap, nodes in ((0.5, 3), (0.3, 4)):
        ptr, gxy = _flatten_geometries(ends, np.array([0, 2]), np.array([1, 3]), [np.array(r, float) for r in rows])
        r = RawNetwork("wkt", ["p.csv"], ends, None, np.array([0, 2]), np.array([1, 3]), ["a", "b"], np.full(2, np.nan), ptr, gxy)
        hmap, rep = simplify(r, snap=snap, corner_angle_deg=0, keep_all_components=True)
        assert hmap.n_nodes == nodes and rep.ends_snapped == 4 - nodes


def test_zero_length_link_collapses_its_end_nodes():
    nodes = {"A": (0, 0), "B": (10, 0), "B2": (10, 0), "C": (10, 10), "D": (20, 0)}
    links = [
        ("a", "A", "B", None, None),
        ("z", "B", "B2", None, None),  # coincident nodes: length 0
        ("c", "B2", "C", None, None),
        ("d", "B2", "D", None, None),
    ]
    hmap, rep = run(nodes, links)
    assert rep.zero_length_collapsed == 1
    assert hmap.node_id == ("A", "B", "C", "D") and hmap.n_links == 3
    assert hmap.degree[hmap.node_id.index("B")] == 3


def test_zero_length_column_collapses_too():
    nodes = {"A": (0, 0), "B": (10, 0), "C": (10.2, 0), "D": (20, 0), "E": (10.2, 5)}
    links = [("a", "A", "B", None, None), ("z", "B", "C", 0.0, None), ("d", "C", "D", None, None), ("e", "C", "E", None, None)]
    hmap, rep = run(nodes, links)
    assert rep.zero_length_collapsed == 1 and "C" not in hmap.node_id
    # Links that ended at C now end at B, which kept its position.
    l = link_by_id(hmap, "d")
    np.testing.assert_array_equal(hmap.link_geometry(l)[0], [10, 0])


# --------------------------------------------------------------- components
def test_largest_component_kept_others_reported():
    nodes = {"A": (0, 0), "B": (10, 0), "C": (10, 10), "P": (100, 0), "Q": (110, 0), "I": (500, 500)}
    links = [("1", "A", "B", None, None), ("2", "B", "C", None, None), ("3", "P", "Q", None, None)]
    hmap, rep = simplify(raw(nodes, links))
    assert hmap.node_id == ("A", "B", "C")
    assert rep.components == 2 and rep.isolated_nodes_dropped == 1
    assert rep.components_dropped == [{"nodes": 2, "links": 1, "length_m": 10.0}]
    hmap, rep = simplify(raw(nodes, links), keep_all_components=True)
    assert hmap.n_nodes == 5 and rep.components_dropped == [] and sorted(hmap.component_sizes()) == [2, 3]


# ---------------------------------------------------------------- the tiny map
def test_tiny_network_simplifies_as_designed():
    hmap, rep = import_network([MAPS / "tiny/nodes.csv", MAPS / "tiny/links.csv"])
    # B, B2 (valve) and H (11 degree bend) are joints; D (90 degrees) is a corner.
    assert hmap.node_id == ("A", "C", "D", "E", "F", "G")
    assert hmap.link_id == ("p1+v1+p2", "p3", "p4a+p4b", "p5", "p6", "p7", "p8")
    assert rep.joints_merged == 3 and rep.corners_kept == 1
    assert hmap.link_length[0] == 52 + 1 + 49
    assert hmap.degree.tolist() == [1, 3, 2, 3, 4, 1]


def test_same_input_same_bytes():
    a = map_to_bytes(import_network([MAPS / "tiny/nodes.csv", MAPS / "tiny/links.csv"])[0])
    b = map_to_bytes(import_network([MAPS / "tiny/links.csv", MAPS / "tiny/nodes.csv"])[0])
    assert a == b


# ------------------------------------------------- the hybrid map (paper II-E)
@pytest.fixture(scope="module", params=["tiny", "l-town"])
def imported(request):
    from pipeloc_cli.network.mapfile import read_map

    return read_map(MAPS / f"{request.param}.map")


def test_global_hybrid_global_is_identity_on_the_network(imported):
    """eq. 2 and its inverse: a point on a link -> locate -> to_global gives the point back."""
    m = imported
    rng = np.random.default_rng(7)
    link = rng.integers(0, m.n_links, 400)
    x = rng.uniform(0, 1, 400) * m.link_length[link]
    p = m.to_global(False, link, x, 1)[:, :2]
    l2, x2, dist = m.locate(p)
    np.testing.assert_allclose(dist, 0, atol=1e-7)
    q = m.to_global(False, l2, x2, 1)[:, :2]
    np.testing.assert_allclose(q, p, atol=1e-7)
    # Random points are almost surely away from nodes and crossings: the same link and x come back.
    np.testing.assert_array_equal(l2, link)
    assert np.all(np.abs(x2 - x) <= 1e-9 * (1 + m.link_length[link]))


def test_csr_adjacency_agrees_with_link_ends(imported):
    m = imported
    for n in range(m.n_nodes):
        rows = range(m.adj_ptr[n], m.adj_ptr[n + 1])
        assert len(rows) == m.degree[n]
        for r in rows:
            l, e = m.adj_link[r], m.adj_end[r]
            assert (m.link_u[l] if e == 0 else m.link_v[l]) == n
            assert m.adj_far[r] == (m.link_v[l] if e == 0 else m.link_u[l])
            assert m.link_end_slot[l, e] == r
    assert m.degree.sum() == 2 * m.n_links
    assert np.array_equal(np.bincount(m.link_u, minlength=m.n_nodes) + np.bincount(m.link_v, minlength=m.n_nodes), m.degree)


def test_node_headings_are_incident_link_tangents(imported):
    m = imported
    for n in range(m.n_nodes):
        for k in range(1, m.degree[n] + 1):
            r = m.adj_ptr[n] + k - 1
            g = m.link_geometry(m.adj_link[r])
            a, b = (g[0], g[1]) if m.adj_end[r] == 0 else (g[-1], g[-2])
            leave = math.atan2(b[1] - a[1], b[0] - a[0])
            out = m.to_global(True, n, 0.0, k)
            np.testing.assert_allclose(out[:2], m.node_xy[n])
            assert abs(wrap_angle(out[2] - leave)) < 1e-12
            arrive = m.to_global(True, n, 0.0, -k)[2]
            assert abs(wrap_angle(arrive - leave - math.pi)) < 1e-12
