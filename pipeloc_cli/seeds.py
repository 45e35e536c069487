"""Every seed scheme of pipeloc, in one place (docs/log-format.md "Seeds", docs/sweeps.md "Seeds").

Each random stream is a ``numpy.random.SeedSequence`` whose entropy names
what it is for, so streams never overlap and an output depends only on the
seeds the user gave:

- :func:`simulated_trajectory`: trajectory ``j`` of ``pipeloc simulate --seed S``
  is ``SeedSequence(S, spawn_key=(j,))``, which equals
  ``SeedSequence(S).spawn(K)[j]`` for any ``K > j``: ``traj-0000.mcap`` of any
  run is the single trajectory of the same seed, byte for byte.
- :func:`localize_filter`: filter NAME on a log of seed S and trajectory j
  draws from ``SeedSequence([S, j, crc32(NAME)])``: independent of the robot,
  of the other filters and of the other trajectories of the seed.
- :func:`sensor_streams`: the raw sensor streams of ``pipeloc simulate --ros2``
  for trajectory ``j`` of seed S draw what the log does not hold (the gyro's
  reading of a turn at a node passed undetected) from
  ``SeedSequence([S, j, crc32("sensor streams")])``, so the robot's own
  draws, and its log, are those of ``pipeloc simulate``.
- :func:`sweep_trajectory` and :func:`sweep_filter`: a sweep's trajectory j of
  a condition draws from ``SeedSequence([S, crc32(world), j])``, *world* being
  the canonical text of what the simulation depends on; its filter runs from
  ``SeedSequence([S, crc32(world), j, crc32(NAME), M])``, so every particle
  count M has its own stream.
"""

from __future__ import annotations

import zlib

import numpy as np


def _crc(name: str) -> int:
    return zlib.crc32(name.encode())


def simulated_trajectory(seed: int, j: int) -> np.random.SeedSequence:
    """Trajectory j of ``pipeloc simulate``: SeedSequence(seed).spawn(K)[j], for any K > j."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(j),))


def localize_filter(seed: int, name: str, trajectory: int = 0) -> np.random.SeedSequence:
    """Filter ``name`` of ``pipeloc localize`` on trajectory ``trajectory`` of seed ``seed``."""
    return np.random.SeedSequence([int(seed), int(trajectory), _crc(name)])


def sensor_streams(seed: int, j: int) -> np.random.SeedSequence:
    """The raw sensor streams of trajectory j of ``pipeloc simulate --ros2`` (beyond what the robot draws)."""
    return np.random.SeedSequence([int(seed), int(j), _crc("sensor streams")])


def sweep_trajectory(seed: int, world_crc: int, j: int) -> np.random.SeedSequence:
    """Trajectory j of a sweep condition whose world hashes to ``world_crc``."""
    return np.random.SeedSequence([int(seed), int(world_crc), int(j)])


def sweep_filter(seed: int, world_crc: int, j: int, name: str, particles: int) -> np.random.SeedSequence:
    """The run of filter ``name`` at ``particles`` particles on a sweep trajectory."""
    return np.random.SeedSequence([int(seed), int(world_crc), int(j), _crc(name), int(particles)])


def rng(seq: np.random.SeedSequence) -> np.random.Generator:
    return np.random.default_rng(seq)
