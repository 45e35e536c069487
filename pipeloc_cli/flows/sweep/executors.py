"""Where a sweep's jobs run: local worker processes (the default) or a Dask distributed cluster.

Both call ``on_done(job, rows)`` in this process as each job completes, in
completion order; the results file makes the outcome independent of it.
"""

from __future__ import annotations

import os
import zlib

from ...errors import PipelocError
from ..parallel import run_parallel
from .job import JobContext, run_job
from .spec import Job, _canonical


def _job(ctx: JobContext, job: Job):
    return job, run_job(ctx, job)


def run_local(ctx: JobContext, jobs: list[Job], workers: int, on_done) -> None:
    run_parallel(_job, jobs, workers, context=ctx, on_done=lambda job, r: on_done(*r))


def dask_client(address, workers: int | None = None):
    """A dask.distributed Client for ADDRESS (``local``: a LocalCluster of ``workers`` processes); clear errors."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise PipelocError("--dask needs Dask distributed, an optional dependency: pip install 'pipeloc[dask]'") from None
    if address == "local":
        # One thread per process: a filter step is mostly Python, which holds the GIL.
        return Client(processes=True, n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, dashboard_address=None)
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise PipelocError(f"cannot connect to the Dask scheduler: {e}", f"--dask {address}") from None


def run_dask(ctx: JobContext, jobs: list[Job], client, on_done) -> None:
    from dask.distributed import as_completed

    [ctx_f] = client.scatter([ctx], broadcast=True)
    tag = f"{zlib.crc32(_canonical([ctx.map_hash, sorted(ctx.scenarios), ctx.seed, ctx.steps]).encode()):08x}"
    futs = [client.submit(_job, ctx_f, job, key=f"pipeloc-sweep-{tag}-{job.key}-{job.trajectory}", pure=False) for job in jobs]
    try:
        for fut in as_completed(futs):
            on_done(*fut.result())
    finally:
        client.cancel(futs)
