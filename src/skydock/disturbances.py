"""Disturbance models shared by both simulators: carrier-wake surrogate and OU gusts.

Batched: every function takes arrays with a leading batch axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skydock.config import WakeConfig


def wake_magnitude_n(r_xy_m: np.ndarray, gap_m: np.ndarray, k_dw_n: np.ndarray, cfg: WakeConfig) -> np.ndarray:
    """s(r, h) = k_dw exp(-r^2 / (2 sigma_r^2)) exp(-h / h0) in N; h is the positive gap (clipped at 0)."""
    h = np.maximum(gap_m, 0.0)
    return k_dw_n * np.exp(-(r_xy_m * r_xy_m) / (2.0 * cfg.sigma_r_m**2) - h / cfg.h0_m)


def wake_force_n(e_rel_xy_m: np.ndarray, gap_m: np.ndarray, k_dw_n: np.ndarray, cfg: WakeConfig) -> np.ndarray:
    """Wake force on the child in world ENU (N, 3), in N.

    ``e_rel_xy_m`` is the planar vector from the child to the deck centre (N, 2). The
    vertical part is s(r, h) along ``cfg.direction``; a radial part of
    ``cfg.lateral_fraction * s`` pushes the child away from the deck centre.
    """
    r = np.sqrt(e_rel_xy_m[:, 0] ** 2 + e_rel_xy_m[:, 1] ** 2)
    s = wake_magnitude_n(r, gap_m, k_dw_n, cfg)
    out = np.empty((r.shape[0], 3), dtype=s.dtype)
    scale = -cfg.lateral_fraction * s / np.maximum(r, 1e-6)  # away from the deck: opposite to e
    out[:, 0] = scale * e_rel_xy_m[:, 0]
    out[:, 1] = scale * e_rel_xy_m[:, 1]
    out[:, 2] = -s if cfg.direction == "down" else s
    return out


class OUProcess:
    """Batched Ornstein-Uhlenbeck process with per-row stationary std, exact discretisation.

    x_{k+1} = a x_k + sigma sqrt(1 - a^2) w_k, a = exp(-dt / tau), w_k ~ N(0, 1).
    """

    def __init__(self, n: int, dim: int, correlation_time_s: float, dt_s: float, dtype: Any = np.float64) -> None:
        self.x = np.zeros((n, dim), dtype=dtype)
        self.sigma = np.zeros((n, dim), dtype=dtype)
        self.a = float(np.exp(-dt_s / correlation_time_s))
        self.b = float(np.sqrt(1.0 - self.a**2))

    def reset(self, idx: np.ndarray, sigma: np.ndarray, w0: np.ndarray) -> None:
        """Restart rows ``idx`` with std ``sigma`` (k,) or (k, dim), drawn from the stationary law via ``w0``."""
        sig = sigma if sigma.ndim == 2 else sigma[:, None] * np.ones((1, self.x.shape[1]))
        self.sigma[idx] = sig
        self.x[idx] = sig * w0

    def step(self, w: np.ndarray) -> np.ndarray:
        """Advance one step with standard normal innovations ``w`` (n, dim); returns the new state."""
        self.x *= self.a
        self.x += (self.b * self.sigma) * w
        return self.x
