"""A filter's step in this code against another commit's, both in one process, stepped in turn.

Pairs of processes (bench_pairs.py) compare whole commands; a step of a few
tens of microseconds needs finer pairing than that. Here the other commit's
``pipeloc_cli`` is exported (``git archive``) as a package of another name,
``pipeloc_before``, which its relative imports allow, and imported beside
this code's. Both filters are built alike (map, seeds, start) over one
simulated trajectory and stepped in turn, the order swapped every step, so
each step of one has the other's same step next to it in the same spell of
the machine, with the same caches and the same random numbers. Every pair
of estimates must be equal (the change measured is one for speed), and the
difference of each pair of step times is kept: reported are each code's
median step, the pairs' median difference (this code less the other), the
mean of their middle half, and the share of steps where this code was
faster. Two copies of one code lie at different addresses (the compiled
kernels, the arrays), which alone moves a step by a few percent: run
``--before HEAD`` on an unchanged tree for that null difference, and read
a change smaller than it as none.

A step measured in a loop over one state repeats the same data, and the
processor's branch predictor learns it: a loop whose branches follow the
data then looks far faster than in a run, where each step's data are new.
Stepping a real trajectory keeps that cost in. ``--same-state K`` shows the
difference (the continuous filter): this code's filter is stepped over the
trajectory again, and at each of ``--states`` steps after the first
``--warm`` it is stepped K times from the same saved state (its particles,
drift and random generator's state), the first of them as a run steps it;
reported are the median of the first steps and of each state's best.

    python benchmarks/bench_step_pairs.py --before HEAD~1
    python benchmarks/bench_step_pairs.py --before 0bc3f5a --filter continuous --particles 400 1000 10000
    python benchmarks/bench_step_pairs.py --before HEAD~1 --filter hybrid --particles 100 --map grid --init global
    python benchmarks/bench_step_pairs.py --before HEAD --particles 1000 --same-state 15

Writes ``benchmarks/results/step_pairs.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import record  # noqa: E402  (benchmarks/record.py)

BEFORE = "pipeloc_before"


def export(rev: str, into: Path) -> str:
    """``rev``'s pipeloc_cli as the package ``pipeloc_before`` under ``into``; returns the commit's hash."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", rev + "^{commit}"], capture_output=True,
                            text=True)
    if commit.returncode != 0:
        raise SystemExit(f"error: no commit {rev!r}: {commit.stderr.strip()}")
    sha = commit.stdout.strip()
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", sha, "pipeloc_cli"], capture_output=True,
                         check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(into, filter="data")
    (into / "pipeloc_cli").rename(into / BEFORE)
    for py in (into / BEFORE).rglob("*.py"):  # an absolute import would load this code's module, not its own
        for line in py.read_text().splitlines():
            if line.lstrip().startswith(("import pipeloc_cli", "from pipeloc_cli")):
                raise SystemExit(f"error: {py.relative_to(into)} imports pipeloc_cli by name; cannot import it beside")
    return sha


def build(package: str, a, particles: int):
    """(filter, measurements) of ``package`` (pipeloc_cli or pipeloc_before), built as the benchmarks build them."""
    run = importlib.import_module(package + ".filters.run")
    simulate = importlib.import_module(package + ".flows.simulate")
    mapfile = importlib.import_module(package + ".network.mapfile")
    scenario = importlib.import_module(package + ".scenario")
    p = Path(a.map)
    hmap = mapfile.read_map(p if p.suffix == ".map" or p.exists() else ROOT / "maps" / f"{a.map}.map")
    sc = scenario.load_scenario(None, ())
    start, meas, _ = simulate.simulate_in_memory(hmap, sc, np.random.default_rng(a.seed), a.steps)
    params = dataclasses.replace(scenario.filter_params(sc, a.filter), particles=particles)
    f = run.start(run.make(a.filter, hmap, params, np.random.default_rng(a.seed + 1)), a.init, start)
    return f, meas


def same(e0, e1) -> bool:
    """The two codes' estimates hold the same values (their classes are each code's own)."""
    return dataclasses.asdict(e0) == dataclasses.asdict(e1)


def pairs(a, particles: int) -> dict:
    runs = [build(BEFORE, a, particles), build("pipeloc_cli", a, particles)]
    spent = np.zeros((2, a.steps))
    clock = time.perf_counter
    for i in range(a.steps):
        est = [None, None]
        for k in ((0, 1) if i % 2 == 0 else (1, 0)):
            f, meas = runs[k]
            t = clock()
            est[k] = f.step(meas[i])
            spent[k, i] = clock() - t
        if not same(est[0], est[1]):
            raise SystemExit(f"error: the estimates differ at step {i + 1} ({particles} particles): "
                             f"{est[0]} against {est[1]}")
    us = 1e6 * spent[:, a.warm:]
    d = us[1] - us[0]
    mid = np.sort(d)[len(d) // 4 : 3 * len(d) // 4]
    return {"particles": particles, "steps_paired": int(len(d)), "before_median_us": float(np.median(us[0])),
            "now_median_us": float(np.median(us[1])), "pairs_median_diff_us": float(np.median(d)),
            "pairs_middle_half_mean_diff_us": float(mid.mean()), "now_faster_share": float(np.mean(d < 0))}


def same_state(a, particles: int) -> dict:
    """This code's continuous filter stepped ``a.same_state`` times from each of ``a.states`` saved states: the
    median first step (a run's) and the median of each state's best (a loop over one state)."""
    f, meas = build("pipeloc_cli", a, particles)
    for m in meas[: a.warm]:
        f.step(m)
    first, best, clock = [], [], time.perf_counter
    for m in meas[a.warm : a.warm + a.states]:
        xy, theta, b, rng_state = f.xy.copy(), f.theta.copy(), f.b.copy(), f.rng.bit_generator.state
        spent, estimates = [], []
        for _ in range(a.same_state):
            f.xy, f.theta, f.b = xy.copy(), theta.copy(), b.copy()
            f.rng.bit_generator.state = rng_state
            t = clock()
            estimates.append(f.step(m))
            spent.append(clock() - t)
        if any(not same(e, estimates[0]) for e in estimates):
            raise SystemExit("error: a step from one saved state gave different estimates")
        first.append(spent[0])
        best.append(min(spent))
    return {"particles": particles, "states": len(first), "repeats": a.same_state,
            "first_step_median_us": 1e6 * float(np.median(first)),
            "best_of_repeats_median_us": 1e6 * float(np.median(best))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", required=True, help="the commit to compare with (any git revision)")
    ap.add_argument("--filter", default="continuous")
    ap.add_argument("--particles", nargs="+", type=int, default=[1000])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warm", type=int, default=50, help="first steps left out (compiling, settling)")
    ap.add_argument("--map", default="l-town", help="a bundled map's name or a map file")
    ap.add_argument("--init", default="known", choices=["known", "global"])
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--same-state", type=int, default=0, metavar="K",
                    help="also step this code's continuous filter K times from each of --states saved states")
    ap.add_argument("--states", type=int, default=100)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "step_pairs.json"))
    a = ap.parse_args(argv)
    if a.steps <= a.warm or a.warm < 0:
        ap.error("--steps must exceed --warm")
    if a.same_state and (a.filter != "continuous" or a.same_state < 2 or a.states < 1):
        ap.error("--same-state takes the continuous filter, K of at least 2 and --states of at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        sha = export(a.before, Path(tmp))
        sys.path.insert(0, tmp)
        rows = []
        for m in a.particles:
            r = pairs(a, m)
            rows.append(r)
            print(f"{a.filter} {a.map} {a.init} M={m}: before {r['before_median_us']:.1f} us, now "
                  f"{r['now_median_us']:.1f} us; pairs' median {r['pairs_median_diff_us']:+.2f} us (middle half "
                  f"{r['pairs_middle_half_mean_diff_us']:+.2f}), now faster in {r['now_faster_share']:.0%} of "
                  f"{r['steps_paired']} steps", flush=True)
            if a.same_state:
                r["same_state"] = q = same_state(a, m)
                print(f"  this code from {q['states']} saved states, {q['repeats']} steps each: the first "
                      f"{q['first_step_median_us']:.1f} us, the best {q['best_of_repeats_median_us']:.1f} us (medians)",
                      flush=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "pipeloc_cli"], capture_output=True,
                                text=True).stdout.strip())
    args = sys.argv[1:] if argv is None else argv
    record.write(a.out, {"command": "python benchmarks/bench_step_pairs.py " + " ".join(args),
                         "machine": record.machine(), "before": sha, "now": head + (" with changes" if dirty else ""),
                         "filter": a.filter, "map": a.map, "init": a.init, "rows": rows})


if __name__ == "__main__":
    main()
