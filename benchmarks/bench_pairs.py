"""A pipeloc command of this code against another checkout's, in alternating pairs of fresh processes.

This machine's speed swings by up to two or three times from one spell to the
next, and a change worth a few tenths of a second (a command's start, the
demo's compiling) is lost in that unless each run of the new code has a run
of the old beside it. Each pair runs the command once with each code, in
fresh processes, the order swapped from one pair to the next (the first of
a pair would otherwise always meet the spell first); each run has a working
directory of its own (outputs named relative to it do not collide), and with
``--fresh-cache`` an empty kernel cache (``NUMBA_CACHE_DIR``): a fresh
install's run. Reported per code: the wall and CPU time (user and system, of
the command and every process it waited for) of its runs; per pair: this
code's time less the other's, with the number of pairs where it is slower and
the two-sided sign test's p-value (how often a coin would look as lopsided).

    git worktree add /tmp/old <commit>
    python benchmarks/bench_pairs.py --tree /tmp/old --pairs 10 --fresh-cache -- demo --quick
    python benchmarks/bench_pairs.py --tree /tmp/old --pairs 20 -- localize run.mcap --filter hybrid -o est.mcap --force

Arguments after ``--`` are pipeloc's; one that names an existing file or
folder is passed as an absolute path. Writes ``benchmarks/results/pairs.json``
(``--out``).
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

import record  # noqa: E402  (benchmarks/record.py)

from bench_startup import LAUNCH  # noqa: E402  pipeloc from a checkout of its own: one launcher for both


def run(cmd: list[str], cwd: str, env: dict) -> tuple[float, float]:
    """(wall, CPU) seconds of one run; CPU is the user and system time of it and the processes it waited for."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stderr[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def sign_test(slower: int, n: int) -> float:
    """Two-sided p-value of ``slower`` of ``n`` pairs under a fair coin."""
    k = min(slower, n - slower)
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n) if n else 1.0


def summary(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", required=True, help="the other checkout (a git worktree of the older commit)")
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--fresh-cache", action="store_true", help="every run with an empty kernel cache")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "pairs.json"))
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- then pipeloc's arguments")
    a = ap.parse_args(argv)
    args = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not args:
        ap.error("no pipeloc command given (after --)")
    args = [str(Path(x).resolve()) if not x.startswith("-") and Path(x).exists() else x for x in args]
    codes = {"this": "", "other": str(Path(a.tree).resolve())}
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in codes}
    with tempfile.TemporaryDirectory() as tmp:
        launch = Path(tmp) / "launch.py"
        launch.write_text(LAUNCH)
        for k in codes:
            (Path(tmp) / k).mkdir()
        for i in range(a.pairs):
            order = list(codes) if i % 2 == 0 else list(codes)[::-1]
            for k in order:
                env = dict(os.environ)
                with tempfile.TemporaryDirectory() as cache:
                    if a.fresh_cache:
                        env["NUMBA_CACHE_DIR"] = cache
                    runs[k].append(run([sys.executable, str(launch), codes[k], *args], str(Path(tmp) / k), env))
            d = [runs["this"][-1][j] - runs["other"][-1][j] for j in (0, 1)]
            print(f"pair {i + 1}: this {runs['this'][-1][0]:.2f} s, other {runs['other'][-1][0]:.2f} s wall; "
                  f"this - other {d[0]:+.2f} s wall, {d[1]:+.2f} s CPU", flush=True)
    res = {}
    for j, what in ((0, "wall"), (1, "cpu")):
        diffs = [t[j] - o[j] for t, o in zip(runs["this"], runs["other"])]
        slower = sum(x > 0 for x in diffs)
        res[what] = {"this": summary([r[j] for r in runs["this"]]), "other": summary([r[j] for r in runs["other"]]),
                     "this_less_other": {**summary(diffs), "slower_pairs": slower, "pairs": len(diffs),
                                         "sign_test_p": sign_test(slower, len(diffs))}}
        p = res[what]
        print(f"{what:4s}: this median {p['this']['median']:.2f} s ({p['this']['min']:.2f}-{p['this']['max']:.2f}), "
              f"other median {p['other']['median']:.2f} s ({p['other']['min']:.2f}-{p['other']['max']:.2f}); "
              f"this - other median {p['this_less_other']['median']:+.2f} s "
              f"({p['this_less_other']['min']:+.2f} to {p['this_less_other']['max']:+.2f}), "
              f"slower in {slower} of {len(diffs)} pairs (sign test p = {p['this_less_other']['sign_test_p']:.2f})")
    doc = {"command": "python benchmarks/bench_pairs.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "pipeloc": args, "other_tree": codes["other"], "fresh_cache": a.fresh_cache,
           "machine": record.machine(),
           "at": time.strftime("%Y-%m-%d"), "runs": runs, **res}
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
