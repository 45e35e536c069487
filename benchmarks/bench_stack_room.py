"""Compiling with room on the frame stack: what CPython's frame-stack chunks cost a deep copy, by stack depth.

CPython (3.11 on) keeps Python frames on a stack of 16 KiB chunks and frees a chunk as soon as the first
frame in it returns. numba's inliner copies IR with ``copy.deepcopy``, whose recursion goes down and up a few
frames for every variable of a function; when a chunk's edge falls among those frames, every variable costs
an ``mmap`` and a ``munmap``. Where the edge falls depends only on how deep the stack already is.

This copies an IR-like structure (a scope holding ``--vars`` variables, each pointing back at it, as numba's
``ir.Scope`` and ``ir.Var`` do) from each stack depth of ``--depths``, plainly and from
:func:`pipeloc_cli.jit._in_room`, and reports each depth's CPU time (user and system) per copy, and the
spread over depths: the plain copy's slowest depth against its fastest, and the room's.

    python benchmarks/bench_stack_room.py                 # writes benchmarks/results/stack_room.json
    python benchmarks/bench_stack_room.py --depths 200 --vars 2000 --copies 5
"""

from __future__ import annotations

import argparse
import copy
import resource
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli.jit import _in_room  # noqa: E402


class Scope:
    def __init__(self):
        self.localvars = {}


class Var:
    def __init__(self, scope, name):
        self.scope, self.name = scope, name

    def __deepcopy__(self, memo):  # as numba's ir.Var: the scope through the memo, a new variable
        return Var(copy.deepcopy(self.scope, memo), self.name)


def structure(n: int) -> list:
    scope = Scope()
    for i in range(n):
        scope.localvars[f"v{i}"] = Var(scope, f"v{i}")
    return [Var(scope, "a"), Var(scope, "b")]  # a block's statements, each reaching the whole scope


def cpu() -> tuple[float, float]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime


def copies(block, k: int) -> None:
    for _ in range(k):
        copy.deepcopy(block)


def at_depth(d: int, fn, *args):
    """fn(*args) called from ``d`` frames deeper than here."""
    if d:
        return at_depth(d - 1, fn, *args)
    return fn(*args)


def timed(d: int, block, k: int, room: bool) -> tuple[float, float]:
    u0, s0 = cpu()
    if room:
        at_depth(d, _in_room, lambda kk: copies(block, kk), k)
    else:
        at_depth(d, copies, block, k)
    u1, s1 = cpu()
    return (u1 - u0) / k, (s1 - s0) / k


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--depths", type=int, default=200, help="stack depths 0 .. DEPTHS-1: a frame here is about 120 bytes, a chunk 16 KiB")
    ap.add_argument("--vars", type=int, default=2000)
    ap.add_argument("--copies", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "stack_room.json"))
    a = ap.parse_args(argv)
    block = structure(a.vars)
    copies(block, 2)  # warm
    rows = []
    for d in range(a.depths):
        pu, ps = timed(d, block, a.copies, room=False)
        ru, rs = timed(d, block, a.copies, room=True)
        rows.append({"depth": d, "plain_user_ms": pu * 1e3, "plain_sys_ms": ps * 1e3,
                     "room_user_ms": ru * 1e3, "room_sys_ms": rs * 1e3})
        print(f"depth {d:3d}  plain {1e3 * (pu + ps):7.2f} ms (sys {1e3 * ps:6.2f})"
              f"  room {1e3 * (ru + rs):7.2f} ms (sys {1e3 * rs:6.2f})", flush=True)

    def spread(kind):
        t = [r[f"{kind}_user_ms"] + r[f"{kind}_sys_ms"] for r in rows]
        return {"fastest_ms": min(t), "slowest_ms": max(t), "median_ms": sorted(t)[len(t) // 2],
                "slowest_depth": rows[t.index(max(t))]["depth"]}

    summary = {"plain": spread("plain"), "room": spread("room")}
    doc = {
        "command": "python benchmarks/bench_stack_room.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": record.machine(),
        "vars": a.vars, "copies": a.copies, "per_copy_cpu": summary, "depths": rows,
    }
    for kind, s in summary.items():
        print(f"{kind}: fastest {s['fastest_ms']:.2f} ms, median {s['median_ms']:.2f} ms, "
              f"slowest {s['slowest_ms']:.2f} ms (depth {s['slowest_depth']}) a copy")
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
