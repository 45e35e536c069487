"""Log I/O against another commit: `bench_log_io.py`'s parts in alternating pairs of processes.

The machine's speed swings by up to two times from one spell to the next,
so a change of a microsecond a step shows only beside the code before it,
in the same minutes. This checks out ``--before`` (a commit) in a temporary
worktree, writes one log with this code's ``pipeloc simulate``, then runs
``--pairs`` pairs of processes, one of each code, their order swapped every
pair. Each process imports its own code's ``pipeloc_cli`` and times the
parts asked for (``bench_log_io.py``'s functions: ``write``, ``stub``,
``replay``, ``read``, ``localize``, ``filter``), the best of ``--repeat``
runs of each, after one untimed run that loads the compiled kernels. The
report gives each part's best per step for both codes and the median of the
pairs' differences (now - before), with how many pairs were faster; with
``localize`` and ``filter`` both, also ``log_io``, their difference in each
process (what the log costs on top of the filter).

    python benchmarks/bench_log_io_pairs.py --before c2017ef
    python benchmarks/bench_log_io_pairs.py --before HEAD~3 --pairs 6 --parts write,stub,replay

Writes benchmarks/results/log_io_pairs.json unless ``--out`` says otherwise.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PARTS = ("write", "stub", "replay", "read", "localize", "filter")


def child(tree: str, log: str, parts: list, repeat: int) -> dict:
    """This process's parts with ``tree``'s pipeloc_cli, best of ``repeat``, µs a step."""
    sys.path.insert(0, str(HERE))
    sys.path.insert(0, tree)
    import pipeloc_cli

    if not Path(pipeloc_cli.__file__).resolve().is_relative_to(Path(tree).resolve()):
        raise SystemExit(f"imported {pipeloc_cli.__file__}, not the code of {tree}")
    import bench_log_io as b

    path = Path(log)
    est = {"is_node": False, "index": 17, "x": 41.28307619738262, "d": 1, "gx": 1834.6125387113463,
           "gy": -2170.840392745711, "theta": 1.2011287347839216, "spread": 3.4851208541398797,
           "confidence": 0.97, "log_likelihood": -0.05129329438755058}
    b.time_stub(path)  # loads the compiled kernels, untimed
    recorded = b.recorded_estimates(path) if "replay" in parts else None
    run = {
        "write": lambda: b.time_write(path, est)[0], "stub": lambda: b.time_stub(path),
        "replay": lambda: b.time_replay(path, recorded), "read": lambda: b.time_read(path),
        "localize": lambda: b.time_localize(path)[0], "filter": lambda: b.time_filter(path),
    }
    with open(path, "rb") as f:
        steps = int(b.open_log(f, str(path)).metadata["steps"])
    best: dict = {}
    for _ in range(repeat):
        for p in parts:
            best[p] = min(best.get(p, float("inf")), run[p]())
    out = {p: v / steps * 1e6 for p, v in best.items()}
    if "localize" in out and "filter" in out:  # bench_log_io.py's log_io: the log on top of the filter
        out["log_io"] = out["localize"] - out["filter"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", help="the commit to compare with (required unless --child)")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--parts", default="write,stub,replay,read")
    ap.add_argument("--out", default=str(HERE / "results" / "log_io_pairs.json"))
    ap.add_argument("--child", nargs=2, metavar=("TREE", "LOG"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    parts = [p for p in a.parts.split(",") if p]
    if not parts or any(p not in PARTS for p in parts):
        ap.error(f"--parts: a comma-separated list of {', '.join(PARTS)}")
    if a.pairs < 1 or a.repeat < 1 or a.steps < 1:
        ap.error("--pairs, --repeat and --steps must be at least 1")
    if a.child:
        print(json.dumps(child(a.child[0], a.child[1], parts, a.repeat)))
        return
    if not a.before:
        ap.error("--before COMMIT is required")
    sys.path.insert(0, str(HERE))
    import bench_log_io
    import record

    before_sha = record.commit_of(ROOT, a.before)
    if before_sha is None:
        ap.error(f"--before: {a.before!r} is not a commit of this repository")
    with tempfile.TemporaryDirectory() as tmp, record.worktree(ROOT, before_sha, tmp) as tree:
        log = Path(tmp) / "run.mcap"
        bench_log_io.simulate_log(log, a.steps)
        codes = {"before": str(tree), "now": str(ROOT)}
        runs: dict = {"before": [], "now": []}
        for i in range(a.pairs):
            for name in (("before", "now") if i % 2 == 0 else ("now", "before")):
                r = subprocess.run([sys.executable, __file__, "--child", codes[name], str(log), "--parts",
                                    ",".join(parts), "--repeat", str(a.repeat)], capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(r.stderr)
                runs[name].append(json.loads(r.stdout.strip().splitlines()[-1]))
            print(f"pair {i + 1}: " + "  ".join(
                f"{p} {runs['before'][-1][p]:.2f} -> {runs['now'][-1][p]:.2f}" for p in runs["now"][-1]), flush=True)
    summary = {}
    for p in parts + (["log_io"] if "log_io" in runs["now"][0] else []):
        diffs = [n[p] - b[p] for b, n in zip(runs["before"], runs["now"])]
        summary[p] = {"before_us": statistics.median(r[p] for r in runs["before"]),
                      "now_us": statistics.median(r[p] for r in runs["now"]),
                      "pairs_median_difference_us": statistics.median(diffs),
                      "pairs_faster": sum(d < 0 for d in diffs), "pairs": len(diffs)}
        s = summary[p]
        print(f"{p:9s} before {s['before_us']:7.2f}  now {s['now_us']:7.2f}  pairs' median difference "
              f"{s['pairs_median_difference_us']:+.2f} us  ({s['pairs_faster']} of {s['pairs']} faster)")
    doc = {"command": "python benchmarks/bench_log_io_pairs.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "machine": record.machine(), "before": before_sha, "steps": a.steps, "repeat": a.repeat,
           "parts": parts, "runs": runs, "summary": summary}
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
