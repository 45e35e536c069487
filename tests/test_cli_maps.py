"""``pipeloc import-map`` and ``pipeloc info`` through the command line: bad input, outputs, bundled maps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeloc_cli.network.bundled import bundled_map
from pipeloc_cli.network.mapfile import read_map

from conftest import cli

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT / "maps"

NODES = "id,x,y\na,0,0\nb,10,0\nc,10,10\n"
LINKS = "id,from,to\np,a,b\nq,b,c\n"


def invoke(*args):
    return cli(*args, catch=False)


def files(tmp_path, nodes=NODES, links=LINKS):
    n, l = tmp_path / "nodes.csv", tmp_path / "links.csv"
    n.write_text(nodes)
    l.write_text(links)
    return n, l


def assert_user_error(result, where: str, what: str, out: Path | None = None):
    """Exit 2, one line `error: WHERE: ...what...` on stderr, no traceback, no output file."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {where}: "), lines[0]
    assert what in lines[0], lines[0]
    assert "Traceback" not in result.output
    if out is not None:
        assert not out.exists()
        assert not list(out.parent.glob(f".{out.name}.*"))  # no temporary file left either


# ------------------------------------------------------------------ bad input
BAD_CSV = [
    # (name, nodes.csv, links.csv, file with the error, line or None, what the message says)
    ("empty file", "", LINKS, "nodes.csv", None, "empty"),
    ("wrong delimiter", "id x y\na 0 0\nb 10 0\n", LINKS, "nodes.csv", 1, "only one column"),
    ("missing required column", "id,x\na,0\nb,10\n", LINKS, "nodes.csv", 1, "missing y coordinate column"),
    ("non-numeric coordinate", "id,x,y\na,0,0\nb,ten,0\nc,10,10\n", LINKS, "nodes.csv", 3, "'ten' is not a number"),
    ("NaN coordinate", "id,x,y\na,0,0\nb,10,NaN\nc,10,10\n", LINKS, "nodes.csv", 3, "finite"),
    ("empty coordinate", "id,x,y\na,0,0\nb,,0\nc,10,10\n", LINKS, "nodes.csv", 3, "empty"),
    ("duplicate node ids", "id,x,y\na,0,0\nb,10,0\nb,10,10\n", LINKS, "nodes.csv", 4, "duplicate node id 'b'"),
    ("duplicate link ids", NODES, "id,from,to\np,a,b\np,b,c\n", "links.csv", 3, "duplicate link id 'p'"),
    ("unknown node", NODES, "id,from,to\np,a,b\nq,b,zz\n", "links.csv", 3, "end node 'zz' is not in"),
    ("unparsable WKT", NODES, 'id,from,to,wkt\np,a,b,"LINESTRING (0 0, 10"\nq,b,c,\n', "links.csv", 2, "unparsable WKT"),
    ("no links", NODES, "id,from,to\n", "links.csv", None, "no links"),
    ("negative length", NODES, "id,from,to,length\np,a,b,-3\nq,b,c,4\n", "links.csv", 2, "negative"),
    ("ragged row", NODES, "id,from,to\np,a,b\nq,b,c,extra\n", "links.csv", 3, "4 fields but the header has 3"),
]


@pytest.mark.parametrize("case", BAD_CSV, ids=[c[0] for c in BAD_CSV])
def test_bad_node_link_csv(tmp_path, case):
    _, nodes, links, bad, line, what = case
    n, l = files(tmp_path, nodes, links)
    out = tmp_path / "out.map"
    where = str(tmp_path / bad) + ("" if line is None else f":{line}")
    assert_user_error(invoke("import-map", n, l, "-o", out), where, what, out)


BAD_WKT = [
    ("unparsable WKT", 'id,wkt\n1,"LINESTRING (0 0, 1 1)"\n2,"LINESTRING (0 0 1 1)"\n', 3, "unparsable WKT"),
    ("not a line", 'id,wkt\n1,"POLYGON ((0 0, 1 0, 1 1, 0 0))"\n', 2, "not a LINESTRING"),
    ("empty geometry", 'id,wkt\n1,"LINESTRING (0 0, 1 1)"\n2,\n', 3, "empty geometry"),
    ("unquoted WKT", "id,wkt\n1,LINESTRING (0 0, 1 1)\n", 2, "is a WKT value not quoted?"),
    ("no links", "id,wkt\n", None, "no links"),
    ("duplicate ids", 'id,wkt\n1,"LINESTRING (0 0, 1 1)"\n1,"LINESTRING (1 1, 2 2)"\n', 3, "duplicate link id '1'"),
    ("NaN coordinate", 'id,wkt\n1,"LINESTRING (0 0, nan 1)"\n', 2, "non-finite"),
]


@pytest.mark.parametrize("case", BAD_WKT, ids=[c[0] for c in BAD_WKT])
def test_bad_wkt_table(tmp_path, case):
    _, text, line, what = case
    p = tmp_path / "pipes.csv"
    p.write_text(text)
    out = tmp_path / "out.map"
    where = str(p) + ("" if line is None else f":{line}")
    assert_user_error(invoke("import-map", p, "-o", out), where, what, out)


def test_missing_file(tmp_path):
    n, _ = files(tmp_path)
    out = tmp_path / "out.map"
    assert_user_error(invoke("import-map", n, tmp_path / "nope.csv", "-o", out), str(tmp_path / "nope.csv"), "no such file", out)


def test_link_table_alone(tmp_path):
    _, l = files(tmp_path)
    assert_user_error(invoke("import-map", l, "-o", tmp_path / "o.map"), str(l), "give both tables")


def test_bad_epanet_file(tmp_path):
    p = tmp_path / "net.inp"
    p.write_text("[JUNCTIONS]\n a 0 0\n b 0 0\n[PIPES]\n p a b 10 100 100 0 Open\n[COORDINATES]\n a 0 0\n[OPTIONS]\n Units LPS\n[END]\n")
    out = tmp_path / "out.map"
    assert_user_error(invoke("import-map", p, "-o", out), str(p), "node 'b' has no [COORDINATES]", out)
    p.write_text("[JUNCTIONS]\n a 0 0\n[PIPES]\n p a zz 10 100 100 0 Open\n[END]\n")
    assert_user_error(invoke("import-map", p, "-o", out), f"{p}:4", "end node 'zz' of link 'p' is not a node of the file", out)


def _good_map(tmp_path) -> Path:
    n, l = files(tmp_path)
    out = tmp_path / "good.map"
    assert invoke("import-map", n, l, "-o", out, "-q").exit_code == 0
    return out


def test_map_of_another_version(tmp_path):
    m = _good_map(tmp_path)
    doc = json.loads(m.read_text())
    doc["version"] = 99
    m.write_text(json.dumps(doc))
    assert_user_error(invoke("info", m), str(m), "version 99 is not supported")


def test_truncated_map(tmp_path):
    m = _good_map(tmp_path)
    data = m.read_bytes()
    m.write_bytes(data[: len(data) // 2])
    assert_user_error(invoke("info", m), str(m), "truncated")
    m.write_bytes(b"")
    assert_user_error(invoke("info", m), str(m), "empty")


def test_existing_output_kept_without_force(tmp_path):
    n, l = files(tmp_path)
    out = tmp_path / "out.map"
    out.write_bytes(b"precious")
    assert_user_error(invoke("import-map", n, l, "-o", out), str(out), "exists; use --force")
    assert out.read_bytes() == b"precious"
    r = invoke("import-map", n, l, "-o", out, "--force", "-q")
    assert r.exit_code == 0
    assert read_map(out).n_links == 2  # b is a 90 degree corner

# ------------------------------------------------------------------ good runs
def test_import_map_summary_and_info_json(tmp_path):
    n, l = files(tmp_path, links="id,from,to\np,a,b\nq,b,c\n")
    out = tmp_path / "town.map"
    r = invoke("import-map", n, l, "-o", out, "--corner-angle", "95")
    assert r.exit_code == 0
    assert "joints merged" in r.stderr and "links" in r.stderr
    r = invoke("info", out, "--json")
    assert r.exit_code == 0
    d = json.loads(r.stdout)
    assert d["nodes"] == 2 and d["links"] == 1 and d["total_length_m"] == 20.0 and d["components"] == 1
    assert d["degree_histogram"] == {"1": 2}
    assert d["extent"]["xmin"] == 0 and d["extent"]["ymax"] == 10
    r = invoke("info", out)
    assert r.exit_code == 0 and "total length" in r.stdout


def test_map_to_stdout(tmp_path):
    n, l = files(tmp_path)
    r = invoke("import-map", n, l, "-o", "-")
    assert r.exit_code == 0
    doc = json.loads(r.stdout_bytes)
    assert doc["format"] == "pipeloc-map" and len(doc["links"]["id"]) == 2


@pytest.mark.parametrize("name, units", [("tiny", "m"), ("l-town", "m"), ("ky4", "ft")])
def test_bundled_maps_are_import_map_of_their_csvs(tmp_path, name, units):
    out = tmp_path / f"{name}.map"
    r = invoke("import-map", MAPS / name / "nodes.csv", MAPS / name / "links.csv", "--units", units, "-o", out, "-q")
    assert r.exit_code == 0
    assert out.read_bytes() == (MAPS / f"{name}.map").read_bytes()


def test_packaged_default_map_is_maps_l_town():
    assert bundled_map().read_bytes() == (MAPS / "l-town.map").read_bytes()
    assert bundled_map("l-town") == bundled_map()


def test_ky4_map_is_in_metres():
    m = read_map(MAPS / "ky4.map")
    # 260 km of pipe (SOURCES.md); read as feet it would be 3.3 times longer.
    assert 255e3 < m.total_length < 265e3


def test_info_on_a_log_prints_its_summary(tmp_path):
    log = tmp_path / "run.mcap"
    r = invoke("simulate", "--map", MAPS / "tiny.map", "--seed", "3", "--steps", "20", "-o", log)
    assert r.exit_code == 0, r.output
    r = invoke("info", log, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["steps"] == 20
