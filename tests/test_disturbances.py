"""Carrier-wake surrogate s(r, h) and the Ornstein-Uhlenbeck gust process."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skydock.config import WakeConfig
from skydock.disturbances import OUProcess, wake_force_n, wake_magnitude_n

Z = 5.0  # tolerance in standard errors


def paper_s(r: float, h: float, k_dw: float) -> float:
    """The paper's Eq. (wake) with sigma_r = 0.40 m, h0 = 0.60 m; h is the positive gap."""
    return k_dw * math.exp(-(r**2) / (2 * 0.40**2)) * math.exp(-max(h, 0.0) / 0.60)


def fl(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Finite floats in [lo, hi]."""
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


def test_wake_defaults_are_paper_values() -> None:
    """sigma_r = 0.40 m, h0 = 0.60 m, k_dw in [0.5, 2.0] N."""
    cfg = WakeConfig()
    assert (cfg.sigma_r_m, cfg.h0_m, cfg.k_dw_min_n, cfg.k_dw_max_n) == (0.40, 0.60, 0.5, 2.0)


@settings(max_examples=200, deadline=None)
@given(
    r=fl(0, 5),
    h=fl(-1, 5),
    k=fl(0.5, 2.0),
)
def test_wake_magnitude_equals_paper_formula(r: float, h: float, k: float) -> None:
    """wake_magnitude_n(r, h, k) = k exp(-r^2 / 2 sigma_r^2) exp(-h / h0), negative gaps clipped to 0."""
    got = wake_magnitude_n(np.array([r]), np.array([h]), np.array([k]), WakeConfig())[0]
    assert got == pytest.approx(paper_s(r, h, k), rel=1e-12, abs=1e-300)


def test_wake_magnitude_landmarks() -> None:
    """s(0, 0) = k_dw; one sigma_r out it drops by exp(-1/2); one h0 up by exp(-1)."""
    cfg = WakeConfig()
    k = np.array([1.3, 1.3, 1.3, 1.3])
    r = np.array([0.0, 0.40, 0.0, 0.40])
    h = np.array([0.0, 0.0, 0.60, 0.60])
    s = wake_magnitude_n(r, h, k, cfg)
    np.testing.assert_allclose(s, 1.3 * np.array([1.0, math.exp(-0.5), math.exp(-1.0), math.exp(-1.5)]), rtol=1e-14)


def test_wake_magnitude_uses_config_length_scales() -> None:
    """The radial and vertical scales come from WakeConfig, not constants."""
    cfg = dataclasses.replace(WakeConfig(), sigma_r_m=1.0, h0_m=2.0)
    s = wake_magnitude_n(np.array([1.0]), np.array([2.0]), np.array([2.0]), cfg)
    assert s[0] == pytest.approx(2.0 * math.exp(-0.5) * math.exp(-1.0), rel=1e-14)


@settings(max_examples=200, deadline=None)
@given(
    ex=fl(-3, 3),
    ey=fl(-3, 3),
    h=fl(0, 4),
    k=fl(0.5, 2.0),
    direction=st.sampled_from(["down", "up"]),
    frac=fl(0, 1),
)
def test_wake_force_direction_and_lateral_fraction(
    ex: float, ey: float, h: float, k: float, direction: str, frac: float
) -> None:
    """Vertical part is -s (down) or +s (up); lateral part has norm frac * s and points away from the deck."""
    cfg = dataclasses.replace(WakeConfig(), direction=direction, lateral_fraction=frac)
    f = wake_force_n(np.array([[ex, ey]]), np.array([h]), np.array([k]), cfg)[0]
    r = math.hypot(ex, ey)
    s = paper_s(r, h, k)
    assert f[2] == pytest.approx(-s if direction == "down" else s, rel=1e-12, abs=1e-300)
    lat = math.hypot(f[0], f[1])
    if r > 1e-6:
        assert lat == pytest.approx(frac * s, rel=1e-9, abs=1e-300)
        # e points from child to deck: the push is opposite, i.e. anti-parallel to e
        if lat > 1e-300:
            cos = (f[0] * ex + f[1] * ey) / (lat * r)
            assert cos == pytest.approx(-1.0, abs=1e-9)
    else:
        assert lat <= frac * s * (1 + 1e-12) + 1e-300  # float rounding of the unit vector at tiny r


def test_wake_force_default_direction_down_and_no_lateral_at_centre() -> None:
    """Default: downward force of magnitude s; exactly over the centre there is no lateral push."""
    cfg = WakeConfig()
    f = wake_force_n(np.zeros((1, 2)), np.array([0.3]), np.array([1.0]), cfg)[0]
    assert f[0] == 0.0 and f[1] == 0.0
    assert f[2] == pytest.approx(-paper_s(0.0, 0.3, 1.0), rel=1e-14)
    f2 = wake_force_n(np.array([[0.2, 0.0]]), np.array([0.3]), np.array([1.0]), cfg)[0]
    assert f2[0] == pytest.approx(-0.25 * paper_s(0.2, 0.3, 1.0), rel=1e-12)
    assert f2[1] == 0.0


def test_wake_force_batched_matches_rows() -> None:
    """The batched call equals row-by-row calls."""
    rng = np.random.default_rng(1)
    e = rng.uniform(-2, 2, (50, 2))
    h = rng.uniform(-0.2, 3, 50)
    k = rng.uniform(0.5, 2, 50)
    cfg = WakeConfig()
    batch = wake_force_n(e, h, k, cfg)
    for i in range(50):
        np.testing.assert_allclose(batch[i], wake_force_n(e[i : i + 1], h[i : i + 1], k[i : i + 1], cfg)[0], rtol=1e-15)


# ----------------------------------------------------------------------------- OU gusts


@pytest.mark.parametrize(("tau", "dt"), [(1.0, 0.05), (0.3, 0.05), (2.0, 0.004)])
def test_ou_stationary_std_and_lag1_autocorrelation(tau: float, dt: float) -> None:
    """Started stationary, the std stays sigma (per row) and the lag-1 autocorrelation is exp(-dt / tau)."""
    n, dim, steps = 20_000, 3, 60
    rng = np.random.default_rng(7)
    sig = rng.choice([0.5, 1.5], n)
    ou = OUProcess(n, dim, tau, dt)
    ou.reset(np.arange(n), sig, rng.standard_normal((n, dim)))
    prev = None
    for _ in range(steps):
        prev = ou.x.copy()
        x = ou.step(rng.standard_normal((n, dim)))
    z, z_prev = x / sig[:, None], prev / sig[:, None]
    m = z.size
    assert abs(z.std() - 1.0) < Z / math.sqrt(2 * m)
    assert abs(z.mean()) < Z / math.sqrt(m)
    rho = math.exp(-dt / tau)
    r = float(np.mean(z * z_prev) / math.sqrt(np.mean(z * z) * np.mean(z_prev * z_prev)))
    assert abs(r - rho) < Z * (1 - rho**2) / math.sqrt(m)
    for s in (0.5, 1.5):
        sel = x[sig == s]
        assert abs(sel.std() - s) < Z * s / math.sqrt(2 * sel.size)


def test_ou_autocorrelation_over_many_lags() -> None:
    """The autocorrelation after k steps is exp(-k dt / tau) (exact discretisation, not Euler)."""
    n, tau, dt = 20_000, 0.5, 0.05
    rng = np.random.default_rng(8)
    ou = OUProcess(n, 1, tau, dt)
    ou.reset(np.arange(n), np.ones(n), rng.standard_normal((n, 1)))
    x0 = ou.x[:, 0].copy()
    for k in range(1, 21):
        x = ou.step(rng.standard_normal((n, 1)))[:, 0]
        if k in (1, 5, 10, 20):
            rho = math.exp(-k * dt / tau)
            assert abs(np.corrcoef(x0, x)[0, 1] - rho) < Z * (1 - rho**2) / math.sqrt(n) + Z / n, k


def test_ou_converges_to_stationary_std_from_zero() -> None:
    """Started at zero, the std after many correlation times is sigma; per-axis sigma (k, dim) is honoured."""
    n, tau, dt = 20_000, 0.2, 0.05
    rng = np.random.default_rng(9)
    ou = OUProcess(n, 2, tau, dt)
    sigma = np.tile([1.5, 0.75], (n, 1))
    ou.reset(np.arange(n), sigma, np.zeros((n, 2)))
    assert np.all(ou.x == 0.0)
    for _ in range(80):  # 20 tau
        x = ou.step(rng.standard_normal((n, 2)))
    for axis, s in enumerate([1.5, 0.75]):
        assert abs(x[:, axis].std() - s) < Z * s / math.sqrt(2 * n)


def test_ou_coefficients() -> None:
    """a = exp(-dt/tau) and b = sqrt(1 - a^2), so the stationary variance is preserved exactly."""
    ou = OUProcess(1, 1, 1.0, 0.05)
    assert ou.a == pytest.approx(math.exp(-0.05))
    assert ou.a**2 + ou.b**2 == pytest.approx(1.0, abs=1e-15)


def test_ou_reset_only_touches_given_rows() -> None:
    """reset(idx) restarts only rows idx."""
    rng = np.random.default_rng(10)
    ou = OUProcess(6, 3, 1.0, 0.05)
    ou.reset(np.arange(6), np.ones(6), rng.standard_normal((6, 3)))
    ou.step(rng.standard_normal((6, 3)))
    before = ou.x.copy()
    ou.reset(np.array([1, 4]), np.array([2.0, 3.0]), np.ones((2, 3)))
    np.testing.assert_array_equal(ou.x[[1, 4]], [[2.0] * 3, [3.0] * 3])
    np.testing.assert_array_equal(ou.x[[0, 2, 3, 5]], before[[0, 2, 3, 5]])
