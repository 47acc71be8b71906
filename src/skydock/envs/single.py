"""A single terminal-recovery environment (a batch of one) as a ``gymnasium.Env``."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from skydock.config import SkydockConfig
from skydock.envs.spaces import action_space, observation_space
from skydock.rng import SEED_SPACE_TRAIN
from skydock.sim.outcomes import Outcome
from skydock.sim.terminal import TerminalRecoverySim


class TerminalRecoveryEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One child, one carrier; ``info`` carries the reward terms and, at the end, the outcome."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012  (gymnasium declares it an instance variable)

    def __init__(
        self, cfg: SkydockConfig | None = None, difficulty: float = 1.0, seed_space: int = SEED_SPACE_TRAIN
    ) -> None:
        self.cfg = cfg if cfg is not None else SkydockConfig()
        self.observation_space = observation_space()
        self.action_space = action_space()
        self._sim = TerminalRecoverySim(
            1, self.cfg, seed=0, seed_space=seed_space, difficulty=difficulty, auto_reset=False
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        first = self._np_random is None
        super().reset(seed=seed)
        if options and "difficulty" in options:
            self._sim.set_difficulty(float(options["difficulty"]))
        # A seed (or the first reset) re-seeds the simulator's streams; later resets continue them.
        sim_seed = int(self.np_random.integers(2**31)) if (seed is not None or first) else None
        obs = self._sim.reset(seed=sim_seed)
        return obs[0].copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        res = self._sim.step(np.asarray(action, dtype=np.float32).reshape(1, 3))
        info: dict[str, Any] = {"reward_terms": {k: float(v[0]) for k, v in res.reward_terms.items()}}
        terminated, truncated = bool(res.terminated[0]), bool(res.truncated[0])
        if terminated or truncated:
            info["outcome"] = Outcome(int(res.outcome[0])).label
            info["episode_stats"] = {k: float(v[0]) for k, v in res.episodes.items()}
        return res.obs[0].copy(), float(res.reward[0]), terminated, truncated, info

    def close(self) -> None:
        self._sim.close()
