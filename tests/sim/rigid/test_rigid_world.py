"""The MuJoCo rigid-body recovery world: contact, capture weld, outcomes, robustness."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from skydock.config import SkydockConfig
from skydock.controllers import TeacherController
from skydock.sim.outcomes import Outcome
from skydock.sim.recovery_loop import EPISODE_FIELDS, REWARD_TERMS
from skydock.sim.rigid.contacts import CONTACT_EPISODE_FIELDS
from skydock.sim.rigid.world import RigidRecoveryWorld, quat_to_rotmat


def hold(world: RigidRecoveryWorld, seconds: float, v_ref_C: np.ndarray | None = None) -> list[np.ndarray]:
    """Physics steps with the child tracking ``v_ref_C`` (default: the deck velocity).

    Returns the child's offset from the carrier in the carrier's body frame after each step.
    """
    steps = round(seconds / world.physics_dt)
    zero = np.zeros((world.n, 3))
    out = []
    for _ in range(steps):
        world._physics_step(world.v_M0 if v_ref_C is None else v_ref_C, zero, zero)
        R_M = quat_to_rotmat(world.qpos[:, 0, 3:])
        out.append(np.einsum("nji,nj->ni", R_M, world.qpos[:, 1, :3] - world.qpos[:, 0, :3]))
    return out


def fresh_world(n: int = 2, v_deck: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> RigidRecoveryWorld:
    w = RigidRecoveryWorld(n, SkydockConfig(), seed=0, difficulty=0.0)
    w.v_M0[:] = v_deck
    w.qvel[:, 0, :3] = v_deck
    w.trim_force_M[:] = 0.0
    w.k_dw[:] = 0.0
    return w


@pytest.mark.parametrize("v_deck", [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
def test_seated_welded_child_stays_put(v_deck: tuple[float, float, float]) -> None:
    """On a hovering and on a 1 m/s translating carrier the welded, disarmed child neither sinks nor jitters."""
    w = fresh_world(2, v_deck)
    w.seat_child(np.arange(2))
    w._weld(np.arange(2))
    w.child_armed[:] = False
    rel = np.array(hold(w, 3.0))
    drift = np.abs(rel - rel[0]).max()
    assert drift < 2e-3
    assert rel[-50:].std(axis=0).max() < 1e-4
    if v_deck[0] > 0:
        assert w.qpos[0, 0, 0] - w.origin[0, 0] == pytest.approx(3.0, abs=0.3)


def test_released_child_is_pushed_off_but_welded_one_is_not() -> None:
    """A 40 N lateral push slides a released, disarmed child off the deck; the weld holds a captured one."""
    w = fresh_world(2)
    w.seat_child(np.arange(2))
    w._weld(np.array([0]))
    w.child_armed[:] = False
    w.extra_force_C[:] = (40.0, 0.0, 0.0)
    rel = np.array(hold(w, 1.0))
    assert np.abs(rel[-1, 0, :2] - rel[0, 0, :2]).max() < 5e-3  # welded
    assert rel[-1, 1, 0] - rel[0, 1, 0] > 0.5  # released: pushed off the 0.475 m deck radius
    assert w.captured().tolist() == [True, False]


def test_unwelded_seated_child_rests_on_the_deck() -> None:
    """Deck contact alone carries a disarmed child's weight: it settles at the seated height."""
    w = fresh_world(1)
    w.seat_child(np.arange(1))
    w.child_armed[:] = False
    rel = np.array(hold(w, 2.0))
    expected = w.pM.deck_height_m + w.seat
    assert rel[-1, 0, 2] == pytest.approx(expected, abs=2e-3)


def test_episode_reports_the_terminal_simulators_fields() -> None:
    """A recovery episode in MuJoCo gives the same outcome enum, reward terms and episode fields."""
    cfg = SkydockConfig()
    w = RigidRecoveryWorld(4, cfg, seed=3, difficulty=0.3)
    teacher = TeacherController(cfg.autonomy)
    obs = w.reset()
    episodes: dict[str, list[np.ndarray]] = {}
    for _ in range(w.max_steps):
        res = w.step(teacher.act(obs))
        obs = res.obs
        assert set(res.reward_terms) == set(REWARD_TERMS)
        np.testing.assert_allclose(res.reward, sum(res.reward_terms.values()), rtol=1e-6, atol=1e-6)
        for k, v in res.episodes.items():
            episodes.setdefault(k, []).append(v)
        if w.ended.all():
            break
    assert w.ended.all()
    table = {k: np.concatenate(v) for k, v in episodes.items()}
    assert set(table) == set(EPISODE_FIELDS) | set(CONTACT_EPISODE_FIELDS)  # plus the contact outcomes
    assert set(table["outcome"].astype(int)) <= {int(o) for o in Outcome if o != Outcome.RUNNING}
    assert (table["outcome"] == Outcome.SUCCESS).sum() >= 3  # easy episodes: the teacher docks
    assert w.captured()[table["outcome"] == Outcome.SUCCESS].all() if len(table["outcome"]) == 4 else True


def test_random_actions_never_produce_nan() -> None:
    cfg = SkydockConfig()
    w = RigidRecoveryWorld(3, cfg, seed=1, difficulty=1.0, auto_reset=True)
    g = np.random.default_rng(0)
    obs = w.reset()
    for _ in range(150):
        res = w.step(g.uniform(-1, 1, (3, 3)))
        assert np.isfinite(res.obs).all() and np.isfinite(res.reward).all()
        assert np.isfinite(w.data.qpos).all()
        assert not (res.outcome == Outcome.NUMERICAL_FAULT).any()
    del obs


def test_batched_pair_matches_single_pair_physics() -> None:
    """Pair 0 of a 3-pair model follows the same trajectory as a 1-pair model from the same state."""
    big, small = fresh_world(3), fresh_world(1)
    for w in (big, small):
        w.qpos[0, 1, :3] = w.qpos[0, 0, :3] + np.array([0.3, -0.2, 1.2])
        w.qvel[0, 1, :3] = (0.1, 0.05, -0.2)
    v_ref = np.array([[0.2, -0.1, -0.3]])
    a = np.array(hold(big, 1.0, np.repeat(v_ref, 3, axis=0)))[:, 0]
    b = np.array(hold(small, 1.0, v_ref))[:, 0]
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_generalized_forces_equal_the_body_wrench() -> None:
    """The world's free-joint generalized forces are the wrench xfrc_applied would apply at each CoM."""
    w = RigidRecoveryWorld(3, SkydockConfig(), seed=2, difficulty=1.0)
    g = np.random.default_rng(1)
    for _ in range(5):
        w.step(g.uniform(-1, 1, (3, 3)))
    zero = np.zeros((3, 3))
    w._physics_step(w.v_M0, zero + 0.5, zero - 0.3)  # leaves this step's forces in qfrc_applied
    m, d = w.model, w.data
    mujoco.mj_forward(m, d)
    qacc = d.qacc.copy()
    assert np.abs(w.qfrc).max() > 1.0
    xfrc = d.xfrc_applied[1:].reshape(3, 2, 6)
    for b in range(2):
        R = quat_to_rotmat(w.qpos[:, b, 3:])
        xfrc[:, b, :3] = w.qfrc[:, b, :3]
        xfrc[:, b, 3:] = np.einsum("nij,nj->ni", R, w.qfrc[:, b, 3:])
    d.qfrc_applied[:] = 0.0
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc, qacc, rtol=1e-12, atol=1e-12 * np.abs(qacc).max())


@pytest.mark.parametrize("tau_s", [0.16, 0.32])
def test_hard_touchdown_is_reported_as_a_contact_outcome(tau_s: float) -> None:
    """A child driven down onto the deck at 1 m/s with the gate off lands hard: contact_hard, whatever its tuning.

    (The episode's outcome is the loop's 20 Hz classification of the state after the impact:
    CRASH or, if the child is sampled slow in the seated corridor after the bounce, SUCCESS.)
    """
    from skydock.config import with_overrides

    cfg = with_overrides(SkydockConfig(), {"rigid_world.gate_enabled": False})
    w = RigidRecoveryWorld(1, cfg, seed=0, difficulty=0.0)
    w.set_child_response(np.arange(1), np.array([tau_s]))
    w.seat_child(np.arange(1))
    w.qpos[0, 1, 2] += 1.0
    w.qvel[0, 1, 2] = -1.2
    w.k_dw[:] = 0.0
    outcome, fields = None, {}
    for _ in range(40):
        res = w.step(np.array([[0.0, 0.0, -1.0]]))
        if res.done_rows.size:
            outcome, fields = int(res.episodes["outcome"][0]), res.episodes
            break
    assert outcome in (Outcome.CRASH, Outcome.SUCCESS)
    assert fields["length_s"][0] < 1.2  # ended at the touchdown
    assert fields["contact_hard"][0] == 1.0 and fields["impact_speed_m_s"][0] > w.cfg.success.vertical_speed_max_m_s


def _range_world() -> RigidRecoveryWorld:
    """Level carriers at their cells; children level and at rest: seated (0), 1.2 m above the deck centre (1),
    beside the deck 1.0 m above its plane (2), beside it 5 m up (3, beyond the 12 m range to the ground)."""
    w = fresh_world(4)
    w.seat_child(np.arange(4))
    w._weld(np.array([0]))
    w.qpos[1:, 1, 2] += (1.2, 1.0, 5.0)
    w.qpos[2:, 1, 0] += (1.5, 1.5)
    return w


def test_child_range_ray_reads_the_deck_or_the_ground() -> None:
    """The child's downward beam: over the deck it reads the landing-gear gap (plus the seated reading); beside
    the deck it reads the ground plane 7.6 m below the carriers, or nothing beyond the sensor's range."""
    w = _range_world()
    st = w._true_state()
    r = w._child_range_truth(st)
    gap = -(st["p_M"] - st["p_C"])[:, 2]
    np.testing.assert_allclose(r[:2] - w.seated_range_C, gap[:2], atol=1e-9)  # deck under the beam
    assert gap[0] == pytest.approx(0.0, abs=1e-9) and gap[1] == pytest.approx(1.2, abs=1e-9)
    hub_z = w.qpos[:, 1, 2] + w.hub_bottom  # hub underside above MuJoCo's ground plane (z = 0)
    assert r[2] == pytest.approx(hub_z[2], abs=1e-9) and 8.0 < r[2] < 12.0  # the ground
    assert np.isnan(r[3]) and hub_z[3] > w.cfg.sensors.range.max_range_m  # out of range: no return
    # a tilted child's beam is slanted: it hits the deck farther away
    q = w.qpos[1, 1, 3:].copy()
    a = np.radians(10.0)
    w.qpos[1, 1, 3:] = (np.cos(a / 2), np.sin(a / 2), 0.0, 0.0)
    r_tilt = w._child_range_truth(w._true_state())[1]
    w.qpos[1, 1, 3:] = q
    assert r_tilt > r[1] * 1.01


def test_loop_senses_the_ray_cast_range_with_its_own_noise() -> None:
    """Each step hands the loop the ray-cast gap with the loop's range noise and dropout (its per-step blocks;
    the sensor's own generator is not drawn); invalid where out of range."""
    w = _range_world()
    w.child_armed[:] = False  # the welded child (row 0) stays seated; the others are put back before each step
    q0, v0 = w.qpos[1:, 1].copy(), w.qvel[1:, 1].copy()
    rng_before = copy.deepcopy(w.loop.range.rng)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    observe = w.loop.observe

    def spy(*args: object, **kw: object) -> object:
        gap_ok = kw["range_gap"]
        seen.append((gap_ok[0].copy(), gap_ok[1].copy()))  # type: ignore[index]
        return observe(*args, **kw)  # type: ignore[arg-type]

    w.loop.observe = spy  # type: ignore[method-assign]
    errs, truth_gap = [], []
    for _ in range(60):
        w.qpos[1:, 1], w.qvel[1:, 1] = q0, v0
        w.step(np.zeros((4, 3)))
        st = w._true_state()
        truth_gap.append(w._child_range_truth(st) - w.seated_range_C)
        errs.append(w.range_gap_C[0] - truth_gap[-1])
    np.testing.assert_array_equal(w.loop.range.rng.random(4), rng_before.random(4))
    gaps = np.array([g for g, _ in seen])
    valid = np.array([v for _, v in seen])
    np.testing.assert_array_equal(gaps[-1], w.range_gap_C[0])
    assert not valid[:, 3].any() and np.isnan(gaps[:, 3]).all()  # no return beyond 12 m
    ok = valid[:, 0]
    assert 0.8 < ok.mean() < 1.0  # ~4 % dropout
    e = np.array(errs)[:, 0][ok]
    sigma = w.cfg.sensors.range.noise_sigma_m
    assert abs(e.mean()) < 3 * sigma / np.sqrt(e.size) + 1e-3 and 0.5 * sigma < e.std() < 1.5 * sigma
    assert np.all(np.abs(gaps[ok, 0]) < 5 * sigma)  # the seated child reads a gap of ~0
    assert valid[:, 2].mean() > 0.8 and np.all(gaps[valid[:, 2], 2] > 7.0)  # the one beside the deck: the ground
