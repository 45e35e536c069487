"""Start-up: the wall time of short commands, where the process's start, not the work, is most of it.

A shell pipeline runs ``pipeloc`` several times on small logs, so each
command's start (Python, the imports, numba's compiler and the compiled
kernels loaded from their cache) counts as much as its work. Each command
below runs ``--repeat`` times in a fresh process, alternating; the median
and the best wall time are reported, with ``python -c pass`` as the floor:

- ``help``: ``pipeloc --help``;
- ``score``: ``pipeloc score`` of a localized 1000-step log;
- ``localize``: ``pipeloc localize --filter hybrid`` of a 1000-step log (the
  filter's own work is about 0.05 s of it).

``--tree DIR`` runs the commands of another checkout (its ``pipeloc_cli``
first on the path, the installed editable finder set aside), for a before
and after in one run: ``--tree`` a ``git worktree`` of the older commit.

    python benchmarks/bench_startup.py                       # benchmarks/results/startup.json
    python benchmarks/bench_startup.py --tree /tmp/old --out /tmp/startup-old.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # benchmarks/record.py

ROOT = Path(__file__).resolve().parents[1]

LAUNCH = """import sys
tree = sys.argv.pop(1)
if tree:
    sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
    sys.path.insert(0, tree)
from pipeloc_cli.cli import main
sys.argv[0] = "pipeloc"
sys.exit(main())
"""


def run(cmd: list[str]) -> float:
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stderr[-2000:]}")
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--tree", default="", help="a checkout whose pipeloc_cli to run (default: the installed one)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "startup.json"))
    a = ap.parse_args(argv)
    tree = str(Path(a.tree).resolve()) if a.tree else ""
    with tempfile.TemporaryDirectory() as tmp:
        launch = Path(tmp) / "launch.py"
        launch.write_text(LAUNCH)
        pipeloc = [sys.executable, str(launch), tree]
        log, est = str(Path(tmp) / "run.mcap"), str(Path(tmp) / "est.mcap")
        run([*pipeloc, "simulate", "--seed", "1", "--steps", "1000", "-o", log])
        run([*pipeloc, "localize", log, "--filter", "hybrid", "-o", est])  # compiles, or loads, the kernels
        cases = {
            "python": [sys.executable, "-c", "pass"],
            "help": [*pipeloc, "--help"],
            "score": [*pipeloc, "score", est],
            "localize": [*pipeloc, "localize", log, "--filter", "hybrid", "-o", str(Path(tmp) / "o.mcap"), "--force"],
        }
        times: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(a.repeat):
            for k, cmd in cases.items():
                times[k].append(run(cmd))
    res = {k: {"median_s": statistics.median(v), "best_s": min(v), "runs": v} for k, v in times.items()}
    for k, v in res.items():
        print(f"{k:9s} median {v['median_s']:.3f} s  best {v['best_s']:.3f} s")
    doc = {"command": "python benchmarks/bench_startup.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "tree": tree or "installed",
           "machine": record.machine(PYTHONDONTWRITEBYTECODE=os.environ.get("PYTHONDONTWRITEBYTECODE", "")),
           "repeat": a.repeat, "wall": res}
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
