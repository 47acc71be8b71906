"""Simulated worlds by name: the batched terminal simulator and the MuJoCo rigid-body world."""

from __future__ import annotations

from typing import Any

from skydock.config import SkydockConfig
from skydock.errors import SkydockError

WORLDS = ("terminal", "rigid")


def make_world(
    world: str,
    n_envs: int,
    cfg: SkydockConfig,
    seed: int,
    seed_space: int,
    difficulty: float = 1.0,
    auto_reset: bool = False,
    track_stats: bool = True,
) -> Any:
    """A world with the :class:`~skydock.sim.terminal.TerminalRecoverySim` interface."""
    if world == "terminal":
        from skydock.sim.terminal import TerminalRecoverySim

        return TerminalRecoverySim(n_envs, cfg, seed, seed_space, difficulty, auto_reset, track_stats)
    if world == "rigid":
        from skydock.sim.rigid.world import RigidRecoveryWorld

        return RigidRecoveryWorld(n_envs, cfg, seed, seed_space, difficulty, auto_reset, track_stats)
    raise SkydockError(f"unknown world {world!r}; choose from {', '.join(WORLDS)}")
