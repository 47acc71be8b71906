"""Mixer: allocation matrix, exact inversion when unsaturated, PX4-like priorities when saturated."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.sim.rigid.mixer import Mixer, allocation_matrix
from skydock.sim.rigid.vehicles import rotor_wrench_B

from ._rigid_helpers import VEHICLES

NAMES = ["carrier", "child"]


def _mixer(name: str) -> Mixer:
    return Mixer(VEHICLES[name][0])


@pytest.mark.parametrize("name", NAMES)
def test_allocation_matrix_matches_rotor_model(name: str) -> None:
    p = VEHICLES[name][0]
    rng = np.random.default_rng(1)
    omega = rng.uniform(p.omega_min_rad_s, p.omega_max_rad_s, size=(16, p.n_rotors))
    f_B, tau_B = rotor_wrench_B(p, omega)
    w = np.square(omega) @ allocation_matrix(p).T
    np.testing.assert_allclose(w[:, 0], f_B[:, 2], rtol=1e-12)
    np.testing.assert_allclose(w[:, 1:], tau_B, rtol=1e-10, atol=1e-12)
    m = Mixer(p)
    np.testing.assert_allclose(m.A @ m.B, np.eye(4), atol=1e-9)  # full row rank: A B = I


def _feasible_wrenches(name: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    p = VEHICLES[name][0]
    rng = np.random.default_rng(seed)
    T = p.weight_N * rng.uniform(0.7, 1.3, n)
    arm = p.arm_length_m * p.weight_N
    tau = np.stack(
        [
            rng.uniform(-0.03, 0.03, n) * arm,
            rng.uniform(-0.03, 0.03, n) * arm,
            rng.uniform(-0.02, 0.02, n) * p.weight_N * 0.02,
        ],
        axis=1,
    )
    return T, tau


@pytest.mark.parametrize("name", NAMES)
def test_unsaturated_allocation_reproduces_the_wrench(name: str) -> None:
    m = _mixer(name)
    T, tau = _feasible_wrenches(name, 200, seed=2)
    a = m.allocate(T, tau)
    assert not a.any_saturated.any()
    np.testing.assert_allclose(a.wrench[:, 0], T, rtol=1e-9)
    np.testing.assert_allclose(a.wrench[:, 1:], tau, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(m.wrench(a.omega_rad_s), a.wrench, rtol=1e-12, atol=1e-12)
    p = VEHICLES[name][0]
    assert np.all((a.omega_rad_s >= p.omega_min_rad_s) & (a.omega_rad_s <= p.omega_max_rad_s))


@pytest.mark.parametrize("name", NAMES)
def test_yaw_is_reduced_before_thrust_and_roll_pitch(name: str) -> None:
    p = VEHICLES[name][0]
    m = _mixer(name)
    arm = p.arm_length_m * p.weight_N
    T = np.full(4, p.weight_N)
    tau = np.array(
        [[0.05 * arm, -0.03 * arm, 5.0], [0.0, 0.04 * arm, -5.0], [0.0, 0.0, 50.0], [-0.02 * arm, 0.0, -50.0]]
    )
    tau[:, 2] *= p.k_m_Nm_per_rad2_s2 / p.k_f_N_per_rad2_s2 * p.weight_N / 5.0  # far beyond the yaw authority
    a = m.allocate(T, tau)
    np.testing.assert_allclose(a.wrench[:, 0], T, rtol=1e-9)  # thrust kept
    np.testing.assert_allclose(a.wrench[:, 1:3], tau[:, :2], rtol=1e-7, atol=1e-9)  # roll/pitch kept
    assert np.all(a.saturated[:, 3]) and not a.saturated[:, :3].any()
    yaw = a.wrench[:, 3]
    assert np.all(np.sign(yaw) == np.sign(tau[:, 2]))  # reduced, never reversed
    assert np.all(np.abs(yaw) < np.abs(tau[:, 2]))
    # the yaw obtained is the most the bounds allow: some rotor sits on a bound
    u = np.square(a.omega_rad_s)
    on_bound = np.isclose(u, m.u_max, rtol=1e-6) | np.isclose(u, m.u_min, rtol=1e-6)
    assert on_bound.any(axis=1).all()


@pytest.mark.parametrize("name", NAMES)
def test_collective_is_shifted_to_keep_roll_pitch(name: str) -> None:
    p = VEHICLES[name][0]
    m = _mixer(name)
    arm = p.arm_length_m * p.weight_N
    T_max = p.n_rotors * p.thrust_max_per_rotor_N
    T_min = p.n_rotors * p.k_f_N_per_rad2_s2 * p.omega_min_rad_s**2
    # near full thrust with a roll demand, and near idle with a pitch demand
    T = np.array([0.98 * T_max, 1.02 * T_min])
    tau = np.array([[0.06 * arm, 0.0, 0.0], [0.0, -0.06 * arm, 0.0]])
    a = m.allocate(T, tau)
    np.testing.assert_allclose(a.wrench[:, 1:3], tau[:, :2], rtol=1e-7, atol=1e-9)  # attitude kept
    assert a.wrench[0, 0] < T[0] and a.wrench[1, 0] > T[1]  # collective gave way (down at the top, up at idle)
    assert np.all(a.saturated[:, 0])


@pytest.mark.parametrize("name", NAMES)
def test_infeasible_roll_pitch_is_scaled_keeping_direction(name: str) -> None:
    p = VEHICLES[name][0]
    m = _mixer(name)
    arm = p.arm_length_m * p.weight_N
    T = np.array([p.weight_N])
    tau = np.array([[3.0 * arm, 2.0 * arm, 0.0]])
    a = m.allocate(T, tau)
    got = a.wrench[0, 1:3]
    assert np.all(np.sign(got) == np.sign(tau[0, :2]))
    assert got[0] / got[1] == pytest.approx(tau[0, 0] / tau[0, 1], rel=1e-6)  # direction kept
    assert np.linalg.norm(got) < np.linalg.norm(tau[0, :2])


@pytest.mark.parametrize("name", NAMES)
def test_random_wrenches_stay_in_bounds_and_batch_equals_single(name: str) -> None:
    p = VEHICLES[name][0]
    m = _mixer(name)
    rng = np.random.default_rng(3)
    n = 300
    T = rng.uniform(-0.5, 4.0, n) * p.weight_N
    tau = rng.normal(size=(n, 3)) * np.array([0.3, 0.3, 0.05]) * p.weight_N * p.arm_length_m
    a = m.allocate(T, tau)
    assert np.all(np.isfinite(a.omega_rad_s))
    assert np.all(a.omega_rad_s >= p.omega_min_rad_s - 1e-9)
    assert np.all(a.omega_rad_s <= p.omega_max_rad_s + 1e-9)
    single = np.concatenate([m.allocate(T[i : i + 1], tau[i : i + 1]).omega_rad_s for i in range(n)])
    np.testing.assert_array_equal(single, a.omega_rad_s)


@pytest.mark.parametrize("name", NAMES)
def test_priorities_beat_plain_clipping(name: str) -> None:
    p = VEHICLES[name][0]
    m = _mixer(name)
    rng = np.random.default_rng(4)
    n = 200
    T = rng.uniform(1.4, 2.2, n) * p.weight_N
    tau = rng.normal(size=(n, 3)) * np.array([0.08, 0.08, 0.02]) * p.weight_N * p.arm_length_m
    a = m.allocate(T, tau)
    u_clip = np.clip(np.concatenate([T[:, None], tau], axis=1) @ m.B.T, m.u_min, m.u_max)
    w_clip = u_clip @ m.A.T
    sat = a.any_saturated
    assert sat.sum() > 40  # the draw does saturate
    err_rp = np.linalg.norm(a.wrench[sat, 1:3] - tau[sat, :2], axis=1)
    err_rp_clip = np.linalg.norm(w_clip[sat, 1:3] - tau[sat, :2], axis=1)
    assert np.all(err_rp <= err_rp_clip + 1e-9)
    assert err_rp.mean() < 0.5 * err_rp_clip.mean()
