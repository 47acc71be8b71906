"""Export a stable-baselines3 actor to the framework-free :class:`MLPPolicy`."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from skydock.controllers.policy import MLPPolicy


def export_actor(policy: Any, meta: dict[str, Any] | None = None) -> MLPPolicy:
    """Weights of ``policy.mlp_extractor.policy_net`` (Linear + Tanh) and ``policy.action_net``.

    PyTorch stores ``Linear.weight`` as (out, in); the numpy runtime computes x @ W + b,
    so W is transposed here.
    """
    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(policy.action_net)
    weights = [
        (m.weight.detach().cpu().numpy().T.astype(np.float32), m.bias.detach().cpu().numpy().astype(np.float32))
        for m in layers
    ]
    # copies: a numpy view of a torch parameter would follow PPO's later in-place updates
    log_std = policy.log_std.detach().cpu().numpy().copy() if hasattr(policy, "log_std") else None
    from skydock.learning.normalization import normalizer_of

    norm = normalizer_of(policy)
    mean, std = (norm[0].copy(), norm[1].copy()) if norm is not None else (None, None)
    return MLPPolicy(weights, activation="tanh", obs_mean=mean, obs_std=std, log_std=log_std, meta=meta or {})
