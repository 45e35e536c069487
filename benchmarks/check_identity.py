"""Record, or compare against a record, a filter's estimates on seeded runs.

A change made for speed must not change results: the same seed gives the
same estimates, bit for bit. This runs 5 trajectories x 300 steps of the
default scenario on L-Town and stores every estimate field.

- hybrid: 100 and 1000 particles, from the known and the global start, with
  mixture sampling on and off, Gaussian and drift motion, plus one run each
  of the options that are off by default (ESS resampling, KLD sampling,
  recovery, a smoother's parent tracking);
- continuous: 100, 400 and 1000 particles, known and global start, Gaussian
  and drift motion;
- grid: known and global start, then the smoothed and Viterbi estimates of
  a run of each, and a global start of 100 steps on the rural map (about a
  million cells that the belief keeps for hundreds of steps).

``--compare`` fails unless every array is equal, and prints the largest
difference of those that are not.

    python benchmarks/check_identity.py --record /tmp/hybrid-before.npz
    python benchmarks/check_identity.py --compare /tmp/hybrid-before.npz
    python benchmarks/check_identity.py --filter continuous --record /tmp/continuous-before.npz
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.flows.simulate import simulate_in_memory  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402
from pipeloc_cli.network.mapfile import read_map  # noqa: E402
from pipeloc_cli.scenario import filter_params, load_scenario  # noqa: E402

FIELDS = ("is_node", "index", "x", "d", "gx", "gy", "theta", "spread", "confidence", "log_likelihood")


def cases(name: str):
    if name == "grid":
        for init in ("known", "global"):
            yield f"{init}", {}, init, False
            yield f"{init}-smooth", {}, init, True
        return
    if name == "continuous":
        for n, init, motion in itertools.product((100, 400, 1000), ("known", "global"), ("gaussian", "drift")):
            yield f"M{n}-{init}-{motion}", dict(particles=n, motion=motion), init, False
        return
    for n, init, mixture, motion in itertools.product((100, 1000), ("known", "global"), (True, False),
                                                      ("gaussian", "drift")):
        yield f"M{n}-{init}-mix{int(mixture)}-{motion}", dict(particles=n, mixture=mixture, motion=motion), init, False
    yield "M300-ess", dict(particles=300, resample="ess"), "known", False
    yield "kld", dict(adaptive="kld", particles_min=50, particles_max=500), "global", False
    yield "M300-recovery", dict(particles=300, recovery="inject"), "global", False
    yield "M300-parents", dict(particles=300), "global", True


def run(filter_name: str, trajectories: int, steps: int) -> dict:
    hmap = read_map(bundled_map())
    scenario = load_scenario(None, ())
    logs = [simulate_in_memory(hmap, scenario, np.random.default_rng(100 + t), steps)[:2] for t in range(trajectories)]
    out = {}
    for name, over, init, parents in cases(filter_name):
        params = dataclasses.replace(filter_params(scenario, filter_name), **over)
        rows = []
        for t, (start, meas) in enumerate(logs):
            f = filtering.start(filtering.make(filter_name, hmap, params, np.random.default_rng(7 + t)), init, start)
            rows += estimates(f, meas, parents)
        arr = np.array(rows, dtype=np.float64)
        for j, k in enumerate(FIELDS):
            out[f"{name}/{k}"] = arr[:, j]
    if filter_name == "grid":  # a belief of a million cells
        rural = read_map(Path(__file__).resolve().parents[1] / "maps" / "rural.map")
        start, meas = simulate_in_memory(rural, scenario, np.random.default_rng(100), 100)[:2]
        f = filtering.start(filtering.make("grid", rural, filter_params(scenario, "grid"), np.random.default_rng(7)),
                                 "global", start)
        arr = np.array(estimates(f, meas, False), dtype=np.float64)
        for j, k in enumerate(FIELDS):
            out[f"rural-global/{k}"] = arr[:, j]
    return out


def estimates(f, meas, smoother: bool) -> list:
    """Every estimate field of every step, then of the smoother's estimates (grid: smoothed and Viterbi)."""
    sm = (f.smoother(None, viterbi=True) if f.name == "grid" else f.smoother()) if smoother else None
    rows = []
    for i, m in enumerate(meas):
        e = f.step(m)
        rows.append([getattr(e, k) if getattr(e, k) is not None else np.nan for k in FIELDS])
        if sm is not None:
            list(sm.record(i, m))
    if sm is not None:
        rows.extend([[getattr(e, k) if getattr(e, k) is not None else np.nan for k in FIELDS]
                     for _, _, e in sm.finish()])
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--record")
    g.add_argument("--compare")
    ap.add_argument("--filter", default="hybrid", choices=("hybrid", "continuous", "grid"))
    ap.add_argument("--trajectories", type=int, default=5)
    ap.add_argument("--steps", type=int, default=300)
    a = ap.parse_args(argv)
    res = run(a.filter, a.trajectories, a.steps)
    if a.record:
        np.savez(a.record, **res)
        print(f"{len(res)} arrays -> {a.record}")
        return 0
    ref = np.load(a.compare)
    bad = [k for k in ref.files if k not in res or not np.array_equal(ref[k], res[k], equal_nan=True)]
    bad += [k for k in res if k not in ref.files]
    for k in bad:
        if k in res and k in ref.files and ref[k].shape == res[k].shape:
            dev = np.abs(ref[k] - res[k])
            print(f"DIFFERS: {k}: {int(np.sum(~(dev == 0) & ~(np.isnan(ref[k]) & np.isnan(res[k]))))} of {len(dev)} values,"
                  f" largest difference {np.nanmax(dev):.3g}")
        else:
            print("DIFFERS:", k)
    print(f"{len(ref.files) - len(bad)} of {len(ref.files)} arrays identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
