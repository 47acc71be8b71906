"""Training: determinism, curriculum, warm start, PD tuning, policy export."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.controllers.teacher import TeacherController
from skydock.learning.curriculum import difficulty_at, full_difficulty_update

TINY = {
    "training.bc.updates": 20,
    "training.bc.rounds": 2,
    "training.bc.envs_per_round": 16,
    "training.bc.value_updates": 10,
    "training.bc.batch_size": 256,
    "training.ppo.n_envs": 8,
    "training.ppo.n_steps": 32,
    "training.ppo.updates": 2,
    "training.ppo.minibatch_size": 64,
    "training.checkpoint_episodes": 16,
    "training.checkpoint_every": 1,
    "training.torch_threads": 1,
    "training.world": "terminal",
}


def tiny_cfg(**extra: object) -> SkydockConfig:
    return with_overrides(SkydockConfig(), {**TINY, **extra})


def test_curriculum_reaches_full_difficulty_at_45_percent() -> None:
    cfg = SkydockConfig().curriculum
    assert difficulty_at(0, 24, cfg) == pytest.approx(cfg.start_difficulty)
    assert difficulty_at(24, 24, cfg) == 1.0
    vals = [difficulty_at(u, 24, cfg) for u in range(24)]
    assert all(b >= a for a, b in itertools.pairwise(vals))
    assert full_difficulty_update(24, cfg) == 11  # ceil(0.45 * 24) = 11


def test_seeded_training_is_deterministic(tmp_path: Path) -> None:
    from skydock.learning.train import train

    a = train(tiny_cfg(), tmp_path / "a", progress=False)
    (tmp_path / "b").mkdir()
    b = train(tiny_cfg(), tmp_path / "b", progress=False)
    for (Wa, ba), (Wb, bb) in zip(a.policy.weights, b.policy.weights):
        np.testing.assert_array_equal(Wa, Wb)
        np.testing.assert_array_equal(ba, bb)
    assert [r["mean_step_reward"] for r in a.rows[1:]] == [r["mean_step_reward"] for r in b.rows[1:]]
    for name in (
        "training.csv",
        "policy.npz",
        "policy_bc.npz",
        "policy_final.npz",
        "train_metrics.json",
        "config.toml",
    ):
        assert (tmp_path / "a" / name).is_file()
    # same seed, same config: byte-identical policy files (no wall-clock quantity inside)
    for name in ("policy.npz", "policy_bc.npz"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    c = train(tiny_cfg(**{"training.seed": 1}), None, progress=False)
    assert not np.array_equal(a.policy.weights[0][0], c.policy.weights[0][0])


def test_seeded_training_in_mujoco_is_deterministic() -> None:
    """The paper's world: warm start and PPO in the MuJoCo rigid world, twice with one seed, give the same weights."""
    from skydock.learning.train import train

    cfg = tiny_cfg(**{"training.world": "rigid", "training.ppo.updates": 1, "training.bc.rounds": 1})
    a = train(cfg, None, progress=False)
    b = train(cfg, None, progress=False)
    assert a.metrics["world"] == "rigid"
    for (Wa, ba), (Wb, bb) in zip(a.policy.weights, b.policy.weights):
        np.testing.assert_array_equal(Wa, Wb)
        np.testing.assert_array_equal(ba, bb)
    assert a.rows[1]["mean_step_reward"] == b.rows[1]["mean_step_reward"]
    # the warm start alone is kept beside the PPO result, and it differs from it
    assert not np.array_equal(a.policies["bc"].weights[0][0], a.policy.weights[0][0])
    assert a.policies["bc"].meta["provenance"]["stage"] == "bc"


def test_training_rows_cover_every_update_with_checkpoint_success() -> None:
    from skydock.learning.train import train

    res = train(tiny_cfg(), None, progress=False)
    assert [r["update"] for r in res.rows] == [0, 1, 2]
    assert [r["transitions"] for r in res.rows] == [0, 256, 512]
    for r in res.rows:
        assert 0.0 <= r["checkpoint_success_rate"] <= 1.0
        assert r["checkpoint_success_ci95_low"] <= r["checkpoint_success_rate"] <= r["checkpoint_success_ci95_high"]
    assert np.isfinite(res.rows[1]["mean_step_reward"])
    assert res.metrics["seeds"]["training"] == 0


def test_checkpoints_every_k_updates_and_always_the_last() -> None:
    """checkpoint_every = 2 over 3 updates: checkpoints at 0 (warm start), 2 and 3 (the last); NaN between."""
    from skydock.learning.train import train

    res = train(tiny_cfg(**{"training.checkpoint_every": 2, "training.ppo.updates": 3}), None, progress=False)
    evaluated = [bool(np.isfinite(r["checkpoint_success_rate"])) for r in res.rows]
    assert evaluated == [True, False, True, True]


def test_warm_start_imitates_the_teacher() -> None:
    """After the warm start alone, the student's actions are close to the teacher's."""
    import torch
    from stable_baselines3 import PPO

    from skydock.envs.sb3 import SB3TerminalVecEnv
    from skydock.learning.bc import warm_start
    from skydock.learning.export import export_actor
    from skydock.learning.rollouts import run_episodes
    from skydock.rng import SEED_SPACE_CHECKPOINT
    from skydock.sim.terminal import TerminalRecoverySim

    cfg = with_overrides(
        SkydockConfig(), {"training.bc.updates": 400, "training.bc.envs_per_round": 64, "training.world": "terminal"}
    )  # 400 updates: the error falls to 8-10 % of the untrained one (seeds 0-2), well below the bound
    venv = SB3TerminalVecEnv(TerminalRecoverySim(4, cfg))
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"activation_fn": torch.nn.Tanh})
    teacher = TeacherController(cfg.autonomy)
    _, trace = run_episodes(teacher.act, cfg, 32, 5, SEED_SPACE_CHECKPOINT, record=True)
    obs = trace["obs"][trace["alive"]]
    before = np.mean((export_actor(model.policy).act(obs) - teacher.act(obs)) ** 2)
    warm_start(model.policy, cfg, seed=0)
    after = np.mean((export_actor(model.policy).act(obs) - teacher.act(obs)) ** 2)
    assert after < 0.2 * before


def test_pd_tuning_runs_and_gains_round_trip(tmp_path: Path) -> None:
    from skydock.learning.tune_pd import SEARCH_SPACE, pd_config_from_file, tune_pd

    cfg = with_overrides(
        SkydockConfig(), {"tuning.trials": 3, "tuning.episodes_per_trial": 8, "tuning.world": "terminal"}
    )
    r = tune_pd(cfg, tmp_path)
    assert r["world"] == "terminal"
    assert len(r["history"]) == 3
    assert r["history"][0]["params"] == {k: getattr(cfg.autonomy.pd, k) for k in SEARCH_SPACE}  # trial 0 = configured
    for k, (lo, hi, _) in SEARCH_SPACE.items():
        assert lo <= r["gains"][k] <= hi or r["best_trial"] == 0
    loaded = pd_config_from_file(tmp_path / "pd_gains.toml", SkydockConfig())
    assert loaded.autonomy.pd.kp_xy_1_s == pytest.approx(r["gains"]["kp_xy_1_s"])
    loaded_json = pd_config_from_file(tmp_path / "pd_tuning.json", SkydockConfig())
    assert loaded_json.autonomy.pd == loaded.autonomy.pd


def test_tune_pd_progress_bar_per_trial(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Forced bars (SKYDOCK_PROGRESS=1) go to stderr, one step per trial; not forced (pytest's stderr is no
    terminal): nothing."""
    import functools

    import skydock.learning.tune_pd as tune_pd_module
    from skydock.learning.tune_pd import tune_pd
    from skydock.progress import progress_bar

    # every update drawn (tqdm's 0.5 s throttle would make the last one depend on the machine's speed)
    monkeypatch.setattr(tune_pd_module, "progress_bar", functools.partial(progress_bar, mininterval=0))
    monkeypatch.setenv("SKYDOCK_PROGRESS", "1")
    cfg = with_overrides(
        SkydockConfig(), {"tuning.trials": 3, "tuning.episodes_per_trial": 4, "tuning.world": "terminal"}
    )
    tune_pd(cfg, None, progress=True)
    err = capsys.readouterr().err
    assert "tune-pd (terminal)" in err and "3/3" in err and "trial" in err
    monkeypatch.delenv("SKYDOCK_PROGRESS")
    tune_pd(cfg, None, progress=True)
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_training_progress_bars_warm_start_then_ppo(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A warm-start bar (rollout batches, critic, checkpoint 0), then a PPO bar per update, on stderr."""
    import functools

    import skydock.learning.train as train_module
    from skydock.learning.bc import warm_start_steps
    from skydock.learning.train import train
    from skydock.progress import progress_bar

    # every update drawn (tqdm's 0.5 s throttle would make the last one depend on the machine's speed)
    monkeypatch.setattr(train_module, "progress_bar", functools.partial(progress_bar, mininterval=0))
    monkeypatch.setenv("SKYDOCK_PROGRESS", "1")
    tcfg = tiny_cfg()
    train(tcfg, None, progress=True)
    err = capsys.readouterr().err
    steps = warm_start_steps(tcfg) + 1  # 2 rounds x difficulties, the critic, checkpoint 0
    assert "warm start (terminal): 100%" in err and f"{steps}/{steps}" in err
    assert "PPO (terminal)" in err and "2/2" in err
