"""1-D downward range sensor with Gaussian noise and random dropout."""

from __future__ import annotations

from typing import Any

import numpy as np

from skydock.config import RangeSensorConfig
from skydock.rng import RandomSource


class RangeSensor:
    """Returns ``(range_m, valid)``; invalid on dropout or beyond ``max_range_m`` (value then NaN)."""

    def __init__(self, cfg: RangeSensorConfig, rng: RandomSource, dtype: Any = np.float64) -> None:
        self.cfg = cfg
        self.rng = rng
        self.dtype = dtype

    def measure(
        self, true_range_m: np.ndarray, w: np.ndarray | None = None, u: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``w`` (N,) standard normals and ``u`` (N,) uniforms may be given instead of drawn."""
        n = true_range_m.shape[0]
        if w is None or u is None:
            w = self.rng.standard_normal(n, dtype=self.dtype)
            u = self.rng.random(n, dtype=self.dtype)
        valid = (u >= self.cfg.dropout_prob) & (true_range_m <= self.cfg.max_range_m) & (true_range_m >= 0.0)
        value = np.where(valid, np.maximum(true_range_m + self.cfg.noise_sigma_m * w, 0.0), np.nan)
        return value, valid
