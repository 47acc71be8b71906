"""Fiducial-marker detector on the child's downward camera.

Model (paper, "Simulation environment and sensor models" and "Mother-child hardware"):

* the camera captures frames at its own rate ``f`` (drawn per episode in
  [frame_rate_min_hz, frame_rate_max_hz]; the paper's detector runs "at up to 30 fps"),
  with a random phase, decoupled from the 20 Hz control step. The relative position at a
  frame's capture time is interpolated linearly between the two control instants around it;
* a frame sees the marker only inside the camera's detection cone and decode range, and is
  dropped with the episode's dropout probability (drawn per episode around the nominal
  value: "randomizes camera visibility");
* a seen frame measures the planar child-to-deck vector e_xy (world axes, m) plus Gaussian
  noise (std drawn per episode around the nominal 1.5 cm) and a slowly drifting bias
  (random walk in the paper's unit, 0.5 cm/s: per control step N(0, (sigma dt)^2));
* every frame is delivered ``latency`` control steps after its capture (latency drawn per
  episode from [latency_min_steps, latency_max_steps], the paper's 1-8 steps). At each
  control step the detector hands over the newest detection that has become available since
  the previous step, with its age (delivery time minus capture time, s), as a time-stamped
  frame does on the vehicle. A control step in which no new detection arrived delivers
  nothing (``valid`` False): the estimator then keeps the last contribution, s_V = 0 and
  tau_V grows.

With latency L steps, the frames available at control step k are exactly those captured
during control interval k - L, so a ring buffer holds, per interval, its newest valid frame.

``sensors.marker.model = "fitted"`` keeps all of this (frame clock, latency, cone, bias walk,
the per-episode spreads and the random numbers drawn) and replaces the constant dropout and
noise by the detector's fit (:mod:`skydock.sensors.marker_fit`): a frame is dropped where
``u >= 1 - p_detect(geometry) + offset`` fails, with the episode's dropout offset
``dropout_prob_spread (2 u - 1)``, and its noise std is ``sigma(distance)`` times the episode's
factor, plus the fit's constant bias. The geometry is the camera-to-marker vector of the frame and
the relative velocity of the interval ((e_k - e_{k-1}) / dt, for the motion blur).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from skydock.config import MarkerConfig
from skydock.rng import RandomSource
from skydock.sensors.marker_fit import FittedMarkerModel, load_fitted_model

DOWN_W = np.array([0.0, 0.0, -1.0])


def marker_in_view(e_rel_W_m: np.ndarray, cfg: MarkerConfig, cam_axis_W: np.ndarray | None = None) -> np.ndarray:
    """True where the deck marker lies inside the camera cone and decode range.

    ``e_rel_W_m`` (N, 3) is the vector from the child's landing-gear reference point to the
    marker in world ENU; the camera sits ``camera_height_m`` above that point along the body z
    axis, looking along ``cam_axis_W`` (N, 3), the unit optical axis (default straight down).
    """
    h = cfg.camera_height_m
    if cam_axis_W is None:
        ex, ey, ez = e_rel_W_m[:, 0], e_rel_W_m[:, 1], e_rel_W_m[:, 2] - h
    else:
        ex = e_rel_W_m[:, 0] + h * cam_axis_W[:, 0]
        ey = e_rel_W_m[:, 1] + h * cam_axis_W[:, 1]
        ez = e_rel_W_m[:, 2] + h * cam_axis_W[:, 2]
    dist2 = ex * ex + ey * ey + ez * ez
    if cam_axis_W is None:
        along = -ez
    else:
        along = ex * cam_axis_W[:, 0] + ey * cam_axis_W[:, 1] + ez * cam_axis_W[:, 2]
    cos_half = np.cos(np.deg2rad(cfg.fov_half_angle_deg))
    # along / |e| > cos(half-angle), written without a square root or a division
    in_cone = (along > 0.0) & (along * along > (cos_half * cos_half) * dist2)
    return in_cone & (dist2 <= cfg.max_range_m**2) & (dist2 >= cfg.min_range_m**2)


def frames_per_interval(cfg: MarkerConfig, dt_s: float) -> int:
    """Largest number of frames one control interval can hold at the highest frame rate."""
    return max(1, math.ceil(cfg.frame_rate_max_hz * dt_s - 1e-9) + 1)


@dataclass
class MarkerReading:
    """What the detector delivers this step (batched)."""

    e_xy_m: np.ndarray  # (N, 2) measured planar child-to-deck vector, world axes; 0 where not valid
    valid: np.ndarray  # (N,) a new detection was delivered this step
    age_s: np.ndarray  # (N,) time since that frame was captured (s); meaningful where valid


class MarkerDetector:
    """Batched detector: per-row frame clock, latency ring buffer, dropout, noise and bias walk.

    Per-step random numbers (drawn by the caller or from ``rng``): ``w`` (M + 1, N, 2)
    standard normals (the noise of the M frame slots of the interval, then the bias walk) and
    ``u`` (M, N) uniforms (dropout per frame slot), with M = :func:`frames_per_interval`.

    With ``cfg.model == "fitted"`` the detection probability and noise come from ``fitted``, or
    when it is None from ``cfg.fitted_file``, or when that is empty from the shipped fit of
    ``family`` (``vision.fiducial.family``).
    """

    def __init__(
        self,
        n: int,
        cfg: MarkerConfig,
        dt_s: float,
        rng: RandomSource,
        dtype: Any = np.float64,
        fitted: FittedMarkerModel | None = None,
        family: str = "qr",
    ) -> None:
        self.cfg = cfg
        self.fitted: FittedMarkerModel | None = None
        if cfg.model == "fitted":
            self.fitted = fitted if fitted is not None else load_fitted_model(cfg.fitted_file, family)
        self.rng = rng
        self.dtype = dtype
        self.n = n
        self.dt = dt_s
        self.slots = frames_per_interval(cfg, dt_s)
        self.depth = cfg.latency_max_steps + 1
        self._val = np.zeros((self.depth, n, 2), dtype=dtype)
        self._ok = np.zeros((self.depth, n), dtype=bool)
        self._t_cap = np.zeros((self.depth, n))  # capture time of the interval's newest valid frame, s since reset
        self.latency_steps = np.full(n, cfg.latency_min_steps, dtype=np.int64)
        self.frame_rate_hz = np.full(n, cfg.frame_rate_max_hz)
        self.frame_phase_s = np.zeros(n)
        self.dropout_prob = np.full(n, cfg.dropout_prob, dtype=dtype)
        self.noise_sigma_m = np.full(n, cfg.noise_sigma_m, dtype=dtype)
        self.dropout_offset = np.zeros(n)  # fitted model: the episode's shift of 1 - p_detect
        self.noise_scale = np.ones(n)  # fitted model: the episode's factor on sigma(distance)
        self.bias_m = np.zeros((n, 2), dtype=dtype)
        self.steps_since_reset = np.zeros(n, dtype=np.int64)
        self._e_prev = np.zeros((n, 3), dtype=dtype)
        self._k = 0
        self._rows = np.arange(n)
        self._walk_std = math.sqrt((cfg.bias_walk_sigma_m_s * dt_s) ** 2 + cfg.bias_walk_sigma_m_sqrt_s**2 * dt_s)

    def reset(self, idx: np.ndarray, e_rel_W_m: np.ndarray | None = None) -> None:
        """New episode for rows ``idx``: new latency, frame clock, dropout and noise level; zero bias; empty pipeline.

        ``e_rel_W_m`` (k, 3): the true relative position at the reset (start of the first interval).
        """
        c, k = self.cfg, idx.shape[0]
        self.latency_steps[idx] = self.rng.integers(c.latency_min_steps, c.latency_max_steps + 1, size=k)
        u = self.rng.random((k, 4))
        rate = c.frame_rate_min_hz + u[:, 0] * (c.frame_rate_max_hz - c.frame_rate_min_hz)
        self.frame_rate_hz[idx] = rate
        self.frame_phase_s[idx] = u[:, 1] / rate
        p = c.dropout_prob + c.dropout_prob_spread * (2.0 * u[:, 2] - 1.0)
        self.dropout_prob[idx] = np.clip(p, 0.0, 1.0)
        self.noise_sigma_m[idx] = c.noise_sigma_m * (1.0 + c.noise_sigma_spread * (2.0 * u[:, 3] - 1.0))
        if self.fitted is not None:
            self.dropout_offset[idx] = c.dropout_prob_spread * (2.0 * u[:, 2] - 1.0)
            self.noise_scale[idx] = 1.0 + c.noise_sigma_spread * (2.0 * u[:, 3] - 1.0)
        self.bias_m[idx] = 0.0
        self.steps_since_reset[idx] = 0
        self._ok[:, idx] = False
        self._e_prev[idx] = 0.0 if e_rel_W_m is None else e_rel_W_m

    def step(
        self,
        e_rel_W_m: np.ndarray,
        cam_axis_W: np.ndarray | None = None,
        w: np.ndarray | None = None,
        u: np.ndarray | None = None,
    ) -> MarkerReading:
        """Capture the frames of the interval that ends now (true relative position (N, 3) now) and deliver.

        ``w`` (M + 1, N, 2) standard normals and ``u`` (M, N) uniforms may be given instead of
        drawn from ``rng``.
        """
        n, dt, M = self.n, self.dt, self.slots
        if w is None or u is None:
            w = self.rng.standard_normal((M + 1, n, 2), dtype=self.dtype)
            u = self.rng.random((M, n), dtype=self.dtype)
        t0, t1, j_lo, j_hi = self._interval_frames()
        f, phase = self.frame_rate_hz, self.frame_phase_s
        val, ok, t_cap = self._interval_buffers()
        e_prev = self._e_prev
        fit = self.fitted
        if fit is not None:
            v_rel = (np.asarray(e_rel_W_m, dtype=np.float64) - e_prev) / dt  # marker relative to the camera
            h = self.cfg.camera_height_m
        for m in range(M - 1, -1, -1):  # oldest slot first: the newest valid frame is written last
            j = j_hi - m
            present = (j >= j_lo) & (j >= 0.0)
            t_j = phase + j / f
            lam = ((t_j - t0) / dt).astype(self.dtype)
            e_j = e_prev + lam[:, None] * (e_rel_W_m - e_prev)
            if fit is None:
                seen = present & marker_in_view(e_j, self.cfg, cam_axis_W) & (u[m] >= self.dropout_prob)
            else:
                c_j = e_j + h * (DOWN_W if cam_axis_W is None else cam_axis_W)  # camera -> marker
                d_j, off_j, vp_j, va_j = fit.relative_geometry(c_j, cam_axis_W, v_rel)
                drop = np.clip(1.0 - fit.p_detect(d_j, off_j, vp_j, va_j) + self.dropout_offset, 0.0, 1.0)
                drop = drop.astype(self.dtype)  # compared in the dtype the paper's dropout is held in
                seen = present & marker_in_view(e_j, self.cfg, cam_axis_W) & (u[m] >= drop)
            if seen.any():
                if fit is None:
                    meas = e_j[:, :2] + self.bias_m + self.noise_sigma_m[:, None] * w[m]
                else:
                    sigma = (fit.noise_sigma_m(d_j) * self.noise_scale).astype(self.dtype)
                    bias = (self.bias_m + fit.bias_xy_m).astype(self.dtype)
                    meas = e_j[:, :2] + bias + sigma[:, None] * w[m]
                val[seen] = meas[seen]
                t_cap[seen] = t_j[seen]
                ok |= seen
        reading = self._deliver(t1, e_rel_W_m)
        self.bias_m += self._walk_std * w[M]
        return reading

    def _interval_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The control interval (t0, t1] that ends now and its frames j_lo..j_hi per row (times since the reset, s).

        Frame j of a row is captured at ``frame_phase_s + j / frame_rate_hz``.
        """
        t1 = (self.steps_since_reset + 1) * self.dt
        t0 = t1 - self.dt
        f, phase = self.frame_rate_hz, self.frame_phase_s
        j_hi = np.floor((t1 - phase) * f + 1e-9)
        j_lo = np.floor((t0 - phase) * f + 1e-9) + 1.0
        return t0, t1, j_lo, j_hi

    def _interval_buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This interval's ring-buffer slot, emptied: (value (N, 2), valid (N,), capture time (N,)) views."""
        slot = self._k % self.depth
        self._ok[slot][:] = False
        return self._val[slot], self._ok[slot], self._t_cap[slot]

    def _deliver(self, t1: np.ndarray, e_rel_W_m: np.ndarray) -> MarkerReading:
        """Hand over the frames captured ``latency`` intervals ago and advance the clock to the next interval."""
        n = self.n
        flat = ((self._k - self.latency_steps) % self.depth) * n + self._rows  # (slot, row) in the flat buffers
        valid = self._ok.reshape(-1)[flat] & (self.steps_since_reset >= self.latency_steps)
        e_xy = self._val.reshape(-1, 2)[flat]
        e_xy *= valid[:, None]
        age = np.where(valid, t1 - self._t_cap.reshape(-1)[flat], 0.0)
        self._k += 1
        self.steps_since_reset += 1
        self._e_prev = np.array(e_rel_W_m, dtype=self.dtype, copy=True)
        return MarkerReading(e_xy_m=e_xy.astype(self.dtype, copy=False), valid=valid, age_s=age.astype(self.dtype))
