"""Per-episode closed-loop responses realised in the MuJoCo world: the child's velocity time constant, the
carrier's attitude oscillation."""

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


# --------------------------------------------------------------------------- carrier attitude oscillation

AMP_TOL = 0.10  # achieved amplitude within 10 % of the sampled one (or 0.05 deg)
FREQ_TOL_HZ = 0.2
PHASE_TOL_RAD = np.radians(15.0)


def _fit_sine(t: np.ndarray, y: np.ndarray, f_hz: float) -> tuple[float, float, float]:
    """Least-squares ``c + d t + A sin(2 pi f t + phase)``: (A, phase, c)."""
    w = 2.0 * np.pi * f_hz
    X = np.stack([np.sin(w * t), np.cos(w * t), np.ones_like(t), t], axis=1)
    a, b, c, _ = np.linalg.lstsq(X, y, rcond=None)[0]
    return float(np.hypot(a, b)), float(np.arctan2(b, a)), float(c)


def _dominant_freq(t: np.ndarray, y: np.ndarray) -> float:
    """Frequency (Hz) of the largest fitted sinusoid on a 0.01 Hz grid over 0.5-10 Hz (least-squares periodogram)."""
    grid = np.arange(0.5, 10.0, 0.01)
    return float(grid[np.argmax([_fit_sine(t, y, f)[0] for f in grid])])


def test_carrier_tilt_oscillates_at_the_sampled_frequency_and_amplitude() -> None:
    """Roll and pitch of the MuJoCo carrier, as the loop senses them: the sampled sinusoid from the episode start."""
    deg = np.pi / 180.0
    freq = np.array([2.0, 3.3, 5.0, 4.2])
    amp = deg * np.array([[1.5, 0.5], [0.8, 1.5], [1.5, 1.5], [1.0, 1.0]])
    phase = np.array([[0.3, 2.0], [4.0, 1.0], [0.0, 0.5 * np.pi], [1.0, -2.0]])
    w = _quiet_world(4)
    static = np.array([2.0 * deg, -1.0 * deg])  # row 3 also leans into a steady force (the static trim)
    w.set_carrier_trim(np.array([3]), static[None])
    w.set_carrier_oscillation(np.arange(4), amp, freq, phase)
    steps = round(4.0 / w.physics_dt)
    zero = np.zeros((4, 3))
    t = w.physics_dt * np.arange(1, steps + 1)
    tilt = np.empty((steps, 4, 2))
    for k in range(steps):
        w._physics_step(zero, zero, zero)
        tilt[k] = w._true_state()["tilt"]
    np.testing.assert_allclose(w.osc_t, t[-1], rtol=1e-12)  # time since the episode start
    late = t >= 1.0  # after the start transient
    for i in range(4):
        for j in range(2):
            y = tilt[late, i, j]
            f_meas = _dominant_freq(t[late], y)
            assert abs(f_meas - freq[i]) < FREQ_TOL_HZ, (i, j, f_meas)
            a_meas, ph_meas, mean = _fit_sine(t[late], y, freq[i])
            assert abs(a_meas - amp[i, j]) < max(AMP_TOL * amp[i, j], 0.05 * deg), (i, j, a_meas / deg)
            dph = np.angle(np.exp(1j * (ph_meas - phase[i, j])))
            assert abs(dph) < PHASE_TOL_RAD, (i, j, dph)
            expected_mean = static[j] if i == 3 else 0.0  # the static trim (still settling: position hold)
            assert abs(mean - expected_mean) < 0.3 * deg, (i, j, mean / deg)


def test_episodes_sample_the_carrier_oscillation() -> None:
    """Resets give each row its episode's oscillation (amplitude 0 at difficulty 0: no setpoint offset)."""
    cfg = SkydockConfig()
    w = RigidRecoveryWorld(8, cfg, seed=6, difficulty=1.0)
    cm = cfg.carrier
    assert np.all((w.tilt_osc_freq_hz >= cm.tilt_osc_freq_min_hz) & (w.tilt_osc_freq_hz <= cm.tilt_osc_freq_max_hz))
    assert np.all(w.tilt_osc_amp <= np.radians(cm.tilt_osc_amplitude_max_deg)) and w.tilt_osc_amp.max() > 0
    np.testing.assert_array_equal(w.osc_t, 0.0)
    assert np.all((w.osc_amp_cmd > 0.0) == (w.tilt_osc_amp > 0.0))
    w0 = RigidRecoveryWorld(2, cfg, seed=6, difficulty=0.0)
    np.testing.assert_array_equal(w0.osc_amp_cmd, 0.0)
