"""Cascaded flight control in the loop with the reference integrator: hover, step response, batching, robustness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from skydock.sim.rigid.flight_control import CascadedController, attitude_from_thrust, attitude_rate_setpoint
from skydock.sim.rigid.rigid_body import (
    RigidBodySim,
    quat_from_yaw,
    quat_mul,
    quat_to_rotmat,
    quat_to_rpy,
    quat_z_axis,
)

from ._rigid_helpers import CONTROL_DT_S, DT_S, VEHICLES, closed_loop, rise_time_63

NAMES = ["carrier", "child"]
STEP_M_S = 0.2  # "small" step: no acceleration or tilt limit is reached
TAU_RANGE_S = (0.16, 0.32)  # the paper's PX4 velocity-response time constants


@pytest.mark.parametrize("name", NAMES)
def test_hover_is_exact(name: str) -> None:
    p, cfg = VEHICLES[name]
    ctl = CascadedController(p, cfg, 3)
    sim = RigidBodySim(p, 3)
    yaw = np.array([0.0, 1.0, -2.5])
    sim.reset(q_WB=quat_from_yaw(yaw), p_W=np.array([[0.0, 0.0, 5.0], [1.0, 2.0, 3.0], [-4.0, 0.0, 10.0]]))
    p0 = sim.p_W.copy()
    w = ctl.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, np.zeros((3, 3)), yaw, DT_S)
    thrust = p.k_f_N_per_rad2_s2 * np.square(w).sum(axis=1)
    np.testing.assert_allclose(thrust, p.weight_N, rtol=0.01)  # motor thrusts sum to the weight within 1 %
    np.testing.assert_allclose(w, p.omega_hover_rad_s, rtol=1e-9)  # in fact exactly
    tr = closed_loop(p, cfg, np.zeros((3, 3)), 5.0, yaw_ref=yaw, sim=sim, ctl=ctl)
    np.testing.assert_allclose(tr.p_W[-1], p0, atol=1e-6)  # no drift over 5 s
    np.testing.assert_allclose(tr.v_W, 0.0, atol=1e-7)
    np.testing.assert_allclose(quat_to_rpy(tr.q_WB[-1])[:, 2], yaw, atol=1e-7)


def _step_metrics(t: np.ndarray, y: np.ndarray, final: float) -> tuple[float, float, float]:
    """(63 % rise time, overshoot fraction, late peak-to-peak fraction) of a step response."""
    t0 = np.concatenate([[0.0], t])
    y0 = np.concatenate([[0.0], y])
    tau = rise_time_63(t0, y0, final)
    overshoot = y.max() / final - 1.0
    late = y[t > t[-1] - 1.0]
    return tau, overshoot, (late.max() - late.min()) / final


@pytest.mark.parametrize("name", NAMES)
def test_velocity_step_time_constant(name: str) -> None:
    p, cfg = VEHICLES[name]
    a = STEP_M_S
    # x, y (world), x with the vehicle yawed 40 deg, up, down
    v_ref = np.array([[a, 0, 0], [0, a, 0], [a, 0, 0], [0, 0, a], [0, 0, -a]])
    axis = [0, 1, 0, 2, 2]
    sign = [1, 1, 1, 1, -1]
    yaw = np.array([0.0, 0.0, np.radians(40.0), 0.0, 0.0])
    sim = RigidBodySim(p, 5)
    sim.reset(q_WB=quat_from_yaw(yaw))
    tr = closed_loop(p, cfg, v_ref, 4.0, yaw_ref=yaw, sim=sim)
    taus = []
    for j in range(5):
        y = sign[j] * tr.v_W[:, j, axis[j]]
        tau, overshoot, late_p2p = _step_metrics(tr.t_s, y, a)
        taus.append(tau)
        assert TAU_RANGE_S[0] <= tau <= TAU_RANGE_S[1], (name, j, tau)
        assert overshoot < 0.15, (name, j, overshoot)
        assert late_p2p < 0.03, (name, j, late_p2p)  # no sustained oscillation
        assert abs(y[-1] / a - 1.0) < 0.03, (name, j, y[-1])
        cross = np.delete(tr.v_W[:, j], axis[j], axis=1)
        assert np.abs(cross).max() < 0.05 * a
    # horizontal response independent of direction and heading
    assert taus[0] == pytest.approx(taus[1], abs=0.01)
    assert taus[0] == pytest.approx(taus[2], abs=0.01)


@pytest.mark.parametrize("name", NAMES)
def test_large_step_respects_limits(name: str) -> None:
    p, cfg = VEHICLES[name]
    v_ref = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, -2.0]])
    tr = closed_loop(p, cfg, v_ref, 5.0)
    tilt = np.degrees(np.arccos(np.clip(quat_z_axis(tr.q_WB.reshape(-1, 4))[:, 2], -1, 1)))
    assert tilt.max() < cfg.tilt_max_deg + 3.0
    acc = np.diff(tr.v_W, axis=0) / DT_S
    assert np.abs(acc[:, 0, 0]).max() < cfg.acc_xy_max_m_s2 * 1.1 + 0.2
    assert acc[:, 1, 2].max() < cfg.acc_up_max_m_s2 * 1.1 + 0.2
    assert acc[:, 2, 2].min() > -cfg.acc_down_max_m_s2 * 1.1 - 0.2
    np.testing.assert_allclose(tr.v_W[-1], v_ref, atol=0.05 * 3.0)


def _random_scenario(
    name: str, n: int, seed: int, duration_s: float
) -> tuple[RigidBodySim, CascadedController, np.ndarray, np.ndarray, np.ndarray]:
    """Random initial states, 20 Hz random-walk velocity references and yaw, random gust forces."""
    p, cfg = VEHICLES[name]
    rng = np.random.default_rng(seed)
    sim = RigidBodySim(p, n)
    rpy = rng.uniform(-0.5, 0.5, (n, 3)) * np.array([1.0, 1.0, 6.0])
    q = quat_mul(quat_from_yaw(rpy[:, 2]), quat_mul(_qx(rpy[:, 0]), _qy(rpy[:, 1])))
    sim.reset(
        p_W=rng.normal(size=(n, 3)),
        v_W=rng.normal(size=(n, 3)),
        q_WB=q,
        omega_B=rng.normal(scale=1.0, size=(n, 3)),
    )
    ctl = CascadedController(p, cfg, n)
    steps = round(duration_s / DT_S)
    hold = round(CONTROL_DT_S / DT_S)
    n_ctl = steps // hold + 1
    v_ref = np.cumsum(rng.normal(scale=0.3, size=(n_ctl, n, 3)), axis=0)
    v_ref = np.clip(v_ref, [-3.0, -3.0, -1.5], [3.0, 3.0, 1.5])
    yaw = np.cumsum(rng.normal(scale=0.2, size=(n_ctl, n)), axis=0)
    gust_scale = 0.3 * p.weight_N  # far beyond the paper's 1.5 N gust std for the child
    f_ext = gust_scale * rng.normal(size=(n_ctl, n, 3)) * rng.uniform(0, 1, (1, n, 1))
    return sim, ctl, v_ref, yaw, f_ext


def _qx(a: np.ndarray) -> np.ndarray:
    z = np.zeros_like(a)
    return np.stack([np.cos(a / 2), np.sin(a / 2), z, z], axis=-1)


def _qy(a: np.ndarray) -> np.ndarray:
    z = np.zeros_like(a)
    return np.stack([np.cos(a / 2), z, np.sin(a / 2), z], axis=-1)


def _fly_random(name: str, n: int, seed: int, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sim, ctl, v_ref, yaw, f_ext = _random_scenario(name, n, seed, duration_s)
    steps = round(duration_s / DT_S)
    hold = round(CONTROL_DT_S / DT_S)
    cmds = np.empty((steps, n, sim.params.n_rotors))
    err = np.empty((steps, n, 3))
    for k in range(steps):
        j = k // hold
        w = ctl.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, v_ref[j], yaw[j], DT_S)
        sim.step(w, DT_S, f_ext_W=f_ext[j])
        cmds[k] = w
        err[k] = v_ref[j] - sim.v_W
    state = np.concatenate([sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, sim.omega_rotor], axis=1)
    return cmds, err, state


@pytest.mark.parametrize("name", NAMES)
def test_batch_equals_single(name: str) -> None:
    n = 4
    cmds, _, state = _fly_random(name, n, seed=7, duration_s=1.5)
    p, cfg = VEHICLES[name]
    sim_b, _, v_ref, yaw, f_ext = _random_scenario(name, n, 7, 1.5)
    init = (sim_b.p_W, sim_b.v_W, sim_b.q_WB, sim_b.omega_B)
    hold = round(CONTROL_DT_S / DT_S)
    for i in range(n):
        sim = RigidBodySim(p, 1)
        sim.reset(p_W=init[0][i], v_W=init[1][i], q_WB=init[2][i], omega_B=init[3][i])
        ctl = CascadedController(p, cfg, 1)
        for k in range(cmds.shape[0]):
            j = k // hold
            w = ctl.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, v_ref[j, i : i + 1], yaw[j, i], DT_S)
            sim.step(w, DT_S, f_ext_W=f_ext[j, i : i + 1])
            np.testing.assert_allclose(w[0], cmds[k, i], rtol=1e-9, atol=1e-9)
        single = np.concatenate([sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, sim.omega_rotor], axis=1)
        np.testing.assert_allclose(single[0], state[i], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_long_random_runs_stay_finite_and_track(name: str) -> None:
    p, _ = VEHICLES[name]
    cmds, err, state = _fly_random(name, n=32, seed=11, duration_s=8.0)
    assert np.all(np.isfinite(cmds)) and np.all(np.isfinite(state))
    assert np.all(cmds >= p.omega_min_rad_s - 1e-9) and np.all(cmds <= p.omega_max_rad_s + 1e-9)
    np.testing.assert_allclose(np.linalg.norm(state[:, 6:10], axis=1), 1.0, atol=1e-12)
    # it flies where it is told despite the disturbances: median tracking error after the start-up transient
    assert np.median(np.abs(err[500:])) < 0.3


def test_carrier_position_hold_rejects_a_steady_force() -> None:
    p, cfg = VEHICLES["carrier"]
    sim = RigidBodySim(p, 2)
    sim.reset(p_W=np.array([[1.0, -0.5, 9.5], [0.0, 0.0, 10.0]]))
    p_ref = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
    f = np.array([[0.0, 0.0, 0.0], [8.0, -5.0, 3.0]])  # e.g. the child's wake and a steady wind on the deck
    tr = closed_loop(p, cfg, np.zeros((2, 3)), 10.0, p_ref_W=p_ref, f_ext_W=f, sim=sim)
    np.testing.assert_allclose(tr.p_W[-1], p_ref, atol=0.03)
    assert np.abs(tr.p_W[:, 1] - p_ref[1]).max() < 0.15  # 8 N (0.06 g) pushes the 14 kg carrier < 15 cm
    # the move from the offset start stays within the position-hold speed limit
    assert np.linalg.norm(tr.v_W[:, 0, :2], axis=1).max() <= cfg.vel_max_xy_m_s + 0.1


@pytest.mark.parametrize("name", NAMES)
def test_integrators_take_up_a_mass_error(name: str) -> None:
    p, cfg = VEHICLES[name]
    heavy = dataclasses.replace(p, mass_kg=1.1 * p.mass_kg)  # the plant is 10 % heavier than the model
    sim = RigidBodySim(heavy, 1)
    ctl = CascadedController(p, cfg, 1)
    tr = closed_loop(heavy, cfg, np.zeros((1, 3)), 8.0, sim=sim, ctl=ctl)
    v_z = tr.v_W[:, 0, 2]
    assert abs(v_z[-1]) < 0.01  # the vertical integrator has taken up the missing thrust
    assert abs(v_z[-1]) < 0.2 * abs(v_z[round(2.0 / DT_S)])
    assert tr.p_W[:, 0, 2].min() > -0.6  # the sag is bounded


@pytest.mark.parametrize("name", NAMES)
def test_yaw_step(name: str) -> None:
    p, cfg = VEHICLES[name]
    target = np.radians(60.0)
    tr = closed_loop(p, cfg, np.zeros((1, 3)), 5.0, yaw_ref=target)
    rpy = quat_to_rpy(tr.q_WB[:, 0])
    assert rpy[-1, 2] == pytest.approx(target, abs=np.radians(1.0))
    assert np.degrees(np.abs(rpy[:, :2])).max() < 1.0  # yaw does not disturb the tilt
    assert np.abs(tr.p_W[:, 0]).max() < 0.05


def test_reset_clears_only_the_given_rows() -> None:
    p, cfg = VEHICLES["child"]
    ctl = CascadedController(p, cfg, 3)
    sim = RigidBodySim(p, 3)
    closed_loop(p, cfg, np.array([[1.0, 0.5, 0.2]] * 3), 1.0, sim=sim, ctl=ctl)
    before = ctl.vel_int.copy()
    assert np.all(np.abs(before) > 0)
    ctl.reset(np.array([1]))
    np.testing.assert_array_equal(ctl.vel_int[[0, 2]], before[[0, 2]])
    assert np.all(ctl.vel_int[1] == 0) and np.all(ctl.rate_int[1] == 0)
    ctl.reset(np.array([True, False, False]))
    assert np.all(ctl.vel_int[0] == 0) and np.all(ctl.vel_int[2] == before[2])


def test_attitude_setpoint_geometry() -> None:
    rng = np.random.default_rng(5)
    z = rng.normal(size=(50, 3)) + np.array([0, 0, 3.0])
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    yaw = rng.uniform(-np.pi, np.pi, 50)
    q = attitude_from_thrust(z, yaw)
    np.testing.assert_allclose(quat_z_axis(q), z, atol=1e-12)
    # PX4 bodyzToAttitude: x_B = y_C x z_B (normalised), y_C = (-sin yaw, cos yaw, 0)
    y_c = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros(50)], axis=1)
    x_b = np.cross(y_c, z)
    x_b /= np.linalg.norm(x_b, axis=1, keepdims=True)
    R = np.stack([x_b, np.cross(z, x_b), z], axis=-1)
    np.testing.assert_allclose(quat_to_rotmat(q), R, atol=1e-12)
    # the heading of the body x axis projected on the ground is the yaw setpoint
    level = attitude_from_thrust(np.tile([0.0, 0.0, 1.0], (50, 1)), yaw)
    np.testing.assert_allclose(np.angle(np.exp(1j * (quat_to_rpy(level)[:, 2] - yaw))), 0.0, atol=1e-12)
    # rate setpoint: zero at the setpoint; a small roll error asks for a rate of K * angle about x
    assert np.abs(attitude_rate_setpoint(q, q, 6.0, 3.0, 0.4)).max() < 1e-9
    q_err = _qx(np.array([0.02]))
    rate = attitude_rate_setpoint(np.array([[1.0, 0, 0, 0]]), q_err, 6.0, 3.0, 0.4)
    np.testing.assert_allclose(rate[0], [6.0 * 0.02, 0.0, 0.0], rtol=1e-3, atol=1e-9)
    # a small yaw error gets the yaw gain despite the yaw weight
    rate = attitude_rate_setpoint(np.array([[1.0, 0, 0, 0]]), quat_from_yaw(np.array([0.02])), 6.0, 3.0, 0.4)
    np.testing.assert_allclose(rate[0], [0.0, 0.0, 3.0 * 0.02], rtol=1e-3, atol=1e-9)
