"""Adapter from a batched world (terminal simulator or MuJoCo rigid world) to stable-baselines3's ``VecEnv``.

An adapter, not a base class of the core: the worlds know nothing of SB3. Infos
carry ``terminal_observation`` and ``TimeLimit.truncated`` so that PPO can bootstrap the
value at a time-limit cut-off, plus ``outcome`` and the per-episode statistics.

``bootstrap_time_limit``: whether a time-limit cut-off is reported to SB3 as a truncation (the
value of the last state is bootstrapped, as for an arbitrary cut-off) or as the end of the
task (no bootstrap). The recovery task's time limit is part of the task: a time-out is the
paper's failure and the normalised time t_n is in the observation, so the training default is
not to bootstrap (Pardo et al. 2018, "Time limits in reinforcement learning"). The worlds
always keep ``terminated`` and ``truncated`` apart; only what SB3 is told differs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from skydock.envs.spaces import action_space, observation_space
from skydock.sim.outcomes import Outcome


class SB3TerminalVecEnv(VecEnv):
    """Wraps one batched world with the :class:`~skydock.sim.terminal.TerminalRecoverySim` interface
    (auto-reset on; the terminal simulator or :class:`~skydock.sim.rigid.world.RigidRecoveryWorld`)
    as ``num_envs`` SB3 environments."""

    def __init__(self, sim: Any, bootstrap_time_limit: bool = True) -> None:
        if not sim.auto_reset:
            raise ValueError("the SB3 adapter needs a simulator with auto_reset=True")
        self.sim = sim
        self.bootstrap_time_limit = bootstrap_time_limit
        self.render_mode = None
        super().__init__(sim.n, observation_space(), action_space())
        self._actions: np.ndarray | None = None
        self.reward_terms_sum: dict[str, float] = {}  # running sums for logging
        self.reward_terms_count = 0
        self.finished: list[dict[str, float]] = []  # episodes ended since the last drain

    def reset(self) -> VecEnvObs:
        seed = self._seeds[0]
        obs = self.sim.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None
        res = self.sim.step(self._actions)
        for k, v in res.reward_terms.items():
            self.reward_terms_sum[k] = self.reward_terms_sum.get(k, 0.0) + float(v.sum())
        self.reward_terms_count += self.num_envs
        dones = res.terminated | res.truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for j, i in enumerate(res.done_rows):
            ep = {k: float(v[j]) for k, v in res.episodes.items()}
            self.finished.append(ep)
            infos[i] = {
                "terminal_observation": res.final_obs[i].copy(),
                "TimeLimit.truncated": bool(self.bootstrap_time_limit and res.truncated[i] and not res.terminated[i]),
                "outcome": Outcome(int(res.outcome[i])).label,
                "episode_stats": ep,
            }
        return res.obs.copy(), res.reward.astype(np.float32), dones, infos

    def drain_finished(self) -> list[dict[str, float]]:
        out, self.finished = self.finished, []
        return out

    def drain_reward_terms(self) -> dict[str, float]:
        """Mean of each reward term per transition since the last call."""
        n = max(self.reward_terms_count, 1)
        out = {k: v / n for k, v in self.reward_terms_sum.items()}
        self.reward_terms_sum, self.reward_terms_count = {}, 0
        return out

    def close(self) -> None:
        self.sim.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.sim, attr_name, None) if attr_name == "render_mode" else getattr(self.sim, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.sim, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        result = getattr(self.sim, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: VecEnvIndices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)


SB3WorldVecEnv = SB3TerminalVecEnv
