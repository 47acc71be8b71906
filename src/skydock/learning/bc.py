"""Behaviour-cloning warm start of the PPO actor from the teacher (paper: 350 updates).

Data are collected in rounds (DAgger): round 0 rolls out the teacher, later rounds roll
out the current student, and every visited observation is labelled with the teacher's
action, so the student also learns to recover from its own mistakes. The actor's
Gaussian mean is regressed on the labels (MSE) for ``bc.updates`` updates spread over
the rounds. The critic is then fitted to the discounted returns of the same episodes
(``bc.value_updates``), so that PPO's first advantages are informative rather than noise
from a random value function (paper silent; a standard choice).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from skydock.config import SkydockConfig
from skydock.controllers.teacher import TeacherController
from skydock.learning.export import export_actor
from skydock.learning.rollouts import run_episodes
from skydock.rng import SEED_SPACE_TRAIN

# Difficulties at which warm-start episodes are collected: the curriculum's easy end
# is covered by the spread of the hard episodes, the hard end is what is evaluated.
BC_DIFFICULTIES = (0.5, 1.0)


def _round_seed(seed: int, round_index: int, part: int) -> int:
    return int(np.random.SeedSequence([int(seed), 7001, round_index, part]).generate_state(1)[0])


def discounted_returns(reward: np.ndarray, alive: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return-to-go (T, N) of rows that ran while ``alive`` (zero after the end)."""
    out = np.zeros_like(reward, dtype=np.float64)
    acc = np.zeros(reward.shape[1])
    for t in range(reward.shape[0] - 1, -1, -1):
        acc = np.where(alive[t], reward[t] + gamma * acc, 0.0)
        out[t] = acc
    return out


def _actor_mean(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def _value(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    features = policy.extract_features(obs, policy.vf_features_extractor)
    return policy.value_net(policy.mlp_extractor.forward_critic(features)).squeeze(-1)


def warm_start_steps(cfg: SkydockConfig) -> int:
    """Number of progress steps of :func:`warm_start`: rollout batches plus the critic fit."""
    return cfg.training.bc.rounds * len(BC_DIFFICULTIES) + 1


def warm_start(
    policy: Any,
    cfg: SkydockConfig,
    seed: int,
    world: str = "terminal",
    on_step: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Warm-start ``policy`` (an SB3 ``ActorCriticPolicy``) in place on episodes of ``world``; returns metrics.

    ``on_step(label)`` (progress) is called after each of the :func:`warm_start_steps` steps: every
    rollout batch (round x difficulty), then the critic fit.
    """
    bc = cfg.training.bc
    teacher = TeacherController(cfg.autonomy)
    gen = torch.Generator().manual_seed(int(seed))
    actor_params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    critic_params = list(policy.mlp_extractor.value_net.parameters()) + list(policy.value_net.parameters())
    actor_opt = torch.optim.Adam(actor_params, lr=bc.learning_rate)
    critic_opt = torch.optim.Adam(critic_params, lr=bc.learning_rate)

    obs_parts: list[np.ndarray] = []
    label_parts: list[np.ndarray] = []
    return_parts: list[np.ndarray] = []
    history: list[dict[str, Any]] = []
    per_round = [bc.updates // bc.rounds + (1 if r < bc.updates % bc.rounds else 0) for r in range(bc.rounds)]
    n_each = max(1, bc.envs_per_round // len(BC_DIFFICULTIES))
    for r in range(bc.rounds):
        act = teacher.act if r == 0 else export_actor(policy).act
        successes = 0
        episodes = 0
        for k, difficulty in enumerate(BC_DIFFICULTIES):
            table, trace = run_episodes(
                act,
                cfg,
                n_each,
                _round_seed(seed, r, k),
                SEED_SPACE_TRAIN,
                difficulty=difficulty,
                record=True,
                world=world,
            )
            alive = trace["alive"]
            obs = trace["obs"][alive]
            obs_parts.append(obs)
            label_parts.append(teacher.act(obs).astype(np.float32))
            ret = discounted_returns(trace["reward"], alive, cfg.training.ppo.gamma)
            return_parts.append(ret[alive].astype(np.float32))
            successes += int((table["outcome"] == 1).sum())
            episodes += n_each
            if on_step is not None:
                on_step(f"round {r + 1}/{bc.rounds}")
        x = torch.as_tensor(np.concatenate(obs_parts))
        y = torch.as_tensor(np.concatenate(label_parts))
        loss_val = float("nan")
        for _ in range(per_round[r]):
            idx = torch.randint(0, x.shape[0], (min(bc.batch_size, x.shape[0]),), generator=gen)
            loss = torch.mean((_actor_mean(policy, x[idx]) - y[idx]) ** 2)
            actor_opt.zero_grad()
            loss.backward()
            actor_opt.step()
            loss_val = float(loss.detach())
        history.append(
            {
                "round": r,
                "rollout": "teacher" if r == 0 else "student",
                "rollout_success_rate": successes / episodes,
                "transitions": int(x.shape[0]),
                "updates": per_round[r],
                "bc_loss": loss_val,
            }
        )

    x = torch.as_tensor(np.concatenate(obs_parts))
    g = torch.as_tensor(np.concatenate(return_parts))
    v_loss = float("nan")
    for _ in range(bc.value_updates):
        idx = torch.randint(0, x.shape[0], (min(bc.batch_size, x.shape[0]),), generator=gen)
        loss = torch.mean((_value(policy, x[idx]) - g[idx]) ** 2)
        critic_opt.zero_grad()
        loss.backward()
        critic_opt.step()
        v_loss = float(loss.detach())
    if on_step is not None:
        on_step("critic")
    return {
        "rounds": history,
        "actor_updates": int(sum(per_round)),
        "value_updates": bc.value_updates,
        "final_bc_loss": history[-1]["bc_loss"] if history else float("nan"),
        "final_value_loss": v_loss,
        "transitions": int(x.shape[0]),
        "episodes": int(bc.rounds * n_each * len(BC_DIFFICULTIES)),
    }
