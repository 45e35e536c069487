"""Log I/O: what reading and writing a log adds to `pipeloc localize`, per step, and where it goes.

A log of the default scenario on L-Town (``--steps``, default 10 000) is
simulated to a file once. Then, in this process and in CPU time:

- ``localize``: the whole of ``localize_log`` (read, filter, write) into an
  in-memory stream;
- ``filter``: the same filter, built the same way (map, seed, start),
  stepped over the same measurements held in memory; the difference
  ``localize - filter`` per step (``log_io``) is what the log costs on top
  of the filter;
- ``stub``: ``localize_log`` with a filter whose step returns a fixed
  estimate: the log and the loop alone;
- ``replay``: ``localize_log`` with a filter whose step returns, in turn,
  the estimates the real filter made on this log (recorded beforehand):
  the log and the loop with a real run's messages, whose chunks take zstd
  about twice as long as the stub's repeated one; ``log_io - replay`` is
  what the filter's computing and the log still cost each other;
- ``read``: iterating the log's steps and building each Measurement;
- ``encode``: the JSON of the estimate message and its Foxglove pose;
- ``write``: the output log's messages per step as localize writes them
  (the input step's measurement, truth and truth pose as the log holds
  them, the estimate and its pose) through the writer, encoding included,
  with the filter and the reading left out;
- ``write_level3``: the same with the chunks finalized by the mcap
  library itself, at its zstd level 3 (pipeloc's are level 1,
  ``writer.ZSTD_LEVEL``), and ``bytes_level3`` against ``bytes``: the
  output log's size each way.

    python benchmarks/bench_log_io.py                      # writes benchmarks/results/log_io.json
    python benchmarks/bench_log_io.py --steps 2000 --repeat 2

Each figure is the best of ``--repeat`` runs (the machine's other jobs only
ever add time), the kinds of run interleaved; ``log_io`` is the best
``localize`` less the best ``filter``, and ``log_io_pairs`` the median of
each run's ``localize`` less the ``filter`` run right after it, with its
ratio to that filter (``log_io_per_filter``): the machine's speed swings
by up to two times from one spell to the next, and a run and the one after
it mostly share a spell. The first run loads the compiled kernels and is
left out of the pairs.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import record  # noqa: E402  (benchmarks/record.py)

from pipeloc_cli import seeds  # noqa: E402
from pipeloc_cli.filters import run as filtering  # noqa: E402
from pipeloc_cli.filters.base import Estimate  # noqa: E402
from pipeloc_cli.filters.hybrid import HybridFilter  # noqa: E402
from pipeloc_cli.flows.localize import LocalizeSpec, localize_log, scenario_for, step_measurement  # noqa: E402
from pipeloc_cli.scenario import filter_params  # noqa: E402
from pipeloc_cli.logs.foxglove import pose_in_frame_json  # noqa: E402
from pipeloc_cli.logs.reader import open_log  # noqa: E402
from pipeloc_cli.logs import writer as writer_mod  # noqa: E402
from pipeloc_cli.logs.writer import LogWriter  # noqa: E402

clock = time.process_time


def simulate_log(path: Path, steps: int) -> None:
    """The log, written by ``pipeloc simulate`` in a process of its own: the process timed here reads a log as
    ``pipeloc localize`` does, without a simulation's memory and state before it."""
    import subprocess

    args = ["simulate", "--seed", "3", "--steps", str(steps), "-o", str(path)]
    exe = Path(sys.executable).parent / "pipeloc"
    if exe.exists():
        r = subprocess.run([str(exe), *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(r.stderr)
        return
    from click.testing import CliRunner

    from pipeloc_cli.cli import main

    r = CliRunner().invoke(main, args)
    if r.exit_code != 0:
        raise SystemExit(r.output)


def time_localize(path: Path) -> tuple[float, int]:
    """(the whole of localize_log, steps) in CPU seconds."""
    t = clock()
    with open(path, "rb") as f:
        info = localize_log(f, io.BytesIO(), LocalizeSpec(filters=("hybrid",)), name=str(path))
    return clock() - t, info["steps"]


def time_filter(path: Path) -> float:
    """The filter of time_localize alone, built as localize builds it, over the measurements in memory."""
    with open(path, "rb") as f:
        reader = open_log(f, str(path))
        meas = [step_measurement(st) for st in reader.steps()]
        spec = LocalizeSpec(filters=("hybrid",))
        scenario = scenario_for(reader.metadata, spec, str(path))
        meta = reader.metadata
        seed, trajectory = int(meta.get("seed", 0)), int(meta.get("trajectory", 0))
        hmap, pose = reader.believed_map, reader.start_pose(needed_by="--init known")
    t = clock()
    f = filtering.make("hybrid", hmap, filter_params(scenario, "hybrid"),
                       seeds.rng(seeds.localize_filter(seed, "hybrid", trajectory)))
    filtering.start(f, "known", pose)
    for m in meas:
        f.step(m)
    return clock() - t


def localize_with_step(path: Path, make) -> float:
    """time_localize with the hybrid filter's step replaced by ``make(the real step)`` for the run."""
    step = HybridFilter.step
    HybridFilter.step = make(step)
    try:
        return time_localize(path)[0]
    finally:
        HybridFilter.step = step


def time_stub(path: Path) -> float:
    """localize_log with a filter that returns the same estimate every step."""
    fixed = {}

    def make(step):
        def stub(self, m):
            e = fixed.get(id(self))
            if e is None:
                e = fixed[id(self)] = step(self, m)
            return e
        return stub

    return localize_with_step(path, make)


def time_replay(path: Path, estimates: list) -> float:
    """localize_log with a filter that returns, step by step, the estimates the real filter made."""
    at = {}

    def replay(self, m):
        i = at.get(id(self), 0)
        at[id(self)] = i + 1
        return estimates[i]

    return localize_with_step(path, lambda step: replay)


def recorded_estimates(path: Path) -> list:
    """The real filter's estimates on the log, as localize makes them."""
    out = []

    def make(step):
        def record_(self, m):
            e = step(self, m)
            out.append(e)
            return e
        return record_

    localize_with_step(path, make)
    return out


def time_read(path: Path) -> float:
    t = clock()
    with open(path, "rb") as f:
        reader = open_log(f, str(path))
        for st in reader.steps():
            step_measurement(st)
    return clock() - t


def time_write(path: Path, est_msg: dict, library_chunks: bool = False) -> tuple[float, float, int]:
    """(writing the output's messages, encoding the estimate and its pose alone) in CPU seconds, and the
    output's size; ``library_chunks``: the chunks finalized by the mcap library (zstd level 3)."""
    with open(path, "rb") as f:
        reader = open_log(f, str(path))
        steps = list(reader.steps())
        true_b, bel_b, meta = reader.true_map_bytes, reader.believed_map_bytes, dict(reader.metadata)
    meta = {k: v for k, v in meta.items() if k not in ("format", "format_version", "maps")}
    est = Estimate(**est_msg)
    init = writer_mod._Chunks.__init__
    if library_chunks:
        writer_mod._Chunks.__init__ = lambda self, w, compress=None: setattr(self, "installed", False)
    try:
        out = io.BytesIO()
        t = clock()
        with LogWriter(out, meta, true_b, bel_b) as w:
            for st in steps:  # as localize writes them
                w.write_step(st.measurement, st.truth, st.time_ns, st.encoded)
                w.write_estimate_json("hybrid", st.step, est.to_json(st.step), est.gx, est.gy, est.theta)
        write = clock() - t
    finally:
        writer_mod._Chunks.__init__ = init
    t = clock()
    for st in steps:
        est.to_json(st.step)
        pose_in_frame_json(st.step, est.gx, est.gy, est.theta, None)
    encode = clock() - t
    return write, encode, len(out.getvalue())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "log_io.json"))
    a = ap.parse_args(argv)
    if a.repeat < 1 or a.steps < 1:
        ap.error("--steps and --repeat must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        simulate_log(path, a.steps)
        size = path.stat().st_size
        best, pairs, write_pairs, sizes = {}, [], [], {}
        estimates = recorded_estimates(path)
        for _ in range(a.repeat):
            whole, n = time_localize(path)
            filt = time_filter(path)
            stub = time_stub(path)
            replay = time_replay(path, estimates)
            read = time_read(path)
            est = {"is_node": False, "index": 17, "x": 41.28307619738262, "d": 1, "gx": 1834.6125387113463,
                   "gy": -2170.840392745711, "theta": 1.2011287347839216, "spread": 3.4851208541398797,
                   "confidence": 0.97, "log_likelihood": -0.05129329438755058}
            write, encode, nbytes = time_write(path, est)
            write3, _, nbytes3 = time_write(path, est, library_chunks=True)
            run = {"localize_us": whole / n * 1e6, "filter_us": filt / n * 1e6, "log_io_us": (whole - filt) / n * 1e6,
                   "stub_us": stub / n * 1e6, "replay_us": replay / n * 1e6, "read_us": read / n * 1e6,
                   "write_us": write / n * 1e6,
                   "write_level3_us": write3 / n * 1e6, "encode_us": encode / n * 1e6}
            sizes = {"bytes": nbytes, "bytes_level3": nbytes3}
            write_pairs.append(run["write_level3_us"] - run["write_us"])
            best = {k: min(v, best.get(k, np.inf)) for k, v in run.items()}
            pairs.append((run["log_io_us"], run["filter_us"]))
            print("  ".join(f"{k} {v:7.1f}" for k, v in run.items()), flush=True)
        best["log_io_us"] = best["localize_us"] - best["filter_us"]  # of the least disturbed runs of each
        later = pairs[1:] or pairs
        best["log_io_pairs_us"] = float(np.median([d for d, _ in later]))
        best["log_io_per_filter"] = float(np.median([d / f for d, f in later]))
        best["write_level3_less_write_us"] = float(np.median(write_pairs))  # each run's, in the same minute
    doc = {
        "command": "python benchmarks/bench_log_io.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": record.machine(),
        "steps": a.steps, "log_bytes": size, "output_bytes": sizes, "repeat": a.repeat, "best_per_step": best,
    }
    print("best per step (us): " + "  ".join(f"{k} {v:.1f}" for k, v in best.items()))
    record.write(a.out, doc)


if __name__ == "__main__":
    main()
