"""Where a fresh install's `pipeloc demo --quick` spends its compiling: each worker's kernels, in time.

`pipeloc demo --quick` runs from an empty kernel cache (``NUMBA_CACHE_DIR``, a
temporary directory) in a child process that records every top-level
compile (numba's ``numba:compile`` events; a kernel's callees compile inside
it and count in it) of each process: the parent and the demo's workers,
which fork from it. Printed per process: the kernels in the order they
compiled, with their start and end in seconds from the demo's start; then
the kernels more than one process compiled (each compiled at once in both,
before either had written it to the cache), the kernels (callees included)
that one process compiled for more than one signature (a literal argument
or an array layout of one caller: numba compiles the kernel again), and
each process's total.

    python benchmarks/trace_demo_compile.py     # writes benchmarks/results/demo_compile.json
    python benchmarks/trace_demo_compile.py --code /tmp/old --out /tmp/old.json    # another checkout's code

``--code``: the checkout whose ``pipeloc_cli`` the demo runs (first on the child's path: an editable install
would otherwise supply this one's to a child in any directory).

A fresh install's demo is mostly compiling (benchmarks/bench_jit.py times it
whole); this says which kernels, in which worker, and what both compiled.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # benchmarks/record.py

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import os, sys, time
if os.environ.get("TRACE_CODE"):
    sys.path.insert(0, os.environ["TRACE_CODE"])
T0 = float(os.environ["TRACE_T0"])
OUT = os.environ["TRACE_DIR"]
import numba
from numba.core import event
depth = []

class Compiles(event.Listener):
    def on_start(self, ev):
        depth.append(time.time())

    def on_end(self, ev):
        t0 = depth.pop()
        fn = ev.data["dispatcher"].py_func
        with open(os.path.join(OUT, f"{os.getpid()}.txt"), "a") as f:
            # depth 0: a top-level compile, its callees' counted in it; every compile with its signature
            f.write(f"{len(depth)} {t0 - T0:.3f} {time.time() - T0:.3f} {fn.__module__}.{fn.__qualname__} "
                    f"{ev.data.get('args')}\n")

event.register("numba:compile", Compiles())
from pipeloc_cli.cli import main
sys.argv = ["pipeloc", "demo", "--quick"]
main()
"""


def trace(work: Path, code: str = "") -> dict:
    cache, events = work / "cache", work / "events"
    cache.mkdir()
    events.mkdir()
    t0 = time.time()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), TRACE_T0=repr(t0), TRACE_DIR=str(events), TRACE_CODE=code)
    r = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=work, capture_output=True, text=True)
    wall = time.time() - t0
    if r.returncode != 0:
        raise SystemExit(r.stderr[-3000:])
    procs, multi = {}, {}
    for f in sorted(events.glob("*.txt")):
        rows, sigs = [], {}
        for line in f.read_text().splitlines():
            d, a, b, qual, sig = line.split(" ", 4)
            sigs.setdefault(qual, set()).add(sig)
            if d == "0":
                rows.append({"kernel": qual.rsplit(".", 1)[-1], "start_s": float(a), "end_s": float(b)})
        procs[f.stem] = sorted(rows, key=lambda r: r["start_s"])
        several = {q: len(s) for q, s in sigs.items() if len(s) > 1 and q.startswith("pipeloc_cli.")}  # not numba's own
        if several:
            multi[f.stem] = several
    return {"wall_s": wall, "processes": procs, "several_signatures": multi}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--code", default=str(ROOT), help="the checkout whose code runs (default: this one)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "demo_compile.json"))
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        res = trace(Path(tmp), str(Path(a.code).resolve()))
    by_kernel: dict[str, list[str]] = {}
    for i, (pid, rows) in enumerate(sorted(res["processes"].items(), key=lambda kv: kv[1][0]["start_s"])):
        total = sum(r["end_s"] - r["start_s"] for r in rows)
        print(f"process {i + 1} ({pid}): {len(rows)} kernels, {total:.1f} s of compiling")
        for r in rows:
            print(f"  {r['start_s']:6.2f} - {r['end_s']:6.2f} s  {r['kernel']}")
            by_kernel.setdefault(r["kernel"], []).append(pid)
    twice = {k: len(v) for k, v in by_kernel.items() if len(v) > 1}
    print("compiled by more than one process: " + (", ".join(sorted(twice)) if twice else "none"))
    several = sorted({q for m in res["several_signatures"].values() for q in m})
    print("compiled for more than one signature in a process: " + (", ".join(several) if several else "none"))
    print(f"pipeloc demo --quick from an empty cache: {res['wall_s']:.1f} s")
    doc = {"command": "python benchmarks/trace_demo_compile.py", "code": record.commit_of(Path(a.code), "HEAD"),
           "machine": record.machine(),
           "at": time.strftime("%Y-%m-%d"), **res, "compiled_more_than_once": twice}
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
