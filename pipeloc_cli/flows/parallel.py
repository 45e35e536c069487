"""Worker processes shared by every flow that runs many jobs.

``run_parallel`` runs ``fn(context, item)`` for each item in worker processes
(or in this process with one worker) and returns the results in item order,
so the outcome never depends on scheduling. ``context`` (the map's bytes, the
scenario, ...) is sent to each worker once, not with every job. A failing job
stops the others at once: queued jobs are dropped, running ones get SIGTERM,
which unwinds like Ctrl-C so their atomic outputs remove their temporary files.

Workers die with their parent, whatever kills it (SIGKILL included): on Linux
the kernel sends them SIGTERM when it goes (``PR_SET_PDEATHSIG``), and a
watchdog thread in each worker checks that the parent is still there
(elsewhere, and for a parent that died before the worker was set up). So a
killed sweep or localize leaves no idle worker behind, and its lock is free
for the resume at once (the lock file is the parent's alone: io.exclusive_lock).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from ..io import close_own_parts

WATCH_EVERY_S = 0.5  # the watchdog's period
GRACE_S = 5.0  # after SIGTERM, time for a worker to remove its temporary files before it is cut short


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


_CONTEXT = {}  # per worker process: the context of the pool it belongs to


def _die_with_parent(parent: int) -> None:
    """SIGTERM this worker when its parent ends; then exit even if the worker is stuck."""
    ppid = os.getppid()  # the pool's process (or the fork server that made this worker)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG: Linux only
    except (OSError, AttributeError, TypeError):
        pass

    def gone() -> bool:
        if os.getppid() != ppid:
            return True  # reparented: the parent is gone
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            return True
        except OSError:
            pass
        return False

    def watch():
        while not gone():
            time.sleep(WATCH_EVERY_S)
        os.kill(os.getpid(), signal.SIGTERM)  # unwind: atomic outputs remove their temporary files
        time.sleep(GRACE_S)
        # The main thread did not unwind in time (stuck in a long call, or it swallowed the termination inside a
        # finalizer and went on): remove them here, and let it make no more before the exit.
        close_own_parts()
        os._exit(128 + signal.SIGTERM)

    if gone():  # the parent died before prctl could take effect
        os._exit(128 + signal.SIGTERM)
    threading.Thread(target=watch, name="pipeloc-parent-watchdog", daemon=True).start()


def _init_worker(context, parent: int):
    signal.signal(signal.SIGTERM, on_sigterm)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    _die_with_parent(parent)
    _CONTEXT["ctx"] = context


def _call_in_worker(fn, item):
    try:
        return fn(_CONTEXT["ctx"], item)
    except SystemExit as e:
        # Terminated: its temporary files are gone (and any that a termination landing as one was being
        # opened left, removed here); leave now rather than take the next queued job.
        close_own_parts()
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


def worker_count(workers: int | None, n_items: int) -> int:
    """The number of worker processes run_parallel starts for ``n_items`` jobs (1: it runs them in this process)."""
    return max(1, min(workers or os.cpu_count() or 1, n_items or 1))


def run_parallel(fn, items, workers: int | None = None, context=None, progress=None, on_done=None) -> list:
    """``[fn(context, item) for item in items]`` in worker processes, results in item order.

    ``progress(n_done)`` after each job; ``on_done(item, result)`` in this
    process as each job completes (in completion order), for results that
    must be saved as they come. A few jobs per worker are queued at a time,
    not all, so that stopping has little to cancel.
    """
    items = list(items)
    workers = worker_count(workers, len(items))
    results = [None] * len(items)
    if workers == 1:
        for i, item in enumerate(items):
            results[i] = fn(context, item)
            if on_done is not None:
                on_done(item, results[i])
            if progress is not None:
                progress(i + 1)
        return results
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(context, os.getpid()))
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
