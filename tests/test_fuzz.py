"""Property-based fuzzing of every reader of a user's file (issue 16, docs/errors.md "Fuzzing").

For any input each reader either returns a result or raises one PipelocError
whose message is one line: never another exception (a traceback for the
user), never a hang (each example has a time bound). Readers: the CSV, WKT
and EPANET importers, the map file, the scenario and sweep files, a sweep's
results.csv, and the log reader.

In CI each reader gets a few examples, drawn the same way every time. For a
long run::

    PIPELOC_FUZZ_EXAMPLES=5000 python -m pytest tests/test_fuzz.py

``PIPELOC_FUZZ_EXAMPLES`` (default 15) is the number of examples per reader;
when it is set, examples are drawn afresh on every run. ``PIPELOC_FUZZ_SECONDS``
(default 30) is the time bound of one example.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeloc_cli.errors import PipelocError

EXAMPLES = int(os.environ.get("PIPELOC_FUZZ_EXAMPLES", "15"))
SECONDS = float(os.environ.get("PIPELOC_FUZZ_SECONDS", "30"))
REPO = Path(__file__).resolve().parents[1]

FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,  # the bound is SECONDS, enforced below, so a loaded machine does not fail a fast reader
    derandomize="PIPELOC_FUZZ_EXAMPLES" not in os.environ,
    database=None,
    suppress_health_check=list(HealthCheck),
)


class Hang(BaseException):
    """An example that took longer than its bound (a BaseException: no reader may swallow it)."""


@contextlib.contextmanager
def time_bound(seconds: float):
    def alarm(signum, frame):
        raise Hang(f"took more than {seconds:g} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def holds_the_contract(read):
    """Run ``read()``: a result, or one PipelocError of one line; anything else fails the example."""
    try:
        with time_bound(SECONDS):
            read()
    except PipelocError as e:
        assert e.message.strip() and "\n" not in e.message, repr(e.message)


@contextlib.contextmanager
def files(**contents):
    """Write {name: text or bytes} into a fresh folder -> {name: path}."""
    with tempfile.TemporaryDirectory() as d:
        out = {}
        for name, data in contents.items():
            p = Path(d) / name.replace("_", ".")
            p.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8", "surrogatepass"))
            out[name] = p
        yield out


# ------------------------------------------------------------------ pieces
numbers = st.one_of(
    st.integers(-10**6, 10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "-0", "1,5", "ten", "1e999", " 3 "]),
)
words = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12)
cells = st.one_of(numbers, words, st.sampled_from(["a", "b", "c", "n1", "n2", '"', '""', ",", ";", "\t"]))


def csv_text(header, rows, delimiter):
    return "\n".join(delimiter.join(r) for r in [header] + rows) + "\n"


@st.composite
def wkt(draw):
    pts = draw(st.lists(st.tuples(numbers, numbers), min_size=0, max_size=5))
    body = ", ".join(f"{x} {y}" for x, y in pts)
    kind = draw(st.sampled_from(["LINESTRING", "MULTILINESTRING", "POINT", "POLYGON", "LINESTRING Z", "GEOMETRYCOLLECTION", ""]))
    text = f"{kind} (({body}), ({body}))" if kind == "MULTILINESTRING" else f"{kind} ({body})"
    cut = draw(st.integers(0, len(text)))
    return f'"{text[:cut] if draw(st.booleans()) else text}"'


@st.composite
def node_link_tables(draw):
    delimiter = draw(st.sampled_from([",", ";", "\t"]))
    nh = draw(st.lists(st.sampled_from(["id", "x", "y", "node_id", "easting", "northing", "lon", "lat", "wkt", "junk"]),
                       min_size=1, max_size=5))
    lh = draw(st.lists(st.sampled_from(["id", "from", "to", "start_node", "end_node", "length", "wkt", "junk"]),
                       min_size=1, max_size=6))
    n = draw(st.integers(0, 6))
    nrows = [[draw(cells) for _ in nh] for _ in range(n)]
    lrows = [[draw(st.one_of(cells, wkt())) for _ in lh] for _ in range(draw(st.integers(0, 6)))]
    if draw(st.booleans()):  # sometimes a well-formed start to get past the header checks
        nh, nrows = ["id", "x", "y"], [[f"n{i}", draw(numbers), draw(numbers)] for i in range(n)]
        lh = ["id", "from", "to"] + draw(st.lists(st.sampled_from(["length", "wkt"]), max_size=2, unique=True))
        lrows = [[f"l{i}", f"n{draw(st.integers(0, n + 1))}", f"n{draw(st.integers(0, n + 1))}"]
                 + [draw(numbers) if c == "length" else draw(wkt()) for c in lh[3:]] for i in range(draw(st.integers(0, 6)))]
    return csv_text(nh, nrows, delimiter), csv_text(lh, lrows, delimiter)


@FUZZ
@given(tables=node_link_tables(), raw=st.one_of(st.none(), st.binary(max_size=300)))
@example(tables=("id,id\n", "id,id\n"), raw=None)  # found by fuzzing: tables of no kind compared None with None
@example(tables=("id\n", "id\n"), raw=b'"')  # found by fuzzing: a lone quote, no header line
def test_node_and_link_tables(tables, raw):
    from pipeloc_cli.network.importers import import_network

    nodes, links = tables
    with files(nodes_csv=nodes if raw is None else raw, links_csv=links) as f:
        holds_the_contract(lambda: import_network([f["nodes_csv"], f["links_csv"]]))


@FUZZ
@given(rows=st.lists(st.tuples(wkt(), numbers), max_size=8), header=st.sampled_from(["id,wkt,length", "wkt,length", "wkt", "geometry,len"]),
       snap=st.sampled_from([0.0, 0.5, 100.0]))
@example(rows=[('"LINESTRING (0 0, 0 1e308)"', "0")], header="id,wkt,length", snap=0.0)  # found: KD-tree overflow
def test_wkt_pipe_tables(rows, header, snap):
    from pipeloc_cli.network.importers import import_network

    cols = header.split(",")
    lines = [",".join({"id": f"p{i}", "wkt": w, "geometry": w, "length": ln, "len": ln}[c] for c in cols)
             for i, (w, ln) in enumerate(rows)]
    with files(pipes_csv="\n".join([header] + lines) + "\n") as f:
        holds_the_contract(lambda: import_network([f["pipes_csv"]], snap=snap))


SECTIONS = ["[JUNCTIONS]", "[RESERVOIRS]", "[TANKS]", "[PIPES]", "[PUMPS]", "[VALVES]", "[COORDINATES]", "[VERTICES]",
            "[OPTIONS]", "[RULES]", "[CURVES]", "[END]", "[junk"]


@FUZZ
@given(lines=st.lists(st.one_of(st.sampled_from(SECTIONS),
                                st.lists(st.one_of(st.sampled_from(["j1", "j2", "p1", "UNITS", "GPM", "LPS", ";"]), numbers),
                                         max_size=6).map(" ".join)), max_size=30))
def test_epanet_files(lines):
    from pipeloc_cli.network.importers import import_network

    with files(net_inp="[JUNCTIONS]\n" + "\n".join(lines) + "\n") as f:
        holds_the_contract(lambda: import_network([f["net_inp"]]))


@functools.lru_cache(maxsize=None)
def tiny_map_bytes() -> bytes:
    return (REPO / "maps" / "tiny.map").read_bytes()


def mutate(data: bytes, draw_ops) -> bytes:
    b = bytearray(data)
    for op, pos, value in draw_ops:
        if not b:
            break
        i = pos % len(b)
        if op == "flip":
            b[i] ^= value & 0xFF or 1
        elif op == "cut":
            del b[i:]
        elif op == "insert":
            b[i:i] = bytes([value & 0xFF]) * (1 + value % 17)
        elif op == "huge":  # a length field that claims a lot
            b[i : i + 8] = (value * 0x0101010101010101 % 2**64).to_bytes(8, "little")
        elif op == "repeat":
            b[i:i] = b[i : i + 1 + value % 512]
    return bytes(b)


ops = st.lists(st.tuples(st.sampled_from(["flip", "cut", "insert", "huge", "repeat"]), st.integers(0, 2**31), st.integers(0, 2**40)),
               min_size=1, max_size=4)


@FUZZ
@given(ops=ops)
def test_map_files(ops):
    from pipeloc_cli.network.mapfile import map_from_bytes

    holds_the_contract(lambda: map_from_bytes(mutate(tiny_map_bytes(), ops), "fuzz.map"))


# ---------------------------------------------------------------- scenarios
def scenario_leaves():
    from pipeloc_cli.scenario import ALL_KEYS

    return list(ALL_KEYS) + ["robot.sigam_x", "filters.hybrid.bogus", "start.link", "start.x", "start.d"]


values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(), words,
              st.sampled_from(["1.2 * sigma_x", "dx", "10*sigma_theta", "2 ** dx", "random", "gaussian", "std", "1e308", "-1e-300"])),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(words, inner, max_size=3)),
    max_leaves=6,
)


@st.composite
def scenario_docs(draw):
    doc: dict = {}
    for key in draw(st.lists(st.sampled_from(scenario_leaves()), max_size=6)):
        node = doc
        *parents, leaf = key.split(".")
        for p in parents:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                break
            node = nxt
        else:
            node[leaf] = draw(values)
    return doc


def yaml_text(draw, doc) -> str:
    text = yaml.safe_dump(doc, sort_keys=False)
    if draw(st.booleans()):
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.sampled_from(["\n", ":", "  ", "- ", "&a ", "*a", "{", "[", "!!python/object ", "\t", "x: 1\nx: 2\n"])) + text[i:]
    return text


@FUZZ
@given(data=st.data())
def test_scenario_files(data):
    from pipeloc_cli.scenario import load_scenario

    text = yaml_text(data.draw, data.draw(scenario_docs()))
    sets = data.draw(st.lists(st.sampled_from(scenario_leaves()).flatmap(
        lambda k: values.map(lambda v: f"{k}={yaml.safe_dump(v, default_flow_style=True).strip()}")), max_size=2))
    with files(sc_yaml=text) as f:
        holds_the_contract(lambda: load_scenario(f["sc_yaml"], tuple(sets)))


@st.composite
def sweep_docs(draw):
    doc = {"format": "pipeloc-sweep/1", "steps": draw(st.sampled_from([10, 0, -1, "x", 10**12])),
           "trajectories": draw(st.sampled_from([1, 0, 10**9, None, 2.5])),
           "filters": draw(st.sampled_from([["hybrid"], ["hybrid", "hybrid"], [], "hybrid", ["nope"], None])),
           "particles": draw(st.sampled_from([[10], [0], [10**15], [], "10", [True], None])),
           "init": draw(st.sampled_from(["known", "global", "elsewhere", None])),
           "threshold_m": draw(st.sampled_from([25, -1, "nan", float("inf"), None])),
           "map": draw(st.sampled_from([None, "nowhere.map", 3, str(REPO / "maps" / "tiny.map")])),
           "scenario": draw(st.sampled_from([None, "nowhere.yaml", ["x"]]))}
    doc = {k: v for k, v in doc.items() if v is not None and draw(st.booleans())}
    panels = []
    for i in range(draw(st.integers(0, 3))):
        conds = [draw(scenario_docs().map(lambda d: {k: v for k, v in d.items() if not isinstance(v, dict)}) | values)
                 for _ in range(draw(st.integers(0, 3)))]
        panels.append(draw(st.sampled_from([{"name": f"p{i}", "conditions": conds}, {"name": f"p{i}", "set": draw(values), "conditions": conds},
                                            {"conditions": conds}, conds, f"p{i}"])))
    doc["panels"] = panels
    if draw(st.booleans()):
        doc[draw(words)] = draw(values)
    return doc


@FUZZ
@given(data=st.data())
def test_sweep_files(data):
    from pipeloc_cli.flows.sweep import load_sweep

    text = yaml_text(data.draw, data.draw(sweep_docs()))
    with files(sw_yaml=text) as f:
        holds_the_contract(lambda: load_sweep(f["sw_yaml"]))


@FUZZ
@given(body=st.one_of(st.binary(max_size=400), st.lists(st.lists(cells, max_size=12), max_size=6).map(
    lambda rows: "\n".join(",".join(r) for r in rows))), header=st.booleans())
def test_sweep_results_tables(body, header):
    from pipeloc_cli.flows.sweep.results import HEAD_COLUMNS, RUN_COLUMNS, read_results

    head = ",".join(HEAD_COLUMNS + ("robot.sigma_x",) + RUN_COLUMNS) + "\n" if header else ""
    data = head.encode() + (body if isinstance(body, bytes) else body.encode("utf-8", "surrogatepass"))
    with files(results_csv=data) as f:
        holds_the_contract(lambda: read_results(f["results_csv"].parent))


# --------------------------------------------------------------------- logs
@functools.lru_cache(maxsize=None)
def small_log() -> bytes:
    """A localized log of 15 steps on the tiny map, made once."""
    import io

    from pipeloc_cli.flows.localize import LocalizeSpec, localize_log
    from pipeloc_cli.flows.simulate import load_world, write_trajectory

    sim = io.BytesIO()
    write_trajectory(sim, load_world(REPO / "maps" / "tiny.map", None, ["filters.hybrid.particles=20"], 3, 15), 0)
    sim.seek(0)
    out = io.BytesIO()
    localize_log(sim, out, LocalizeSpec(particles_topic=3))
    return out.getvalue()


def read_whole_log(data: bytes):
    import io

    from pipeloc_cli.logs.reader import open_log

    r = open_log(io.BytesIO(data), "fuzz.mcap")
    r.start_pose()
    _ = r.true_map, r.believed_map
    for step in r.steps():
        for e in step.estimates.values():
            float(e["gx"])


@FUZZ
@given(ops=ops)
def test_logs(ops):
    holds_the_contract(lambda: read_whole_log(mutate(small_log(), ops)))


@FUZZ
@given(ops=ops, command=st.sampled_from(["score", "info", "localize"]))
def test_logs_through_the_commands(ops, command):
    """The same through the flows the commands call, which read more of each message."""
    import io

    data = mutate(small_log(), ops)

    def run():
        if command == "score":
            from pipeloc_cli.flows.score import score_log

            score_log(io.BytesIO(data), baseline=True, name="fuzz.mcap")
        elif command == "info":
            from pipeloc_cli.logs.summary import summarize_log

            summarize_log(io.BytesIO(data))
        else:
            from pipeloc_cli.flows.localize import LocalizeSpec, localize_log

            localize_log(io.BytesIO(data), io.BytesIO(), LocalizeSpec(filters=("hybrid", "continuous")), name="fuzz.mcap")

    holds_the_contract(run)
