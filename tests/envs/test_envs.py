"""Gymnasium and stable-baselines3 environment checks and adapters."""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from skydock.envs import ENV_ID, TerminalRecoveryEnv, TerminalRecoveryVectorEnv
from skydock.envs.sb3 import SB3TerminalVecEnv
from skydock.sim.terminal import TerminalRecoverySim


def test_gymnasium_env_checker_passes() -> None:
    check_env(gymnasium.make(ENV_ID).unwrapped, skip_render_check=True)


def test_sb3_env_checker_passes() -> None:
    sb3_check_env(TerminalRecoveryEnv(), warn=True)


def test_single_env_seeding_is_reproducible() -> None:
    def run(seed: int) -> list[np.ndarray]:
        env = TerminalRecoveryEnv()
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(30):
            obs, *_ = env.step(np.array([0.1, -0.2, -0.3], dtype=np.float32))
            out.append(obs)
        return out

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5)[1], run(6)[1])


def test_single_env_reports_outcome_at_the_end() -> None:
    env = TerminalRecoveryEnv()
    env.reset(seed=0)
    for _ in range(1000):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        if term or trunc:
            assert info["outcome"] in {"success", "gate_timeout", "left_deck", "crash", "numerical_fault"}
            assert "episode_stats" in info
            return
    raise AssertionError("episode never ended")


def test_vector_env_same_step_autoreset() -> None:
    env = TerminalRecoveryVectorEnv(6)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (6, 12)
    ended = False
    for _ in range(500):
        obs, rew, term, trunc, infos = env.step(env.action_space.sample())
        assert rew.shape == (6,) and term.dtype == bool
        if "final_obs" in infos:
            ended = True
            done = term | trunc
            np.testing.assert_array_equal(infos["_final_obs"], done)
            for i in np.flatnonzero(done):
                assert infos["final_obs"][i].shape == (12,)
    assert ended
    env.close()


def test_sb3_adapter_marks_time_limit_truncation() -> None:
    from skydock.config import SkydockConfig, with_overrides

    cfg = with_overrides(SkydockConfig(), {"episode.time_limit_s": 0.5})
    venv = SB3TerminalVecEnv(TerminalRecoverySim(4, cfg, seed=0))
    venv.reset()
    for _ in range(10):
        _obs, _rew, dones, infos = venv.step(np.zeros((4, 3), dtype=np.float32))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (12,)
    assert len(venv.drain_finished()) == 4


def test_vector_env_over_the_rigid_world() -> None:
    env = TerminalRecoveryVectorEnv(2, world="rigid")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (2, 12)
    for _ in range(20):
        obs, _rew, _term, _trunc, infos = env.step(np.zeros((2, 3), dtype=np.float32))
        assert env.observation_space.contains(obs.astype(np.float32))
        assert set(infos["reward_terms"]) >= {"planar_error", "success"}
    env.close()
