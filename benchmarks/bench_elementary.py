"""The continuous step's sin, cos and exp (pipeloc_cli/elementary.py, D26) against libm's, in compiled loops.

Two parts, each the best of ``--repeat`` timings of 100 calls, in ns a value or a particle:

- ``functions``: a loop of ``elementary.sincos`` against one of ``math.sin`` and ``math.cos`` over headings
  uniform in [-pi, pi], and ``elementary.exp_shifted`` against a loop of ``math.exp`` over eq. 16's log-weights
  (``-d2 / sigma^2``, d2 exponential with mean 30 m^2, sigma 5 m); numba compiles all four alike (no
  ``fastmath``), so the difference is the functions' own;
- ``kernels``: the continuous step's move (``continuousstep._move``, eq. 13-14) and weights
  (``continuousstep._eq16``) as the code given by ``--code`` has them: run it once with this checkout and
  once with a worktree of an earlier commit for the two side by side.

    python benchmarks/bench_elementary.py
    git worktree add /tmp/old 74c956f && python benchmarks/bench_elementary.py --code /tmp/old --out /tmp/old.json

Writes ``benchmarks/results/elementary.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def best_ns(fn, args, n, repeat):
    """The least time of 100 calls of ``fn(*args)`` over ``repeat`` tries, in ns per value."""
    fn(1, *args)
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn(100, *args)
        best = min(best, time.perf_counter() - t)
    return best / 100 / n * 1e9


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--code", default=str(HERE.parent), help="the checkout whose pipeloc_cli is timed")
    ap.add_argument("--particles", nargs="+", type=int, default=[400, 1000, 10000])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--out", default=str(HERE / "results" / "elementary.json"))
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(a.code).resolve()))
    sys.path.insert(1, str(HERE))
    import numba
    import record

    import pipeloc_cli
    from pipeloc_cli.filters import continuousstep as CS

    if Path(pipeloc_cli.__file__).resolve().parents[1] != Path(a.code).resolve():
        ap.error(f"--code: pipeloc_cli was imported from {pipeloc_cli.__file__}, not {a.code}")

    def kernel(k):
        return k.compiled() if hasattr(k, "compiled") else k

    move, eq16 = kernel(CS._move), kernel(CS._eq16)

    @numba.njit
    def moves(k, u, omega, xy, theta, out):
        for _ in range(k):
            move(u, 0.3, 5.0, 1.0, 0.0, 0.0, omega, 0.01, xy, theta, out)

    @numba.njit
    def weighs(k, d2, logw, w):
        for _ in range(k):
            eq16(d2, 5.0, logw, w)

    @numba.njit
    def libm_sincos(k, x, s, c):
        for _ in range(k):
            for i in range(len(x)):
                s[i], c[i] = math.sin(x[i]), math.cos(x[i])

    @numba.njit
    def libm_exp(k, x, out):
        for _ in range(k):
            for i in range(len(x)):
                out[i] = math.exp(x[i])

    try:
        from pipeloc_cli import elementary
    except ImportError:  # an earlier commit's code
        elementary = None
    # an editable install's finder supplies a module the code given lacks from the installed checkout
    if elementary is not None and Path(elementary.__file__).resolve().parents[1] != Path(a.code).resolve():
        elementary = None
    if elementary is not None:
        sincos, exp_shifted = kernel(elementary.sincos), kernel(elementary.exp_shifted)

        @numba.njit
        def own_sincos(k, x, s, c):
            for _ in range(k):
                for i in range(len(x)):
                    s[i], c[i] = sincos(x[i])

        @numba.njit
        def own_exp(k, x, out):
            for _ in range(k):
                exp_shifted(x, 0.0, out)

    rng = np.random.default_rng(0)
    rows = []
    for n in a.particles:
        theta = rng.uniform(-math.pi, math.pi, n)
        logw = -rng.exponential(30.0, n) / 25.0
        u, omega, xy = rng.standard_normal(n), rng.standard_normal(n), rng.uniform(0.0, 1000.0, (n, 2))
        row = {"particles": n,
               "move_ns": best_ns(moves, (u, omega, xy, theta, np.empty(n)), n, a.repeat),
               "eq16_ns": best_ns(weighs, (-logw * 25.0, np.empty(n), np.empty(n)), n, a.repeat),
               "libm_sincos_ns": best_ns(libm_sincos, (theta, np.empty(n), np.empty(n)), n, a.repeat),
               "libm_exp_ns": best_ns(libm_exp, (logw, np.empty(n)), n, a.repeat)}
        if elementary is not None:
            row["sincos_ns"] = best_ns(own_sincos, (theta, np.empty(n), np.empty(n)), n, a.repeat)
            row["exp_shifted_ns"] = best_ns(own_exp, (logw, np.empty(n)), n, a.repeat)
        rows.append(row)
        print(f"M={n:6d}  " + "  ".join(f"{k[:-3]} {v:.2f} ns" for k, v in row.items() if k.endswith("_ns")),
              flush=True)
    doc = {"command": "python benchmarks/bench_elementary.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "machine": record.machine(), "code": str(Path(a.code).resolve()), "repeat": a.repeat, "results": rows}
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
