"""Localize: a log in, the same log plus every filter's estimates out.

The filters see only what a robot has: the measurements of each step, the
believed map and the start pose of the log's metadata. Ground truth and the
true map are copied through to the output for scoring, never shown to a
filter (a test checks that a log without truth gives byte-identical
estimates). Filter parameters come from the log's scenario (or
``--scenario``), then the overrides; the filters run through the one
filtering loop, :mod:`pipeloc_cli.filters.run`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass
from itertools import islice
from pathlib import Path

from .. import seeds
from ..errors import InputError
from ..filters import run as filtering
from ..filters.base import Measurement
from ..io import atomic_output, binary_stdout, check_output, make_output_dir
from ..logs import schema as S
from ..logs.reader import Step, open_log
from ..logs.writer import LogWriter
from ..scenario import apply_overrides, filter_params, load_scenario, validate
from .parallel import run_parallel


# Steps read, filtered and written at a time: each of the three runs over a block with its code and data
# still in the caches, a sixth less time a step than step by step (docs/benchmarks.md, "Log I/O").
BLOCK_STEPS = 64


@dataclass(frozen=True)
class LocalizeSpec:
    """What to run: filters, start, seed (None: the log's), the scenario and its overrides (``--set``)."""

    filters: tuple = ("hybrid",)
    init: str = "known"
    seed: int | None = None
    scenario_path: str | None = None
    overrides: tuple = ()
    particles_topic: int = 0  # particles per step to log (0: none)
    smooth: bool = False  # also smoothed estimates (and the grid filter's Viterbi path)
    lag: int | None = None  # smoothing with a fixed lag of at least this many steps


def scenario_for(meta: dict, spec: LocalizeSpec, where: str) -> dict:
    """The scenario the filters take their parameters from: --scenario, else the log's; then the overrides."""
    if spec.scenario_path is not None:
        return load_scenario(spec.scenario_path, spec.overrides)
    sc = meta.get("scenario")
    if not isinstance(sc, dict):
        raise InputError("log metadata has no scenario; give one with --scenario", where)
    sc = validate(sc, where=f"{where}:scenario")
    return apply_overrides(sc, list(spec.overrides)) if spec.overrides else sc


def step_measurement(step: Step) -> Measurement:
    """The filters' view of a log step: its pipeloc.Measurement message."""
    m = step.measurement
    turn = m.get("turn")
    return Measurement(float(m["dx"]), float(m.get("bend", 0.0)), None if turn is None else float(turn), m["z"] == "node")


def localize_log(source, out_stream, spec: LocalizeSpec, name: str | None = None, progress=None) -> dict:
    """Read a log from ``source``, run the filters, write the log plus estimates to ``out_stream``.

    Returns a small summary (steps, filters, recoveries). ``progress(done, total)``
    is called every 100 steps when given.
    """
    reader = open_log(source, name)
    where = reader.path or "-"
    meta = reader.metadata
    scenario = scenario_for(meta, spec, where)
    seed = spec.seed if spec.seed is not None else int(meta.get("seed", 0))
    trajectory = int(meta.get("trajectory", 0))
    hmap = reader.believed_map
    pose = reader.start_pose(needed_by="--init known") if spec.init == "known" else None
    runs, record = {}, {}
    for fname in spec.filters:
        params = filter_params(scenario, fname)
        f = filtering.make(fname, hmap, params, seeds.rng(seeds.localize_filter(seed, fname, trajectory)))
        runs[fname] = filtering.start(f, spec.init, pose)
        record[fname] = {"particles": params.particles, "init": spec.init, "seed": seed, "trajectory": trajectory,
                         "params": asdict(params)}
    out_meta = {k: v for k, v in meta.items() if k not in ("format", "format_version", "maps")}
    out_meta["localize"] = {**meta.get("localize", {}), **record}
    # This run's filters replace their own earlier estimates in the log; other filters' pass through.
    replaced = tuple(t for f in spec.filters for t in (S.estimate_topic(f), f"/estimate/{f}/", S.events_topic(f),
                                                        f"/events/{f}/"))
    smoothers = {}
    if spec.smooth or spec.lag is not None:
        smoothers = {fname: f.smoother(spec.lag, viterbi=spec.lag is None) for fname, f in runs.items()}
        for fname, sm in smoothers.items():
            record[fname]["smoothing"] = {"kinds": list(sm.kinds), "lag": spec.lag}
    kinds = [(fname, kind) for fname, sm in smoothers.items() for kind in sm.kinds]
    total = int(meta.get("steps", 0)) or None
    n_steps = 0
    pending: deque = deque()  # steps waiting for their smoothed estimates: [index, step, estimates, particles, smoothed]
    with LogWriter(out_stream, out_meta, reader.true_map_bytes, reader.believed_map_bytes) as w:

        def copy_preamble():
            w.copy_raw([r for r in reader.preamble if not r.topic.startswith(replaced)])

        def write(step, estimates, parts, smoothed, events):
            if step.leading:
                w.copy_raw(step.leading)  # a recording's own topics, logged since the step before
            w.write_step(step.measurement, step.truth, step.time_ns, step.encoded)
            if step.raw:
                w.copy_raw([r for r in step.raw if not r.topic.startswith(replaced)])
            t = step.step
            for fname, est in estimates.items():
                w.write_estimate_json(fname, t, est.to_json(t), est.gx, est.gy, est.theta, parts.get(fname))
            for fname, kind, detail in events:
                w.write_event(fname, t, kind, detail)
            for fname, kind in kinds:
                e = smoothed[(fname, kind)]
                w.write_estimate_json(f"{fname}.{kind}", t, e.to_json(t), e.gx, e.gy, e.theta)

        def particles(estimates):
            return {f: runs[f].particles_xyt(spec.particles_topic) for f in estimates} if spec.particles_topic else {}

        def events_of(estimates):
            out = []  # a loop, not a comprehension: it runs every step and is nearly always empty
            for f in estimates:
                for kind, detail in runs[f].events:
                    out.append((f, kind, detail))
            return out

        if not smoothers:  # each block of steps is written as soon as its estimates are made
            steps, filters = reader.steps(), list(runs.values())
            with_parts, none = bool(spec.particles_topic), {}
            while block := list(islice(steps, BLOCK_STEPS)):
                done = []
                for step, estimates in filtering.track(runs, block, step_measurement):
                    # a filter's events are those of its last step: read now, before the next (nearly always none)
                    events = ()
                    for f in filters:  # a loop, not any(): it runs every step
                        if f.events:
                            events = events_of(estimates)
                            break
                    done.append((step, estimates, particles(estimates) if with_parts else none, events))
                for step, estimates, parts, events in done:
                    if n_steps == 0:  # messages at time 0 are read with the first step
                        copy_preamble()
                    write(step, estimates, parts, None, events)
                    n_steps += 1
                    if progress is not None and n_steps % 100 == 0:
                        progress(n_steps, total)
        else:  # each step waits for its smoothed estimates
            for step, estimates, ready in filtering.track_smoothed(runs, reader.steps(), step_measurement, smoothers):
                if step is not filtering.END:
                    if n_steps == 0:
                        copy_preamble()
                    pending.append([n_steps, step, estimates, particles(estimates), {}, events_of(estimates)])
                    n_steps += 1
                first = pending[0][0] if pending else 0
                for fname, kind, i, e in ready:
                    pending[i - first][4][(fname, kind)] = e
                while pending and len(pending[0][4]) == len(kinds):
                    _, st, est, parts, smoothed, events = pending.popleft()
                    write(st, est, parts, smoothed, events)
                if progress is not None and n_steps % 100 == 0 and step is not filtering.END:
                    progress(n_steps, total)
        if n_steps == 0:
            copy_preamble()
        w.copy_raw(reader.trailer)
    if progress is not None:
        progress(n_steps, n_steps)
    return {"steps": n_steps, "filters": {fname: {"recoveries": int(f.n_recoveries)} for fname, f in runs.items()}}


def localize_to(source, output, spec: LocalizeSpec, force: bool = False, name: str | None = None, progress=None) -> dict:
    """One log into one output: a file (atomically) or ``-`` for stdout."""
    if output == "-":
        out = binary_stdout()
        summary = localize_log(source, out, spec, name=name, progress=progress)
        out.flush()
        return summary
    with atomic_output(output, force) as f:
        return localize_log(source, f, spec, name=name, progress=progress)


@dataclass(frozen=True)
class _ManyContext:
    spec: LocalizeSpec
    force: bool


def _localize_one(ctx: _ManyContext, job: tuple[str, str]) -> dict:
    src, dst = job
    with atomic_output(dst, ctx.force) as f:
        return localize_log(src, f, ctx.spec)


def localize_many(logs, out_dir: Path, spec: LocalizeSpec, force: bool = False, workers=None, progress=None) -> list[Path]:
    """Each LOG into ``OUT/<its file name>``, in parallel processes; everything is checked before any work."""
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", out_dir)
    names = [Path(p).name for p in logs]
    if len(set(names)) != len(names):
        raise InputError("several LOGs share a file name; they would overwrite each other in the output directory")
    for p in logs:
        if not Path(p).is_file():
            raise InputError("no such file", p)
    if not out_dir.parent.is_dir():
        raise InputError("folder does not exist", out_dir.parent)
    make_output_dir(out_dir)
    dsts = [out_dir / n for n in names]
    for dst in dsts:  # refuse before any work is done
        check_output(dst, force)
    run_parallel(_localize_one, [(str(p), str(d)) for p, d in zip(logs, dsts)], workers,
                 context=_ManyContext(spec, force), progress=progress)
    return dsts
