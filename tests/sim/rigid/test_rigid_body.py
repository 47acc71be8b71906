"""Reference integrator and quaternion helpers: conventions, conservation laws, forces."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from skydock.sim.rigid.rigid_body import (
    RigidBodySim,
    cross3,
    quat_conj,
    quat_from_rotmat,
    quat_from_yaw,
    quat_integrate_body_rate,
    quat_mul,
    quat_normalize,
    quat_to_rotmat,
    quat_to_rpy,
    quat_z_axis,
)

from ._rigid_helpers import DT_S, VEHICLES


def _random_quats(n: int, seed: int) -> np.ndarray:
    q = quat_normalize(np.random.default_rng(seed).normal(size=(n, 4)))
    return np.where(q[:, :1] < 0, -q, q)


def test_quaternion_helpers() -> None:
    q = _random_quats(200, 0)
    R = quat_to_rotmat(q)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_from_rotmat(R), q, atol=1e-12)
    np.testing.assert_allclose(quat_z_axis(q), R[:, :, 2], atol=1e-15)
    p = _random_quats(200, 1)
    np.testing.assert_allclose(quat_to_rotmat(quat_mul(p, q)), quat_to_rotmat(p) @ R, atol=1e-12)
    np.testing.assert_allclose(quat_mul(q, quat_conj(q)), np.tile([1.0, 0, 0, 0], (200, 1)), atol=1e-12)
    a, b = np.random.default_rng(2).normal(size=(2, 50, 3))
    np.testing.assert_allclose(cross3(a, b), np.cross(a, b), atol=1e-12)


def test_frame_conventions() -> None:
    # ENU yaw: +90 deg points the body x axis north (world +y)
    R = quat_to_rotmat(quat_from_yaw(np.array([np.pi / 2])))[0]
    np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-12)
    # FLU: a positive rotation about body y (pitch) puts the nose down
    h = 0.1
    q_pitch = np.array([[np.cos(h / 2), 0.0, np.sin(h / 2), 0.0]])
    assert quat_to_rotmat(q_pitch)[0][2, 0] < 0  # body x has a downward world component
    np.testing.assert_allclose(quat_to_rpy(q_pitch)[0], [0.0, h, 0.0], atol=1e-12)


def test_body_rate_integration_is_exact_for_constant_rates() -> None:
    rng = np.random.default_rng(3)
    q0 = _random_quats(10, 4)
    w = rng.normal(size=(10, 3))
    q = q0.copy()
    for _ in range(250):  # 1 s
        q = quat_integrate_body_rate(q, w, DT_S)
    # exact: q0 ⊗ exp(w t / 2)
    ang = np.linalg.norm(w, axis=1, keepdims=True)
    dq = np.concatenate([np.cos(ang / 2), np.sin(ang / 2) * w / ang], axis=1)
    expect = quat_mul(q0, dq)
    np.testing.assert_allclose(quat_to_rotmat(q), quat_to_rotmat(expect), atol=1e-10)
    # zero rate keeps the attitude
    np.testing.assert_allclose(quat_integrate_body_rate(q0, np.zeros((10, 3)), DT_S), q0, atol=1e-15)


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_hover_speeds_balance_gravity(name: str) -> None:
    p, _ = VEHICLES[name]
    sim = RigidBodySim(p, 2)
    sim.reset(q_WB=quat_from_yaw(np.array([0.3, -2.0])))
    for _ in range(250):
        sim.step(np.full((2, p.n_rotors), p.omega_hover_rad_s), DT_S)
    np.testing.assert_allclose(sim.a_W, 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.p_W, 0.0, atol=1e-12)


def test_external_force_gravity_and_drag() -> None:
    p, _ = VEHICLES["child"]
    sim = RigidBodySim(p, 3)
    hover = np.full((3, 4), p.omega_hover_rad_s)
    f = np.array([[1.9, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    sim.step(hover, DT_S, f_ext_W=f)
    np.testing.assert_allclose(sim.a_W[0], [1.0, 0.0, 0.0], atol=1e-12)  # a = f / m
    # rotors at idle (the command is clipped to omega_min): nearly free fall
    sim.reset()
    sim.reset(omega_rotor=p.omega_min_rad_s)
    sim.step(np.zeros((3, 4)), DT_S)
    idle = p.n_rotors * p.k_f_N_per_rad2_s2 * p.omega_min_rad_s**2 / p.mass_kg
    np.testing.assert_allclose(sim.a_W[:, 2], -p.gravity_m_s2 + idle, rtol=1e-12)
    # a wind from the west pushes a hovering vehicle east
    sim.reset()
    sim.step(hover, DT_S, wind_W=np.tile([5.0, 0.0, 0.0], (3, 1)))
    assert np.all(sim.a_W[:, 0] > 0)


def test_torque_free_rotation_conserves_momentum_and_energy() -> None:
    p, _ = VEHICLES["carrier"]
    sim = RigidBodySim(p, 1)
    sim.reset(omega_B=np.array([[0.3, -0.4, 1.0]]))
    J = np.asarray(p.inertia_B_kg_m2)
    # switch thrust and drag off: rotors stopped, no drag (free fall)
    sim.omega_rotor[:] = 0.0
    sim.params = replace(
        p, omega_min_rad_s=0.0, omega_max_rad_s=0.0, drag_lin_B_n_s_m=np.zeros(3), drag_quad_B_n_s2_m2=np.zeros(3)
    )

    def momentum() -> np.ndarray:
        return (quat_to_rotmat(sim.q_WB) @ (J @ sim.omega_B[0]))[0]

    L0, E0 = momentum(), 0.5 * sim.omega_B[0] @ J @ sim.omega_B[0]
    for _ in range(500):  # 2 s
        sim.step(np.zeros((1, 6)), DT_S)
    energy = 0.5 * sim.omega_B[0] @ J @ sim.omega_B[0]
    np.testing.assert_allclose(momentum(), L0, rtol=0.01, atol=1e-3 * float(np.linalg.norm(L0)))
    assert energy == pytest.approx(E0, rel=0.01)
    np.testing.assert_allclose(sim.a_W[0], [0.0, 0.0, -p.gravity_m_s2], atol=1e-12)
