"""RTK-vision relative-state estimate with explicit marker visibility and staleness.

The estimate of the child-to-deck vector e = p_M - p_C (world ENU, m) is

    e_hat = e_rtk_f + c

* ``e_rtk_f`` filters the RTK relative position (carrier RTK minus child RTK): it is
  predicted with the relative velocity (carrier broadcast minus child navigation
  velocity) and corrected with gain ``rtk_gain``. RTK is never switched off.
* ``c`` is the vision/range correction on top of RTK. Each delivered marker detection
  is compared with an RTK estimate and ``c_xy`` moves towards the difference with gain
  ``marker_gain``. In the paper's configuration (``latency_compensation`` off) that is the
  *current* RTK estimate: a stale detection is used as it is, and its staleness is left
  to the policy through s_V and tau_V. With ``latency_compensation`` on (skydock's
  improvement) it is the RTK estimate *at the frame's capture time* (frames are
  time-stamped; a ring buffer keeps the recent RTK estimates, interpolated linearly
  between control instants). A valid range sample (deck under the beam, close to the RTK
  height) updates ``c_z`` the same way.
* When no new marker observation arrives, the last valid contribution ``c_xy`` is
  kept, ``s_V = 0`` and ``tau_V`` (age of the last accepted observation, s) grows, so
  staleness is explicit to the policy and the gate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from skydock.config import EstimatorConfig


@dataclass
class EstimatorOutput:
    e_hat_m: np.ndarray  # (N, 3) estimated child-to-deck vector, world ENU
    s_v: np.ndarray  # (N,) 1.0 if a marker observation was accepted this step else 0.0
    tau_v_s: np.ndarray  # (N,) age of the last accepted marker observation (capped)


class RelativeStateEstimator:
    """Batched estimator; one row per child."""

    def __init__(
        self,
        n: int,
        cfg: EstimatorConfig,
        dt_s: float,
        history_steps: int,
        tau_cap_s: float,
        dtype: Any = np.float64,
    ) -> None:
        self.cfg = cfg
        self.dt = dt_s
        self.tau_cap = tau_cap_s
        self.depth = max(history_steps, 0) + 2  # capture times reach back up to history_steps + 1 steps
        self.e_rtk_f = np.zeros((n, 3), dtype=dtype)
        self.c = np.zeros((n, 3), dtype=dtype)
        self.tau_v = np.full(n, tau_cap_s, dtype=dtype)
        self.s_v = np.zeros(n, dtype=dtype)
        self.ever_seen = np.zeros(n, dtype=bool)
        self._hist = np.zeros((self.depth, n, 2), dtype=dtype)
        self._k = 0
        self._rows = np.arange(n)

    def reset(self, idx: np.ndarray, e_rtk_m: np.ndarray) -> None:
        """Start rows ``idx`` from the raw RTK relative position ``e_rtk_m`` (k, 3)."""
        self.e_rtk_f[idx] = e_rtk_m
        self.c[idx] = 0.0
        self.tau_v[idx] = self.tau_cap
        self.s_v[idx] = 0.0
        self.ever_seen[idx] = False
        self._hist[:, idx] = e_rtk_m[None, :, :2]

    def update(
        self,
        e_rtk_m: np.ndarray,
        v_rel_m_s: np.ndarray,
        marker_e_xy_m: np.ndarray,
        marker_valid: np.ndarray,
        marker_age_s: np.ndarray,
        range_gap_m: np.ndarray,
        range_valid: np.ndarray,
    ) -> EstimatorOutput:
        """One control step.

        e_rtk_m (N, 3): RTK carrier minus child position; v_rel_m_s (N, 3): carrier minus
        child velocity; marker_* from the detector; range_gap_m (N,): measured gap from
        the child's landing gear to the deck (range minus mounting offset; ignored where not valid);
        marker_age_s (N,): time since the delivered frame was captured (s).
        """
        cfg = self.cfg
        ft = self.c.dtype.type
        f = self.e_rtk_f
        f += v_rel_m_s * self.dt
        f += cfg.rtk_gain * (e_rtk_m - f)
        slot = self._k % self.depth
        self._hist[slot] = f[:, :2]

        if cfg.latency_compensation:
            # RTK estimate at the capture time, between the control instants i0 and i0 + 1 steps ago
            age_steps = np.clip(np.asarray(marker_age_s, dtype=np.float64) / self.dt, 0.0, self.depth - 1.0)
            i0 = np.minimum(np.floor(age_steps).astype(np.int64), self.depth - 2)
            frac = (age_steps - i0).astype(ft)[:, None]
            flat = self._hist.reshape(-1, 2)
            n = self._hist.shape[1]
            near = flat[((self._k - i0) % self.depth) * n + self._rows]
            far = flat[((self._k - i0 - 1) % self.depth) * n + self._rows]
            ref_xy = near + frac * (far - near)
        else:
            ref_xy = f[:, :2]
        # rows without a delivery may carry 0 or NaN: they must not touch the correction
        innov_xy = np.where(marker_valid[:, None], marker_e_xy_m - ref_xy - self.c[:, :2], ft(0.0))
        gain = np.where(marker_valid, np.where(self.ever_seen, ft(cfg.marker_gain), ft(1.0)), ft(0.0))
        self.c[:, :2] += gain[:, None] * innov_xy
        self.ever_seen |= marker_valid
        age_s = np.asarray(marker_age_s).astype(ft)
        self.tau_v = np.minimum(np.where(marker_valid, age_s, self.tau_v + self.dt), ft(self.tau_cap))
        self.s_v = marker_valid.astype(ft)

        innov_z = np.where(range_valid, -range_gap_m - f[:, 2] - self.c[:, 2], ft(np.inf))
        ok_z = np.abs(innov_z) < cfg.range_gate_m
        self.c[:, 2] += np.where(ok_z, cfg.range_gain * innov_z, ft(0.0))
        self._k += 1
        return EstimatorOutput(e_hat_m=f + self.c, s_v=self.s_v, tau_v_s=self.tau_v)
