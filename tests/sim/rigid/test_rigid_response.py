"""Per-episode closed-loop responses realised in the MuJoCo world: the child's velocity time constant."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.errors import ConfigError
from skydock.sim.rigid import kernels as kn
from skydock.sim.rigid.flight_control import nominal_row_gains
from skydock.sim.rigid.world import RigidRecoveryWorld

from ._rigid_helpers import rise_time_63

STEP_M_S = 0.2  # small step (no limit reached), as docs/flight_control.md
TAU_TOL_S = 0.004  # measured vs target time constant (one physics step)


def _quiet_world(n: int) -> RigidRecoveryWorld:
    """Pairs with no wake, trim, gusts or deck motion; each child hovering at rest 2 m above its deck."""
    w = RigidRecoveryWorld(n, SkydockConfig(), seed=0, difficulty=0.0)
    w.k_dw[:] = 0.0
    w.trim_force_M[:] = 0.0
    w.v_M0[:] = 0.0
    w.qvel[:] = 0.0
    w.qpos[:, 0, :3] = w.origin
    w.qpos[:, 1, :3] = w.origin + w.deck_B + np.array([0.0, 0.0, w.seat + 2.0])
    w.qpos[:, :, 3:] = (1.0, 0.0, 0.0, 0.0)
    w.omega_M[:] = w.pM.omega_hover_rad_s
    w.omega_C[:] = w.pC.omega_hover_rad_s
    w.ctrl_M.reset()
    w.ctrl_C.reset()
    return w


def _step_response(w: RigidRecoveryWorld, v_ref: np.ndarray, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Child velocities (steps + 1, N, 3) after each physics step (0 at t = 0) with ``v_ref`` held."""
    steps = round(seconds / w.physics_dt)
    zero = np.zeros((w.n, 3))
    v = np.zeros((steps + 1, w.n, 3))
    for k in range(steps):
        w._physics_step(v_ref, zero, zero)
        v[k + 1] = w.qvel[:, 1, :3]
    return w.physics_dt * np.arange(steps + 1), v


def test_child_velocity_time_constant_is_the_target_in_mujoco() -> None:
    """Measured 63 % rise time of small velocity steps = the target tau at min, middle and max of the range."""
    ic = SkydockConfig().initial
    lo, hi = ic.time_constant_min_s, ic.time_constant_max_s
    targets = np.array([lo, 0.5 * (lo + hi), hi])
    w = _quiet_world(6)  # rows 0-2: horizontal (x) steps, 3-5: vertical (up) steps
    w.set_child_response(np.arange(6), np.concatenate([targets, targets]))
    v_ref = np.zeros((6, 3))
    v_ref[:3, 0] = STEP_M_S
    v_ref[3:, 2] = STEP_M_S
    t, v = _step_response(w, v_ref, 3.0)
    measured = {}
    for i in range(6):
        axis = 0 if i < 3 else 2
        y = v[:, i, axis]
        tau = rise_time_63(t, y, STEP_M_S)
        measured[(i, axis)] = tau
        assert tau == pytest.approx(targets[i % 3], abs=TAU_TOL_S), (i, tau, targets[i % 3])
        assert lo - 1e-3 <= tau <= hi + 1e-3  # inside the paper's range (to the 1 ms of the fit)
        assert y.max() / STEP_M_S - 1.0 < 0.10, (i, y.max())  # well damped at every time constant
        late = y[t > t[-1] - 1.0]
        assert np.ptp(late) / STEP_M_S < 0.03  # no sustained oscillation
        assert abs(y[-1] / STEP_M_S - 1.0) < 0.05  # settles (the PI's slow integrator mode)
        cross = np.delete(v[:, i], axis, axis=1)
        assert np.abs(cross).max() < 0.1 * STEP_M_S  # little coupling into the other axes
    # faster targets are faster on both axes
    assert measured[(0, 0)] < measured[(1, 0)] < measured[(2, 0)]
    assert measured[(3, 2)] < measured[(4, 2)] < measured[(5, 2)]


def test_each_episode_gets_its_sampled_time_constant() -> None:
    """Resets tune each row's child to its episode's tau (uniform in the configured range); the carrier keeps its gains."""
    cfg = SkydockConfig()
    w = RigidRecoveryWorld(16, cfg, seed=4, difficulty=1.0, auto_reset=True)
    ic = cfg.initial
    tau0 = w.tau_C.copy()
    assert np.all((tau0 >= ic.time_constant_min_s) & (tau0 <= ic.time_constant_max_s))
    assert np.ptp(tau0) > 0.05  # they differ per episode
    k_xy, k_z = w.response_C.scales_for(tau0)
    nom = nominal_row_gains(cfg.rigid.control_child)
    np.testing.assert_allclose(w.ctrl_C.row_gains[:, kn.R_VEL_P], k_xy * nom[kn.R_VEL_P], rtol=1e-12)
    np.testing.assert_allclose(w.ctrl_C.row_gains[:, kn.R_VEL_P + 2], k_z * nom[kn.R_VEL_P + 2], rtol=1e-12)
    np.testing.assert_allclose(w.ctrl_C.row_gains[:, kn.R_VEL_I + 2], k_z**2 * nom[kn.R_VEL_I + 2], rtol=1e-12)
    np.testing.assert_array_equal(w.ctrl_M.row_gains, np.tile(nominal_row_gains(cfg.rigid.control_carrier), (16, 1)))
    rows = np.array([2, 9])
    w._reset_rows(rows)
    changed = np.flatnonzero(w.tau_C != tau0)
    assert set(changed.tolist()) == set(rows.tolist())


def test_unrealisable_time_constant_range_is_a_config_error() -> None:
    cfg = with_overrides(SkydockConfig(), {"initial.time_constant_max_s": 0.9})
    with pytest.raises(ConfigError, match=r"initial\.time_constant_max_s"):
        RigidRecoveryWorld(1, cfg)
