"""``skydock train``: behaviour-cloning warm start, then PPO with the paper's settings.

Both stages run in ``training.world``: the MuJoCo rigid-body world by default, as in the
paper, or the first-order terminal surrogate for fast experiments. Writes into the run
folder: ``config.toml`` (resolved), ``training.csv`` (one row per update: transitions,
difficulty, mean step reward and each reward term, training episodes and success, SB3
losses, deterministic checkpoint success with its 95 % interval where evaluated),
TensorBoard events, ``policy.npz`` (the selected checkpoint, framework-free),
``policy_bc.npz`` (the warm start alone, 0 PPO updates), ``policy_final.npz``,
``policy_best.npz`` and ``train_metrics.json`` with every seed used and the wall time.

The provenance embedded in the policy files holds no wall-clock quantity, so retraining
with the same seed and config gives files with the same digest.
"""

from __future__ import annotations

import csv
import hashlib
import io
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from skydock import __version__
from skydock.config import SkydockConfig, to_toml
from skydock.controllers.policy import MLPPolicy
from skydock.envs.sb3 import SB3WorldVecEnv
from skydock.evaluation.metrics import wilson_interval
from skydock.learning.bc import warm_start, warm_start_steps
from skydock.learning.curriculum import difficulty_at, full_difficulty_update
from skydock.learning.export import export_actor
from skydock.learning.normalization import FixedNormalizer, observation_statistics
from skydock.learning.rollouts import run_episodes
from skydock.progress import phase, plural, progress_bar
from skydock.rng import SEED_SPACE_CHECKPOINT, SEED_SPACE_TRAIN
from skydock.runio import write_json_atomic, write_text_atomic
from skydock.sim.outcomes import Outcome
from skydock.sim.recovery_loop import REWARD_TERMS
from skydock.sim.worlds import make_world

CSV_FIELDS = (
    "update",
    "transitions",
    "difficulty",
    "mean_step_reward",
    *(f"reward_{t}" for t in REWARD_TERMS),
    "train_episodes",
    "train_success_rate",
    "approx_kl",
    "clip_fraction",
    "policy_loss",
    "value_loss",
    "entropy_loss",
    "checkpoint_success_rate",
    "checkpoint_success_ci95_low",
    "checkpoint_success_ci95_high",
    "checkpoint_median_planar_error_m",
    "elapsed_s",
)


def config_digest(cfg: SkydockConfig) -> str:
    return hashlib.sha256(to_toml(cfg).encode("utf-8")).hexdigest()[:16]


# Config sections a trained policy depends on (the worlds, sensors, autonomy and training; not, e.g., the
# field-log analysis or the mission scenarios).
TRAINING_SECTIONS = (
    "timing",
    "vehicles",
    "sensors",
    "disturbances",
    "carrier",
    "initial",
    "reward",
    "success",
    "episode",
    "curriculum",
    "autonomy",
    "terminal",
    "training",
    "rigid",
    "rigid_world",
)


# Keys inside those sections that do not define the training problem: execution only, the PD and MPC
# baselines' parameters (not used by training), and the training budget and checkpointing (recorded apart
# as ppo_updates), so PPO at the paper's and at a longer budget share the digest when they solve the same problem.
DIGEST_EXCLUDED_PREFIXES = (
    "rigid_world.threads",
    "terminal.prefetch_min_envs",
    "autonomy.pd.",
    "autonomy.mpc.",
    "training.ppo.updates",
    "training.checkpoint_episodes",
    "training.checkpoint_every",
    "training.select",
    "training.torch_threads",
)


# Keys added after the shipped policies were trained whose defaults pose exactly the problem they were trained on
# (the paper's marker model, no final approach: paper-model episodes are byte-identical): they enter the digest only
# when set to another value, so adding a key with a neutral default does not make every artifact look stale.
DIGEST_NEUTRAL_DEFAULTS: dict[str, Any] = {
    "sensors.marker.model": "paper",
    "sensors.marker.fitted_file": "",
    "autonomy.gate.final_approach_height_m": 0.0,
}
# Keys removed since the shipped policies were trained that never changed training (the child camera's field of
# view: visual only, now vision.camera.fovy_deg), as (key, last value, the key it followed): their lines stay in
# the digest until the artifacts are next retrained (make ship), so that an unchanged problem keeps its digest.
DIGEST_REMOVED_KEYS: tuple[tuple[str, Any, str], ...] = (
    ("rigid_world.camera_fovy_deg", 70.0, "rigid_world.foot_friction"),
)


def training_config_digest(cfg: SkydockConfig) -> str:
    """Digest of the :data:`TRAINING_SECTIONS` of the config (less :data:`DIGEST_EXCLUDED_PREFIXES`, with
    :data:`DIGEST_NEUTRAL_DEFAULTS` and :data:`DIGEST_REMOVED_KEYS`): equal digests, same training problem."""
    from skydock.config_base import iter_params

    removed_after = {after: (key, value) for key, value, after in DIGEST_REMOVED_KEYS}
    h = hashlib.sha256()
    for name in TRAINING_SECTIONS:
        for key, _f, value in iter_params(getattr(cfg, name), f"{name}."):
            if key.startswith(DIGEST_EXCLUDED_PREFIXES):
                continue
            if key in DIGEST_NEUTRAL_DEFAULTS and value == DIGEST_NEUTRAL_DEFAULTS[key]:
                continue
            h.update(f"{key}={value!r}\n".encode())
            if key in removed_after:
                old_key, old_value = removed_after[key]
                h.update(f"{old_key}={old_value!r}\n".encode())
    return h.hexdigest()[:16]


@dataclass
class TrainResult:
    policy: MLPPolicy
    rows: list[dict[str, Any]]
    metrics: dict[str, Any]
    out_dir: Path | None = None
    policies: dict[str, MLPPolicy] = field(default_factory=dict)


def checkpoint_evaluation(
    policy: MLPPolicy, cfg: SkydockConfig, episodes: int, seed: int, world: str = "terminal"
) -> dict[str, float]:
    """Deterministic success on independent episodes of ``world`` (checkpoint seed space, full difficulty)."""
    if episodes <= 0:
        return {"rate": float("nan"), "low": float("nan"), "high": float("nan"), "median_err": float("nan")}
    table, _ = run_episodes(policy.act, cfg, episodes, seed, SEED_SPACE_CHECKPOINT, difficulty=1.0, world=world)
    ok = table["outcome"] == Outcome.SUCCESS
    low, high = wilson_interval(int(ok.sum()), episodes)
    med = float(np.median(table["planar_error_m"][ok])) if ok.any() else float("nan")
    return {"rate": float(ok.mean()), "low": low, "high": high, "median_err": med}


class _UpdateLogger(BaseCallback):
    """Curriculum, per-update metrics, checkpoint evaluation, progress."""

    def __init__(self, trainer: _Trainer) -> None:
        super().__init__(verbose=0)
        self.trainer = trainer
        self.update = 0

    def _on_rollout_start(self) -> None:
        t = self.trainer
        if self.update > 0:  # the policy has now been trained `update` times
            t.finish_update(self.update, self.model)  # type: ignore[arg-type]
        t.venv.sim.set_difficulty(difficulty_at(self.update, t.total_updates, t.cfg.curriculum))
        self.update += 1

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer  # type: ignore[attr-defined]
        self.trainer.pending = {
            "mean_step_reward": float(np.mean(buf.rewards)),
            "difficulty": self.trainer.venv.sim.difficulty,
            **{f"reward_{k}": v for k, v in self.trainer.venv.drain_reward_terms().items()},
        }


class _Trainer:
    def __init__(self, cfg: SkydockConfig, out_dir: Path | None, progress: bool) -> None:
        self.cfg = cfg
        self.out_dir = out_dir
        self.total_updates = cfg.training.ppo.updates
        self.rows: list[dict[str, Any]] = []
        self.pending: dict[str, Any] = {}
        self.t0 = time.perf_counter()
        self.best: tuple[float, int, MLPPolicy] | None = None
        self.bc_policy: MLPPolicy | None = None
        self.progress = progress
        self.bar: Any = None  # the PPO bar, opened after the warm start
        self.tb: Any = None
        self.venv: SB3WorldVecEnv
        self.ckpt_seed = int(np.random.SeedSequence([cfg.training.seed, 9001]).generate_state(1)[0])
        if out_dir is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.tb = SummaryWriter(log_dir=str(out_dir / "tensorboard"))
            except ImportError:  # tensorboard is optional
                self.tb = None

    def record(self, update: int, model: PPO | None, policy: MLPPolicy) -> None:
        tc = self.cfg.training
        ppo = tc.ppo
        due = update == 0 or update >= self.total_updates or update % tc.checkpoint_every == 0
        episodes = tc.checkpoint_episodes if due else 0
        ck = checkpoint_evaluation(policy, self.cfg, episodes, self.ckpt_seed, tc.world)
        finished = self.venv.drain_finished() if update > 0 else []
        succ = [e["outcome"] == Outcome.SUCCESS for e in finished]
        logs = model.logger.name_to_value if model is not None else {}
        row: dict[str, Any] = {k: float("nan") for k in CSV_FIELDS}
        row.update(
            {
                "update": update,
                "transitions": update * ppo.n_envs * ppo.n_steps,
                "train_episodes": len(finished),
                "train_success_rate": float(np.mean(succ)) if succ else float("nan"),
                "approx_kl": logs.get("train/approx_kl", float("nan")),
                "clip_fraction": logs.get("train/clip_fraction", float("nan")),
                "policy_loss": logs.get("train/policy_gradient_loss", float("nan")),
                "value_loss": logs.get("train/value_loss", float("nan")),
                "entropy_loss": logs.get("train/entropy_loss", float("nan")),
                "checkpoint_success_rate": ck["rate"],
                "checkpoint_success_ci95_low": ck["low"],
                "checkpoint_success_ci95_high": ck["high"],
                "checkpoint_median_planar_error_m": ck["median_err"],
                "elapsed_s": time.perf_counter() - self.t0,
            }
        )
        if update > 0:
            row.update(self.pending)
        else:
            row["difficulty"] = difficulty_at(0, self.total_updates, self.cfg.curriculum)
        self.rows.append(row)
        if update == 0:
            self.bc_policy = policy
        evaluated = np.isfinite(ck["rate"])
        if evaluated and (self.best is None or not (ck["rate"] < self.best[0])):  # ties go to the later checkpoint
            self.best = (ck["rate"], update, policy)
        if self.tb is not None:
            for k, v in row.items():
                if k != "update" and isinstance(v, float) and np.isfinite(v):
                    self.tb.add_scalar(k, v, global_step=int(row["transitions"]))
        if self.out_dir is not None:
            write_text_atomic(self.out_dir / "training.csv", _csv_text(self.rows))
        if update > 0 and self.bar is not None:
            self.bar.update(1)
            if evaluated:
                self.bar.set_postfix(ckpt=f"{ck['rate']:.3f}", reward=f"{row['mean_step_reward']:.3f}")

    def finish_update(self, update: int, model: PPO) -> None:
        self.record(update, model, export_actor(model.policy))


def _csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def read_training_csv(path: Path) -> list[dict[str, float]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [
            {k: float(v) if v not in ("", "nan") else float("nan") for k, v in row.items()}
            for row in csv.DictReader(fh)
        ]


def train(cfg: SkydockConfig, out_dir: Path | None = None, progress: bool = True, command: str = "") -> TrainResult:
    """Warm start + PPO. ``out_dir`` (already prepared) receives the run's files."""
    tc, ppo = cfg.training, cfg.training.ppo
    torch.set_num_threads(tc.torch_threads)
    if ppo.minibatch_size > ppo.n_envs * ppo.n_steps:
        from skydock.errors import ConfigError

        raise ConfigError(
            f"training.ppo.minibatch_size = {ppo.minibatch_size} exceeds the rollout size "
            f"n_envs * n_steps = {ppo.n_envs * ppo.n_steps}"
        )
    if out_dir is not None:
        write_text_atomic(out_dir / "config.toml", to_toml(cfg))
    trainer = _Trainer(cfg, out_dir, progress)
    d0 = difficulty_at(0, ppo.updates, cfg.curriculum)
    sim = make_world(tc.world, ppo.n_envs, cfg, tc.seed, SEED_SPACE_TRAIN, d0, auto_reset=True)
    venv = SB3WorldVecEnv(sim, bootstrap_time_limit=tc.bootstrap_time_limit)
    trainer.venv = venv
    venv.seed(tc.seed)
    norm_seed = int(np.random.SeedSequence([tc.seed, 9002]).generate_state(1)[0])
    obs_mean, obs_std = observation_statistics(cfg, norm_seed, SEED_SPACE_TRAIN, world=tc.world)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=ppo.n_steps,
        batch_size=ppo.minibatch_size,
        n_epochs=ppo.epochs,
        learning_rate=ppo.learning_rate,
        gamma=ppo.gamma,
        gae_lambda=ppo.gae_lambda,
        clip_range=ppo.clip_range,
        ent_coef=ppo.ent_coef,
        vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm,
        policy_kwargs={
            "net_arch": {"pi": [ppo.hidden_units, ppo.hidden_units], "vf": [ppo.hidden_units, ppo.hidden_units]},
            "activation_fn": torch.nn.Tanh,
            "log_std_init": ppo.log_std_init,
            "features_extractor_class": FixedNormalizer,
            "features_extractor_kwargs": {"mean": obs_mean.tolist(), "std": obs_std.tolist()},
        },
        seed=tc.seed,
        device="cpu",
        verbose=0,
    )
    # progress: the warm start (rollout batches, critic fit, checkpoint 0), then one bar over the PPO updates;
    # each stage also named on one line (shown in logs, where bars are not)
    phase(
        f"train: warm start in {tc.world} ({cfg.training.bc.rounds} DAgger rounds, {cfg.training.bc.updates} "
        "behaviour-cloning updates, critic fit, checkpoint 0)",
        progress,
    )
    with progress_bar(
        total=warm_start_steps(cfg) + 1, desc=f"warm start ({tc.world})", unit="step", enabled=progress
    ) as ws_bar:

        def ws_step(label: str) -> None:
            ws_bar.set_postfix_str(label, refresh=False)
            ws_bar.update(1)

        bc_metrics = warm_start(model.policy, cfg, tc.seed, world=tc.world, on_step=ws_step)
        ws_bar.set_postfix_str("checkpoint 0", refresh=False)
        trainer.record(0, None, export_actor(model.policy))
        ws_bar.update(1)
    phase(
        f"train: PPO in {tc.world} ({plural(ppo.updates, 'update')} x {ppo.n_envs * ppo.n_steps} transitions, "
        f"checkpoints every {plural(tc.checkpoint_every, 'update')})",
        progress,
    )
    trainer.bar = progress_bar(total=ppo.updates, desc=f"PPO ({tc.world})", unit="update", enabled=progress)
    if ppo.updates > 0:
        cb = _UpdateLogger(trainer)
        model.learn(total_timesteps=ppo.updates * ppo.n_envs * ppo.n_steps, callback=cb, log_interval=10**9)
        trainer.finish_update(cb.update, model)
    trainer.bar.close()
    if trainer.tb is not None:
        trainer.tb.close()
    venv.close()

    final = export_actor(model.policy)
    assert trainer.best is not None and trainer.bc_policy is not None
    best_rate, best_update, best = trainer.best
    bc_only = trainer.bc_policy
    chosen, chosen_update = (best, best_update) if tc.select == "best" else (final, ppo.updates)
    provenance = {
        "skydock_version": __version__,
        "command": command,
        "seeds": {
            "training": tc.seed,
            "training_seed_space": SEED_SPACE_TRAIN,
            "checkpoint": trainer.ckpt_seed,
            "checkpoint_seed_space": SEED_SPACE_CHECKPOINT,
        },
        "config_digest": config_digest(cfg),
        "training_config_digest": training_config_digest(cfg),
        "world": tc.world,
        "ppo_transitions": ppo.updates * ppo.n_envs * ppo.n_steps,
        "ppo_updates": ppo.updates,
        "full_difficulty_update": full_difficulty_update(ppo.updates, cfg.curriculum),
        "warm_start": bc_metrics,
        "selected": tc.select,
        "selected_update": chosen_update,
        "selected_checkpoint_success_rate": trainer.rows[chosen_update]["checkpoint_success_rate"],
        "best_checkpoint_success_rate": best_rate,
        "final_checkpoint_success_rate": trainer.rows[-1]["checkpoint_success_rate"],
        "train_episodes": int(sum(r["train_episodes"] for r in trainer.rows)),
    }
    # the policy files carry the provenance without wall-clock figures (digest independent of the machine)
    for p, stage in ((chosen, tc.select), (final, "final"), (best, "best"), (bc_only, "bc")):
        p.meta.update({"provenance": {**provenance, "stage": stage}})
    metrics = {**provenance, "wall_time_s": time.perf_counter() - trainer.t0}
    if out_dir is not None:
        chosen.save(out_dir / "policy.npz")
        final.save(out_dir / "policy_final.npz")
        best.save(out_dir / "policy_best.npz")
        bc_only.save(out_dir / "policy_bc.npz")
        write_json_atomic(out_dir / "train_metrics.json", metrics)
    return TrainResult(chosen, trainer.rows, metrics, out_dir, {"final": final, "best": best, "bc": bc_only})
