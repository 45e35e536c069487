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
from .parallel import run_parallel
from .score import score_log
from .simulate import world_from_bytes, write_trajectory

DEMO_FILTERS = ("hybrid", "continuous")


@dataclass(frozen=True)
class _Context:
    map_bytes: bytes
    scenario: dict
    out_dir: Path
    spec: LocalizeSpec
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    def world(self):
        if "world" not in self.cache:
            self.cache["world"] = world_from_bytes(self.map_bytes, self.scenario)
        return self.cache["world"]


def _paths(out_dir: Path, j: int) -> tuple[Path, Path]:
    name = f"traj-{j:04d}.mcap"
    return out_dir / "logs" / name, out_dir / "estimates" / name


def _compile_first(ctx: _Context, j: int) -> None:
    """Run the filters for a few steps on a small map, job j's filter's estimate first.

    The filters' compiled kernels (:mod:`pipeloc_cli.jit`) are cached on disk. On a fresh install
    every worker would compile the same kernels at the same moment, each for itself; started on
    different filters, the workers compile different kernels at once and load the rest from the cache
    as the other worker writes them. The worker that begins with the other filter's estimate steps the
    hybrid filter without its estimate at first: the hybrid estimate's mode kernels are the largest to
    compile (docs/benchmarks.md, "The hybrid filter's node detections in kernels"), and the other
    worker is compiling them. Each filter has a generator of its own here: the demo's results do not
    depend on this.
    """
    import numpy as np

    from ..filters import run as filtering
    from ..filters.hybrid import HybridFilter
    from ..network.model import HybridMap
    from ..scenario import filter_params
    from .simulate import simulate_in_memory

    if "warm" in ctx.cache:
        return
    ctx.cache["warm"] = True
    # A 3 x 3 block grid of 40 m links with a dead end: junctions, corners and a turn back.
    xy = [(40.0 * i, 40.0 * k) for k in range(3) for i in range(3)] + [(120.0, 0.0)]
    links = [(a, a + 1) for a in range(9) if a % 3 < 2] + [(a, a + 3) for a in range(6)] + [(2, 9)]
    hmap = HybridMap.from_parts(xy, [u for u, _ in links], [v for _, v in links])
    start, meas, _ = simulate_in_memory(hmap, ctx.scenario, np.random.default_rng(j), 60)
    names = ctx.spec.filters[j % len(ctx.spec.filters):] + ctx.spec.filters[: j % len(ctx.spec.filters)]

    def started(name):
        return filtering.start(filtering.make(name, hmap, filter_params(ctx.scenario, name), np.random.default_rng(j)),
                               "known", start)

    # Job j's filter's estimate first (the hybrid filter's is its largest kernel, which every step needs), then
    # every filter's steps from the next one on: while one worker compiles an estimate, the other compiles
    # another filter's step.
    started(names[0]).estimate()
    for k, name in enumerate(names[1:] + names[:1]):
        f = started(name)
        if k == 0 and isinstance(f, HybridFilter):
            # The hybrid filter's steps without their estimate (every one ends in _estimate_step), whose kernels
            # the worker that began with it is compiling: else both compile the largest kernels at once.
            f._estimate_step = lambda ll: None
        for m in meas:
            f.step(m)


def _demo_job(ctx: _Context, j: int) -> Path:
    """Simulate trajectory j and localize it: one log with truth and estimates."""
    _compile_first(ctx, j)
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
    ctx = _Context(map_path.read_bytes(), scenario, out_dir, LocalizeSpec(filters=DEMO_FILTERS))
    est = run_parallel(_demo_job, range(trajectories), workers, context=ctx, progress=progress)
    return {"map": map_path, "estimates": est, "scores": [score_log(p, baseline=True) for p in est]}
