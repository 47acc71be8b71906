"""1-D range sensor: 2 cm noise, 4 % dropout, invalid (NaN) beyond max range."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from skydock.config import RangeSensorConfig
from skydock.sensors import RangeSensor

Z = 5.0  # tolerance in standard errors


def test_defaults_are_paper_values() -> None:
    """Paper: 2 cm Gaussian noise and 4 % random dropout."""
    cfg = RangeSensorConfig()
    assert cfg.noise_sigma_m == 0.02
    assert cfg.dropout_prob == 0.04


@pytest.mark.parametrize(
    "cfg", [RangeSensorConfig(), RangeSensorConfig(noise_sigma_m=0.1, dropout_prob=0.3)], ids=["default", "custom"]
)
def test_noise_std_and_dropout_rate(cfg: RangeSensorConfig) -> None:
    """Valid samples have std noise_sigma and zero mean error; the dropout fraction is dropout_prob (binomial tol)."""
    n = 100_000
    sensor = RangeSensor(cfg, np.random.default_rng(1))
    truth = np.random.default_rng(2).uniform(2.0, 10.0, n)
    value, valid = sensor.measure(truth)
    p = cfg.dropout_prob
    assert abs((1.0 - valid.mean()) - p) < Z * math.sqrt(p * (1 - p) / n)
    err = value[valid] - truth[valid]
    m, s = err.size, cfg.noise_sigma_m
    assert abs(err.std() - s) < Z * s / math.sqrt(2 * m)
    assert abs(err.mean()) < Z * s / math.sqrt(m)
    assert np.all(np.isnan(value[~valid]))


def test_invalid_beyond_max_range() -> None:
    """Beyond max_range the sample is never valid and reads NaN; at and below it, valid (no dropout)."""
    cfg = dataclasses.replace(RangeSensorConfig(), dropout_prob=0.0)
    sensor = RangeSensor(cfg, np.random.default_rng(3))
    mx = cfg.max_range_m
    truth = np.array([0.5, mx * (1 - 1e-9), mx, mx * (1 + 1e-9), mx + 1.0, 1e3])
    value, valid = sensor.measure(truth)
    np.testing.assert_array_equal(valid, [True, True, True, False, False, False])
    assert np.all(np.isnan(value[~valid]))
    assert np.all(np.isfinite(value[valid]))


def test_invalid_beyond_max_range_many_samples() -> None:
    """Out-of-range truths are invalid for every draw, whatever the noise."""
    cfg = RangeSensorConfig()
    sensor = RangeSensor(cfg, np.random.default_rng(4))
    truth = np.random.default_rng(5).uniform(cfg.max_range_m + 1e-6, 3 * cfg.max_range_m, 20_000)
    value, valid = sensor.measure(truth)
    assert not valid.any()
    assert np.isnan(value).all()


def test_negative_truth_invalid_and_values_nonnegative() -> None:
    """A negative true range is invalid; valid readings are never negative (clipped at 0)."""
    cfg = dataclasses.replace(RangeSensorConfig(), dropout_prob=0.0)
    sensor = RangeSensor(cfg, np.random.default_rng(6))
    truth = np.concatenate([np.full(1000, -0.01), np.full(10_000, 0.005)])
    value, valid = sensor.measure(truth)
    assert not valid[:1000].any()
    assert valid[1000:].all()
    assert np.all(value[1000:] >= 0.0)


def test_given_draws_are_used_exactly() -> None:
    """With explicit normals and uniforms: value = truth + sigma * w, dropped where u < dropout_prob."""
    cfg = RangeSensorConfig()
    sensor = RangeSensor(cfg, np.random.default_rng(0))
    truth = np.array([1.0, 2.0, 3.0, 4.0])
    w = np.array([1.0, -2.0, 0.5, 0.0])
    u = np.array([0.5, 0.039, 0.04, 0.99])
    value, valid = sensor.measure(truth, w, u)
    np.testing.assert_array_equal(valid, [True, False, True, True])
    np.testing.assert_allclose(value[valid], [1.02, 3.01, 4.0], rtol=0, atol=1e-15)


def test_zero_noise_is_exact() -> None:
    """With zero noise and dropout, the reading equals the truth."""
    cfg = RangeSensorConfig(noise_sigma_m=0.0, dropout_prob=0.0)
    truth = np.linspace(0.0, 12.0, 101)
    value, valid = RangeSensor(cfg, np.random.default_rng(0)).measure(truth)
    assert valid.all()
    np.testing.assert_array_equal(value, truth)
