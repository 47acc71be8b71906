"""RTK receiver and relative-state bias: sample statistics match RTKConfig / RelativeBiasConfig."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from skydock.config import RelativeBiasConfig, RTKConfig
from skydock.sensors import RelativeStateBias, RTKReceiver

Z = 5.0  # tolerance in standard errors


def std_tol(sigma: float, n: int) -> float:
    """Z standard errors of a sample std of n normal draws (SE = sigma / sqrt(2 n))."""
    return Z * sigma / math.sqrt(2.0 * n)


def mean_tol(sigma: float, n: int) -> float:
    """Z standard errors of a sample mean of n draws with std sigma."""
    return Z * sigma / math.sqrt(n)


CONFIGS = [
    RTKConfig(),
    RTKConfig(sigma_horizontal_m=0.10, sigma_vertical_m=0.25, velocity_sigma_m_s=0.07),
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "custom"])
def test_rtk_position_and_velocity_noise_std_per_axis(cfg: RTKConfig) -> None:
    """Position noise std is sigma_h on x, y and sigma_v on z; velocity noise std is velocity_sigma on all axes."""
    n = 40_000
    rng = np.random.default_rng(11)
    rx = RTKReceiver(cfg, rng)
    p = rng.uniform(-50, 50, size=(n, 3))
    v = rng.uniform(-3, 3, size=(n, 3))
    p_m, v_m = rx.measure(p, v)
    dp, dv = p_m - p, v_m - v
    expected_p = [cfg.sigma_horizontal_m, cfg.sigma_horizontal_m, cfg.sigma_vertical_m]
    for axis, sigma in enumerate(expected_p):
        assert abs(dp[:, axis].std() - sigma) < std_tol(sigma, n), axis
        assert abs(dp[:, axis].mean()) < mean_tol(sigma, n), axis
        s_v = cfg.velocity_sigma_m_s
        assert abs(dv[:, axis].std() - s_v) < std_tol(s_v, n), axis
        assert abs(dv[:, axis].mean()) < mean_tol(s_v, n), axis


def test_rtk_default_is_paper_2cm_horizontal_4cm_vertical() -> None:
    """Default horizontal std is 2 cm and vertical 4 cm; the measured vertical std is twice the horizontal."""
    cfg = RTKConfig()
    assert cfg.sigma_horizontal_m == 0.02
    assert cfg.sigma_vertical_m == 0.04
    n = 40_000
    rx = RTKReceiver(cfg, np.random.default_rng(3))
    d = rx.measure_position(np.zeros((n, 3)))
    ratio = d[:, 2].std() / d[:, :2].std()
    # ratio of two sample stds: relative SE ~ sqrt(1/(2n) + 1/(4n))
    assert abs(ratio - 2.0) < Z * 2.0 * math.sqrt(1 / (2 * n) + 1 / (4 * n))


def test_rtk_noise_axes_uncorrelated() -> None:
    """Position noise on different axes and position vs velocity noise are uncorrelated."""
    n = 40_000
    rx = RTKReceiver(RTKConfig(), np.random.default_rng(5))
    p_m, v_m = rx.measure(np.zeros((n, 3)), np.zeros((n, 3)))
    c = np.corrcoef(np.hstack([p_m, v_m]).T)
    off = c[~np.eye(6, dtype=bool)]
    assert np.all(np.abs(off) < Z / math.sqrt(n))


def test_rtk_measure_position_std() -> None:
    """measure_position uses the same per-axis position std as measure."""
    cfg = RTKConfig(sigma_horizontal_m=0.05, sigma_vertical_m=0.12)
    n = 40_000
    d = RTKReceiver(cfg, np.random.default_rng(8)).measure_position(np.ones((n, 3)) * 7.0) - 7.0
    for axis, sigma in enumerate([0.05, 0.05, 0.12]):
        assert abs(d[:, axis].std() - sigma) < std_tol(sigma, n)


def test_rtk_given_normals_are_scaled_exactly() -> None:
    """With explicit normals w the noise is exactly std * w (additive, independent of the true state)."""
    cfg = RTKConfig()
    rx = RTKReceiver(cfg, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    w = rng.normal(size=(2, 5, 3))
    p_m, v_m = rx.measure(p, v, w)
    np.testing.assert_allclose(p_m, p + np.array([0.02, 0.02, 0.04]) * w[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(v_m, v + 0.03 * w[1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rx.measure_position(p, w[0]), p_m, rtol=0, atol=0)


def test_rtk_zero_noise_is_exact() -> None:
    """With all stds zero the receiver returns the truth."""
    cfg = RTKConfig(sigma_horizontal_m=0.0, sigma_vertical_m=0.0, velocity_sigma_m_s=0.0)
    rx = RTKReceiver(cfg, np.random.default_rng(0))
    p = np.random.default_rng(2).normal(size=(10, 3))
    p_m, v_m = rx.measure(p, -p)
    np.testing.assert_array_equal(p_m, p)
    np.testing.assert_array_equal(v_m, -p)


def test_rtk_same_seed_same_noise() -> None:
    """Two receivers on equal seeds draw identical noise (common random numbers)."""
    p = np.zeros((100, 3))
    a = RTKReceiver(RTKConfig(), np.random.default_rng(42)).measure(p, p)
    b = RTKReceiver(RTKConfig(), np.random.default_rng(42)).measure(p, p)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# ----------------------------------------------------------------------------- relative-state bias


def test_relative_bias_initial_std() -> None:
    """After reset the horizontal bias has std initial_sigma per axis and the vertical one vertical_initial_sigma."""
    n = 40_000
    cfg = RelativeBiasConfig(initial_sigma_m=0.03, vertical_initial_sigma_m=0.07)
    rb = RelativeStateBias(n, cfg, 0.05, np.random.default_rng(4))
    rb.reset(np.arange(n))
    for axis, sigma in enumerate([0.03, 0.03, 0.07]):
        assert abs(rb.b[:, axis].std() - sigma) < std_tol(sigma, n), axis
        assert abs(rb.b[:, axis].mean()) < mean_tol(sigma, n), axis


@pytest.mark.parametrize(("walk", "dt", "t_s"), [(0.005, 0.05, 5.0), (0.02, 0.1, 3.0), (0.005, 0.05, 1.0)])
def test_relative_bias_random_walk_drift_rate(walk: float, dt: float, t_s: float) -> None:
    """After T seconds the horizontal drift b(T) - b(0) has std walk * sqrt(T); the vertical bias stays constant."""
    n = 20_000
    cfg = dataclasses.replace(RelativeBiasConfig(), walk_sigma_m_sqrt_s=walk)
    rb = RelativeStateBias(n, cfg, dt, np.random.default_rng(9))
    rb.reset(np.arange(n))
    b0 = rb.b.copy()
    steps = round(t_s / dt)
    for _ in range(steps):
        out = rb.step()
    drift = out - b0
    expected = walk * math.sqrt(t_s)
    for axis in (0, 1):
        assert abs(drift[:, axis].std() - expected) < std_tol(expected, n), axis
        assert abs(drift[:, axis].mean()) < mean_tol(expected, n), axis
    np.testing.assert_array_equal(drift[:, 2], 0.0)
    # the total horizontal variance adds: initial^2 + walk^2 T
    total = math.sqrt(cfg.initial_sigma_m**2 + expected**2)
    assert abs(out[:, 0].std() - total) < std_tol(total, n)


def test_relative_bias_variance_grows_linearly_in_time() -> None:
    """The drift variance at 4 s is four times the one at 1 s (a random walk, not a constant offset)."""
    n, dt = 20_000, 0.05
    cfg = RelativeBiasConfig(initial_sigma_m=0.0, vertical_initial_sigma_m=0.0, walk_sigma_m_sqrt_s=0.005)
    rb = RelativeStateBias(n, cfg, dt, np.random.default_rng(21))
    rb.reset(np.arange(n))
    snaps = {}
    for k in range(1, 81):
        rb.step()
        if k in (20, 80):
            snaps[k] = rb.b[:, :2].copy()
    for k, t in ((20, 1.0), (80, 4.0)):
        expected = 0.005 * math.sqrt(t)
        assert abs(snaps[k].std() - expected) < std_tol(expected, 2 * n)


def test_relative_bias_reset_only_touches_given_rows() -> None:
    """reset(idx) redraws only rows idx; the other rows keep their bias."""
    n = 10
    rb = RelativeStateBias(n, RelativeBiasConfig(), 0.05, np.random.default_rng(1))
    rb.reset(np.arange(n))
    for _ in range(5):
        rb.step()
    before = rb.b.copy()
    idx = np.array([2, 7])
    rb.reset(idx)
    keep = np.setdiff1d(np.arange(n), idx)
    np.testing.assert_array_equal(rb.b[keep], before[keep])
    assert np.all(rb.b[idx] != before[idx])


def test_relative_bias_step_with_given_normals() -> None:
    """step(w) adds exactly walk * sqrt(dt) * w to the horizontal bias."""
    n, dt = 4, 0.05
    rb = RelativeStateBias(n, RelativeBiasConfig(), dt, np.random.default_rng(1))
    rb.reset(np.arange(n))
    before = rb.b.copy()
    w = np.random.default_rng(2).normal(size=(n, 2))
    rb.step(w)
    np.testing.assert_allclose(rb.b[:, :2] - before[:, :2], 0.005 * math.sqrt(dt) * w, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(rb.b[:, 2], before[:, 2])
