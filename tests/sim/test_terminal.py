"""Behaviour of the batched terminal-recovery simulator."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.controllers import TeacherController
from skydock.sim.outcomes import Outcome
from skydock.sim.terminal import REWARD_TERMS, TerminalRecoverySim


def rollout(sim: TerminalRecoverySim, steps: int, seed_actions: int = 7) -> dict[str, np.ndarray]:
    """Random-action rollout; returns the stacked observations, rewards and flags."""
    g = np.random.default_rng(seed_actions)
    obs, rew, term, trunc = [sim.reset()], [], [], []
    for _ in range(steps):
        res = sim.step(g.uniform(-1, 1, (sim.n, 3)))
        obs.append(res.obs)
        rew.append(res.reward)
        term.append(res.terminated)
        trunc.append(res.truncated)
    return {"obs": np.stack(obs), "reward": np.stack(rew), "terminated": np.stack(term), "truncated": np.stack(trunc)}


def run_teacher(n: int, difficulty: float, seed: int, cfg: SkydockConfig | None = None) -> np.ndarray:
    """One episode per row with the teacher; returns the outcome codes."""
    cfg = cfg or SkydockConfig()
    sim = TerminalRecoverySim(n, cfg, seed=seed, difficulty=difficulty, auto_reset=False)
    teacher = TeacherController(cfg.autonomy)
    obs = sim.reset()
    outcomes = np.zeros(n, dtype=int)
    for _ in range(sim.max_steps):
        res = sim.step(teacher.act(obs))
        obs = res.obs
        if res.done_rows.size:
            outcomes[res.done_rows] = res.episodes["outcome"].astype(int)
    return outcomes


def test_same_seed_identical_rollouts() -> None:
    a = rollout(TerminalRecoverySim(16, seed=3), 300)
    b = rollout(TerminalRecoverySim(16, seed=3), 300)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_different_seeds_differ() -> None:
    a = rollout(TerminalRecoverySim(16, seed=3), 50)
    b = rollout(TerminalRecoverySim(16, seed=4), 50)
    assert not np.array_equal(a["obs"], b["obs"])


def test_threaded_noise_prefetch_does_not_change_results() -> None:
    threaded = with_overrides(SkydockConfig(), {"terminal.prefetch_min_envs": 1})
    a = rollout(TerminalRecoverySim(32, SkydockConfig(), seed=11), 200)
    sim = TerminalRecoverySim(32, threaded, seed=11)
    assert sim.noise._pool is not None
    b = rollout(sim, 200)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_reset_with_seed_restarts_the_streams() -> None:
    sim = TerminalRecoverySim(8, seed=1)
    first = rollout(sim, 40)
    sim.reset(seed=1)
    again = rollout(sim, 40)  # rollout() resets without a seed: streams continue from the re-seed
    sim2 = TerminalRecoverySim(8, seed=1)
    sim2.reset(seed=1)
    ref = rollout(sim2, 40)
    np.testing.assert_array_equal(again["obs"], ref["obs"])
    assert first["obs"].shape == again["obs"].shape


def test_reward_equals_sum_of_terms() -> None:
    sim = TerminalRecoverySim(64, seed=5)
    teacher = TeacherController(sim.cfg.autonomy)
    obs = sim.reset()
    for _ in range(400):
        res = sim.step(teacher.act(obs))
        obs = res.obs
        assert set(res.reward_terms) == set(REWARD_TERMS)
        total = np.sum([res.reward_terms[k] for k in REWARD_TERMS], axis=0)
        np.testing.assert_allclose(res.reward, total, rtol=1e-5, atol=1e-5)


def test_success_bonus_paid_exactly_on_success() -> None:
    sim = TerminalRecoverySim(128, seed=2, difficulty=0.3)
    teacher = TeacherController(sim.cfg.autonomy)
    obs = sim.reset()
    seen_success = 0
    for _ in range(400):
        res = sim.step(teacher.act(obs))
        obs = res.obs
        succ = res.outcome == Outcome.SUCCESS
        np.testing.assert_array_equal(res.reward_terms["success"] > 0, succ)
        seen_success += int(succ.sum())
    assert seen_success > 0


def test_teacher_docks_most_episodes_at_low_difficulty() -> None:
    outcomes = run_teacher(400, difficulty=0.2, seed=21)
    assert (outcomes == Outcome.SUCCESS).mean() > 0.9


def test_time_limit_truncates_and_does_not_terminate() -> None:
    cfg = with_overrides(SkydockConfig(), {"episode.time_limit_s": 1.0})
    sim = TerminalRecoverySim(8, cfg, seed=0, auto_reset=False)
    sim.reset()
    hold = np.zeros((8, 3))
    for k in range(sim.max_steps):
        res = sim.step(hold)
        if k < sim.max_steps - 1:
            assert not res.truncated.any()
    assert res.truncated.all()
    assert not res.terminated.any()
    assert (res.outcome == Outcome.GATE_TIMEOUT).all()


def test_auto_reset_returns_final_obs_and_fresh_episode() -> None:
    cfg = with_overrides(SkydockConfig(), {"episode.time_limit_s": 0.5})
    sim = TerminalRecoverySim(4, cfg, seed=0)
    sim.reset()
    for _ in range(sim.max_steps):
        res = sim.step(np.zeros((4, 3)))
    assert res.truncated.all()
    assert np.allclose(res.final_obs[:, 10], 1.0)  # t_n at the cut-off
    assert np.allclose(res.obs[:, 10], 0.0)  # new episode
    assert res.episodes["outcome"].shape == (4,)


def test_frozen_rows_after_end_without_auto_reset() -> None:
    cfg = with_overrides(SkydockConfig(), {"episode.time_limit_s": 0.5})
    sim = TerminalRecoverySim(4, cfg, seed=0, auto_reset=False)
    sim.reset()
    for _ in range(sim.max_steps):
        sim.step(np.zeros((4, 3)))
    res = sim.step(np.zeros((4, 3)))
    assert not res.terminated.any() and not res.truncated.any()
    assert np.all(res.reward == 0.0)


def test_non_finite_state_is_a_numerical_fault() -> None:
    sim = TerminalRecoverySim(4, seed=0)
    sim.reset()
    sim.v_C[1, 0] = np.nan
    res = sim.step(np.zeros((4, 3)))
    assert res.outcome[1] == Outcome.NUMERICAL_FAULT
    assert res.terminated[1]
    assert np.isfinite(res.obs).all()
    assert np.isfinite(res.reward).all()


def test_nan_action_is_treated_as_zero() -> None:
    sim = TerminalRecoverySim(4, seed=0)
    sim.reset()
    res = sim.step(np.full((4, 3), np.nan))
    assert np.isfinite(res.obs).all()


def test_curriculum_scales_initial_spread() -> None:
    easy = TerminalRecoverySim(2000, seed=0, difficulty=0.0, auto_reset=False)
    hard = TerminalRecoverySim(2000, seed=0, difficulty=1.0, auto_reset=False)
    r_easy = easy._stats["initial_radius_m"]
    r_hard = hard._stats["initial_radius_m"]
    c = easy.cfg.initial
    assert np.allclose(r_easy, c.planar_radius_min_m, atol=1e-5)
    assert r_hard.min() >= c.planar_radius_min_m - 1e-5 and r_hard.max() <= c.planar_radius_max_m + 1e-5
    assert r_hard.max() > 1.7
    h_hard = hard._stats["initial_height_m"]
    assert h_hard.min() >= c.height_min_m - 1e-5 and h_hard.max() <= c.height_max_m + 1e-5
    assert easy.k_dw.max() == 0.0
    assert hard.k_dw.min() >= hard.cfg.disturbances.wake.k_dw_min_n - 1e-6


def test_touchdown_inside_envelope_is_success_and_outside_is_crash() -> None:
    cfg = with_overrides(SkydockConfig(), {"terminal.gate_enabled": False})
    sim = TerminalRecoverySim(2, cfg, seed=0, difficulty=0.0, auto_reset=False)
    sim.reset()
    # place row 0 just above the deck centre, row 1 just above the deck off-centre
    for i, x in enumerate((0.02, 0.30)):
        sim.p_M[i] = 0.0
        sim.v_M0[i] = sim.v_M[i] = sim.dv_M[i] = 0.0
        sim.p_C[i] = (x, 0.0, 0.04)
        sim.v_C[i] = (0.0, 0.0, -0.2)
    sim.k_dw[:] = 0.0
    act = np.array([[0.0, 0.0, -0.2], [0.0, 0.0, -0.2]])
    outcomes = np.zeros(2, dtype=int)
    for _ in range(10):
        res = sim.step(act)
        if res.done_rows.size:
            outcomes[res.done_rows] = res.episodes["outcome"]
    assert outcomes[0] == Outcome.SUCCESS
    assert outcomes[1] == Outcome.CRASH


def test_leaving_the_region_ends_the_episode() -> None:
    sim = TerminalRecoverySim(1, seed=0, difficulty=0.0, auto_reset=False)
    sim.reset()
    outcome = Outcome.RUNNING
    for _ in range(200):
        res = sim.step(np.array([[1.0, 0.0, 0.0]]))
        if res.done_rows.size:
            outcome = Outcome(int(res.episodes["outcome"][0]))
            break
    assert outcome == Outcome.LEFT_DECK


@pytest.mark.parametrize("n", [1, 3, 130])
def test_any_batch_size_steps(n: int) -> None:
    sim = TerminalRecoverySim(n, seed=0)
    res = sim.step(np.zeros((n, 3)))
    assert res.obs.shape == (n, 12) and res.obs.dtype == np.float32
