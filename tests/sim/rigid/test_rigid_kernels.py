"""The numba kernels: the fused world step equals the composition of the public functions; one compiled version each."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from skydock.config import SkydockConfig, WakeConfig
from skydock.disturbances import wake_force_n
from skydock.sim.rigid import kernels as kn
from skydock.sim.rigid.flight_control import CascadedController, attitude_from_thrust, attitude_rate_setpoint
from skydock.sim.rigid.mixer import Mixer
from skydock.sim.rigid.rigid_body import quat_to_rotmat, rotate_W_to_B
from skydock.sim.rigid.vehicles import drag_force_B, motor_lag_step, rotor_wrench_B
from skydock.sim.rigid.world import RigidRecoveryWorld

from ._rigid_helpers import DT_S, VEHICLES


@pytest.mark.parametrize("direction", ["down", "up"])
def test_wake_kernel_matches_the_shared_wake_model(direction: str) -> None:
    """The world kernel's wake is ``skydock.disturbances.wake_force_n`` (the terminal simulator's model)."""
    cfg = dataclasses.replace(WakeConfig(), direction=direction)
    rng = np.random.default_rng(4)
    n = 200
    e = rng.normal(scale=0.5, size=(n, 2))
    e[:3] = 0.0  # on the axis
    gap = rng.uniform(-0.3, 2.0, n)
    k = rng.uniform(0.0, 2.0, n)
    ref = wake_force_n(e, gap, k, cfg)
    got = np.array(
        [
            kn._wake(
                e[i, 0],
                e[i, 1],
                gap[i],
                k[i],
                2.0 * cfg.sigma_r_m**2,
                cfg.h0_m,
                cfg.lateral_fraction,
                direction == "down",
            )
            for i in range(n)
        ]
    )
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-15)


def test_fused_world_step_equals_the_public_functions() -> None:
    """One ``world_physics_step`` call = controllers, motor lag, rotor wrench, drag, wake and forces composed from the API."""
    n = 4
    w = RigidRecoveryWorld(n, SkydockConfig(), seed=5, difficulty=1.0)
    g = np.random.default_rng(2)
    for _ in range(4):
        w.step(g.uniform(-1, 1, (n, 3)))
    w.k_dw[:] = (0.5, 1.0, 2.0, 1.5)
    w.extra_force_C[:] = g.normal(size=(n, 3))
    w.child_armed[:] = (True, False, True, True)
    v_ref_C = g.normal(size=(n, 3))
    f_gust_C, f_gust_M = g.normal(size=(n, 3)), g.normal(size=(n, 3))
    h = w.physics_dt
    omega_C0 = w.omega_C.copy()
    qM, qC = w.qpos[:, 0].copy(), w.qpos[:, 1].copy()
    vM, vC = w.qvel[:, 0].copy(), w.qvel[:, 1].copy()
    # reference: the same step from the public functions
    cM, cC = copy.deepcopy(w.ctrl_M), copy.deepcopy(w.ctrl_C)
    p_ref = w.p_ref_M + w.v_M0 * h
    att_off = w.osc_amp_cmd * np.sin(w.osc_w[:, None] * w.osc_t[:, None] + w.osc_phase_cmd)  # carrier wobble
    assert np.abs(att_off).max() > 1e-3
    osc_t = w.osc_t + h
    cmd_M = cM.update(qM[:, :3], vM[:, :3], qM[:, 3:], vM[:, 3:], w.v_M0, 0.0, h, p_ref_W=p_ref, att_offset=att_off)
    cmd_C = cC.update(qC[:, :3], vC[:, :3], qC[:, 3:], vC[:, 3:], v_ref_C, 0.0, h)
    cmd_C[~w.child_armed] = 0.0
    om_M = motor_lag_step(w.omega_M, cmd_M, w.pM, h)
    om_C = motor_lag_step(w.omega_C, cmd_C, w.pC, h)
    R_M, R_C = quat_to_rotmat(qM[:, 3:]), quat_to_rotmat(qC[:, 3:])
    fM, tM = rotor_wrench_B(w.pM, om_M)
    fC, tC = rotor_wrench_B(w.pC, om_C)
    fM += drag_force_B(w.pM, rotate_W_to_B(R_M, vM[:, :3]))
    fC += drag_force_B(w.pC, rotate_W_to_B(R_C, vC[:, :3]))
    e = qM[:, :3] + R_M @ w.deck_B - (qC[:, :3] - np.array([0.0, 0.0, w.seat]))
    f_wake = wake_force_n(e[:, :2], -e[:, 2], w.k_dw, w.cfg.disturbances.wake)
    expect = np.empty((n, 2, 6))
    expect[:, 0, :3] = np.einsum("nij,nj->ni", R_M, fM) + f_gust_M + w.trim_force_M
    expect[:, 0, 3:] = tM
    expect[:, 1, :3] = np.einsum("nij,nj->ni", R_C, fC) + f_gust_C + f_wake + w.extra_force_C
    expect[:, 1, 3:] = tC
    assert np.abs(f_wake).max() > 1e-3  # the wake acts
    # the fused kernel (then mj_step, which leaves qfrc_applied as it is)
    w._physics_step(v_ref_C, f_gust_C, f_gust_M)
    scale = np.abs(expect).max()
    np.testing.assert_allclose(w.qfrc, expect, rtol=1e-12, atol=1e-13 * scale)
    np.testing.assert_allclose(w.omega_M, om_M, rtol=1e-14)
    np.testing.assert_allclose(w.omega_C, om_C, rtol=1e-14)
    assert np.all(w.omega_C[1] < omega_C0[1])  # the disarmed child spins down towards idle
    np.testing.assert_allclose(w.p_ref_M, p_ref, rtol=1e-15)
    np.testing.assert_array_equal(w.osc_t, osc_t)
    np.testing.assert_allclose(w.ctrl_M.state, cM.state, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(w.ctrl_C.state, cC.state, rtol=1e-12, atol=1e-14)
    dM, dC = w.ctrl_M.debug, cM.debug
    assert dM is not None and dC is not None
    np.testing.assert_allclose(dM.q_sp_WB, dC.q_sp_WB, rtol=1e-12, atol=1e-15)


def test_true_state_kernel() -> None:
    w = RigidRecoveryWorld(3, SkydockConfig(), seed=1, difficulty=1.0)
    g = np.random.default_rng(0)
    for _ in range(10):
        w.step(g.uniform(-1, 1, (3, 3)))
    st = w._true_state()
    qM, qC = w.qpos[:, 0], w.qpos[:, 1]
    R_M, R_C = quat_to_rotmat(qM[:, 3:]), quat_to_rotmat(qC[:, 3:])
    np.testing.assert_array_equal(st["R_M"], R_M)
    np.testing.assert_array_equal(st["R_C"], R_C)
    np.testing.assert_allclose(st["p_M"], qM[:, :3] + R_M @ w.deck_B - w.origin, rtol=0, atol=1e-12)
    np.testing.assert_allclose(st["p_C"], qC[:, :3] - w.origin - np.array([0.0, 0.0, w.seat]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(st["v_C"], w.qvel[:, 1, :3])
    np.testing.assert_array_equal(st["cam_axis"], -R_C[:, :, 2])
    roll = np.arctan2(R_M[:, 2, 1], R_M[:, 2, 2])
    pitch = -np.arcsin(np.clip(R_M[:, 2, 0], -1.0, 1.0))
    np.testing.assert_allclose(st["tilt"], np.stack([roll, pitch], axis=1), rtol=1e-14, atol=1e-15)


def test_controller_debug_is_consistent() -> None:
    p, cfg = VEHICLES["child"]
    ctl = CascadedController(p, cfg, 2)
    assert ctl.debug is None
    q = np.array([[1.0, 0.0, 0.0, 0.0], [np.cos(0.1), np.sin(0.1), 0.0, 0.0]])
    w = ctl.update(
        np.zeros((2, 3)), np.zeros((2, 3)), q, np.zeros((2, 3)), np.array([[1.0, 0, 0], [0, 0, 0.5]]), 0.3, DT_S
    )
    d = ctl.debug
    assert d is not None
    np.testing.assert_array_equal(d.allocation.omega_rad_s, w)
    np.testing.assert_allclose(np.linalg.norm(d.q_sp_WB, axis=1), 1.0, atol=1e-12)
    # the mixer's request is the debug thrust and torque
    a = d.allocation
    np.testing.assert_allclose(a.wrench[:, 0] + a.unachieved[:, 0], d.thrust_N, rtol=1e-12)
    np.testing.assert_allclose(a.wrench[:, 1:] + a.unachieved[:, 1:], d.torque_sp_B, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(ctl.sat_pos | ctl.sat_neg, a.saturated)
    w[:] = 0.0  # the returned commands are the caller's
    assert np.all(ctl.debug.allocation.omega_rad_s > 0)  # type: ignore[union-attr]


def test_each_kernel_is_compiled_once() -> None:
    """Literal constants or odd layouts would make numba compile extra versions (compile time)."""
    p, cfg = VEHICLES["carrier"]
    w = RigidRecoveryWorld(2, SkydockConfig(), seed=0)
    w.step(np.zeros((2, 3)))
    c = CascadedController(p, cfg, 2)
    z = np.zeros((2, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    c.update(z, z, q, z, z, 0.0, DT_S)
    c.update(z.T.copy().T, z, q, z[:, :], z, np.zeros(2), DT_S, p_ref_W=z, a_ff_W=z)
    Mixer(p).allocate(np.ones(2), z)
    attitude_from_thrust(np.tile([0.0, 0.0, 1.0], (2, 1)), 0.0)
    attitude_rate_setpoint(q, q, 1.0, 1.0, 0.4)
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    attitude_rate_setpoint(q, q, 1.0, 1.0, 0.4, body_z_W=up, body_z_sp_W=up)
    motor_lag_step(np.ones((2, 6)), np.ones((2, 6), dtype=np.float32), p, DT_S)
    omega = np.ones((2, 6))
    omega.flags.writeable = False
    rotor_wrench_B(p, omega)
    drag_force_B(p, np.ones(3))
    multi = {
        name: len(f.signatures)
        for name in dir(kn)
        if hasattr(f := getattr(kn, name), "signatures") and len(f.signatures) > 1
    }
    assert multi == {}
