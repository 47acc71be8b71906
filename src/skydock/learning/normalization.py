"""Fixed observation normalisation inside the SB3 policy (and exported with it).

The observation mixes metres, m/s, seconds and flags of very different spread; a tanh
MLP imitates and learns faster on standardised inputs. The statistics are measured once
on teacher episodes before training and then frozen, so the policy is a fixed function
of the raw observation (the exported file carries ``obs_mean``/``obs_std``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from skydock.config import SkydockConfig
from skydock.controllers.teacher import TeacherController
from skydock.learning.rollouts import run_episodes


class FixedNormalizer(BaseFeaturesExtractor):
    """(obs - mean) / std with frozen statistics."""

    def __init__(self, observation_space: gymnasium.spaces.Box, mean: list[float], std: list[float]) -> None:
        super().__init__(observation_space, features_dim=int(np.prod(observation_space.shape)))
        self.mean: torch.Tensor
        self.std: torch.Tensor
        self.register_buffer("mean", torch.as_tensor(np.asarray(mean, dtype=np.float32)))
        self.register_buffer("std", torch.as_tensor(np.asarray(std, dtype=np.float32)))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return (observations - self.mean) / self.std


def observation_statistics(
    cfg: SkydockConfig, seed: int, seed_space: int, episodes: int = 256, world: str = "terminal"
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std (floored at 0.05) of the observation over teacher episodes at full difficulty in ``world``."""
    teacher = TeacherController(cfg.autonomy)
    _, trace = run_episodes(teacher.act, cfg, episodes, seed, seed_space, difficulty=1.0, record=True, world=world)
    obs = trace["obs"][trace["alive"]].astype(np.float64)
    return obs.mean(axis=0).astype(np.float32), np.maximum(obs.std(axis=0), 0.05).astype(np.float32)


def normalizer_of(policy: Any) -> tuple[np.ndarray, np.ndarray] | None:
    ext = getattr(policy, "features_extractor", None)
    if isinstance(ext, FixedNormalizer):
        return ext.mean.detach().cpu().numpy(), ext.std.detach().cpu().numpy()
    return None
