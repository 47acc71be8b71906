"""Shared helpers of the evaluation tests (a plain module: ``conftest`` names clash across test folders)."""

from __future__ import annotations

import numpy as np

from skydock.controllers.policy import MLPPolicy


def random_policy(seed: int = 0, hidden: int = 16) -> MLPPolicy:
    """A small untrained MLP policy (random weights), standing in for a trained one."""
    g = np.random.default_rng(seed)
    return MLPPolicy(
        [
            (g.normal(0.0, 0.3, (12, hidden)), np.zeros(hidden)),
            (g.normal(0.0, 0.3, (hidden, 3)), np.zeros(3)),
        ],
        name="ppo",
    )
