"""The particles' foxglove.PosesInFrame (``localize --particles-topic N``): its JSON per particle, and a run.

Times ``logs.foxglove.poses_in_frame_json`` at each of ``--particles``
(best of five, CPU time, ns a particle), then ``pipeloc localize`` of a
``--steps``-step log with the hybrid filter at 2000 particles logging all of
them every step (wall time of the command, in this process). Run it in a
worktree of another commit for that code's figures: it imports the
``pipeloc_cli`` of the checkout it sits in.

    python benchmarks/bench_particles_json.py     # writes benchmarks/results/particles_json.json
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import record  # noqa: E402

from pipeloc_cli.logs.foxglove import poses_in_frame_json  # noqa: E402


def run(cmd: list) -> float:
    from click.testing import CliRunner

    from pipeloc_cli.cli import main

    t = time.perf_counter()
    r = CliRunner().invoke(main, cmd)
    if r.exit_code != 0:
        raise SystemExit(r.output)
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", default="100,2000,20000")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "particles_json.json"))
    a = ap.parse_args(argv)
    sizes = [int(x) for x in a.particles.split(",") if x]
    if a.steps < 1 or not sizes or min(sizes) < 1:
        ap.error("--steps and every particle count must be at least 1")
    per = {}
    rng = np.random.default_rng(0)
    for m in sizes:
        xyt = rng.normal(size=(m, 3)) * [1000.0, 1000.0, 3.0]
        n = max(1, 200_000 // m)
        best = min(timeit.repeat(lambda: poses_in_frame_json(17, xyt), number=n, repeat=5, timer=time.process_time))
        per[str(m)] = best / n / m * 1e9
        print(f"poses_in_frame_json, {m:6d} particles: {per[str(m)]:.0f} ns a particle", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        log, out = Path(tmp) / "run.mcap", Path(tmp) / "out.mcap"
        run(["simulate", "--seed", "4", "--steps", str(a.steps), "-o", str(log)])
        run(["localize", str(log), "--filter", "hybrid", "-n", "2000", "-o", str(out)])  # the kernels compiled
        plain = run(["localize", str(log), "--filter", "hybrid", "-n", "2000", "-o", str(out), "--force"])
        logged = run(["localize", str(log), "--filter", "hybrid", "-n", "2000", "--particles-topic", "2000",
                      "-o", str(out), "--force"])
    print(f"localize of {a.steps} steps at 2000 particles: {plain:.2f} s, logging every particle {logged:.2f} s")
    record.write(a.out, {"command": "python benchmarks/bench_particles_json.py " + " ".join(sys.argv[1:] if argv is None else argv),
                         "machine": record.machine(), "ns_per_particle": per, "steps": a.steps,
                         "localize_s": plain, "localize_particles_topic_s": logged})


if __name__ == "__main__":
    main()
