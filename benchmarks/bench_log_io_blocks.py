"""What the filter and the log cost each other in `pipeloc localize`: the filter's step by its place in a block.

``localize`` reads a block of steps (``flows.localize.BLOCK_STEPS``), steps
the filters over it, then writes it, so that each part runs with its own
code and data in the caches. This times every call of the hybrid filter's
step (a wrapper, wall time) inside ``localize_log`` and in the filter alone
over the same measurements (``bench_log_io.py``'s two runs), and reports the
median by the step's place in its block; then ``localize_log`` whole at each
of ``--blocks`` block sizes, alternating, ``--repeat`` times each.

    python benchmarks/bench_log_io_blocks.py       # writes benchmarks/results/log_io_blocks.json
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_log_io as b  # noqa: E402  (benchmarks/bench_log_io.py)
import record  # noqa: E402

import pipeloc_cli.flows.localize as localize  # noqa: E402
from pipeloc_cli.filters.hybrid import HybridFilter  # noqa: E402

PLACES = (0, 1, 2, 3, 4, 8, 16, 32, 63)


def step_times(path: Path, runs: int) -> dict:
    """Each call of the filter's step (µs) inside localize_log and alone, the median of ``runs`` runs' medians
    at each place in a block."""
    times: list = []
    step, clock = HybridFilter.step, time.perf_counter_ns

    def timed(self, m):
        t = clock()
        e = step(self, m)
        times.append(clock() - t)
        return e

    HybridFilter.step = timed
    try:
        b.time_localize(path)  # loads the compiled kernels
        by = {"localize": [], "alone": []}
        for _ in range(runs):
            for kind, run in (("localize", lambda: b.time_localize(path)), ("alone", lambda: b.time_filter(path))):
                times.clear()
                run()
                by[kind].append(np.array(times) / 1e3)
    finally:
        HybridFilter.step = step
    block = localize.BLOCK_STEPS
    out = {}
    for kind, arrays in by.items():
        place = np.arange(len(arrays[0])) % block
        out[kind] = {"median_us": statistics.median(float(np.median(a)) for a in arrays),
                     "mean_us": statistics.median(float(a.mean()) for a in arrays),
                     "by_place_us": {str(k): statistics.median(float(np.median(a[place == k])) for a in arrays)
                                     for k in PLACES if k < block}}
    excess = [out["localize"]["by_place_us"][str(k)] - out["alone"]["by_place_us"][str(k)] for k in PLACES if k < block]
    out["block_steps"] = block
    out["excess_by_place_us"] = dict(zip((str(k) for k in PLACES if k < block), excess))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--runs", type=int, default=3, help="runs of each for the step times")
    ap.add_argument("--blocks", default="64,128,256,1024", help="block sizes to time localize_log at")
    ap.add_argument("--repeat", type=int, default=4, help="runs of localize_log at each block size")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "log_io_blocks.json"))
    a = ap.parse_args(argv)
    blocks = [int(x) for x in a.blocks.split(",") if x]
    if a.steps < 1 or a.runs < 1 or a.repeat < 1 or not blocks or min(blocks) < 1:
        ap.error("--steps, --runs, --repeat and every block size must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        b.simulate_log(path, a.steps)
        steps = step_times(path, a.runs)
        for kind in ("localize", "alone"):
            s = steps[kind]
            print(f"the filter's step, {kind:8s}: median {s['median_us']:.2f} us, mean {s['mean_us']:.2f} us; by place: "
                  + " ".join(f"{k}:{v:.1f}" for k, v in s["by_place_us"].items()), flush=True)
        whole: dict = {}
        default = localize.BLOCK_STEPS
        try:
            for r in range(a.repeat):
                for bs in (blocks if r % 2 == 0 else blocks[::-1]):
                    localize.BLOCK_STEPS = bs
                    secs, n = b.time_localize(path)
                    whole.setdefault(bs, []).append(secs / n * 1e6)
        finally:
            localize.BLOCK_STEPS = default
    sizes = {str(bs): {"median_us": statistics.median(v), "best_us": min(v), "runs_us": v} for bs, v in whole.items()}
    for bs, v in sizes.items():
        print(f"localize_log with blocks of {bs:>5s} steps: median {v['median_us']:.2f} us, best {v['best_us']:.2f} us",
              flush=True)
    record.write(a.out, {"command": "python benchmarks/bench_log_io_blocks.py " + " ".join(sys.argv[1:] if argv is None else argv),
                         "machine": record.machine(), "steps": a.steps, "step_times": steps, "block_sizes": sizes})


if __name__ == "__main__":
    main()
