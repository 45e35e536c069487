"""Worker processes and progress bars shared by the commands that run many jobs.

``run_parallel`` runs ``fn(item)`` for each item in worker processes (or in
this process with one worker) and returns the results in item order, so the
outcome never depends on scheduling. A failing job stops the others at
once: queued jobs are dropped, running ones get SIGTERM, which unwinds
like Ctrl-C so their atomic outputs remove their temporary files.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait


def on_sigterm(signum, frame):
    # A terminated run unwinds like Ctrl-C, so atomic_output removes its temp file;
    # a second SIGTERM (the pool stopping its workers) must not cut that short.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def sigterm_unwinds():
    old = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def progress_bar(total: int | None, label: str):
    """A rich progress bar on stderr when it is a terminal; a no-op callback otherwise.

    Yields ``update(done, total=None)``.
    """
    if not sys.stderr.isatty():
        yield lambda done, total=None: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=True
    ) as bar:
        task = bar.add_task(label, total=total)

        def update(done, new_total=None):
            if new_total is not None:
                bar.update(task, total=new_total)
            bar.update(task, completed=done)

        yield update


def _init_worker(initializer, initargs):
    signal.signal(signal.SIGTERM, on_sigterm)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    if initializer is not None:
        initializer(*initargs)


def _call_in_worker(fn, item):
    try:
        return fn(item)
    except SystemExit as e:
        # Terminated: its temporary files are gone; leave now rather than take the next queued job.
        os._exit(e.code if isinstance(e.code, int) else 1)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop at once: queued jobs are dropped, running ones get SIGTERM and remove their temporary files."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(5)


def run_parallel(fn, items, workers: int | None = None, initializer=None, initargs=(), progress=None, on_done=None) -> list:
    """``[fn(item) for item in items]`` in worker processes, results in item order.

    ``progress(n_done)`` after each job; ``on_done(item, result)`` in this
    process as each job completes (in completion order), for results that
    must be saved as they come. A few jobs per worker are queued at a time,
    not all, so that stopping has little to cancel.
    """
    items = list(items)
    workers = max(1, min(workers or os.cpu_count() or 1, len(items) or 1))
    results = [None] * len(items)
    if workers == 1:
        if initializer is not None:
            initializer(*initargs)
        for i, item in enumerate(items):
            results[i] = fn(item)
            if on_done is not None:
                on_done(item, results[i])
            if progress is not None:
                progress(i + 1)
        return results
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(initializer, initargs))
    ok = False
    try:
        todo = iter(enumerate(items))
        index = {}

        def submit_next():
            nxt = next(todo, None)
            if nxt is not None:
                index[pool.submit(_call_in_worker, fn, nxt[1])] = nxt[0]

        for _ in range(2 * workers):
            submit_next()
        waiting = set(index)
        n_done = 0
        while waiting:
            done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
            for fut in done:
                i = index.pop(fut)
                results[i] = fut.result()  # re-raises a worker's error, PipelocError included
                if on_done is not None:
                    on_done(items[i], results[i])
                n_done += 1
                submit_next()
            waiting = set(index)
            if progress is not None:
                progress(n_done)
        ok = True
    finally:
        if ok:
            pool.shutdown(wait=True)
        else:
            stop_pool(pool)
    return results
