"""The ROS 2 path against the native one, on the same trajectories (docs/ros2.md, "Round trip").

For each of K trajectories of S steps on L-Town (seed SEED + j, so each is
trajectory 0 of its seed and both paths give the filters the same random
streams), it writes

- the native log (``pipeloc simulate``), and
- the bag (``pipeloc simulate --ros2``), imported back (``pipeloc import-log``
  with the native log's start pose and the bag's true pose for truth),

localizes both with each filter at the same filter seed, and localizes the
native log once more at another filter seed: the spread a filter shows on
one trajectory from its own randomness alone, the yardstick for the
difference between the paths. It also compares the rebuilt steps with the
robot's own (docs/ros2.md lists why a few differ).

    python benchmarks/bench_ros2_roundtrip.py                      # 20 x 300 steps at 5 m/s
    python benchmarks/bench_ros2_roundtrip.py --trajectories 4 --steps 100   # a quick look

Writes benchmarks/results/ros2_roundtrip.json (or --out).
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli.flows.import_log import ImportSpec, import_log  # noqa: E402
from pipeloc_cli.flows.localize import LocalizeSpec, localize_log  # noqa: E402
from pipeloc_cli.flows.parallel import run_parallel  # noqa: E402
from pipeloc_cli.flows.score import score_log  # noqa: E402
from pipeloc_cli.flows.simulate import bag_streams, load_world, start_argument, write_bag, write_trajectory  # noqa: E402
from pipeloc_cli.logs.reader import open_log  # noqa: E402
from pipeloc_cli.network.bundled import bundled_map  # noqa: E402

FILTERS = ("hybrid", "continuous")
FILTER_SEED, OTHER_SEED = 7, 8


def compare_steps(run, step_t, imported) -> dict:
    """Counts of the robot's steps: rebuilt as they are (and of those, with the same bend), split at dx
    (odometry beyond dx before the node), merged (a node step without odometry), or otherwise different
    (docs/ros2.md)."""
    times = np.array([s.time_ns for s in imported])
    out = {"robot": len(run), "rebuilt": len(imported), "same": 0, "split": 0, "merged": 0, "other": 0,
           "same_bend": 0}
    for k, (m, _, _) in enumerate(run):
        j = int(np.argmin(np.abs(times - step_t[k])))
        got = imported[j].measurement
        same_time = abs(int(times[j]) - int(step_t[k])) <= 50_000_000  # one odometry period
        turn_ok = (got["turn"] is None) == (m["turn"] is None) and (
            m["turn"] is None or abs(got["turn"] - m["turn"]) <= 1e-3)
        if same_time and abs(got["dx"] - m["dx"]) <= 1e-3 and got["z"] == m["z"] and turn_ok:
            out["same"] += 1
            out["same_bend"] += abs(got["bend"] - m["bend"]) <= 1e-3
        elif m["z"] == "node" and m["dx"] > 5.0 and abs(got["dx"] - (m["dx"] - 5.0)) <= 1e-3:
            out["split"] += 1
        elif (m["z"] == "node" and m["dx"] == 0.0) or (
            k + 1 < len(run) and run[k + 1][0]["z"] == "node" and run[k + 1][0]["dx"] == 0.0
        ):
            out["merged"] += 1  # a node step without odometry and the step before it, rebuilt as one
        else:
            out["other"] += 1
    return out


def one(ctx, j: int) -> dict:
    seed = ctx["seed"] + j
    world = load_world(ctx["map"], None, ctx["overrides"], seed, ctx["steps"])
    native, bag = io.BytesIO(), io.BytesIO()
    write_trajectory(native, world, 0)
    t0 = time.process_time()  # CPU seconds of this worker: what the machine's other load does not change
    info = write_bag(bag, world, 0, ctx["speed"])
    t_write = time.process_time() - t0
    start = start_argument(open_log(io.BytesIO(native.getvalue())).metadata["start_pose"])
    tmp = Path(ctx["tmp"]) / f"bag-{seed}.mcap"
    tmp.write_bytes(bag.getvalue())
    spec = ImportSpec(map_path=ctx["map"], odom="/odom", imu="/imu", detections="/node_detector",
                      truth="/ground_truth/pose", start=start, dx=5.0)
    imported = io.BytesIO()
    t0 = time.process_time()
    import_log(str(tmp), imported, spec)
    t_read = time.process_time() - t0
    tmp.unlink()
    rates = {}
    for name, log, fseed in (("native", native, FILTER_SEED), ("bag", imported, FILTER_SEED),
                             ("native_other_seed", native, OTHER_SEED)):
        out = io.BytesIO()
        localize_log(io.BytesIO(log.getvalue()), out, LocalizeSpec(filters=FILTERS, seed=fseed))
        score = score_log(io.BytesIO(out.getvalue()))
        rates[name] = {f: score["filters"][f].error_rate for f in FILTERS}
    _, run, streams = bag_streams(world, 0, ctx["speed"])
    steps = compare_steps(run, streams.step_t, list(open_log(io.BytesIO(imported.getvalue())).steps()))
    return {"seed": seed, "rates": rates, "steps": steps, "messages": info["messages"],
            "write_s": t_write, "import_s": t_read}  # CPU seconds


def summarize(rows) -> dict:
    out = {}
    for f in FILTERS:
        def col(name):
            return [r["rates"][name][f] for r in rows]

        native, bag, other = col("native"), col("bag"), col("native_other_seed")
        out[f] = {
            "native_mean": statistics.fmean(native), "native_median": statistics.median(native),
            "bag_mean": statistics.fmean(bag), "bag_median": statistics.median(bag),
            "native_other_seed_mean": statistics.fmean(other),
            "mean_abs_diff_bag_vs_native": statistics.fmean(abs(a - b) for a, b in zip(bag, native)),
            "mean_abs_diff_filter_seeds": statistics.fmean(abs(a - b) for a, b in zip(other, native)),
        }  # fmt: skip
    steps = {k: sum(r["steps"][k] for r in rows) for k in rows[0]["steps"]}
    msgs = sum(r["messages"] for r in rows)
    speed = {"messages": msgs, "write_messages_per_cpu_s": msgs / sum(r["write_s"] for r in rows),
             "import_messages_per_cpu_s": msgs / sum(r["import_s"] for r in rows)}
    return {"filters": out, "steps": steps, "throughput": speed}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectories", "-k", type=int, default=20)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--speed", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=2021)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--workers", "-j", type=int, default=None)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "ros2_roundtrip.json"))
    a = ap.parse_args(argv)
    tmp = Path(a.out).parent / ".bench-ros2"
    tmp.mkdir(parents=True, exist_ok=True)
    ctx = {"map": str(bundled_map()), "overrides": list(a.overrides), "seed": a.seed, "steps": a.steps,
           "speed": a.speed, "tmp": str(tmp)}
    t0 = time.perf_counter()
    rows = sorted(run_parallel(one, range(a.trajectories), a.workers, context=ctx), key=lambda r: r["seed"])
    wall = time.perf_counter() - t0
    tmp.rmdir()
    doc = {
        "command": "python benchmarks/bench_ros2_roundtrip.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": record.machine(),
        "map": "L-Town (bundled)", "trajectories": a.trajectories, "steps": a.steps, "speed_m_s": a.speed,
        "seed": a.seed, "overrides": a.overrides, "filter_seeds": [FILTER_SEED, OTHER_SEED],
        "wall_seconds": wall, "summary": summarize(rows), "per_trajectory": rows,
    }  # fmt: skip
    record.write(a.out, doc)
    print(json.dumps(doc["summary"], indent=2))


if __name__ == "__main__":
    main()
