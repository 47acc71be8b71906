"""Per-episode randomisation of the recovery loop (sample_scenarios): levels and ranges per the config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.rng import SEED_SPACE_TRAIN
from skydock.sim.recovery_loop import episode_streams, sample_scenarios

Z = 5.0
N = 40_000


def draw(cfg: SkydockConfig, difficulty: float = 1.0, seed: int = 3):  # type: ignore[no-untyped-def]
    streams = episode_streams(N, seed, SEED_SPACE_TRAIN, [], np.float32)
    streams.start(np.arange(N), np.arange(N))  # N episodes, each from its own streams
    return sample_scenarios(streams, N, cfg, difficulty)


def uniform_ok(x: np.ndarray, lo: float, hi: float) -> None:
    """x looks uniform on [lo, hi]: inside, mean and std within 5 standard errors."""
    assert x.min() >= lo - 1e-12 and x.max() <= hi + 1e-12
    sd = (hi - lo) / math.sqrt(12.0)
    assert abs(x.mean() - 0.5 * (lo + hi)) < Z * sd / math.sqrt(x.size)
    assert abs(x.std() - sd) < Z * sd / math.sqrt(x.size)


def test_gust_level_is_the_papers_full_level_at_full_difficulty() -> None:
    """Paper: gust std up to 1.5 N at full difficulty, read as 1.5 N for every episode (vertical at half)."""
    sc = draw(SkydockConfig())
    np.testing.assert_allclose(sc.gust_sigma_n[:, 0], 1.5)
    np.testing.assert_allclose(sc.gust_sigma_n[:, 2], 0.75)
    np.testing.assert_allclose(draw(SkydockConfig(), difficulty=0.4).gust_sigma_n[:, 1], 0.6)


def test_gust_level_uniform_reading_is_one_key_away() -> None:
    sc = draw(with_overrides(SkydockConfig(), {"disturbances.gust.level_min_fraction": 0.0}))
    uniform_ok(sc.gust_sigma_n[:, 0], 0.0, 1.5)
    sc = draw(with_overrides(SkydockConfig(), {"disturbances.gust.level_min_fraction": 0.5}))
    uniform_ok(sc.gust_sigma_n[:, 0], 0.75, 1.5)


def test_carrier_acceleration_level_drawn_per_episode() -> None:
    """The carrier's OU acceleration std is uniform in [0, accel_sigma] x difficulty, horizontal only."""
    cfg = SkydockConfig()
    sc = draw(cfg)
    uniform_ok(sc.accel_sigma_m_s2[:, 0], 0.0, cfg.carrier.accel_sigma_m_s2)
    np.testing.assert_array_equal(sc.accel_sigma_m_s2[:, 0], sc.accel_sigma_m_s2[:, 1])
    np.testing.assert_array_equal(sc.accel_sigma_m_s2[:, 2], 0.0)
    uniform_ok(draw(cfg, difficulty=0.5).accel_sigma_m_s2[:, 0], 0.0, 0.5 * cfg.carrier.accel_sigma_m_s2)


@pytest.mark.parametrize("difficulty", [1.0, 0.3])
def test_response_time_constant_and_wake_gain(difficulty: float) -> None:
    """tau uniform in the paper's 0.16-0.32 s at any difficulty; k_dw uniform in [0.5, 2] N x difficulty."""
    sc = draw(SkydockConfig(), difficulty)
    uniform_ok(sc.tau_s, 0.16, 0.32)
    uniform_ok(sc.k_dw_n, 0.5 * difficulty, 2.0 * difficulty)


def test_initial_conditions_at_full_difficulty() -> None:
    """Radius 0.30-1.80 m, height 1.50-3.50 m, deck velocity up to 0.5 m/s per axis (paper)."""
    sc = draw(SkydockConfig())
    uniform_ok(np.hypot(sc.e0_m[:, 0], sc.e0_m[:, 1]), 0.30, 1.80)
    uniform_ok(-sc.e0_m[:, 2], 1.50, 3.50)
    uniform_ok(sc.v_M0_m_s[:, 0], -0.5, 0.5)
    uniform_ok(sc.v_M0_m_s[:, 1], -0.5, 0.5)
    assert abs(sc.v_rel0_m_s.std() - 0.15) < Z * 0.15 / math.sqrt(2 * sc.v_rel0_m_s.size)
