"""The hostile-input matrix: every command, walked with bad inputs, keeps the error contract (docs/errors.md).

For each case: exit status 2; one line on stderr, ``error: ...``, that names
the file (and row or key) or the option; no traceback; no output left
behind and no existing file touched (every file of the work folder, hidden
ones included, has the same bytes before and after).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import pytest
import yaml

from pipeloc_cli.flows.sweep import load_sweep, run_sweep

from conftest import cli, ok, one_line_error

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "maps" / "tiny.map"


def snapshot(d: Path) -> dict:
    return {p.relative_to(d): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def w(tmp_path_factory) -> Path:
    """A work folder of good and bad inputs."""
    d = tmp_path_factory.mktemp("hostile")
    ok("simulate", "--map", TINY, "--seed", 4, "--steps", 30, "-o", d / "run.mcap")
    ok("localize", d / "run.mcap", "-n", 20, "-o", d / "run.est.mcap")
    log = (d / "run.mcap").read_bytes()
    est = (d / "run.est.mcap").read_bytes()
    files = {
        "nodes.csv": "id,x,y\na,0,0\nb,10,0\nc,10,10\n",
        "links.csv": "id,from,to\np,a,b\nq,b,c\n",
        "badcols.csv": "ident,east,north\na,0,0\nb,10,0\n",
        "nolink.csv": "id,from,to\np,a,b\nq,b,zz\n",
        "hugecoord.csv": "id,x,y\na,0,0\nb,1e308,0\nc,10,10\n",
        "nancoord.csv": "id,x,y\na,0,0\nb,nan,0\nc,10,10\n",
        "onecol.csv": "id x y\na 0 0\n",
        "empty.csv": "",
        "binary.csv": bytes(range(256)) * 4,
        "pipes.csv": 'id,wkt\n1,"LINESTRING (0 0, 10"\n',
        "inf.csv": 'id,wkt\n1,"LINESTRING (0 0, 1e400 0)"\n',
        "bad.inp": "[JUNCTIONS]\n a 0\n[PIPES]\n p a zz 10\n[COORDINATES]\n a 0 0\n[END]\n",
        "nocoord.inp": "[JUNCTIONS]\n a 0\n b 0\n[PIPES]\n p a b 10\n[COORDINATES]\n a 0 0\n[END]\n",
        "units.inp": "[JUNCTIONS]\n a 0\n b 0\n[PIPES]\n p a b 10\n[COORDINATES]\n a 0 0\n b 1 0\n[OPTIONS]\n UNITS PARSECS\n[END]\n",
        "dup.yaml": "robot:\n  dx: 5\n  dx: 6\n",
        "deep.yaml": "robot:" + "".join("\n" + "  " * i + f"k{i}:" for i in range(1, 1000)) + " 1\n",
        "flowdeep.yaml": "robot: " + "[" * 1000 + "]" * 1000 + "\n",
        "unknown.yaml": "robot:\n  sigam_x: 0.3\n",
        "bigdx.yaml": "robot:\n  dx: 1.0e+308\n",
        "notyaml.yaml": "robot: [1,\n",
        "latin1.yaml": "name: caf\xe9\n".encode("latin-1"),
        "sweep-dup.yaml": "steps: 10\nsteps: 20\npanels: [{name: a, conditions: [{}]}]\n",
        "sweep-deep.yaml": "panels: " + "{a: " * 1000 + "1" + "}" * 1000 + "\n",
        "sweep-unknown.yaml": "stepz: 10\npanels: [{name: a, conditions: [{}]}]\n",
        "sweep-particles.yaml": f"map: {TINY}\nparticles: [1000000000000]\npanels: [{{name: a, conditions: [{{}}]}}]\n",
        "sweep-nomap.yaml": "map: nowhere.map\npanels: [{name: a, conditions: [{}]}]\n",
        "sweep-bound.yaml": f"map: {TINY}\npanels: [{{name: a, conditions: [{{map.dx_M: 1000000}}]}}]\n",
        "nested.map": "[" * 100000 + "]" * 100000,
        "notamap.map": "{\"format\": \"pipeloc-map\", \"version\": 1, \"nodes\": 3}\n",
        "random.mcap": bytes((i * 7919) % 256 for i in range(5000)),
        "trunc.mcap": est[: len(est) // 2],
        "twice.mcap": est + est,
        "exists.png": b"old figure",
        "exists.map": b"old map",
        "exists.mcap": b"old log",
        "fig.gif": b"",
    }
    for name, data in files.items():
        (d / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    # a bomb: the first chunk claims a terabyte
    pos = 8
    while log[pos] != 0x06:
        pos += 9 + struct.unpack_from("<Q", log, pos + 1)[0]
    body = struct.pack("<QQQI", 1, 2, 2**40, 0) + struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", 0)
    (d / "bomb.mcap").write_bytes(log[:pos] + b"\x06" + struct.pack("<Q", len(body)) + body)
    # a log with step 5 missing, one without truth, one without estimates
    from pipeloc_cli.logs.reader import open_log
    from pipeloc_cli.logs.writer import LogWriter

    for name, keep in (("gap.mcap", lambda s: s.step != 5), ("notruth.mcap", None)):
        r = open_log(d / "run.est.mcap")
        with open(d / name, "wb") as f, LogWriter(f, r.metadata, r.true_map_bytes, r.believed_map_bytes) as wr:
            for s in r.steps():
                if keep is None or keep(s):
                    wr.write_step(s.measurement, None if keep is None else s.truth)
                    wr.copy_raw(s.raw)
    # sweep directories: a finished one, one with a foreign results.csv, one whose results.csv is not UTF-8
    (d / "s.yaml").write_text(yaml.safe_dump({
        "map": str(TINY), "trajectories": 1, "steps": 20, "filters": ["hybrid"], "particles": [10],
        "panels": [{"name": "a", "conditions": [{}]}]}))
    run_sweep(load_sweep(d / "s.yaml"), d / "sw", workers=1)
    for name, results in (("foreign", b"name,value\nx,1\n"), ("latin", None)):
        sub = d / name
        sub.mkdir()
        for p in (d / "sw").iterdir():
            (sub / p.name).write_bytes(p.read_bytes())
        (sub / "results.csv").write_bytes(results if results is not None else (d / "sw" / "results.csv").read_bytes() + b"\xe9t\xe9\n")
    (d / "emptydir").mkdir()
    return d


# (id, arguments, what the one line must name); {w} is the work folder
CASES = [
    # import-map
    ("import: no such file", ["import-map", "{w}/missing.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/missing.csv"),
    ("import: wrong column names", ["import-map", "{w}/badcols.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/badcols.csv"),
    ("import: link to a missing node", ["import-map", "{w}/nodes.csv", "{w}/nolink.csv", "-o", "{w}/out.map"], "{w}/nolink.csv:3"),
    ("import: coordinate 1e308", ["import-map", "{w}/hugecoord.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/hugecoord.csv:3"),
    ("import: coordinate nan", ["import-map", "{w}/nancoord.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/nancoord.csv:3"),
    ("import: one column", ["import-map", "{w}/onecol.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/onecol.csv:1"),
    ("import: empty file", ["import-map", "{w}/empty.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/empty.csv"),
    ("import: binary file", ["import-map", "{w}/binary.csv", "{w}/links.csv", "-o", "{w}/out.map"], "{w}/binary.csv"),
    ("import: unparsable WKT", ["import-map", "{w}/pipes.csv", "-o", "{w}/out.map"], "{w}/pipes.csv:2"),
    ("import: infinite WKT", ["import-map", "{w}/inf.csv", "-o", "{w}/out.map"], "{w}/inf.csv:2"),
    ("import: a log as input", ["import-map", "{w}/run.mcap", "-o", "{w}/out.map"], "{w}/run.mcap"),
    ("import: EPANET unknown node", ["import-map", "{w}/bad.inp", "-o", "{w}/out.map"], "{w}/bad.inp:4"),
    ("import: EPANET no coordinates", ["import-map", "{w}/nocoord.inp", "-o", "{w}/out.map"], "{w}/nocoord.inp"),
    ("import: EPANET unknown units", ["import-map", "{w}/units.inp", "-o", "{w}/out.map"], "{w}/units.inp:10"),
    ("import: -o DIR/", ["import-map", "{w}/nodes.csv", "{w}/links.csv", "-o", "{w}/newdir/"], "{w}/newdir/"),
    ("import: -o exists", ["import-map", "{w}/nodes.csv", "{w}/links.csv", "-o", "{w}/exists.map"], "{w}/exists.map"),
    ("import: -o a folder", ["import-map", "{w}/nodes.csv", "{w}/links.csv", "-o", "{w}/emptydir"], "{w}/emptydir"),
    ("import: --snap nan", ["import-map", "{w}/nodes.csv", "{w}/links.csv", "--snap", "nan", "-o", "{w}/out.map"], "--snap"),
    ("import: --corner-angle 200", ["import-map", "{w}/nodes.csv", "{w}/links.csv", "--corner-angle", "200", "-o", "{w}/out.map"], "--corner-angle"),
    ("import: --lengths other", ["import-map", "{w}/nodes.csv", "{w}/links.csv", "--lengths", "other", "-o", "{w}/out.map"], "--lengths"),
    # info
    ("info: no such file", ["info", "{w}/missing.map"], "{w}/missing.map"),
    ("info: empty file", ["info", "{w}/empty.csv"], "{w}/empty.csv"),
    ("info: a folder", ["info", "{w}/emptydir"], "{w}/emptydir"),
    ("info: JSON nested 100000 deep", ["info", "{w}/nested.map"], "{w}/nested.map"),
    ("info: not a map", ["info", "{w}/notamap.map"], "{w}/notamap.map"),
    ("info: random MCAP-less bytes", ["info", "{w}/random.mcap"], "{w}/random.mcap"),
    ("info: truncated log", ["info", "{w}/trunc.mcap"], "{w}/trunc.mcap"),
    ("info: decompression bomb", ["info", "{w}/bomb.mcap"], "{w}/bomb.mcap"),
    ("info: two logs in one", ["info", "{w}/twice.mcap"], "{w}/twice.mcap"),
    ("info: a step missing", ["info", "{w}/gap.mcap"], "{w}/gap.mcap"),
    # simulate
    ("simulate: map missing", ["simulate", "--map", "{w}/missing.map", "-o", "{w}/out.mcap"], "{w}/missing.map"),
    ("simulate: map is a log", ["simulate", "--map", "{w}/run.mcap", "-o", "{w}/out.mcap"], "{w}/run.mcap"),
    ("simulate: map nested", ["simulate", "--map", "{w}/nested.map", "-o", "{w}/out.mcap"], "{w}/nested.map"),
    ("simulate: duplicate key", ["simulate", "--scenario", "{w}/dup.yaml", "-o", "{w}/out.mcap"], "{w}/dup.yaml:3"),
    ("simulate: nested 1000 deep", ["simulate", "--scenario", "{w}/deep.yaml", "-o", "{w}/out.mcap"], "{w}/deep.yaml"),
    ("simulate: flow nested 1000 deep", ["simulate", "--scenario", "{w}/flowdeep.yaml", "-o", "{w}/out.mcap"], "{w}/flowdeep.yaml"),
    ("simulate: unknown key", ["simulate", "--scenario", "{w}/unknown.yaml", "-o", "{w}/out.mcap"], "robot.sigam_x"),
    ("simulate: dx 1e308 in a file", ["simulate", "--scenario", "{w}/bigdx.yaml", "-o", "{w}/out.mcap"], "robot.dx"),
    ("simulate: bad YAML", ["simulate", "--scenario", "{w}/notyaml.yaml", "-o", "{w}/out.mcap"], "{w}/notyaml.yaml"),
    ("simulate: not UTF-8", ["simulate", "--scenario", "{w}/latin1.yaml", "-o", "{w}/out.mcap"], "{w}/latin1.yaml"),
    ("simulate: scenario missing", ["simulate", "--scenario", "{w}/missing.yaml", "-o", "{w}/out.mcap"], "{w}/missing.yaml"),
    ("simulate: dx=1e308", ["simulate", "--set", "robot.dx=1e308", "-o", "{w}/out.mcap"], "robot.dx"),
    ("simulate: dx=1e-300", ["simulate", "--set", "robot.dx=1e-300", "-o", "{w}/out.mcap"], "robot.dx"),
    ("simulate: sigma_x=1e308", ["simulate", "--set", "robot.sigma_x=1e308", "-o", "{w}/out.mcap"], "robot.sigma_x"),
    ("simulate: dx_M=1e6", ["simulate", "--set", "map.dx_M=1e6", "-o", "{w}/out.mcap"], "map.dx_M"),
    ("simulate: sigma_l=1e-300", ["simulate", "--set", "filters.continuous.sigma_l=1e-300", "-o", "{w}/out.mcap"], "filters.continuous.sigma_l"),
    ("simulate: start link missing", ["simulate", "--map", TINY, "--set", "start.link=nope", "-o", "{w}/out.mcap"], "start.link"),
    ("simulate: --set without =", ["simulate", "--set", "robot.dx", "-o", "{w}/out.mcap"], "--set"),
    ("simulate: --steps 0", ["simulate", "--steps", "0", "-o", "{w}/out.mcap"], "--steps"),
    ("simulate: -o exists", ["simulate", "--steps", "5", "-o", "{w}/exists.mcap"], "{w}/exists.mcap"),
    ("simulate: -o DIR/", ["simulate", "--steps", "5", "-o", "{w}/newdir/"], "{w}/newdir/"),
    ("simulate: -o a file for K", ["simulate", "--steps", "5", "--trajectories", "2", "-o", "{w}/exists.mcap"], "{w}/exists.mcap"),
    # localize
    ("localize: no such log", ["localize", "{w}/missing.mcap", "-o", "{w}/out.mcap"], "{w}/missing.mcap"),
    ("localize: not MCAP", ["localize", "{w}/nodes.csv", "-o", "{w}/out.mcap"], "{w}/nodes.csv"),
    ("localize: truncated", ["localize", "{w}/trunc.mcap", "-o", "{w}/out.mcap"], "{w}/trunc.mcap"),
    ("localize: bomb", ["localize", "{w}/bomb.mcap", "-o", "{w}/out.mcap"], "{w}/bomb.mcap"),
    ("localize: two logs in one", ["localize", "{w}/twice.mcap", "-o", "{w}/out.mcap"], "{w}/twice.mcap"),
    ("localize: a step missing", ["localize", "{w}/gap.mcap", "-o", "{w}/out.mcap"], "{w}/gap.mcap"),
    ("localize: particles 1e20", ["localize", "{w}/run.mcap", "--particles", "1e20", "-o", "{w}/out.mcap"], "--particles"),
    ("localize: particles 10^12", ["localize", "{w}/run.mcap", "--particles", "1000000000000", "-o", "{w}/out.mcap"], "--particles"),
    ("localize: sigma_l=1e-300", ["localize", "{w}/run.mcap", "--set", "filters.continuous.sigma_l=1e-300", "-o", "{w}/out.mcap"], "filters.continuous.sigma_l"),
    ("localize: scenario duplicate key", ["localize", "{w}/run.mcap", "--scenario", "{w}/dup.yaml", "-o", "{w}/out.mcap"], "{w}/dup.yaml:3"),
    ("localize: -o exists", ["localize", "{w}/run.mcap", "-o", "{w}/exists.mcap"], "{w}/exists.mcap"),
    ("localize: many into a file", ["localize", "{w}/run.mcap", "{w}/run.est.mcap", "-o", "{w}/exists.mcap"], "{w}/exists.mcap"),
    ("localize: many with one missing", ["localize", "{w}/run.mcap", "{w}/missing.mcap", "-o", "{w}/outdir/"], "{w}/missing.mcap"),
    ("localize: a folder as log", ["localize", "{w}/emptydir", "-o", "{w}/out.mcap"], "{w}/emptydir"),
    # score
    ("score: no such log", ["score", "{w}/missing.mcap"], "{w}/missing.mcap"),
    ("score: not MCAP", ["score", "{w}/nodes.csv"], "{w}/nodes.csv"),
    ("score: no estimates", ["score", "{w}/run.mcap"], "{w}/run.mcap"),
    ("score: no truth", ["score", "{w}/notruth.mcap"], "{w}/notruth.mcap"),
    ("score: bomb", ["score", "{w}/bomb.mcap"], "{w}/bomb.mcap"),
    ("score: two logs in one", ["score", "{w}/twice.mcap"], "{w}/twice.mcap"),
    ("score: a step missing", ["score", "{w}/gap.mcap"], "{w}/gap.mcap"),
    ("score: --threshold nan", ["score", "{w}/run.est.mcap", "--threshold", "nan"], "--threshold"),
    ("score: --threshold inf", ["score", "{w}/run.est.mcap", "--threshold", "inf"], "--threshold"),
    ("score: --fail-above nan", ["score", "{w}/run.est.mcap", "--fail-above", "nan"], "--fail-above"),
    ("score: --json --csv", ["score", "{w}/run.est.mcap", "--json", "--csv"], "--json"),
    ("score: a folder without logs", ["score", "{w}/emptydir"], "{w}/emptydir"),
    # plot
    ("plot: no truth", ["plot", "{w}/notruth.mcap", "-o", "{w}/out.png"], "{w}/notruth.mcap"),
    ("plot: truncated", ["plot", "{w}/trunc.mcap", "-o", "{w}/out.png"], "{w}/trunc.mcap"),
    ("plot: bomb", ["plot", "{w}/bomb.mcap", "-o", "{w}/out.png"], "{w}/bomb.mcap"),
    ("plot: a step missing", ["plot", "{w}/gap.mcap", "-o", "{w}/out.png"], "{w}/gap.mcap"),
    ("plot: unknown format", ["plot", "{w}/run.est.mcap", "-o", "{w}/out.gif"], "{w}/out.gif"),
    ("plot: -o exists", ["plot", "{w}/run.est.mcap", "-o", "{w}/exists.png"], "{w}/exists.png"),
    ("plot: --threshold nan", ["plot", "{w}/run.est.mcap", "--threshold", "nan", "-o", "{w}/out.png"], "--threshold"),
    ("plot: a folder that is no sweep", ["plot", "{w}/emptydir", "-o", "{w}/out.png"], "{w}/emptydir"),
    ("plot: a foreign results.csv", ["plot", "{w}/foreign", "-o", "{w}/out.png"], "{w}/foreign/results.csv"),
    ("plot: results.csv not UTF-8", ["plot", "{w}/latin", "-o", "{w}/out.png"], "{w}/latin/results.csv"),
    # sweep
    ("sweep: no such file", ["sweep", "{w}/missing.yaml", "-o", "{w}/out"], "{w}/missing.yaml"),
    ("sweep: duplicate key", ["sweep", "{w}/sweep-dup.yaml", "-o", "{w}/out"], "{w}/sweep-dup.yaml:2"),
    ("sweep: nested 1000 deep", ["sweep", "{w}/sweep-deep.yaml", "-o", "{w}/out"], "{w}/sweep-deep.yaml"),
    ("sweep: unknown key", ["sweep", "{w}/sweep-unknown.yaml", "-o", "{w}/out"], "stepz"),
    ("sweep: particles too many", ["sweep", "{w}/sweep-particles.yaml", "-o", "{w}/out"], "particles"),
    ("sweep: map missing", ["sweep", "{w}/sweep-nomap.yaml", "-o", "{w}/out"], "{w}/sweep-nomap.yaml"),
    ("sweep: condition out of bounds", ["sweep", "{w}/sweep-bound.yaml", "-o", "{w}/out"], "map.dx_M"),
    ("sweep: --set out of bounds", ["sweep", "{w}/s.yaml", "--set", "robot.dx=1e308", "-o", "{w}/out"], "robot.dx"),
    ("sweep: -o a file", ["sweep", "{w}/s.yaml", "-o", "{w}/exists.map"], "{w}/exists.map"),
    ("sweep: a foreign results.csv", ["sweep", "{w}/s.yaml", "-o", "{w}/foreign", "-j", "1"], "{w}/foreign/results.csv"),
    ("sweep: results.csv not UTF-8", ["sweep", "{w}/s.yaml", "-o", "{w}/latin", "-j", "1"], "{w}/latin/results.csv"),
    ("sweep: another sweep in the folder", ["sweep", "{w}/sweep-bound.yaml", "-o", "{w}/sw"], "map.dx_M"),
    ("sweep: --workers 0", ["sweep", "{w}/s.yaml", "--workers", "0", "-o", "{w}/out"], "--workers"),
    # demo
    ("demo: --steps 0", ["demo", "--steps", "0", "-o", "{w}/demo"], "--steps"),
    ("demo: a file in the way", ["demo", "--quick", "-o", "{w}/exists.map"], "{w}/exists.map"),
]


@pytest.mark.parametrize("args, names", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_keeps_the_contract(w, args, names):
    before = snapshot(w)
    r = cli(*[a.format(w=w) if isinstance(a, str) else a for a in args])
    line = one_line_error(r)
    assert names.format(w=w) in line, line
    after = snapshot(w)
    assert after.keys() == before.keys(), f"left behind: {sorted(set(after) - set(before))}, gone: {sorted(set(before) - set(after))}"
    assert [k for k in before if before[k] != after[k]] == [], "an existing file was changed"


def test_stdin_cut_short_and_concatenated(w):
    est = (w / "run.est.mcap").read_bytes()
    for data, what in ((est[:1000], "truncated"), (est + est, "data after the end"), (b"", "empty")):
        for cmd in (["score", "-"], ["info", "-"], ["localize", "-", "-o", str(w / "out.mcap")]):
            before = snapshot(w)
            line = one_line_error(cli(*cmd, input=data))
            assert what in line and ("-" in line or "<stdin>" in line), line
            assert snapshot(w) == before


@pytest.mark.skipif(os.geteuid() != 0 and not os.path.isdir("/sys"), reason="needs an unwritable folder")
def test_every_writer_refuses_an_unwritable_folder(w, tmp_path):
    ro = Path("/sys") if os.geteuid() == 0 else tmp_path / "ro"
    if ro != Path("/sys"):
        ro.mkdir()
        ro.chmod(0o555)
    for args in (["import-map", w / "nodes.csv", w / "links.csv", "-o", ro / "m.map"],
                 ["simulate", "--steps", 5, "-o", ro / "s.mcap"],
                 ["localize", w / "run.mcap", "-o", ro / "l.mcap"],
                 ["plot", w / "run.est.mcap", "-o", ro / "f.png"],
                 ["sweep", w / "s.yaml", "-o", ro / "sw"]):
        line = one_line_error(cli(*args))
        assert str(ro) in line, line
