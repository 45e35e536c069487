"""The three input forms of import-map: node/link CSVs, WKT pipe tables, EPANET files."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeloc_cli.errors import InputError
from pipeloc_cli.network.importers import read_network
from pipeloc_cli.network.importers.raw import FOOT
from pipeloc_cli.network.importers import import_network
from pipeloc_cli.network.simplify import simplify

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT / "maps"
NETWORKS = Path("/work/shared/networks")


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def canonical(hmap, digits=6):
    """Links as a sorted list of (end points, length): equal for equal networks whatever the ids and order."""
    out = []
    for l in range(hmap.n_links):
        a = tuple(hmap.node_xy[hmap.link_u[l]].round(digits))
        b = tuple(hmap.node_xy[hmap.link_v[l]].round(digits))
        out.append((min(a, b), max(a, b), round(float(hmap.link_length[l]), digits)))
    return sorted(out)


TINY_WKT = {
    "p7": [(160, 60), (180, 90), (160, 120)],
    "p8": [(160, 120), (140, 150), (180, 150), (160, 120)],
}


def tiny_tables():
    """The tiny network of maps/tiny read back as Python: nodes {id: (x, y)}, links [(id, a, b, length or None)]."""
    import csv

    with open(MAPS / "tiny/nodes.csv") as f:
        nodes = {r["id"]: (float(r["x"]), float(r["y"])) for r in csv.DictReader(f)}
    with open(MAPS / "tiny/links.csv") as f:
        links = [(r["id"], r["from"], r["to"], float(r["length"]) if r["length"] else None) for r in csv.DictReader(f)]
    return nodes, links


def tiny_polylines():
    nodes, links = tiny_tables()
    return {lid: TINY_WKT.get(lid, [nodes[a], nodes[b]]) for lid, a, b, _ in links}


def wkt(points):
    return "LINESTRING (" + ", ".join(f"{x!r} {y!r}" for x, y in points) + ")"


# ------------------------------------------------------------------ form 1
def test_node_link_csv_reads_ids_positions_lengths_and_geometry():
    raw = read_network([MAPS / "tiny/nodes.csv", MAPS / "tiny/links.csv"])
    nodes, links = tiny_tables()
    assert raw.form == "csv-pair"
    assert raw.node_id == list(nodes)
    np.testing.assert_array_equal(raw.node_xy, np.array(list(nodes.values())))
    assert raw.link_id == [l[0] for l in links]
    idx = {n: i for i, n in enumerate(nodes)}
    np.testing.assert_array_equal(raw.link_u, [idx[l[1]] for l in links])
    np.testing.assert_array_equal(raw.link_v, [idx[l[2]] for l in links])
    given_len = np.array([math.nan if l[3] is None else l[3] for l in links])
    np.testing.assert_array_equal(np.isnan(raw.link_length), np.isnan(given_len))
    np.testing.assert_array_equal(raw.link_length[~np.isnan(given_len)], given_len[~np.isnan(given_len)])
    p8 = raw.link_id.index("p8")
    np.testing.assert_array_equal(raw.geom_xy[raw.geom_ptr[p8] : raw.geom_ptr[p8 + 1]], TINY_WKT["p8"])


def test_files_recognised_by_columns_not_order():
    a = read_network([MAPS / "tiny/links.csv", MAPS / "tiny/nodes.csv"])
    b = read_network([MAPS / "tiny/nodes.csv", MAPS / "tiny/links.csv"])
    assert a.node_id == b.node_id and a.link_id == b.link_id
    np.testing.assert_array_equal(a.geom_xy, b.geom_xy)


@pytest.mark.parametrize(
    "node_header, link_header, delim",
    [
        ("NODE_ID,EASTING,NORTHING", "FID,FNODE,TNODE,SHAPE_LENGTH", ","),
        ("Name;X Coord;Y Coord", "Pipe ID;From Node;To Node;Len", ";"),
        ("fid\txcoord\tycoord", "id\tnode1\tnode2\tlength", "\t"),
        ("id,x,y", "id,US_NODE,DS_NODE,length", ","),
    ],
)
def test_gis_column_names_and_delimiters(tmp_path, node_header, link_header, delim):
    rows_n = [("a", "0", "0"), ("b", "3", "4"), ("c", "3", "10")]
    rows_l = [("1", "a", "b", "5"), ("2", "b", "c", "")]
    n = write(tmp_path / "n.csv", "\ufeff" + "\n".join([node_header] + [delim.join(r) for r in rows_n]) + "\n")
    l = write(tmp_path / "l.csv", "\n".join([link_header] + [delim.join(r) for r in rows_l]) + "\n")
    raw = read_network([l, n])
    assert raw.node_id == ["a", "b", "c"]
    np.testing.assert_array_equal(raw.node_xy, [[0, 0], [3, 4], [3, 10]])
    np.testing.assert_array_equal(raw.link_u, [0, 1])
    np.testing.assert_array_equal(raw.link_v, [1, 2])
    assert raw.link_length[0] == 5 and np.isnan(raw.link_length[1])


def test_decimal_commas_in_semicolon_files(tmp_path):
    n = write(tmp_path / "n.csv", "id;x;y\na;0,5;1,25\nb;10;1,25\n")
    l = write(tmp_path / "l.csv", "id;from;to;length\np;a;b;9,75\n")
    raw = read_network([n, l])
    np.testing.assert_array_equal(raw.node_xy, [[0.5, 1.25], [10, 1.25]])
    assert raw.link_length[0] == 9.75


def test_point_wkt_node_table(tmp_path):
    n = write(tmp_path / "n.csv", 'WKT,id\n"POINT (1 2)",a\n"POINT (4 6)",b\n')
    l = write(tmp_path / "l.csv", "id,from,to\np,a,b\n")
    raw = read_network([n, l])
    np.testing.assert_array_equal(raw.node_xy, [[1, 2], [4, 6]])


def test_link_geometry_digitised_backwards_is_turned_round(tmp_path):
    n = write(tmp_path / "n.csv", "id,x,y\na,0,0\nb,10,0\n")
    l = write(tmp_path / "l.csv", 'id,from,to,wkt\np,a,b,"LINESTRING (10 0, 5 3, 0 0)"\n')
    raw = read_network([n, l])
    np.testing.assert_array_equal(raw.geom_xy, [[0, 0], [5, 3], [10, 0]])


def test_link_geometry_far_from_its_nodes_is_noted(tmp_path):
    n = write(tmp_path / "n.csv", "id,x,y\na,0,0\nb,10,0\n")
    l = write(tmp_path / "l.csv", 'id,from,to,wkt\np,a,b,"LINESTRING (0.2 0, 5 1, 10 0)"\nq,a,b,"LINESTRING (0 30, 10 30)"\n')
    raw = read_network([n, l])
    assert len(raw.notes) == 1 and raw.notes[0].startswith("1 link geometries end more than 1 m")
    assert "l.csv:3" in raw.notes[0]  # by name only: the map file must not depend on the folder


def test_units_ft_scales_coordinates_and_lengths(tmp_path):
    n = write(tmp_path / "n.csv", "id,x,y\na,0,0\nb,100,0\n")
    l = write(tmp_path / "l.csv", "id,from,to,length\np,a,b,110\n")
    raw = read_network([n, l], units="ft")
    np.testing.assert_array_equal(raw.node_xy[1], [100 * FOOT, 0])
    assert raw.link_length[0] == 110 * FOOT


def test_lon_lat_columns_are_refused(tmp_path):
    n = write(tmp_path / "n.csv", "id,lon,lat\na,-0.1,51.5\nb,-0.2,51.5\n")
    l = write(tmp_path / "l.csv", "id,from,to\np,a,b\n")
    with pytest.raises(InputError, match="degrees, not metres"):
        read_network([n, l])


# ------------------------------------------------------------------ form 2
def test_wkt_table_nodes_are_snapped_pipe_ends(tmp_path):
    # Three pipes meeting at (10, 0) within 0.3 m of each other; a fourth 2 m away stays apart.
    p = write(
        tmp_path / "pipes.csv",
        "WKT,id\n"
        '"LINESTRING (0 0, 10 0)",a\n'
        '"LINESTRING (10.2 0.1, 10 20)",b\n'
        '"LINESTRING Z (20 0 1, 10.1 -0.2 1)",c\n'
        '"LINESTRING (12 0, 30 -10)",d\n',
    )
    raw = read_network([p])
    assert raw.form == "wkt" and raw.n_nodes == 8 and raw.link_id == ["a", "b", "c", "d"]
    hmap, rep = simplify(raw, snap=0.5, keep_all_components=True)
    assert rep.ends_snapped == 2
    junction = [i for i in range(hmap.n_nodes) if hmap.degree[i] == 3]
    assert len(junction) == 1
    # The node sits at the first end of its cluster in file order: a's end (10, 0).
    np.testing.assert_array_equal(hmap.node_xy[junction[0]], [10, 0])
    assert rep.components == 2  # d touches nothing


def test_end_on_the_middle_of_another_pipe_is_reported(tmp_path):
    # s stops 0.3 m from the middle of m: an unsplit T junction, not joined but counted.
    p = write(
        tmp_path / "pipes.csv",
        'id,wkt\nm,"LINESTRING (0 0, 100 0)"\ns,"LINESTRING (50 0.3, 50 40)"\nt,"LINESTRING (100 0, 100 50)"\n',
    )
    hmap, rep = import_network([p], keep_all_components=True)
    assert rep.ends_on_pipe_middle == 1 and "split those pipes" in rep.notes[0]
    assert rep.components == 2
    hmap, rep = import_network([p], snap=0.2, keep_all_components=True)
    assert rep.ends_on_pipe_middle == 0


def test_multilinestring_parts_that_touch_are_joined(tmp_path):
    p = write(
        tmp_path / "pipes.csv",
        "id,geometry\n"
        '1,"MULTILINESTRING ((0 0, 5 0), (10 0, 5 0), (10 0, 10 5))"\n'  # touching, one reversed
        '2,"MULTILINESTRING ((0 10, 5 10), (20 10, 30 10))"\n',  # apart: two links
    )
    raw = read_network([p])
    assert raw.link_id == ["1", "2#1", "2#2"]
    g0 = raw.geom_xy[raw.geom_ptr[0] : raw.geom_ptr[1]]
    np.testing.assert_array_equal(g0, [[0, 0], [5, 0], [10, 0], [10, 5]])


def test_several_wkt_tables_are_one_network(tmp_path):
    a = write(tmp_path / "mains.csv", 'wkt,id\n"LINESTRING (0 0, 10 0)",m1\n')
    b = write(tmp_path / "services.csv", 'wkt,id\n"LINESTRING (10 0, 10 7)",s1\n')
    hmap, rep = import_network([a, b], corner_angle_deg=20)
    assert hmap.n_links == 2 and hmap.n_nodes == 3 and rep.corners_kept == 1


def test_wkt_length_column_is_shared_between_separate_parts(tmp_path):
    p = write(tmp_path / "pipes.csv", 'id,len,wkt\n1,40,"MULTILINESTRING ((0 0, 10 0), (50 0, 80 0))"\n')
    raw = read_network([p])
    np.testing.assert_allclose(raw.link_length, [10, 30])


# ------------------------------------------------------------------ form 3
def tiny_inp() -> str:
    """The tiny network written as an EPANET file (metres, SI flow units)."""
    nodes, links = tiny_tables()
    poly = tiny_polylines()
    out = ["[JUNCTIONS]"] + [f" {n} 0 0" for n in nodes]
    out.append("[PIPES]")
    for lid, a, b, length in links:
        if lid.startswith("v"):
            continue
        pl = sum(math.dist(p, q) for p, q in zip(poly[lid], poly[lid][1:]))
        out.append(f" {lid} {a} {b} {length if length is not None else repr(pl)} 100 100 0 Open")
    out.append("[VALVES]")
    out += [f" {lid} {a} {b} 100 TCV 0 0" for lid, a, b, _ in links if lid.startswith("v")]
    out.append("[COORDINATES]")
    out += [f" {n} {x!r} {y!r}" for n, (x, y) in nodes.items()]
    out.append("[VERTICES]")
    for lid, pts in TINY_WKT.items():
        out += [f" {lid} {x} {y}" for x, y in pts[1:-1]]
    out += ["[OPTIONS]", " Units LPS", "[END]"]
    return "\n".join(out) + "\n"


def test_epanet_tiny_equals_csv_tiny(tmp_path):
    pytest.importorskip("wntr")
    inp = write(tmp_path / "tiny.inp", tiny_inp())
    a, rep = import_network([inp])
    b, _ = import_network([MAPS / "tiny/nodes.csv", MAPS / "tiny/links.csv"])
    assert rep.form == "epanet" and rep.units == "m" and not rep.notes
    assert canonical(a) == canonical(b)


def test_epanet_us_flow_units_mean_feet_and_lengths_come_in_metres():
    """ky4.inp is in feet (flow units GPM): wntr converts lengths, coordinates are scaled by us."""
    pytest.importorskip("wntr")
    raw = read_network([NETWORKS / "ky4.inp"])
    assert raw.units == "ft" and "GPM" in raw.notes[0]
    pipes = ~np.isnan(raw.link_length)
    seg = np.hypot(*np.diff(raw.geom_xy, axis=0).T)
    seg[raw.geom_ptr[1:-1] - 1] = 0.0  # no segment between links
    poly = np.add.reduceat(np.concatenate([seg, [0.0]]), raw.geom_ptr[:-1])
    ratio = raw.link_length[pipes] / poly[pipes]
    # SOURCES.md: lengths agree with coordinate distances (ratio 1.00 at the median);
    # read as metres the ratio would be 0.3048.
    assert abs(np.median(ratio) - 1.0) < 0.01
    explicit = read_network([NETWORKS / "ky4.inp"], units="ft")
    np.testing.assert_array_equal(explicit.node_xy, raw.node_xy)
    metres = read_network([NETWORKS / "ky4.inp"], units="m")
    np.testing.assert_allclose(metres.node_xy * FOOT, raw.node_xy)


def test_epanet_needs_no_wntr(tmp_path, monkeypatch):
    """The geometry sections are read directly: EPANET import works without the hydraulic library."""
    inp = write(tmp_path / "tiny.inp", tiny_inp())
    with_wntr = read_network([inp])
    monkeypatch.setitem(sys.modules, "wntr", None)  # import wntr -> ImportError
    raw = read_network([inp])
    assert raw.node_id == with_wntr.node_id and np.array_equal(raw.geom_xy, with_wntr.geom_xy)


# -------------------------------------------------- property: forms agree
@st.composite
def networks(draw):
    cells = draw(st.lists(st.integers(0, 35), min_size=2, max_size=12, unique=True))
    jitter = draw(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=len(cells), max_size=len(cells)))
    nodes = [(c % 6 * 10.0 + jx, c // 6 * 10.0 + jy) for c, (jx, jy) in zip(cells, jitter)]
    n = len(nodes)
    links = []
    for _ in range(draw(st.integers(1, 18))):
        a, b = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        bend = draw(st.sampled_from([None, (1.5, -2.5), (-4.0, 3.0)]))
        length = draw(st.one_of(st.none(), st.floats(1.0, 200.0)))
        pa, pb = nodes[a], nodes[b]
        if a == b:  # a self-loop needs a shape
            pts = [pa, (pa[0] + 3, pa[1] + 1), (pa[0] + 1, pa[1] + 4), pa]
        elif bend is None:
            pts = [pa, pb]
        else:
            mid = ((pa[0] + pb[0]) / 2 + bend[0], (pa[1] + pb[1]) / 2 + bend[1])
            pts = [pa, mid, pb]
        links.append((a, b, pts, length))
    return nodes, links


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(net=networks(), corner=st.sampled_from([20.0, 45.0]))
def test_forms_import_to_the_same_network(tmp_path, net, corner):
    nodes, links = net
    n_csv = "id,x,y\n" + "".join(f"n{i},{x!r},{y!r}\n" for i, (x, y) in enumerate(nodes))
    l_csv = "id,from,to,length,wkt\n" + "".join(
        f'l{k},n{a},n{b},{"" if ln is None else repr(ln)},"{wkt(pts) if len(pts) > 2 else ""}"\n'
        for k, (a, b, pts, ln) in enumerate(links)
    )
    p_csv = "id,length,wkt\n" + "".join(
        f'l{k},{"" if ln is None else repr(ln)},"{wkt(pts)}"\n' for k, (a, b, pts, ln) in enumerate(links)
    )
    files = [write(tmp_path / "nodes.csv", n_csv), write(tmp_path / "links.csv", l_csv), write(tmp_path / "pipes.csv", p_csv)]
    a, ra = import_network(files[:2], corner_angle_deg=corner, keep_all_components=True)
    b, rb = import_network(files[2:], corner_angle_deg=corner, keep_all_components=True)
    assert canonical(a) == canonical(b)
    assert a.n_nodes == b.n_nodes
    assert math.isclose(a.total_length, b.total_length, rel_tol=1e-12)
    assert sorted(a.degree.tolist()) == sorted(b.degree.tolist())
    assert ra.joints_merged == rb.joints_merged and ra.links_after == rb.links_after
