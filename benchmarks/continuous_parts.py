"""Where the continuous filter's step goes, part by part, timed in place inside its kernel.

Timing a kernel's parts one by one on a snapshot of the particles leaves out
what the real sequence of steps costs them (caches, the cloud moving over
the distance grid). This runs the filter over a simulated L-Town trajectory
with its step kernel replaced by a copy of ``continuousstep._step_estimate``
that reads the processor's time-stamp counter (``llvm.readcyclecounter``,
x86-64) between its parts, its normals (``draws.fill_normal``) among them,
and adds up each part's counts over the steps that run every part. A
second filter, built alike, runs the real kernel on the same measurements,
and the two filters' estimates are checked equal at every step, so the copy
cannot drift from the kernel it measures without this failing. The cycles
are turned into time by the counter's rate over the run.

    python benchmarks/continuous_parts.py                  # 1000 particles
    python benchmarks/continuous_parts.py --particles 400 --steps 3000
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli import draws  # noqa: E402
from pipeloc_cli.filters import continuousstep as CS  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.filters.median import median_in_kernel  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.jit import import_numba  # noqa: E402
from pipeloc_cli.jit import part as jit_part  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.candidates import _nearest, _on_link, unpack_grid  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402

PARTS = ("normals (fill_normal)", "move: eq. 13-14 (sincos)", "distances to the grid (eq. 7)",
         "eq. 16 and the normalisation", "resampling's uniforms", "eq. 17's ancestors (by buckets)",
         "the gather of the survivors",
         "median particle (section III-4)", "its spread", "its point on the links")


def compiled(f):
    return f.compiled() if hasattr(f, "compiled") else f


def instrumented_kernel():
    numba = import_numba()
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def cycles(typingctx):
        def codegen(context, builder, signature, args):
            fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=ir.FunctionType(ir.IntType(64), []))
            return builder.call(fn, [])

        return types.int64(), codegen

    fill_uniform, nearest, on_link = compiled(draws.fill_uniform), compiled(_nearest), compiled(_on_link)
    fill_normal = compiled(draws.fill_normal)
    move, eq16, ancestors = compiled(CS._move), compiled(CS._eq16), compiled(CS._multinomial_runs)
    spread_near, median = compiled(CS._spread_near), compiled(median_in_kernel)
    views, unpack, part = compiled(CS._scratch_views), compiled(unpack_grid), compiled(jit_part)
    log_tiny = CS.LOG_TINY

    # _step_estimate's body (continuousstep.py), its parts between cycle stamps; st[0..9] the parts, st[10] steps.
    @numba.njit
    def step(st, gen, scale, dx, cos_half_bend, half_bend, heading_change, sd_omega, xy, theta, grid_f, grid_i,
             cand, sigma, scratch_f, scratch_i, logw, w, a, xy_out, theta_next, est_f, est_i, lcand, radius):
        m = len(theta)
        (normals, t, d2, theta_out, u, su, counts, distinct), (elem, cell, count, first, parent) = views(
            scratch_f, scratch_i, m)
        c00 = cycles()
        fill_normal(gen, normals)
        c0 = cycles()
        frame, nx, ny, cellmap, ptr, direct, seg = unpack(grid_f, grid_i)
        move(normals[:m], scale, dx, cos_half_bend, half_bend, heading_change, normals[m:], sd_omega, xy, theta,
             theta_out)
        c1 = cycles()
        n_off = nearest(xy, frame, nx, ny, cellmap, ptr, cand, direct, seg, elem, t, d2, cell)
        c2 = cycles()
        if n_off:
            return 0.0, 0.0, n_off, 0, -1, 0.0, 0, -1, 0.0, 0.0
        top, total = eq16(d2, sigma, logw, w)
        n = len(w)
        if not top >= log_tiny:
            for q in range(n):
                w[q] = 1.0 / n
        else:
            for q in range(n):
                w[q] = w[q] / total
        c3 = cycles()
        fill_uniform(gen, u)
        c4 = cycles()
        k = ancestors(u, w, count, su, a, first, counts, parent)
        c5 = cycles()
        for q in range(len(a)):  # _gather_runs's gather, without drift
            j = a[q]
            xy_out[q, 0], xy_out[q, 1], theta_next[q] = xy[j, 0], xy[j, 1], theta_out[j]
        for r in range(k):
            j = parent[r]
            distinct[r, 0], distinct[r, 1] = xy[j, 0], xy[j, 1]
        c6 = cycles()
        i = median(distinct[:k], counts[:k], part(est_i, 3)[0])
        c7 = cycles()
        if i < 0:
            return top, total, 0, k, -1, 0.0, 0, -1, 0.0, 0.0
        j = first[i]
        spread, near = spread_near(distinct[:k], counts[:k], i, radius)
        c8 = cycles()
        lframe, lnx, lny, lcellmap, lptr, ldirect, lseg = unpack(est_f, est_i)
        if nearest(xy_out[j : j + 1], lframe, lnx, lny, lcellmap, lptr, lcand, ldirect, lseg, elem[:1], t[:1], d2[:1],
                   cell[:1]):
            return top, total, 0, k, j, spread, near, -1, 0.0, 0.0
        link_table = part(est_f, 2)
        link, x, heading = on_link(link_table.reshape((len(link_table) // 6, 6)), elem[0], t[0])
        c9 = cycles()
        # Only a step that ran every part counts, in every part: the rest return early.
        st[0] += c0 - c00
        st[1] += c1 - c0
        st[2] += c2 - c1
        st[3] += c3 - c2
        st[4] += c4 - c3
        st[5] += c5 - c4
        st[6] += c6 - c5
        st[7] += c7 - c6
        st[8] += c8 - c7
        st[9] += c9 - c8
        st[10] += 1
        return top, total, 0, k, j, spread, near, link, x, heading

    return step, cycles


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "continuous_parts.json"))
    a = ap.parse_args(argv)
    if platform.machine().lower() not in ("x86_64", "amd64"):
        raise SystemExit("continuous_parts.py reads x86-64's time-stamp counter (llvm.readcyclecounter); "
                         f"this machine is {platform.machine()}")
    hmap = read_map(bundled_map())
    sc = load_scenario(None, ())
    start, meas, _ = simulate_in_memory(hmap, sc, np.random.default_rng(a.seed), a.steps)
    params = dataclasses.replace(filter_params(sc, "continuous"), particles=a.particles)
    timed = filtering.start(filtering.make("continuous", hmap, params, np.random.default_rng(a.seed + 1)), "known", start)
    real = filtering.start(filtering.make("continuous", hmap, params, np.random.default_rng(a.seed + 1)), "known", start)
    step, cycles = instrumented_kernel()
    kernel = CS._step_estimate
    st = np.zeros(11, dtype=np.int64)
    warm = min(300, a.steps // 4)

    def with_parts(*args):
        return step(st, *args)

    @import_numba().njit
    def now():
        return cycles()

    c_start, t_start = now(), time.perf_counter()
    for i, m in enumerate(meas):
        if i == warm:  # the first steps compile and settle: left out
            st[:] = 0
            c_start, t_start = now(), time.perf_counter()
        CS._step_estimate = with_parts
        try:
            e = timed.step(m)
        finally:
            CS._step_estimate = kernel
        if e != real.step(m):
            raise SystemExit(f"the timed copy's estimate differs from the kernel's at step {i + 1}")
    rate = (now() - c_start) / (time.perf_counter() - t_start)  # cycles a second
    steps = int(st[10])
    us = [1e6 * float(v) / rate / steps for v in st[:10]]
    total = sum(us)
    for name, v in zip(PARTS, us):
        print(f"  {name:40s} {v:7.1f} us  {100 * v / total:5.1f} %")
    print(f"  {'the kernel parts in all':40s} {total:7.1f} us  ({steps} steps timed of {len(meas) - warm})")
    record.write(a.out, {"machine": record.machine(), "particles": a.particles, "steps_timed": steps,
                         "parts_us": dict(zip(PARTS, us)), "counter_hz": rate})


if __name__ == "__main__":
    main()
