"""RTK-vision relative-state estimator: exactness, staleness, bias removal and latency compensation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from skydock.autonomy.estimator import RelativeStateEstimator
from skydock.config import EstimatorConfig, MarkerConfig, RangeSensorConfig, RTKConfig
from skydock.sensors import MarkerDetector, RangeSensor, RTKReceiver

DT = 0.05
TAU_CAP = 2.0
Z = 5.0  # tolerance in standard errors

PERFECT_RTK = RTKConfig(sigma_horizontal_m=0.0, sigma_vertical_m=0.0, velocity_sigma_m_s=0.0)
PERFECT_MARKER = dataclasses.replace(
    MarkerConfig(),
    dropout_prob=0.0,
    dropout_prob_spread=0.0,
    noise_sigma_m=0.0,
    bias_walk_sigma_m_s=0.0,
    frame_rate_min_hz=1.0 / DT,  # one frame per control interval, at a random phase
    frame_rate_max_hz=1.0 / DT,
)
COMPENSATED = dataclasses.replace(EstimatorConfig(), latency_compensation=True)
PERFECT_RANGE = RangeSensorConfig(noise_sigma_m=0.0, dropout_prob=0.0)


def circle(steps: int, n: int, radius: float = 0.5, omega: float = 1.0, height: float = 1.8) -> np.ndarray:
    """A (steps + 1, n, 3) child-to-deck trajectory: circling the deck centre at constant height."""
    t = np.arange(steps + 1) * DT
    e = np.zeros((steps + 1, n, 3))
    e[:, :, 0] = (radius * np.cos(omega * t))[:, None]
    e[:, :, 1] = (radius * np.sin(omega * t))[:, None]
    e[:, :, 2] = -height - 0.2 * np.sin(0.7 * t)[:, None]
    return e


def run(
    traj: np.ndarray,
    *,
    rtk: RTKConfig = PERFECT_RTK,
    marker: MarkerConfig = PERFECT_MARKER,
    rng_cfg: RangeSensorConfig = PERFECT_RANGE,
    est_cfg: EstimatorConfig | None = None,
    rtk_bias: np.ndarray | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, RelativeStateEstimator]:
    """Run sensors + estimator along ``traj``; returns the (steps, n, 3) estimate errors e_hat - e_true.

    The relative velocity fed at step k is (e_k - e_{k-1}) / dt plus the RTK velocity noise of both vehicles,
    so the RTK prediction is exact when the sensors are; the range sensor measures the gap -e_z.
    """
    steps, n = traj.shape[0] - 1, traj.shape[1]
    rng = np.random.default_rng(seed)
    rx_c, rx_m = RTKReceiver(rtk, rng), RTKReceiver(rtk, rng)
    det = MarkerDetector(n, marker, DT, rng)
    det.reset(np.arange(n), traj[0])
    rs = RangeSensor(rng_cfg, rng)
    est = RelativeStateEstimator(n, est_cfg or EstimatorConfig(), DT, marker.latency_max_steps, TAU_CAP)
    bias = np.zeros((n, 3)) if rtk_bias is None else rtk_bias
    zero = np.zeros((n, 3))

    def rtk_rel(e: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p_m, v_m = rx_m.measure(e, v)  # carrier at e, child at the origin
        p_c, v_c = rx_c.measure(zero, zero)
        return p_m - p_c + bias, v_m - v_c

    est.reset(np.arange(n), rtk_rel(traj[0], zero)[0])
    errs = np.zeros((steps, n, 3))
    for k in range(1, steps + 1):
        v_true = (traj[k] - traj[k - 1]) / DT
        e_rtk, v_rel = rtk_rel(traj[k], v_true)
        mk = det.step(traj[k])
        gap_val, gap_ok = rs.measure(-traj[k, :, 2])
        out = est.update(e_rtk, v_rel, mk.e_xy_m, mk.valid, mk.age_s, gap_val, gap_ok)
        errs[k - 1] = out.e_hat_m - traj[k]
    return errs, est


# ----------------------------------------------------------------------------- exactness


@pytest.mark.parametrize("compensate", [True, False])
def test_perfect_sensors_estimate_equals_truth(compensate: bool) -> None:
    """Zero noise, no dropout, no bias: e_hat equals the true child-to-deck vector at every step, c stays 0.

    With compensation the child circles the deck (frames between control instants: the RTK history is
    interpolated at the capture time exactly as the camera's truth is); without it only a standing child is
    exact (the delayed marker is then compared with the current RTK estimate, which lags a moving child)."""
    traj = circle(120, 16) if compensate else circle(120, 16, omega=0.0)
    errs, est = run(traj, est_cfg=dataclasses.replace(EstimatorConfig(), latency_compensation=compensate))
    assert EstimatorConfig().latency_compensation is False  # the paper's configuration is the default
    np.testing.assert_allclose(errs, 0.0, atol=1e-12)
    np.testing.assert_allclose(est.c, 0.0, atol=1e-12)


def test_outputs_after_a_delivery() -> None:
    """A delivered frame sets s_V = 1 and tau_V = its age (latency * dt), not zero."""
    n = 1
    est = RelativeStateEstimator(n, EstimatorConfig(), DT, 8, TAU_CAP)
    e = np.array([[0.1, 0.2, -1.5]])
    est.reset(np.arange(n), e)
    z3, z1 = np.zeros((n, 3)), np.zeros(n)
    out = est.update(e, z3, e[:, :2], np.array([True]), np.array([5.3 * DT]), z1, np.array([False]))
    assert out.s_v[0] == 1.0
    assert out.tau_v_s[0] == pytest.approx(5.3 * DT)


# ----------------------------------------------------------------------------- staleness


def test_without_marker_sv_zero_tau_grows_and_correction_kept() -> None:
    """While no marker is delivered: s_V = 0, tau_V grows by dt per step up to tau_cap, and c_xy is kept."""
    n = 3
    cfg = EstimatorConfig()
    est = RelativeStateEstimator(n, cfg, DT, 8, TAU_CAP)
    truth = np.array([[0.1, -0.1, -1.5], [0.0, 0.3, -2.0], [-0.2, 0.05, -1.0]])
    bias = np.array([[0.05, -0.04, 0.0], [0.1, 0.1, 0.0], [-0.07, 0.02, 0.0]])
    est.reset(np.arange(n), truth + bias)
    z3, z1, f1 = np.zeros((n, 3)), np.zeros(n), np.zeros(n, dtype=bool)
    age = np.array([3, 1, 8]) * DT
    for _ in range(20):
        out = est.update(truth + bias, z3, truth[:, :2], np.ones(n, dtype=bool), age, z1, f1)
    np.testing.assert_allclose(out.tau_v_s, age)
    c_xy = est.c[:, :2].copy()
    np.testing.assert_allclose(c_xy, -bias[:, :2], atol=1e-12)
    garbage = np.full((n, 2), 7.5)  # invalid slots carry arbitrary finite values
    for j in range(1, 60):
        out = est.update(truth + bias, z3, garbage, f1, age, z1, f1)
        np.testing.assert_array_equal(out.s_v, 0.0)
        np.testing.assert_allclose(out.tau_v_s, np.minimum(age + j * DT, TAU_CAP), atol=1e-9)
        assert np.all(out.tau_v_s <= TAU_CAP)
        np.testing.assert_array_equal(est.c[:, :2], c_xy)
        np.testing.assert_allclose(out.e_hat_m[:, :2], truth[:, :2], atol=1e-12)


def test_never_seen_marker_tau_is_capped() -> None:
    """Before the first marker, tau_V stays at tau_cap and s_V = 0; the estimate is the RTK one."""
    n = 2
    est = RelativeStateEstimator(n, EstimatorConfig(), DT, 8, TAU_CAP)
    e = np.array([[0.3, 0.1, -2.0], [-0.4, 0.2, -3.0]])
    est.reset(np.arange(n), e)
    z3, z1, f1 = np.zeros((n, 3)), np.zeros(n), np.zeros(n, dtype=bool)
    for _ in range(10):
        out = est.update(e, z3, np.zeros((n, 2)), f1, np.full(n, DT), z1, f1)
        np.testing.assert_array_equal(out.tau_v_s, TAU_CAP)
        np.testing.assert_array_equal(out.s_v, 0.0)
        np.testing.assert_allclose(out.e_hat_m, e, atol=1e-12)


def test_tau_grows_from_marker_dropouts_in_the_loop() -> None:
    """In the loop with default dropout, tau_V is age*dt on delivery and grows by dt on each missed step."""
    traj = circle(80, 200)
    n = traj.shape[1]
    rng = np.random.default_rng(3)
    det = MarkerDetector(n, MarkerConfig(), DT, rng)
    det.reset(np.arange(n), traj[0])
    est = RelativeStateEstimator(n, EstimatorConfig(), DT, 8, TAU_CAP)
    est.reset(np.arange(n), traj[0])
    prev_tau = est.tau_v.copy()
    z1, f1 = np.zeros(n), np.zeros(n, dtype=bool)
    for k in range(1, traj.shape[0]):
        mk = det.step(traj[k])
        out = est.update(traj[k], (traj[k] - traj[k - 1]) / DT, mk.e_xy_m, mk.valid, mk.age_s, z1, f1)
        expected = np.where(mk.valid, mk.age_s, np.minimum(prev_tau + DT, TAU_CAP))
        np.testing.assert_allclose(out.tau_v_s, expected, atol=1e-9)
        np.testing.assert_array_equal(out.s_v, mk.valid.astype(float))
        prev_tau = out.tau_v_s.copy()


# ----------------------------------------------------------------------------- bias removal


def test_constant_rtk_bias_removed_by_marker_and_range_perfect_sensors() -> None:
    """A constant RTK relative-state bias (xy and z) is removed: the estimate converges to the truth."""
    traj = circle(100, 8)
    rng = np.random.default_rng(4)
    bias = rng.uniform(-0.15, 0.15, (8, 3))
    errs, est = run(traj, rtk_bias=bias, est_cfg=COMPENSATED)
    assert np.abs(errs[0]).max() > 0.01  # before the first marker the bias shows
    np.testing.assert_allclose(errs[-20:], 0.0, atol=1e-9)
    np.testing.assert_allclose(est.c, -bias, atol=1e-9)


def test_constant_rtk_bias_removed_with_default_noise() -> None:
    """With the paper's sensor noise, dropout and latency, the mean estimate error is zero (5 SE) despite the bias."""
    n = 2_000
    traj = circle(160, n)
    bias = np.tile([0.12, -0.09, 0.06], (n, 1))
    errs, _ = run(
        traj,
        rtk=RTKConfig(),
        marker=MarkerConfig(),
        rng_cfg=RangeSensorConfig(),
        rtk_bias=bias,
        seed=5,
        est_cfg=COMPENSATED,
    )
    for k in (-41, -1):
        err = errs[k]
        se = err.std(axis=0) / math.sqrt(n)
        assert np.all(np.abs(err.mean(axis=0)) < Z * se), (err.mean(axis=0), se)
        assert np.all(np.abs(err.mean(axis=0)) < 0.1 * np.abs(bias[0]))


def test_range_sample_off_the_deck_is_rejected() -> None:
    """A range sample far (> range_gate) from the RTK height, e.g. the beam hitting the ground, leaves c_z alone."""
    n = 1
    est = RelativeStateEstimator(n, EstimatorConfig(), DT, 8, TAU_CAP)
    e = np.array([[0.0, 0.0, -1.5]])
    est.reset(np.arange(n), e)
    z3, f1 = np.zeros((n, 3)), np.zeros(n, dtype=bool)
    out = est.update(e, z3, np.zeros((n, 2)), f1, np.zeros(n), np.array([1.5 + 7.6]), ~f1)
    assert est.c[0, 2] == 0.0
    assert out.e_hat_m[0, 2] == pytest.approx(-1.5)
    out = est.update(e, z3, np.zeros((n, 2)), f1, np.zeros(n), np.array([np.nan]), f1)
    assert np.isfinite(out.e_hat_m).all()


# ----------------------------------------------------------------------------- latency compensation


def test_latency_compensation_unbiased_for_a_moving_child() -> None:
    """Moving child, delayed marker (1-8 steps), noisy RTK: the compensated estimate's mean error is zero (5 SE),
    while without compensation it lags by about v * latency (sanity check that the test can see a bias)."""
    n = 2_000
    traj = circle(140, n, radius=0.6, omega=1.0)  # 0.6 m/s
    marker = dataclasses.replace(MarkerConfig(), bias_walk_sigma_m_s=0.0)
    common = dict(rtk=RTKConfig(), marker=marker, rng_cfg=RangeSensorConfig(), seed=6)
    errs, _ = run(traj, est_cfg=COMPENSATED, **common)
    errs_nc, _ = run(traj, est_cfg=EstimatorConfig(), **common)
    for k in (-61, -31, -1):
        err = errs[k, :, :2]
        se = err.std(axis=0) / math.sqrt(n)
        assert np.all(np.abs(err.mean(axis=0)) < Z * se), (k, err.mean(axis=0), se)
        lag = np.linalg.norm(errs_nc[k, :, :2].mean(axis=0))
        assert lag > 0.05  # ~ 0.6 m/s * 4.5 steps * 0.05 s = 0.135 m
        assert lag > 20 * se.max()
