"""RTK-GNSS receiver per vehicle, and the slowly varying relative-state bias."""

from __future__ import annotations

from typing import Any

import numpy as np

from skydock.config import RelativeBiasConfig, RTKConfig
from skydock.rng import RandomSource


class RTKReceiver:
    """White Gaussian noise on position (ENU, m) and velocity (m/s); horizontal and vertical std differ."""

    def __init__(self, cfg: RTKConfig, rng: RandomSource, dtype: Any = np.float64) -> None:
        self.cfg = cfg
        self.rng = rng
        self.dtype = dtype
        self._pos_std = np.array([cfg.sigma_horizontal_m, cfg.sigma_horizontal_m, cfg.sigma_vertical_m], dtype=dtype)

    def measure(
        self, p_W_m: np.ndarray, v_W_m_s: np.ndarray, w: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noisy position (N, 3) and velocity (N, 3) for true ``p_W_m``, ``v_W_m_s`` (N, 3).

        ``w`` (2, N, 3): standard normal draws to use instead of drawing from ``rng``.
        """
        if w is None:
            w = self.rng.standard_normal((2, *p_W_m.shape), dtype=self.dtype)
        return p_W_m + self._pos_std * w[0], v_W_m_s + self.cfg.velocity_sigma_m_s * w[1]

    def measure_position(self, p_W_m: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Noisy position only (N, 3), for a vehicle whose velocity comes from elsewhere."""
        if w is None:
            w = self.rng.standard_normal(p_W_m.shape, dtype=self.dtype)
        return p_W_m + self._pos_std * w


class RelativeStateBias:
    """Bias of the RTK relative state e = p_M - p_C (N, 3), m.

    Horizontal: initial N(0, initial_sigma) then a random walk of intensity
    ``walk_sigma_m_sqrt_s`` (std grows as sigma * sqrt(t)). Vertical: constant per episode.
    """

    def __init__(
        self, n: int, cfg: RelativeBiasConfig, dt_s: float, rng: RandomSource, dtype: Any = np.float64
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.dtype = dtype
        self.b = np.zeros((n, 3), dtype=dtype)
        self._step_std = cfg.walk_sigma_m_sqrt_s * np.sqrt(dt_s)

    def reset(self, idx: np.ndarray) -> None:
        w = self.rng.standard_normal((idx.shape[0], 3), dtype=self.dtype)
        self.b[idx, :2] = self.cfg.initial_sigma_m * w[:, :2]
        self.b[idx, 2] = self.cfg.vertical_initial_sigma_m * w[:, 2]

    def step(self, w: np.ndarray | None = None) -> np.ndarray:
        """Advance the walk by one control step (``w``: (N, 2) standard normals); returns the bias (N, 3)."""
        if w is None:
            w = self.rng.standard_normal((self.b.shape[0], 2), dtype=self.dtype)
        self.b[:, :2] += self._step_std * w
        return self.b
