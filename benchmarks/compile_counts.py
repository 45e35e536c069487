"""A filter's first compile in instructions executed, for checkouts side by side: a count no spell of the machine moves.

Compile times on this machine swing by 10-20 % from one run to the next (the same code, minutes apart), so a
change that saves half a second of a twelve-second compile needs many alternating pairs to show in seconds. The
number of instructions the process executes does not swing: valgrind's cachegrind counts them (``--cache-sim=no``:
the count alone, about 20 times slower than the process runs natively), with Python's string hashing fixed
(``PYTHONHASHSEED=0``) and an empty kernel cache. Each run is the child of ``bench_first_step.py`` (L-Town,
the known start, the filter's first ``step``: all its kernels compiled), once with the step and once without it;
the difference is the step's, nearly all of it compiling. Two runs go at once, one a core: the counts do not
depend on what else the machine runs.

    git worktree add /tmp/old e100d67
    python benchmarks/compile_counts.py --code /tmp/old . --filter hybrid continuous

Runs of the same code counted within 0.05-0.2 % of each other (three pairs measured, docs/benchmarks.md), so
a change of a percent or more is a change in the work. It counts work, not time: a saving in LLVM's machine
code and one in numba's Python weigh alike here, and an instruction's cost in cycles varies.

Writes ``benchmarks/results/compile_counts.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent

_CHECK_AND_STEP = """
if not pipeloc_cli.__file__.startswith(sys.argv[1]):
    raise SystemExit(f"pipeloc_cli imported from {pipeloc_cli.__file__}")
if sys.argv[3] == "step":
    f.step(meas[0])
"""


def count(child: str, code: str, name: str, step: bool) -> int:
    """Instructions executed by the child, with or without the filter's first step."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cachegrind.out")
        env = {**os.environ, "NUMBA_CACHE_DIR": os.path.join(tmp, "cache"), "PYTHONHASHSEED": "0"}
        r = subprocess.run(["valgrind", "--tool=cachegrind", "--cache-sim=no", f"--cachegrind-out-file={out}",
                            sys.executable, "-c", child, code, name, "step" if step else "none"],
                           capture_output=True, text=True, cwd=tmp, env=env)
        if r.returncode != 0:
            raise SystemExit(f"{code} {name}: {r.stderr[-2000:]}")
        m = re.search(r"^summary:\s*(\d+)", Path(out).read_text(), re.M)
        if m is None:
            raise SystemExit(f"{code} {name}: no summary in cachegrind's output")
        return int(m.group(1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--code", nargs="+", default=[str(HERE.parent)], help="checkouts whose pipeloc_cli is counted")
    ap.add_argument("--filter", nargs="+", default=["hybrid", "continuous"])
    ap.add_argument("--out", default=str(HERE / "results" / "compile_counts.json"))
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        raise SystemExit("compile_counts.py needs valgrind (apt-get install valgrind)")
    sys.path.insert(0, str(HERE))
    import record
    from bench_first_step import FILTER_ON_LTOWN

    child = FILTER_ON_LTOWN + _CHECK_AND_STEP

    codes = [str(Path(c).resolve()) for c in a.code]
    jobs = [(c, None, False) for c in codes] + [(c, n, True) for c in codes for n in a.filter]
    with ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        got = list(pool.map(lambda j: count(child, j[0], j[1] or a.filter[0], j[2]), jobs))
    counts = dict(zip([(c, n or "none") for c, n, _ in jobs], got))
    results = {}
    for c in codes:
        base = counts[(c, "none")]
        results[c] = {"without the step": base, **{n: counts[(c, n)] - base for n in a.filter}}
    print(f"{'checkout':40s} " + " ".join(f"{n:>14s}" for n in a.filter) + "   (the first step, G instructions)")
    for c in codes:
        row = " ".join(f"{results[c][n] / 1e9:14.3f}" for n in a.filter)
        print(f"{c[-40:]:40s} {row}")
    if len(codes) > 1:
        ref = codes[0]
        for c in codes[1:]:
            print(f"{c[-40:]:40s} " + " ".join(f"{100 * (results[c][n] / results[ref][n] - 1):+13.2f}%"
                                                for n in a.filter) + f"   against {ref}")
    record.write(a.out, {"command": "python benchmarks/compile_counts.py " + " ".join(sys.argv[1:] if argv is None
                                                                                   else argv),
                         "machine": record.machine(), "instructions": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
