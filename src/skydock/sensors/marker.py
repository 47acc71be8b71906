"""Fiducial-marker detector on the child's downward camera.

Model (paper, "Simulation environment and sensor models"): a frame is captured every
control step; it sees the marker only inside the camera's detection cone and range, and
is dropped with probability ``dropout_prob``. A seen frame measures the planar
child-to-deck vector e_xy (world axes, m) plus Gaussian noise and a slowly drifting bias
(random walk). It is delivered ``latency`` control steps later, the latency drawn per
episode from [latency_min_steps, latency_max_steps]. Each delivery carries its age, as
a time-stamped frame does on the vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from skydock.config import MarkerConfig

DOWN_W = np.array([0.0, 0.0, -1.0])


def marker_in_view(e_rel_W_m: np.ndarray, cfg: MarkerConfig, cam_axis_W: np.ndarray | None = None) -> np.ndarray:
    """True where the deck marker lies inside the camera cone and decode range.

    ``e_rel_W_m`` (N, 3) is the vector from the camera to the marker in world ENU;
    ``cam_axis_W`` (N, 3) the unit optical axis (default straight down).
    """
    ex, ey, ez = e_rel_W_m[:, 0], e_rel_W_m[:, 1], e_rel_W_m[:, 2]
    dist2 = ex * ex + ey * ey + ez * ez
    if cam_axis_W is None:
        along = -ez
    else:
        along = ex * cam_axis_W[:, 0] + ey * cam_axis_W[:, 1] + ez * cam_axis_W[:, 2]
    cos_half = np.cos(np.deg2rad(cfg.fov_half_angle_deg))
    # along / |e| > cos(half-angle), written without a square root or a division
    in_cone = (along > 0.0) & (along * along > (cos_half * cos_half) * dist2)
    return in_cone & (dist2 <= cfg.max_range_m**2) & (dist2 >= cfg.min_range_m**2)


@dataclass
class MarkerReading:
    """What the detector delivers this step (batched)."""

    e_xy_m: np.ndarray  # (N, 2) measured planar child-to-deck vector, world axes; 0 where not valid
    valid: np.ndarray  # (N,) a detection was delivered this step
    age_steps: np.ndarray  # (N,) control steps since that frame was captured (its latency)


class MarkerDetector:
    """Batched detector with per-row latency ring buffer, dropout, noise and bias walk."""

    def __init__(
        self, n: int, cfg: MarkerConfig, dt_s: float, rng: np.random.Generator, dtype: Any = np.float64
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.dtype = dtype
        self.n = n
        self.depth = cfg.latency_max_steps + 1
        self._val = np.zeros((self.depth, n, 2), dtype=dtype)
        self._ok = np.zeros((self.depth, n), dtype=bool)
        self.latency_steps = np.full(n, cfg.latency_min_steps, dtype=np.int64)
        self.bias_m = np.zeros((n, 2), dtype=dtype)
        self.steps_since_reset = np.zeros(n, dtype=np.int64)
        self._k = 0
        self._rows = np.arange(n)
        self._walk_std = cfg.bias_walk_sigma_m_sqrt_s * np.sqrt(dt_s)

    def reset(self, idx: np.ndarray) -> None:
        """New episode for rows ``idx``: new latency, zero bias, empty pipeline."""
        self.latency_steps[idx] = self.rng.integers(
            self.cfg.latency_min_steps, self.cfg.latency_max_steps + 1, size=idx.shape[0]
        )
        self.bias_m[idx] = 0.0
        self.steps_since_reset[idx] = 0
        self._ok[:, idx] = False

    def step(
        self,
        e_rel_W_m: np.ndarray,
        cam_axis_W: np.ndarray | None = None,
        w: np.ndarray | None = None,
        u: np.ndarray | None = None,
    ) -> MarkerReading:
        """Capture a frame of the true relative position (N, 3) and deliver the one due now.

        ``w`` (2, N, 2) standard normals (noise, bias walk) and ``u`` (N,) uniforms
        (dropout) may be given instead of drawn from ``rng``.
        """
        n = self.n
        if w is None or u is None:
            w = self.rng.standard_normal((2, n, 2), dtype=self.dtype)
            u = self.rng.random(n, dtype=self.dtype)
        seen = marker_in_view(e_rel_W_m, self.cfg, cam_axis_W) & (u >= self.cfg.dropout_prob)
        slot = self._k % self.depth
        self._val[slot] = e_rel_W_m[:, :2] + self.bias_m + self.cfg.noise_sigma_m * w[0]
        self._ok[slot] = seen
        flat = ((self._k - self.latency_steps) % self.depth) * n + self._rows  # (slot, row) in the flat buffer
        valid = self._ok.reshape(-1)[flat] & (self.steps_since_reset >= self.latency_steps)
        e_xy = self._val.reshape(-1, 2)[flat]
        e_xy *= valid[:, None]
        self._k += 1
        self.steps_since_reset += 1
        self.bias_m += self._walk_std * w[1]
        return MarkerReading(e_xy_m=e_xy, valid=valid, age_steps=self.latency_steps.copy())
