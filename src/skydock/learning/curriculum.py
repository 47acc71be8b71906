"""Curriculum: difficulty rises linearly from ``start_difficulty`` to 1 over the first
``ramp_fraction`` of the PPO updates, then stays at 1 (paper: ~45 %)."""

from __future__ import annotations

from skydock.config import CurriculumConfig


def difficulty_at(update: int, total_updates: int, cfg: CurriculumConfig) -> float:
    """Difficulty for PPO update ``update`` (0-based) of ``total_updates``."""
    ramp = cfg.ramp_fraction * total_updates
    if ramp <= 0.0:
        return 1.0
    frac = min(1.0, update / ramp)
    return cfg.start_difficulty + (1.0 - cfg.start_difficulty) * frac


def full_difficulty_update(total_updates: int, cfg: CurriculumConfig) -> int:
    """First update at full difficulty (the transition marked in the training figure)."""
    for u in range(total_updates):
        if difficulty_at(u, total_updates, cfg) >= 1.0:
            return u
    return total_updates
