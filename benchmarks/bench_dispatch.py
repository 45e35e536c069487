"""What a call of a compiled kernel costs before it runs: numba's dispatcher, by its number of arguments.

numba's dispatcher types every argument of every call and unboxes it (an array gets a reference-counted
wrapper of its own), so a kernel's call costs more the more arrays it takes, whatever it then does. This times
kernels that return at once, with ``--arrays`` array arguments (small float arrays) and ``--scalars`` floats,
against a plain Python function of the same arguments, and the continuous filter's step kernel's own
arguments as the filter passes them (``CS._step_estimate``'s, on L-Town at 1000 particles) to a kernel of the
same signature that returns at once. Best of ``--repeat`` timings of ``--calls`` calls each, microseconds a
call.

    python benchmarks/bench_dispatch.py
    python benchmarks/bench_dispatch.py --arrays 0 8 16 32 --scalars 8 16

Writes ``benchmarks/results/dispatch.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli.jit import import_numba  # noqa: E402


def returns_at_once(n_args: int):
    """A Python function of ``n_args`` arguments that returns at once (compiled, a kernel of that signature)."""
    names = ", ".join(f"a{i}" for i in range(n_args)) or ""
    ns: dict = {}
    exec(f"def f({names}):\n    return 0\n", ns)  # noqa: S102 - a function of n arguments, made here
    return ns["f"]


def per_call(fn, args, calls: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(calls):
            fn(*args)
        best = min(best, (time.perf_counter() - t) / calls)
    return 1e6 * best


def step_arguments():
    """The arguments the continuous filter passes to its step kernel at 1000 particles on L-Town."""
    from pipeloc_cli.filters import continuousstep as CS
    from pipeloc_cli.filters import run as filtering
    from pipeloc_cli.flows.simulate import simulate_in_memory
    from pipeloc_cli.network.bundled import bundled_map
    from pipeloc_cli.network.mapfile import read_map
    from pipeloc_cli.scenario import filter_params, load_scenario

    hmap, sc = read_map(bundled_map()), load_scenario(None, ())
    start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(1), 5)
    params = dataclasses.replace(filter_params(sc, "continuous"), particles=1000)
    f = filtering.start(filtering.make("continuous", hmap, params, np.random.default_rng(0)), "known", start)
    f.step(meas[0])  # compiles the step
    from pipeloc_cli.filters import continuous as C

    owner = C if hasattr(C, "_step_estimate") else CS  # where the filter finds it (a checkout before 846d98b: C)
    seen = []
    kernel = owner._step_estimate
    owner._step_estimate = lambda *a: seen.append(a) or kernel(*a)
    try:
        f.step(meas[1])
    finally:
        owner._step_estimate = kernel
    return seen[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arrays", nargs="+", type=int, default=[0, 4, 8, 16, 32])
    ap.add_argument("--scalars", nargs="+", type=int, default=[0, 8, 16])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "dispatch.json"))
    a = ap.parse_args(argv)
    numba = import_numba()
    rows = []
    for n_arr in a.arrays:
        for n_sc in a.scalars:
            args = tuple(np.zeros(3) for _ in range(n_arr)) + tuple(float(i) for i in range(n_sc))
            py = returns_at_once(len(args))
            k = numba.njit(py)
            k(*args)
            rows.append({"arrays": n_arr, "scalars": n_sc, "kernel_us": per_call(k, args, a.calls, a.repeat),
                         "python_us": per_call(py, args, a.calls, a.repeat)})
            print(f"{n_arr:3d} arrays {n_sc:3d} floats: kernel {rows[-1]['kernel_us']:.2f} us a call, "
                  f"a Python function {rows[-1]['python_us']:.2f} us")
    args = step_arguments()
    k = numba.njit(returns_at_once(len(args)))
    k(*args)
    step = {"arguments": len(args), "arrays": sum(isinstance(x, np.ndarray) for x in args),
            "kernel_us": per_call(k, args, a.calls, a.repeat)}
    print(f"the continuous step kernel's {step['arguments']} arguments ({step['arrays']} arrays): "
          f"{step['kernel_us']:.2f} us a call")
    record.write(a.out, {"machine": record.machine(), "calls": a.calls, "repeat": a.repeat, "rows": rows,
                         "continuous_step": step})


if __name__ == "__main__":
    main()
