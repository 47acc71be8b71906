"""Deterministic batched episodes of any controller (one episode per row, no auto-reset)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from skydock.config import SkydockConfig
from skydock.sim.worlds import make_world


def run_episodes(
    act: Callable[[np.ndarray], np.ndarray],
    cfg: SkydockConfig,
    n_episodes: int,
    seed: int,
    seed_space: int,
    difficulty: float = 1.0,
    record: bool = False,
    world: str = "terminal",
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Run ``n_episodes`` episodes in one batch of ``world`` (``terminal`` or ``rigid``) until all end.

    Returns the per-episode table (``EPISODE_FIELDS``, in row order) and, if
    ``record``, the transitions of every row while it ran: ``obs`` (T, N, 12),
    ``reward`` (T, N), ``alive`` (T, N) bool.
    """
    sim = make_world(world, n_episodes, cfg, seed, seed_space, difficulty, auto_reset=False)
    obs = sim.reset()
    table: dict[str, np.ndarray] = {}
    trace: dict[str, list[np.ndarray]] = {"obs": [], "action": [], "reward": [], "alive": []}
    for _ in range(sim.max_steps):
        alive = ~sim.ended
        a = act(obs)
        res = sim.step(a)
        if record:
            trace["obs"].append(obs)
            trace["action"].append(np.asarray(a, dtype=np.float32))
            trace["reward"].append(res.reward)
            trace["alive"].append(alive)
        for k, v in res.episodes.items():
            table.setdefault(k, np.full(n_episodes, np.nan))[res.done_rows] = v
        obs = res.obs
        if sim.ended.all():
            break
    sim.close()
    return table, {k: np.stack(v) for k, v in trace.items()} if record else {}
