"""Sweeps: the paper's experiment (section V, Fig. 4) over a grid of scenarios (docs/sweeps.md).

The package's modules, in the order data flows through them:

- :mod:`.spec`: the sweep file, read and checked into a :class:`~.spec.Sweep`;
- :mod:`.job`: one job, a trajectory simulated once and every filter x particle count run on it;
- :mod:`.executors`: where jobs run (local processes, Dask);
- :mod:`.results`: the sweep directory, ``results.csv`` and ``sweep.yaml``;
- :mod:`.summary`: medians per cell, and a sweep directory read back (plots).

:func:`run_sweep` ties them: every job not yet in the results is run and its
rows appended as it completes. A run's result depends only on the sweep file
and its seed (:mod:`pipeloc_cli.seeds`): not on the executor, the number of
workers or the order jobs finish in.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError, ScenarioError
from ...io import new_output_dir
from ...network.mapfile import read_map
from ...sim import robot
from ...values import get_dotted
from .executors import dask_client, run_dask, run_local
from .job import JobContext
from .results import LOCK, RESULTS, RUN_COLUMNS, _cell, append_rows, prepare_dir, read_results, run_key, sweep_lock
from .spec import Sweep, load_sweep

__all__ = ["Sweep", "SweepRun", "load_sweep", "run_sweep"]


@dataclass
class SweepRun:
    """What :func:`run_sweep` did."""

    out_dir: Path
    jobs_total: int
    jobs_skipped: int
    jobs_run: int = 0
    rows_written: int = 0
    seconds: float = 0.0
    rows: list = field(default_factory=list)  # every row of results.csv at the end


def run_sweep(sweep: Sweep, out_dir, workers: int | None = None, dask=None, force: bool = False, progress=None) -> SweepRun:
    """Run every job of the sweep not yet in DIR/results.csv; append rows as jobs complete.

    ``workers``: local processes (default: all cores; 1 runs in this process).
    ``dask``: a scheduler address, ``"local"``, or a dask.distributed Client;
    then the jobs run on that cluster. ``progress(done, total)`` is called
    after each job of this run.

    Everything that can be checked is checked before anything is written
    (start poses, the map, the Dask scheduler); the directory's lock is taken
    before anything in it is changed. A run that fails or is stopped before
    its first row removes what it created.
    """
    _check_starts(sweep)
    try:
        map_bytes = Path(sweep.map_path).read_bytes()
    except OSError as e:
        raise InputError(f"cannot read the map: {e.strerror or e}", sweep.map_path) from None
    client = None
    if dask is not None:
        client = dask_client(dask, workers) if isinstance(dask, str) else dask
    try:
        out, new_dir = new_output_dir(out_dir)
        made: list[Path] = [] if (out / LOCK).exists() else [out / LOCK]
        run = SweepRun(out_dir=out, jobs_total=0, jobs_skipped=0)
        try:
            with sweep_lock(out):
                prepare_dir(sweep, out, force, made)
                _run(sweep, out, map_bytes, run, workers, client, progress)
        except BaseException:
            if run.rows_written == 0:
                _undo(made, out, new_dir)
            raise
    finally:
        if client is not None and client is not dask:
            client.close()
    run.rows = read_results(out, sweep.columns)
    return run


def _run(sweep: Sweep, out: Path, map_bytes: bytes, run: SweepRun, workers, client, progress) -> None:
    results = out / RESULTS
    columns = sweep.columns
    done = {run_key(r) for r in read_results(out, columns)}
    jobs = sweep.jobs()
    todo = [job for job in jobs if any(k not in done for k in sweep.runs_of(*job))]
    run.jobs_total, run.jobs_skipped = len(jobs), len(jobs) - len(todo)
    by_key: dict = {}
    for c in sweep.conditions:
        by_key.setdefault(c.job_key, []).append(c)
    ctx = JobContext(
        map_bytes=map_bytes,
        map_hash=sweep.map_hash,
        scenarios={k: cs[0].scenario for k, cs in by_key.items()},
        world_crcs={k: cs[0].world_crc for k, cs in by_key.items()},
        seed=sweep.seed,
        steps=sweep.steps,
        filters=sweep.filters,
        particles=sweep.particles,
        init=sweep.init,
        threshold_m=sweep.threshold_m,
    )
    t0 = time.perf_counter()

    def on_done(job, out_rows):
        rows = []
        for c in by_key[job.key]:
            axis = [_cell(get_dotted(c.scenario, a)) for a in sweep.axis_keys]
            for r in out_rows:
                ident = (c.panel, c.label, r["filter"], r["particles"], job.trajectory)
                if ident in done:
                    continue
                rows.append([c.panel, c.label, *axis, r["filter"], r["particles"], job.trajectory]
                            + [_cell(r[k]) for k in RUN_COLUMNS[3:]])
                done.add(ident)
        append_rows(results, rows)  # opened only now: no worker process ever inherits it
        run.rows_written += len(rows)
        run.jobs_run += 1
        if progress is not None:
            progress(run.jobs_run, len(todo))

    if progress is not None:
        progress(0, len(todo))
    if todo:
        if client is None:
            run_local(ctx, todo, max(1, min(workers or os.cpu_count() or 1, len(todo))), on_done)
        else:
            run_dask(ctx, todo, client, on_done)
    run.seconds = time.perf_counter() - t0


def _undo(made: list[Path], out: Path, new_dir: bool) -> None:
    """Remove what a run that wrote no row created (its files, its lock file), and the directory if it made it."""
    for p in made:
        with contextlib.suppress(OSError):
            p.unlink()
    if new_dir:
        with contextlib.suppress(OSError):
            out.rmdir()


def _check_starts(sweep: Sweep):
    """A fixed start the map lacks is the user's mistake: report it before any work."""
    fixed = [c for c in sweep.conditions if c.scenario["start"] != "random"]
    if fixed:
        m = read_map(sweep.map_path)
        for c in fixed:
            try:
                robot.draw_start(m, c.scenario, np.random.default_rng(0))
            except ScenarioError as e:
                raise ScenarioError(f"panel {c.panel!r}, condition {c.label!r}: {e.what}", sweep.path) from None
