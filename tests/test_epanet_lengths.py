"""EPANET files with sections pipeloc does not need, and maps whose lengths disagree with their geometry."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from pipeloc_cli.errors import InputError
from pipeloc_cli.network.importers import import_network, read_network
from pipeloc_cli.network.mapfile import read_map

from conftest import cli, ok, one_line_error

NETWORKS = Path("/work/shared/networks")
needs_networks = pytest.mark.skipif(not (NETWORKS / "ky4.inp").exists(), reason="needs the public networks")

SMALL = """[TITLE]
 a small network
[JUNCTIONS]
 j1 10 1 pat1
 j2 10 1
 j3 10
[RESERVOIRS]
 r1 50 pat2
[TANKS]
 t1 20 1 0 5 10 0 vcurve
[PIPES]
 p1 j1 j2 100 200 100 0 Open
 p2 j2 j3 150 200 100 0 CV
 p3 j3 t1 80 200 100
[PUMPS]
 pu1 r1 j1 HEAD hc1 PATTERN pp1
[VALVES]
 v1 j3 j1 100 GPV gcurve 0
[COORDINATES]
 j1 0 0
 j2 100 0
 j3 100 150
 r1 -30 0
 t1 180 150
[VERTICES]
 p2 110 70
[OPTIONS]
 UNITS LPS
 PATTERN pat9
[END]
"""

HOSTILE_SECTIONS = """[RULES]
RULE 1
IF SYSTEM CLOCKTIME >= 6 AM
AND SYSTEM CLOCKTIME < 8 PM
THEN PUMP pu1 STATUS IS OPEN
[CONTROLS]
LINK pu1 OPEN IF NODE t1 BELOW oops
[PATTERNS]
 pat1 1 2 three
[CURVES]
 hc1 not a curve
"""


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_sections_pipeloc_does_not_need_do_not_stop_an_import(tmp_path):
    plain = import_network([write(tmp_path / "a.inp", SMALL)], keep_all_components=True)[0]
    hostile = write(tmp_path / "b.inp", SMALL.replace("[END]\n", HOSTILE_SECTIONS + "[END]\n"))
    other = import_network([hostile], keep_all_components=True)[0]
    assert np.array_equal(plain.node_xy, other.node_xy) and np.array_equal(plain.link_length, other.link_length)
    ok("import-map", hostile, "-o", tmp_path / "b.map", "-q")
    assert read_map(tmp_path / "b.map").n_links == plain.n_links


@needs_networks
def test_a_benchmark_network_with_clocktime_rules_imports_as_without(tmp_path):
    src = (NETWORKS / "ky4.inp").read_text(encoding="latin-1")
    rule = "[RULES]\nRULE 1\nIF SYSTEM CLOCKTIME >= 6 AM\nTHEN PUMP ~@Pump-1 STATUS IS OPEN\n\n"
    ruled = write(tmp_path / "ruled.inp", src.replace("[RULES]\n", rule, 1))
    ok("import-map", ruled, "-o", tmp_path / "ruled.map", "-q")
    ok("import-map", NETWORKS / "ky4.inp", "-o", tmp_path / "plain.map", "-q")
    a, b = (json.loads((tmp_path / n).read_text()) for n in ("ruled.map", "plain.map"))
    assert a["nodes"] == b["nodes"] and a["links"] == b["links"]


def test_a_file_without_options_has_epanets_default_units(tmp_path):
    no_options = re.sub(r"\[OPTIONS\].*?(?=\[END\])", "", SMALL, flags=re.S)
    raw = read_network([write(tmp_path / "n.inp", no_options)])
    assert raw.units == "ft" and any("default flow units GPM" in n for n in raw.notes)
    lps = read_network([write(tmp_path / "l.inp", SMALL)])
    np.testing.assert_allclose(raw.link_length[:3], lps.link_length[:3] * 0.3048)  # GPM: lengths in feet
    r = ok("import-map", tmp_path / "n.inp", "-o", tmp_path / "n.map")
    assert "GPM" in r.stderr


@needs_networks
@pytest.mark.parametrize("name", ["ky4.inp", "L-TOWN.inp"])
def test_the_geometry_is_what_wntr_reads(name):
    wntr = pytest.importorskip("wntr")
    import logging
    import warnings

    logging.getLogger("wntr").setLevel(logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wn = wntr.network.WaterNetworkModel(str(NETWORKS / name))
    raw = read_network([NETWORKS / name], units="m")
    assert raw.node_id == list(wn.node_name_list) and raw.link_id == list(wn.link_name_list)
    assert np.array_equal(raw.node_xy, np.array([wn.get_node(n).coordinates for n in wn.node_name_list], float))
    for l, s in enumerate(wn.link_name_list):
        link = wn.get_link(s)
        assert raw.node_id[raw.link_u[l]] == link.start_node_name and raw.node_id[raw.link_v[l]] == link.end_node_name
        if link.link_type == "Pipe":
            assert raw.link_length[l] == link.length  # bit for bit: the same conversion to metres
        else:
            assert np.isnan(raw.link_length[l])
        inner = raw.geom_xy[raw.geom_ptr[l] + 1 : raw.geom_ptr[l + 1] - 1]
        assert np.array_equal(inner.reshape(-1, 2), np.asarray(link.vertices, float).reshape(-1, 2))


@pytest.mark.parametrize("change, bad_line, what", [
    (("p2 j2 j3 150", "p2 j2 zz 150"), "p2 j2 zz", "end node 'zz' of link 'p2' is not a node of the file"),
    (("p1 j1 j2 100", "p1 j1 j2 ten"), "p1 j1 j2 ten", "length 'ten' is not a number"),
    (("p1 j1 j2 100", "p1 j1 j2 -5"), "p1 j1 j2 -5", "length '-5' is negative"),
    (("p1 j1 j2 100", "p1 j1 j2 nan"), "p1 j1 j2 nan", "finite"),
    ((" t1 180 150", " t9 180 150"), " t9 180", "[COORDINATES] of node 't9'"),
    ((" p2 110 70", " p9 110 70"), " p9 110", "[VERTICES] of link 'p9'"),
    ((" j3 100 150", " j3 100 x"), " j3 100 x", "y 'x' is not a number"),
    ((" UNITS LPS", " UNITS FURLONGS"), "FURLONGS", "unknown flow units 'FURLONGS'"),
    ((" j2 10 1\n", " j2 10 1\n j1 5\n"), " j1 5", "node 'j1' is defined twice"),
])
def test_a_bad_line_is_named(tmp_path, change, bad_line, what):
    text = SMALL.replace(*change, 1)
    line = next(i for i, t in enumerate(text.splitlines(), 1) if t.startswith(bad_line) or bad_line in t)
    p = write(tmp_path / "bad.inp", text)
    with pytest.raises(InputError) as e:
        read_network([p])
    assert str(e.value).startswith(f"{p}:{line}: ") and what in str(e.value), str(e.value)
    one_line_error(cli("import-map", p, "-o", tmp_path / "o.map"))
    assert not (tmp_path / "o.map").exists()


# ------------------------------------------------------------- lengths
NODES = "id,x,y\na,0,0\nb,100,0\nc,100,100\nd,200,100\ne,200,0\n"
LINKS = "id,from,to,length\np1,a,b,55\np2,b,c,150\np3,c,d,100\np4,d,e,100\n"  # p1 0.55, p2 1.5 of their polylines


def test_lengths_that_disagree_with_the_geometry_are_reported(tmp_path):
    n, l = write(tmp_path / "nodes.csv", NODES), write(tmp_path / "links.csv", LINKS)
    r = ok("import-map", n, l, "-o", tmp_path / "m.map", "--corner-angle", "1")
    assert re.search(r"off their polyline by > 10%.*2 of 4", r.stderr.replace("\n", " ")), r.stderr
    (warning,) = [x for x in r.stderr.splitlines() if x.startswith("warning:")]
    assert "2 of 4 links (50%)" in warning and "0.55-1.5" in warning and "--lengths geometry" in warning
    d = json.loads(ok("info", tmp_path / "m.map", "--json").stdout)["length_agreement"]
    assert d["links"] == 4 and d["disagree"] == 2 and d["ratio_min"] == pytest.approx(0.55) and d["ratio_max"] == pytest.approx(1.5)
    assert "2 of 4 links" in ok("info", tmp_path / "m.map").stdout


def test_lengths_geometry_takes_every_length_from_the_polyline(tmp_path):
    n, l = write(tmp_path / "nodes.csv", NODES), write(tmp_path / "links.csv", LINKS)
    r = ok("import-map", n, l, "-o", tmp_path / "g.map", "--corner-angle", "1", "--lengths", "geometry")
    assert not [x for x in r.stderr.splitlines() if x.startswith("warning:")]
    m = read_map(tmp_path / "g.map")
    np.testing.assert_allclose(m.link_length, m.poly_length, rtol=1e-12)
    assert json.loads((tmp_path / "g.map").read_text())["provenance"]["lengths"] == "geometry"
    d = json.loads(ok("info", tmp_path / "g.map", "--json").stdout)["length_agreement"]
    assert d["disagree"] == 0
    ok("import-map", n, l, "-o", tmp_path / "c.map", "--corner-angle", "1")
    assert "lengths" not in json.loads((tmp_path / "c.map").read_text())["provenance"]  # the default is not written
    assert read_map(tmp_path / "c.map").link_length.tolist() == [55.0, 150.0, 100.0, 100.0]
