"""The batched terminal simulator as a ``gymnasium.vector.VectorEnv`` (same-step auto-reset)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from skydock.config import SkydockConfig
from skydock.envs.spaces import action_space, observation_space
from skydock.rng import SEED_SPACE_TRAIN
from skydock.sim.worlds import make_world


class TerminalRecoveryVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` terminal-recovery environments stepped as one batch.

    ``world``: ``"terminal"`` (the batched numpy simulator) or ``"rigid"`` (MuJoCo).

    Ended environments are reset in the same step: ``infos["final_obs"]`` (object array,
    mask ``infos["_final_obs"]``) holds their last observation and ``infos["outcome"]``
    their outcome code (:class:`~skydock.sim.outcomes.Outcome`, 0 while running).
    ``infos["reward_terms"]`` has every reward term per environment.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}  # noqa: RUF012  (gymnasium declares it an instance variable)

    def __init__(
        self,
        num_envs: int,
        cfg: SkydockConfig | None = None,
        difficulty: float = 1.0,
        seed_space: int = SEED_SPACE_TRAIN,
        track_stats: bool = False,
        world: str = "terminal",
    ) -> None:
        self.num_envs = num_envs
        self.cfg = cfg if cfg is not None else SkydockConfig()
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.sim = make_world(
            world, num_envs, self.cfg, 0, seed_space, difficulty, auto_reset=True, track_stats=track_stats
        )

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, list):
            seed = seed[0]
        if options and "difficulty" in options:
            self.sim.set_difficulty(float(options["difficulty"]))
        return self.sim.reset(seed=seed), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        res = self.sim.step(actions)
        infos: dict[str, Any] = {"reward_terms": res.reward_terms, "outcome": res.outcome}
        if res.done_rows.size:
            final = np.full(self.num_envs, None, dtype=object)
            mask = np.zeros(self.num_envs, dtype=bool)
            for i in res.done_rows:
                final[i] = res.final_obs[i].copy()
            mask[res.done_rows] = True
            infos["final_obs"], infos["_final_obs"] = final, mask
        return res.obs.copy(), res.reward.astype(np.float64), res.terminated, res.truncated, infos

    def set_difficulty(self, difficulty: float) -> None:
        self.sim.set_difficulty(difficulty)

    def close_extras(self, **kwargs: Any) -> None:
        self.sim.close()
