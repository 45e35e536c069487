"""The demo: simulate a few trajectories on the bundled L-Town map, localize and score them.

Each trajectory is one job (simulate, then localize through the same flows
as the commands), run in parallel processes; the scores are computed from
the logs the jobs wrote, as ``pipeloc score`` would.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..io import atomic_output
from ..network.bundled import bundled_map
from ..scenario import load_scenario
from .localize import LocalizeSpec, localize_log
from .parallel import run_parallel, worker_count
from .score import score_log
from .simulate import world_from_bytes, write_trajectory

DEMO_FILTERS = ("hybrid", "continuous")


@dataclass(frozen=True)
class _Context:
    map_bytes: bytes
    scenario: dict
    out_dir: Path
    spec: LocalizeSpec
    warm: "_WarmUp | None" = field(default=None, compare=False, repr=False)
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    def world(self):
        if "world" not in self.cache:
            self.cache["world"] = world_from_bytes(self.map_bytes, self.scenario)
        return self.cache["world"]


def _paths(out_dir: Path, j: int) -> tuple[Path, Path]:
    name = f"traj-{j:04d}.mcap"
    return out_dir / "logs" / name, out_dir / "estimates" / name


# The warm-up's parts (each the kernels one run of a throwaway filter compiles), and which worker runs which, in
# order: each worker's parts take about half the compiling (docs/benchmarks.md, "The demo's warm-up: parts by
# worker"). A part that runs another's kernels waits for that part (_NEEDS), which the other worker runs first,
# so that no kernel is compiled by both.
_PARTS = ("hybrid steps", "continuous", "hybrid estimate", "hybrid detections", "median particle")
_ORDERS = (("hybrid estimate", "hybrid detections", "median particle"), ("hybrid steps", "continuous"))
_NEEDS = {"hybrid detections": "hybrid steps"}  # the detections' steps run the steps' kernels
_WAIT_S = 300.0  # at most, for another worker's part: a worker that fails stops the demo anyway


class _WarmUp:
    """The workers' shared state of the warm-up: the next worker's rank, and an event per part once its
    kernels are compiled (and cached, for the other workers to load)."""

    def __init__(self):
        import multiprocessing

        mp = multiprocessing.get_context()  # the pool's: run_parallel's ProcessPoolExecutor uses the default
        self._next = mp.Value("i", 0)
        self._done = {p: mp.Event() for p in _PARTS}

    def rank(self) -> int:
        with self._next.get_lock():
            r = self._next.value
            self._next.value = r + 1
        return r

    def mark(self, part: str) -> None:
        self._done[part].set()

    def wait(self, part: str) -> None:
        self._done[part].wait(_WAIT_S)


def _compile_first(ctx: _Context) -> None:
    """Compile the filters' kernels by running throwaway filters for a few steps on a small map, the parts
    of it split between two workers (_ORDERS), before the job's own filters run.

    The compiled kernels (:mod:`pipeloc_cli.jit`) are cached on disk. On a fresh install every worker would
    compile the same kernels at the same moment, each for itself; here each compiles its own half and waits
    for the other's, which it then loads from the cache. With one worker it compiles every part in turn;
    workers past the second wait for the two. Each filter has a generator of its own: the demo's results do
    not depend on this.
    """
    import numpy as np

    from ..filters import run as filtering
    from ..filters.base import Measurement
    from ..filters.median import median_particle
    from ..network.model import HybridMap
    from ..scenario import filter_params
    from .simulate import simulate_in_memory

    if "warm" in ctx.cache:
        return
    ctx.cache["warm"] = True
    warm = ctx.warm
    rank = warm.rank() if warm is not None else 0
    alone = warm is None  # one worker: run_demo gives no shared state
    parts = _PARTS if alone else _ORDERS[rank] if rank < len(_ORDERS) else ()
    # A 3 x 3 block grid of 40 m links with a dead end: junctions, corners and a turn back.
    xy = [(40.0 * i, 40.0 * k) for k in range(3) for i in range(3)] + [(120.0, 0.0)]
    links = [(a, a + 1) for a in range(9) if a % 3 < 2] + [(a, a + 3) for a in range(6)] + [(2, 9)]
    hmap = HybridMap.from_parts(xy, [u for u, _ in links], [v for _, v in links])
    start, meas, _ = simulate_in_memory(hmap, ctx.scenario, np.random.default_rng(0), 60)

    def started(name):
        return filtering.start(filtering.make(name, hmap, filter_params(ctx.scenario, name), np.random.default_rng(0)),
                               "known", start)

    def steps(name, ms, estimate=True):
        f = started(name)
        if not estimate:  # every path of HybridFilter.step ends in _estimate_step: the estimate's kernels stay out
            f._estimate_step = lambda ll: None
        for m in ms:
            f.step(m)

    run = {
        "hybrid steps": lambda: steps("hybrid", [Measurement(m.dx, m.bend) for m in meas], estimate=False),
        "continuous": lambda: steps("continuous", meas),
        # a few distinct particles' median, whole (its every total): the continuous steps may not reach it
        "median particle": lambda: median_particle(np.zeros((2, 2))),
        "hybrid estimate": lambda: started("hybrid").estimate(),
        "hybrid detections": lambda: steps("hybrid", meas, estimate=False),
    }
    for part in parts:
        if not alone and part in _NEEDS:
            warm.wait(_NEEDS[part])
        try:
            run[part]()
        finally:  # marked even where it failed (the job fails, and the demo with it): no worker waits for it
            if not alone:
                warm.mark(part)
    if not alone:
        for part in _PARTS:
            warm.wait(part)


def _demo_job(ctx: _Context, j: int) -> Path:
    """Simulate trajectory j and localize it: one log with truth and estimates."""
    _compile_first(ctx)
    raw, est = _paths(ctx.out_dir, j)
    with atomic_output(raw, force=True) as f:
        write_trajectory(f, ctx.world(), j)
    with atomic_output(est, force=True) as f:
        localize_log(raw, f, ctx.spec)
    return est


def run_demo(out_dir: Path, trajectories: int, steps: int, seed: int, workers=None, progress=None) -> dict:
    """Simulate, localize and score; returns {"map": path, "estimates": [paths], "scores": [score_log dicts]}.

    ``out_dir/logs`` and ``out_dir/estimates`` are made, and a previous run's
    ``traj-*.mcap`` files there removed, so runs never mix.
    """
    map_path = bundled_map()
    scenario = load_scenario(None)
    scenario["seed"], scenario["steps"] = int(seed), int(steps)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", out_dir)
    for sub in ("logs", "estimates"):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
        for old in (out_dir / sub).glob("traj-*.mcap"):
            old.unlink()
    n_workers = worker_count(workers, trajectories)
    ctx = _Context(map_path.read_bytes(), scenario, out_dir, LocalizeSpec(filters=DEMO_FILTERS),
                   _WarmUp() if n_workers > 1 else None)
    est = run_parallel(_demo_job, range(trajectories), workers, context=ctx, progress=progress)
    return {"map": map_path, "estimates": est, "scores": [score_log(p, baseline=True) for p in est]}
