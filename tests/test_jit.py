"""The compiled kernels (pipeloc_cli.jit): numpy's results bit for bit, and a cache that loads."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeloc_cli.filters.median import median_particle
from pipeloc_cli.filters.mode import cell_mode
from pipeloc_cli.exact import kth_smallest, pairwise_sum, select_pair, stable_order, weighted_median


# numpy 1.x sums beyond 8192 values a buffer at a time (pairwise_sum's docstring); numpy 2 sums them whole
_WHOLE = int(np.__version__.split(".")[0]) >= 2


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(st.integers(0, 5000), st.integers(8100, 8300) if _WHOLE else st.integers(8000, 8192),
                 st.integers(16300, 25000) if _WHOLE else st.just(8192)),
       st.integers(0, 2**32 - 1), st.sampled_from([1e-3, 1.0, 1e6]), st.integers(0, 40), st.sampled_from([1, 3]))
def test_pairwise_sum_is_numpys_sum_bit_for_bit(n, seed, scale, lo, stride):
    """Contiguous and strided, and beyond 8192 values (numpy 2)."""
    a = np.random.default_rng(seed).standard_normal((n + lo) * stride) * scale
    v = a[lo * stride :: stride]
    assert pairwise_sum(v) == v.sum()
    assert pairwise_sum(a[:0]) == 0.0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.integers(0, 2000), st.integers(0, 2**32 - 1), st.integers(1, 10**9))
def test_stable_order_and_kth_smallest_are_numpys(n, seed, span):
    rng = np.random.default_rng(seed)
    keys = rng.integers(0, span, n)
    assert np.array_equal(stable_order(keys), np.argsort(keys, kind="stable"))
    if n:
        v = np.round(rng.normal(size=n), int(rng.integers(0, 3)))  # rounded: many equal values
        k = int(rng.integers(0, n))
        assert kth_smallest(v, k) == np.partition(v, k)[k]


def distances(rng, n, kind):
    """n non-negative values of a kind: spread, ties (copies of the same particle: equal distances), zeros,
    or spread with one far outlier, infinity or NaN."""
    if kind == "spread":
        return np.abs(rng.normal(0, 10, n))
    if kind == "ties":
        return np.abs(np.round(rng.normal(0, 3, n), 0))
    if kind == "zeros":
        return np.zeros(n)
    v = np.abs(rng.normal(0, 10, n))
    v[rng.integers(0, n)] = {"outlier": 1e9, "inf": np.inf, "nan": np.nan}[kind]
    return v


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(st.integers(1, 600), st.integers(2040, 2060), st.integers(5000, 9000)), st.integers(0, 2**32 - 1),
       st.sampled_from(["spread", "ties", "zeros", "outlier", "inf", "nan"]))
def test_select_pair_is_the_sorted_pair(n, seed, kind):
    """The (k-1)-th and k-th smallest of non-negative values, by their buckets (fewer buckets than values
    beyond 2048): those of numpy's sort, with many equal values, all zeros, a far outlier that crowds the
    rest into the first bucket, and an infinite top; with a NaN, the quickselect's of every value."""
    rng = np.random.default_rng(seed)
    v = distances(rng, n, kind)
    before = v.copy()
    k = int(rng.integers(0, n))
    top = np.nan if kind == "nan" else float(v.max())
    lo, hi = select_pair(v, k, top)
    np.testing.assert_array_equal(v, before)  # left as it was
    if kind == "nan":
        w = v.copy()
        assert hi == kth_smallest(w, k) or (np.isnan(hi) and np.isnan(kth_smallest(w, k)))
        return
    s = np.sort(v)
    assert (lo, hi) == (s[max(k - 1, 0)], s[k])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(st.integers(1, 600), st.integers(2040, 2060), st.integers(5000, 9000)), st.integers(0, 2**32 - 1),
       st.sampled_from(["spread", "ties", "zeros", "outlier", "inf", "nan"]), st.integers(1, 6))
def test_select_pair_counted_is_the_sorted_pair_of_the_copies(n, seed, kind, most):
    """select_pair_counted of values with whole copy counts (0 to ``most``, one at least 1) is select_pair of the
    values repeated: the sorted pair of the copies, the NaN case quickselect's, and the values left as they
    were."""
    from pipeloc_cli.exact import select_pair_counted

    rng = np.random.default_rng(seed)
    v = distances(rng, n, kind)
    copies = rng.integers(0, most + 1, n).astype(np.float64)
    copies[rng.integers(0, n)] = max(1.0, copies.max())
    before = v.copy()
    rep = np.repeat(v, copies.astype(np.int64))
    k = int(rng.integers(0, len(rep)))
    top = np.nan if kind == "nan" else float(v[copies > 0].max())
    got = select_pair_counted(v, copies, k, top)
    np.testing.assert_array_equal(v, before)
    if kind == "nan":
        want = select_pair(rep, k, np.nan)
        assert all(a == b or (np.isnan(a) and np.isnan(b)) for a, b in zip(got, want))
        return
    s = np.sort(rep)
    assert got == (s[max(k - 1, 0)], s[k])


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(1, 3000), st.integers(0, 2**32 - 1), st.sampled_from(["counts", "floats", "zeros"]))
def test_weighted_median_is_numpys_cumulative_sum_in_stable_order(n, seed, kind):
    """Counts take the selection, float weights the sort; values rounded so that many are equal."""
    rng = np.random.default_rng(seed)
    v = np.round(rng.normal(size=n) * 10, int(rng.integers(0, 2)))
    if kind == "counts":
        w = rng.integers(0, 4, n).astype(np.float64)
    elif kind == "floats":
        w = rng.random(n) * (rng.random(n) < 0.9)
    else:
        w = np.zeros(n)
    o = np.argsort(v, kind="stable")
    cw = np.cumsum(w[o])
    assert weighted_median(v, w) == v[o][min(int(np.searchsorted(cw, 0.5 * cw[-1])), n - 1)]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.integers(1, 3000), st.integers(0, 2**32 - 1), st.booleans())
def test_mode_counts_cells_as_a_brute_force_does(n, seed, wide):
    """The best cell's score (mass plus half each same-link neighbour's) is the highest, the lowest id of equals."""
    rng = np.random.default_rng(seed)
    span = 200 * n if wide else 40  # wide: the sort path; narrow: the table
    cell = rng.integers(0, span, n)
    n_link_cells = span - 5  # the last five ids are nodes
    has_next = rng.random(span + 1) < 0.8
    cell_link = np.arange(span + 1)  # every cell its own link: only the score matters here
    off, last = np.arange(span + 1), np.arange(span + 1)
    x, d = rng.random(n), rng.choice([-1, 1], n)
    keys, mass = np.unique(cell, return_counts=True)
    score = mass.astype(float)
    for i in range(len(keys)):
        if i > 0 and keys[i] == keys[i - 1] + 1 and has_next[keys[i - 1]]:
            score[i] += 0.5 * mass[i - 1]
        if i + 1 < len(keys) and keys[i + 1] == keys[i] + 1 and has_next[keys[i]]:
            score[i] += 0.5 * mass[i + 1]
    best = keys[int(np.argmax(score))]
    is_node, index, xm, dd = cell_mode(cell, x, d, None, has_next, cell_link, off, last, n_link_cells, 1)
    assert is_node == (best >= n_link_cells)
    if is_node:
        assert index == best - n_link_cells and xm == 0.0
        votes = np.bincount(d[cell == best] + 1, minlength=3)
        assert dd == int(np.argmax(votes)) - 1
    else:
        sel = cell == best  # its own link: no neighbours in the mean
        assert index == best and xm == x[sel].sum() / sel.sum()
        assert dd == (1 if d[sel].sum() >= 0 else -1)


def test_collinear_ties_go_to_the_smallest_index():
    """Points on a line with an even split of weight: every point between the middle two has the least total."""
    x = np.array([5.0, 0.0, 3.0, 1.0, 4.0, 2.0])  # weight 3 on each side of the interval [2, 3]
    xy = np.column_stack([x, 2.0 * x]) + 1000.0
    assert median_particle(xy) == 2  # x = 3 (index 2) and x = 2 (index 5) tie; the smaller index wins


def test_a_kernel_with_nowhere_to_cache_still_compiles():
    """Where numba finds no cache directory (here: a function with no source file) the kernel compiles anyway."""
    from pipeloc_cli.jit import jit

    scope = {}
    exec(compile("def twice(a):\n    return 2.0 * a.sum()\n", "<no file>", "exec"), scope)
    assert jit(scope["twice"])(np.arange(4.0)) == 12.0


def test_compiled_kernels_load_from_their_cache(tmp_path):
    """The second process loads what the first compiled (numba cannot load some functions, e.g. recursive ones)."""
    code = textwrap.dedent("""
        import numpy as np
        from pipeloc_cli.exact import kth_smallest, pairwise_sum, stable_order, weighted_median
        from pipeloc_cli.filters.median import median_particle
        a = np.random.default_rng(0).random(10_000)
        assert pairwise_sum(a) == a.sum()
        xy = np.random.default_rng(1).normal(size=(300, 2))
        print(median_particle(xy))
        from pipeloc_cli import draws  # a kernel calling the bit generator's C functions loads too
        out = np.empty(100)
        draws.fill_normal(draws.handle(np.random.default_rng(5)), out)
        assert np.array_equal(out, np.random.default_rng(5).standard_normal(100))
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], [r.stderr[-2000:] for r in runs]
    assert runs[0].stdout == runs[1].stdout
    assert any(p.suffix == ".nbc" for p in tmp_path.rglob("*"))


def test_the_garbage_collector_is_paused_while_a_kernel_compiles_and_as_it_was_after(tmp_path):
    """Compiling one of pipeloc's kernels (from an empty cache): every compile nested in it (its callees, numba's
    own) runs with the cyclic collector off, the collector is on again after it, and a caller's own kernel and
    a caller's disabled collector are left as they are."""
    code = textwrap.dedent("""
        import gc, numba
        import numpy as np
        from numba.core import event
        from pipeloc_cli.exact import pairwise_sum
        from pipeloc_cli.jit import import_numba
        seen = []  # (depth, the compile's module, the collector on) at each compile's start
        class Probe(event.Listener):
            depth = 0
            def on_start(self, ev):
                seen.append((self.depth, ev.data["dispatcher"].py_func.__module__, gc.isenabled()))
                self.depth += 1
            def on_end(self, ev):
                self.depth -= 1
        import_numba()  # pipeloc's listener first, as when a kernel compiles
        event.register("numba:compile", Probe())
        assert pairwise_sum(np.ones(300)) == 300.0  # _pairwise and _block compile inside it
        assert gc.isenabled()
        nested = [on for depth, _, on in seen if depth > 0]
        assert len(nested) >= 2 and not any(nested), seen
        seen.clear()
        numba.njit(lambda a: a.sum())(np.ones(3))  # not pipeloc's: the collector stays on
        assert seen and all(on for _, _, on in seen), seen
        seen.clear()
        gc.disable()
        numba.njit(lambda a: a.max())(np.ones(3))
        from pipeloc_cli.exact import stable_order
        stable_order(np.arange(5.0))  # pipeloc's, with the collector the caller turned off: off after it too
        assert not gc.isenabled() and seen
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]


def test_every_compile_of_a_kernel_runs_with_room_on_the_frame_stack(tmp_path):
    """Compiling one of pipeloc's kernels (from an empty cache): it and every compile nested in it run from the
    frame that leaves room on CPython's frame stack, whose code declares that room; so does a compile after
    one that failed; a caller's own kernel compiles as numba compiles it."""
    code = textwrap.dedent("""
        import sys, numba
        import numpy as np
        from numba.core import event
        from pipeloc_cli import jit
        from pipeloc_cli.exact import pairwise_sum, stable_order
        assert jit._in_room.__code__.co_stacksize >= jit._ROOM_SLOTS > 1 << 18
        def in_room():
            f = sys._getframe()
            while f is not None:
                if f.f_code is jit._in_room.__code__:
                    return True
                f = f.f_back
            return False
        seen = []  # (the kernel, its compile runs in the room) at each compile's start
        class Probe(event.Listener):
            def on_start(self, ev):
                seen.append((ev.data["dispatcher"].py_func.__name__, in_room()))
            def on_end(self, ev):
                pass
        jit.import_numba()
        event.register("numba:compile", Probe())
        assert not in_room()
        assert pairwise_sum(np.ones(300)) == 300.0  # _pairwise and _block compile inside it
        assert len(seen) >= 3 and all(room for _, room in seen), seen
        seen.clear()
        try:
            stable_order(object())
        except numba.core.errors.TypingError:
            pass
        else:
            raise AssertionError("an object typed")
        stable_order(np.arange(5.0))
        assert len(seen) >= 2 and all(room for _, room in seen), seen
        seen.clear()
        numba.njit(lambda a: a.sum())(np.ones(3))  # not pipeloc's
        assert seen and not any(room for _, room in seen), seen
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]


_INLINED = textwrap.dedent("""
    import hashlib, json, sys
    import numpy as np
    from numba.core import inline_closurecall as ic, ir
    from pipeloc_cli import jit
    if sys.argv[1] == "numba":
        jit._share_scope_copies = lambda active: None  # the inliner as numba makes it
    jit.import_numba()
    assert getattr(ic.InlineWorker.inline_ir, "shares_scope", False) == (sys.argv[1] == "shared")
    counts = {"scopes": 0, "inlines": 0}
    reduce = ir.Scope.__reduce_ex__
    def scope_copied(self, protocol):  # how copy.deepcopy copies a Scope; counted: a callee's, not the one above it
        counts["scopes"] += self.has_parent
        return reduce(self, protocol)
    ir.Scope.__reduce_ex__ = scope_copied
    inline_ir = ic.InlineWorker.inline_ir
    def inlined(self, *args, **kwargs):
        counts["inlines"] += 1
        return inline_ir(self, *args, **kwargs)
    ic.InlineWorker.inline_ir = inlined
    from pipeloc_cli.exact import select_pair  # a kernel of its own from Python, its loops' callees inlined in it
    a = np.arange(300.0)[::-1].copy()
    assert select_pair(a, 120, 299.0) == (119.0, 120.0)
    llvm = select_pair.compiled().inspect_llvm()  # the name imported before the compile is jit's lazy kernel
    code = "".join(t for _, t in sorted((str(k), t) for k, t in llvm.items()))
    print(json.dumps({**counts, "llvm": hashlib.sha256(code.encode()).hexdigest()}))
""")


def test_the_inliner_copies_a_callees_scope_once_and_emits_the_same_code(tmp_path):
    """numba's inliner, while one of pipeloc's kernels compiles (jit._share_scope_copies): each copy of a callee
    copies its scope once, where numba's own copies it once for each block, and the kernel's LLVM IR is the same
    byte for byte; in two fresh processes from empty caches, one with the inliner as numba makes it."""
    runs = {}
    for kind in ("shared", "numba"):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / kind), PYTHONHASHSEED="0")
        r = subprocess.run([sys.executable, "-c", _INLINED, kind], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-3000:]
        runs[kind] = json.loads(r.stdout.strip().splitlines()[-1])
    shared, numba_own = runs["shared"], runs["numba"]
    assert shared["inlines"] == numba_own["inlines"] >= 2
    assert shared["scopes"] == 2 * shared["inlines"]  # inline_ir copies the callee twice: its scope once each
    assert numba_own["scopes"] > 2 * shared["scopes"]  # once a block: the callees have loops, so blocks
    assert shared["llvm"] == numba_own["llvm"]


def test_a_kernels_cache_is_kept_only_with_the_modules_it_was_compiled_from(tmp_path):
    """Numba links a kernel's callees into its cached code but keys the cache by the kernel's own file: here the
    key covers every kernel module too. In a copy of the package, a kernel compiles, then loads from the cache;
    after another kernel module changes (one it calls) it compiles again, rather than keep the old callee."""
    import shutil

    import pipeloc_cli

    pkg = tmp_path / "pkg"
    shutil.copytree(Path(pipeloc_cli.__file__).parent, pkg / "pipeloc_cli",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    code = textwrap.dedent("""
        import numpy as np
        import pipeloc_cli.exact as J
        assert J.__file__.startswith(%r), J.__file__
        v = np.random.default_rng(0).random(300)
        assert J.kth_smallest(v, 7) == np.partition(v, 7)[7]
        d = J.kth_smallest  # the dispatcher, bound on first use
        print(sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))
    """ % str(pkg))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(pkg))

    def run():
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 0, r.stderr[-2000:]
        return tuple(int(v) for v in r.stdout.split())

    assert run() == (0, 1)  # compiled
    assert run() == (1, 0)  # loaded
    with open(pkg / "pipeloc_cli" / "exact.py", "a") as f:  # its own module: numba's own key
        f.write("\n# edited\n")
    assert run() == (0, 1)
    with open(pkg / "pipeloc_cli" / "filters" / "median.py", "a") as f:  # another kernel module
        f.write("\n# edited\n")
    assert run() == (0, 1)
    assert run() == (1, 0)


def test_commands_that_run_no_filter_do_not_import_numba(tmp_path):
    """Kernels compile at first use: simulating a log, reading its summary and scoring it never import numba (0.3 s,
    56 MB), nor scipy (0.2 s for scipy.spatial alone: imported where a map is simplified or a spatial index built)."""
    from click.testing import CliRunner

    from pipeloc_cli.cli import main

    est = str(tmp_path / "est.mcap")
    for args in (["simulate", "--seed", "2", "--steps", "30", "-o", str(tmp_path / "a.mcap")],
                 ["localize", str(tmp_path / "a.mcap"), "--filter", "hybrid", "-o", est]):
        assert CliRunner().invoke(main, args).exit_code == 0
    code = textwrap.dedent(f"""
        import sys
        from click.testing import CliRunner
        from pipeloc_cli.cli import main
        log = {str(tmp_path / "run.mcap")!r}
        r = CliRunner().invoke(main, ["simulate", "--seed", "1", "--steps", "30", "-o", log])
        assert r.exit_code == 0, r.output
        for args in (["info", log], ["score", {est!r}]):
            r = CliRunner().invoke(main, args)
            assert r.exit_code == 0, r.output
        print(sorted({{m.split(".")[0] for m in sys.modules}} & {{"numba", "scipy"}}))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[]"


def test_the_demo_is_the_same_with_its_warm_up_split_between_workers(tmp_path, monkeypatch):
    """The demo's workers run its filters on a small map first, each its share of the parts (a fresh
    install's workers then compile different kernels at once): the logs they write, in two worker
    processes, are the same bytes as one process's without it."""
    from pipeloc_cli.flows import demo

    warm = demo.run_demo(tmp_path / "warm", trajectories=2, steps=60, seed=3, workers=2)
    monkeypatch.setattr(demo, "_compile_first", lambda ctx: None)
    cold = demo.run_demo(tmp_path / "cold", trajectories=2, steps=60, seed=3, workers=1)
    for a, b in zip(warm["estimates"], cold["estimates"]):
        assert a.read_bytes() == b.read_bytes()


def test_the_demo_warm_up_splits_its_parts_between_two_workers_and_each_waits_for_the_other(monkeypatch):
    """Workers of one demo (threads here, sharing its _WarmUp as processes do): the first two run the two
    orders of parts, every part once, the detections only after the steps; none returns before every part
    is done; a third runs none. Each part marks the moment it ends, and a wait that times out fails."""
    import threading
    import time

    from pipeloc_cli.flows import demo
    from pipeloc_cli.scenario import load_scenario

    assert sorted(p for order in demo._ORDERS for p in order) == sorted(demo._PARTS)
    warm = demo._WarmUp()
    marks, returned, lock = [], {}, threading.Lock()
    mark = warm.mark

    def marked(part):
        if part == "hybrid steps":
            time.sleep(0.5)  # the steps' kernels late: the detections must still come after them
        with lock:
            marks.append((threading.current_thread().name, part))
        mark(part)

    def waited(part):
        assert warm._done[part].wait(120), part  # never the timeout: the other worker marks it

    monkeypatch.setattr(warm, "mark", marked)
    monkeypatch.setattr(warm, "wait", waited)
    errors = []

    def worker():
        ctx = demo._Context(b"", load_scenario(None), None, demo.LocalizeSpec(filters=demo.DEMO_FILTERS), warm)
        try:
            demo._compile_first(ctx)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)
        with lock:
            returned[threading.current_thread().name] = len(marks)

    threads = [threading.Thread(target=worker, name=f"w{i}") for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    assert not errors and len(returned) == 3
    assert sorted(p for _, p in marks) == sorted(demo._PARTS)  # each part once
    by_worker = {}
    for name, part in marks:
        by_worker.setdefault(name, []).append(part)
    assert sorted(map(tuple, by_worker.values())) == sorted(demo._ORDERS)  # two workers, one order each
    order = [p for _, p in marks]
    assert order.index("hybrid steps") < order.index("hybrid detections")
    assert all(n == len(demo._PARTS) for n in returned.values())  # each returned after the last part


def test_the_demo_warm_up_steps_the_hybrid_filter_without_its_estimate():
    """The demo's warm-up replaces a throwaway hybrid filter's _estimate_step, so that one worker compiles
    its step's kernels while the other compiles its estimate's: every path of HybridFilter.step must end
    in that method (a step then returns nothing), detections and steps past a node included."""
    import numpy as np

    from pipeloc_cli.filters import run as filtering
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import filter_params, load_scenario

    hmap, scenario = read_map(bundled_map()), load_scenario(None)
    start, meas, _ = simulate_in_memory(hmap, scenario, np.random.default_rng(4), 300)
    f = filtering.start(filtering.make("hybrid", hmap, filter_params(scenario, "hybrid"), np.random.default_rng(4)),
                        "known", start)
    f._estimate_step = lambda ll: None
    assert any(m.z_node for m in meas)
    assert all(f.step(m) is None for m in meas)


@pytest.mark.parametrize("setting, seen", [(None, 1), ("0", 0)])
def test_numba_is_imported_without_intel_svml_unless_the_environment_asks(setting, seen):
    """D25: a kernel's exp, sin and cos are libm's on every install; numba reads the setting at its import."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_INTEL_SVML"}
    if setting is not None:
        env["NUMBA_DISABLE_INTEL_SVML"] = setting
    code = "import pipeloc_cli.jit, numba; print(int(numba.config.DISABLE_INTEL_SVML))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == str(seen)


def test_a_filter_runs_its_kernels_without_importing_scipy_linear_algebra(tmp_path):
    """numba's registries load with scipy.linalg unimportable (0.2 s of a command's start): a hybrid
    localize, from the first kernel on, never imports it, and scipy.linalg imports as ever afterwards."""
    code = textwrap.dedent(f"""
        import sys
        from click.testing import CliRunner
        from pipeloc_cli.cli import main
        log, est = {str(tmp_path / "run.mcap")!r}, {str(tmp_path / "est.mcap")!r}
        for args in (["simulate", "--seed", "1", "--steps", "30", "-o", log],
                     ["localize", log, "--filter", "hybrid", "-o", est]):
            r = CliRunner().invoke(main, args)
            assert r.exit_code == 0, r.output
        print("numba.np.arraymath" in sys.modules, "scipy.linalg" in sys.modules)
        import numpy as np, scipy.linalg
        print(float(scipy.linalg.solve(np.eye(2) * 2.0, np.ones(2))[0]))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["True", "False", "0.5"]


def test_no_kernel_calls_what_numba_would_compute_with_blas():
    """With scipy.linalg unimportable at its load (import_numba), numba's np.convolve and np.correlate take a
    plain loop in place of BLAS's inner product, whose sums are associated otherwise: no kernel calls them
    (numpy's own, outside kernels, are untouched)."""
    import ast

    pkg = Path(__file__).resolve().parents[1] / "pipeloc_cli"
    trees = {path: ast.parse(path.read_text()) for path in sorted(pkg.rglob("*.py"))}
    # kernels: functions decorated @jit or @jit(...), and those made one by a call jit(f) (mode.py's pose_on)
    wrapped = {n.args[0].id for t in trees.values() for n in ast.walk(t) if isinstance(n, ast.Call)
               and getattr(n.func, "id", None) == "jit" and n.args and isinstance(n.args[0], ast.Name)}
    assert "pose_on" in wrapped
    found, kernels = [], 0
    for path, tree in trees.items():
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef) or not (fn.name in wrapped or any(
                    getattr(d.func if isinstance(d, ast.Call) else d, "id", None) == "jit" for d in fn.decorator_list)):
                continue
            kernels += 1
            for node in ast.walk(fn):
                if isinstance(node, ast.Attribute) and node.attr in ("convolve", "correlate", "dot", "vdot", "linalg"):
                    found.append(f"{path.name}:{node.lineno}: {node.attr}")
                if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
                    found.append(f"{path.name}:{node.lineno}: @")
    assert kernels > 50 and not found, (kernels, found)
