"""Where a filter's first compile goes, by the compiler's stage: numba's typing, its lowering to LLVM IR, LLVM's
optimisation and machine code, numba's inliner, the cache's writes.

Each run is a fresh process with an empty ``NUMBA_CACHE_DIR`` that imports ``pipeloc_cli`` from ``--code``,
builds the filter on L-Town from the known start and times its first ``step`` (every kernel of the step
compiled), with a timer on each stage's own functions in numba and llvmlite. A stage's time is exclusive: a
compile nested in another's typing (a callee's) counts in the callee's stages, not the caller's typing. Each
timer costs a microsecond or two a call, so the stages add up to a little more than the step takes without
them. ``trace_demo_compile.py`` says which kernels the demo compiles; this says what compiling them costs.

    python benchmarks/compile_stages.py                      # both filters, three runs each
    python benchmarks/compile_stages.py --filter hybrid --runs 5

Writes ``benchmarks/results/compile_stages.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

_TIMERS = r"""
import collections, json, sys, time
sys.path.insert(0, sys.argv[1])
from pipeloc_cli.jit import import_numba
import_numba()
from numba.core import caching, codegen, dispatcher, inline_closurecall, lowering, typeinfer, untyped_passes
from numba.core.types import functions
from llvmlite.binding import newpassmanagers

own = collections.Counter()
calls = collections.Counter()
stack = []


def timed(cls, name, stage):
    orig = getattr(cls, name)

    def wrapper(*a, **k):
        t0 = time.perf_counter()
        stack.append(0.0)
        try:
            return orig(*a, **k)
        finally:
            inner = stack.pop()
            el = time.perf_counter() - t0
            own[stage] += el - inner
            calls[stage] += 1
            if stack:
                stack[-1] += el

    setattr(cls, name, wrapper)


# numba's typing: the inference's own loop and every call's resolution against its templates
timed(typeinfer.TypeInferer, "propagate", "typing")
timed(functions.BaseFunction, "get_call_type", "typing")
timed(functions.BoundFunction, "get_call_type", "typing")
timed(lowering.Lower, "lower", "lowering to LLVM IR")
timed(untyped_passes.TranslateByteCode, "run_pass", "bytecode to numba's IR")
timed(untyped_passes.ReconstructSSA, "run_pass", "numba's IR to SSA form")
timed(inline_closurecall.InlineWorker, "inline_ir", "inliner: the callee's IR copied in")
timed(inline_closurecall.InlineWorker, "run_untyped_passes", "inliner: the callee's untyped passes")
timed(newpassmanagers.FunctionPassManager, "run", "LLVM: function passes")
timed(newpassmanagers.ModulePassManager, "run", "LLVM: module passes")
timed(codegen.JITCodeLibrary, "_finalize_specific", "LLVM: machine code")
timed(codegen.CPUCodeLibrary, "add_ir_module", "LLVM IR: llvmlite's text, parsed by LLVM")
timed(caching.Cache, "save_overload", "cache writes")
timed(dispatcher.Dispatcher, "compile", "the rest (numba's other passes, bookkeeping)")

"""

_STEP = """
c0, t0 = time.process_time(), time.perf_counter()
f.step(meas[0])
print(json.dumps({"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0, "stages": dict(own),
                  "calls": dict(calls), "package": pipeloc_cli.__file__}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--code", default=str(HERE.parent), help="the checkout whose pipeloc_cli is compiled")
    ap.add_argument("--filter", nargs="+", default=["hybrid", "continuous"])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results" / "compile_stages.json"))
    a = ap.parse_args(argv)
    if a.runs < 1:
        ap.error("--runs must be at least 1")
    sys.path.insert(0, str(HERE))
    import record
    from bench_first_step import FILTER_ON_LTOWN

    child = _TIMERS + FILTER_ON_LTOWN + _STEP  # the timers in place before any kernel compiles
    code = str(Path(a.code).resolve())
    runs: dict = {name: [] for name in a.filter}
    for _ in range(a.runs):
        for name in a.filter:
            with tempfile.TemporaryDirectory() as cache:
                r = subprocess.run([sys.executable, "-c", child, code, name], capture_output=True, text=True,
                                   cwd=cache, env={**os.environ, "NUMBA_CACHE_DIR": cache})
            if r.returncode != 0:
                raise SystemExit(f"{name}: {r.stderr}")
            got = json.loads(r.stdout.strip().splitlines()[-1])
            if not got.pop("package").startswith(code):
                raise SystemExit(f"pipeloc_cli was not imported from {code}")
            runs[name].append(got)
            print(f"{name}: {got['wall_s']:.2f} s", flush=True)
    summary = {}
    for name, rs in runs.items():
        stages = sorted({s for r in rs for s in r["stages"]})
        med = {s: statistics.median(r["stages"].get(s, 0.0) for r in rs) for s in stages}
        wall = statistics.median(r["wall_s"] for r in rs)
        summary[name] = {"wall_s": wall, "cpu_s": statistics.median(r["cpu_s"] for r in rs), "stages_s": med}
        print(f"\n{name}: the first step {wall:.2f} s (median of {len(rs)}), by stage:")
        for s, v in sorted(med.items(), key=lambda kv: -kv[1]):
            print(f"  {v:6.2f} s  {100 * v / wall:5.1f} %  {s}")
    record.write(a.out, {"command": "python benchmarks/compile_stages.py " + " ".join(sys.argv[1:] if argv is None
                                                                                    else argv),
                         "machine": record.machine(), "runs": runs, "summary": summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
