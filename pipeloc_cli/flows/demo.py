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


def _demo_job(ctx: _Context, j: int) -> Path:
    """Simulate trajectory j and localize it: one log with truth and estimates."""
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
