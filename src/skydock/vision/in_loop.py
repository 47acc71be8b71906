"""Vision in the loop: marker measurements from rendered camera frames read by the real detector.

``sensors.marker.model = "rendered"`` replaces the statistical marker model of the recovery
loop by this one in the MuJoCo worlds. The frame clock, the per-episode frame rate and phase,
and the latency ring buffer are the paper model's (:class:`~skydock.sensors.marker.MarkerDetector`,
with the same per-episode draws, so the two models see the same frame times and latencies on
the same episodes); what changes is how a captured frame becomes a measurement:

* the child camera's pose relative to the deck at the frame's capture time (positions
  interpolated linearly, attitudes along the geodesic between the two control instants around
  it) and at the end of its exposure (motion blur) are computed from the world's true states;
* the frame is rendered (``vision.render.renderer``: the fast homography path or MuJoCo's
  renderer) with sensor noise from the episode's own camera generator;
* :class:`~skydock.autonomy.vision.detector.FiducialDetector` finds the marker and estimates
  its pose; :meth:`~skydock.autonomy.vision.detector.FiducialDetector.measure` turns it into
  the gear-to-deck vector with the child's attitude (the truth: PX4's attitude estimate is
  good to about a degree, a choice documented in ``docs/vision.md``);
* no dropout, noise or bias is drawn: what the detector misses is a dropout and what it gets
  wrong is the noise. A frame whose marker cannot be in view (:meth:`FastRenderer.marker_in_frame`)
  is not rendered: it is a miss.

The measurement's age is its delivery time minus its capture time plus the detector's
processing time (``vision.detector.processing_time_s``: a fixed value keeps runs deterministic;
-1 adds the time measured on this machine). Frames of one control step are rendered and read on
``threads`` worker threads (OpenCV and the AprilTag library release the GIL); the result does
not depend on their number.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from skydock.autonomy.vision.camera import CameraModel, CameraMount, camera_in_deck
from skydock.autonomy.vision.detector import FiducialDetector
from skydock.autonomy.vision.fiducial import marker_corners_M, marker_pose_deck
from skydock.config import SkydockConfig
from skydock.rng import RandomSource
from skydock.sensors.marker import MarkerDetector, MarkerReading
from skydock.vision.render import interpolate_rotation

__all__ = ["RenderedMarkerDetector"]


class RenderedMarkerDetector(MarkerDetector):
    """Batched marker "sensor" that renders each captured frame and runs the detector on it.

    The world calls :meth:`set_poses` with the vehicles' true poses at every control instant
    (after each physics step, before the loop's ``observe``; with ``rows`` at a reset).
    """

    def __init__(self, n: int, cfg: SkydockConfig, dt_s: float, rng: RandomSource, dtype: Any = np.float64) -> None:
        super().__init__(n, cfg.sensors.marker, dt_s, rng, dtype)
        self.root = cfg
        v = cfg.vision
        if v.render.renderer == "mujoco":
            from skydock.vision.render_mujoco import MujocoCameraRenderer

            self.renderer: Any = MujocoCameraRenderer(cfg)
            self.threads = 1  # one GL context
        else:
            from skydock.vision.render import FastRenderer

            self.renderer = FastRenderer(cfg)
            t = int(cfg.rigid_world.threads)
            self.threads = max(1, min(os.cpu_count() or 1, 2) if t == 0 else t)
        self.camera = self.renderer.camera
        self.mount = CameraMount.from_config(v.camera, cfg.rigid_world.seated_com_height_m)
        self.roi_margin = float(v.detector.roi_margin)
        R_D_M, p_D_M = marker_pose_deck(v.fiducial)
        self.corners_D = p_D_M + marker_corners_M(v.fiducial.size_m) @ R_D_M.T  # (4, 3) in the deck frame
        self._local = threading.local()
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        # beyond the paper model's decode range no frame is rendered (a 40 m return leg would otherwise be drawn)
        self.max_range2 = float(cfg.sensors.marker.max_range_m) ** 2
        self.exposure_s = float(v.camera.exposure_s)
        self.processing_s = float(v.detector.processing_time_s)
        self._now: dict[str, np.ndarray] = {
            "R_W_B": np.tile(np.eye(3), (n, 1, 1)),
            "p_W_com": np.zeros((n, 3)),
            "R_W_D": np.tile(np.eye(3), (n, 1, 1)),
            "p_W_D": np.zeros((n, 3)),
        }
        self._prev = {k: a.copy() for k, a in self._now.items()}
        self.camera_seed = np.zeros((n, 2), dtype=np.uint64)
        self.frame_count = np.zeros(n, dtype=np.int64)
        # per-episode counts for the report: frames captured, frames with the marker possibly in view, detections
        self.frames_captured = np.zeros(n, dtype=np.int64)
        self.frames_in_view = np.zeros(n, dtype=np.int64)
        self.frames_detected = np.zeros(n, dtype=np.int64)
        self.processing_sum_s = np.zeros(n)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        close = getattr(self.renderer, "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------ poses

    def set_poses(
        self,
        R_W_B: np.ndarray,
        p_W_com_m: np.ndarray,
        R_W_D: np.ndarray,
        p_W_D_m: np.ndarray,
        rows: np.ndarray | None = None,
    ) -> None:
        """The child attitude and CoM, the deck frame's attitude and origin (true, world ENU), (N, ...) each.

        Without ``rows``: the poses at the end of the control interval that is being sensed (the
        previous ones become the interval's start). With ``rows``: the poses of rows just reset
        (start and end of their empty first interval).
        """
        given = {"R_W_B": R_W_B, "p_W_com": p_W_com_m, "R_W_D": R_W_D, "p_W_D": p_W_D_m}
        if rows is None:
            for k, a in given.items():
                self._prev[k][...] = self._now[k]
                self._now[k][...] = a
        else:
            for k, a in given.items():
                self._now[k][rows] = a[rows] if a.shape[0] == self.n else a
                self._prev[k][rows] = self._now[k][rows]

    def reset(self, idx: np.ndarray, e_rel_W_m: np.ndarray | None = None) -> None:
        super().reset(idx, e_rel_W_m)
        # after the paper model's draws (the same latency and frame clock per episode): the camera's noise seed
        u = self.rng.random((idx.shape[0], 2))
        self.camera_seed[idx] = np.floor(u * 2.0**32).astype(np.uint64)
        self.frame_count[idx] = 0
        for a in (self.frames_captured, self.frames_in_view, self.frames_detected, self.processing_sum_s):
            a[idx] = 0

    # ------------------------------------------------------------------ frames

    def _pose_at(self, row: int, lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Poses a fraction ``lam`` (0..1) into the interval: the camera in the deck frame (R_D_C, p_D_C) and the
        child and deck attitudes in the world (R_W_B, R_W_D) they come from."""
        a, b = self._prev, self._now
        R_W_B = interpolate_rotation(a["R_W_B"][row], b["R_W_B"][row], lam)
        R_W_D = interpolate_rotation(a["R_W_D"][row], b["R_W_D"][row], lam)
        p_com = a["p_W_com"][row] + lam * (b["p_W_com"][row] - a["p_W_com"][row])
        p_D = a["p_W_D"][row] + lam * (b["p_W_D"][row] - a["p_W_D"][row])
        R_D_C, p_D_C = camera_in_deck(R_W_B, p_com, R_W_D, p_D, self.mount)
        return R_D_C, p_D_C, R_W_B, R_W_D

    def _roi(self, R_D_C: np.ndarray, p_D_C: np.ndarray) -> tuple[int, int, int, int] | None:
        """The crop (x0, y0, x1, y1) px around the marker's image, or None for the whole frame."""
        margin = self.roi_margin
        if margin <= 0.0 or self.root.vision.fiducial.family == "qr":
            # OpenCV's QR detectors are not crop-invariant (measured: 8 of 40 outcomes differ): whole frames
            return None
        corners_C = (R_D_C.T @ (self.corners_D - p_D_C).T).T
        px = self.camera.project(corners_C)
        lo, hi = px.min(axis=0), px.max(axis=0)
        pad = margin * (hi - lo) + 8.0
        w, h = self.camera.width, self.camera.height
        x0, y0 = max(0, math.floor(lo[0] - pad[0])), max(0, math.floor(lo[1] - pad[1]))
        x1, y1 = min(w, math.ceil(hi[0] + pad[0]) + 1), min(h, math.ceil(hi[1] + pad[1]) + 1)
        if (x1 - x0) * (y1 - y0) >= 0.8 * w * h:  # hardly smaller: read the frame itself
            return None
        return x0, y0, x1, y1

    def _crop_camera(self, x0: int, y0: int, w: int, h: int) -> CameraModel:
        """The camera model of a crop: the same lens with the principal point moved by the crop's origin."""
        K = self.camera.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return CameraModel(w, h, K, self.camera.dist)

    def _detector(self) -> FiducialDetector:
        det = getattr(self._local, "detector", None)
        if det is None:
            det = self._local.detector = FiducialDetector(self.root.vision, self.camera)
        return det

    def _frame(self, row: int, lam: float, frame_index: int) -> tuple[bool, np.ndarray, float, bool]:
        """Render and read one frame of ``row`` at ``lam``: (detected, e_xy (2,), processing s, possibly in view)."""
        R_D_C, p_D_C, R_W_B, R_W_D = self._pose_at(row, lam)
        if float(p_D_C @ p_D_C) > self.max_range2 or not self.renderer.marker_in_frame(R_D_C, p_D_C):
            return False, np.zeros(2), 0.0, False
        lam_end = min(1.0, lam + self.exposure_s / self.dt)
        R_end, p_end = self._pose_at(row, lam_end)[:2] if lam_end > lam else (None, None)
        rng = np.random.default_rng([*(int(x) for x in self.camera_seed[row]), int(frame_index)])
        # a region of interest around the marker's expected image: only its pixels are rendered and read, and
        # AprilTag reads it at full resolution at once (measured: 3.4 -> 2.5 ms a crop, the same corners)
        roi = self._roi(R_D_C, p_D_C)
        image = self.renderer.render(R_D_C, p_D_C, rng=rng, R_D_C_end=R_end, p_D_C_end_m=p_end, window=roi)
        det = self._detector()
        if roi is not None:
            x0, y0, x1, y1 = roi
            image = np.ascontiguousarray(image)
            det.camera = self._crop_camera(x0, y0, x1 - x0, y1 - y0)
        else:
            det.camera = self.camera
        m = det.measure(image, 0.0, R_W_B, self.mount, R_W_D, roi=roi is not None)
        if not m.valid:
            return False, np.zeros(2), float(m.processing_s), True
        return True, np.asarray(m.e_rel_W_m[:2], dtype=np.float64), float(m.processing_s), True

    def _newest_detection(
        self, row: int, frames: list[tuple[float, float, int]]
    ) -> tuple[float | None, np.ndarray, int, int, float]:
        """Read ``row``'s frames newest first until one is detected.

        Returns (capture time of the detected frame or None, its e_xy (2,), frames read, frames with the
        marker possibly in view, processing time summed, s).
        """
        read = in_view = 0
        proc = 0.0
        for lam, t_j, k in frames:
            seen, e_xy, proc_s, maybe = self._frame(row, lam, k)
            read += 1
            in_view += maybe
            proc += proc_s
            if seen:
                return t_j, e_xy, read, in_view, proc
        return None, np.zeros(2), read, in_view, proc

    def step(
        self,
        e_rel_W_m: np.ndarray,
        cam_axis_W: np.ndarray | None = None,
        w: np.ndarray | None = None,
        u: np.ndarray | None = None,
        active: np.ndarray | None = None,
    ) -> MarkerReading:
        """Capture (render and read) the frames of the interval that ends now and deliver, as the paper model does.

        ``active`` (N,) bool: rows whose episodes are running (the others are not rendered).
        ``w`` and ``u`` are accepted for the loop's interface and not used.
        """
        n, dt, M = self.n, self.dt, self.slots
        t0, t1, j_lo, j_hi = self._interval_frames()
        f, phase = self.frame_rate_hz, self.frame_phase_s
        val, ok, t_cap = self._interval_buffers()
        live = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        # per row, the frames of this interval newest first: (lam, capture time, frame index); only the newest
        # detected frame of an interval is ever delivered, so older ones are read only while newer ones miss
        frames: dict[int, list[tuple[float, float, int]]] = {}
        for m in range(M - 1, -1, -1):  # oldest slot first
            j = j_hi - m
            present = (j >= j_lo) & (j >= 0.0) & live
            for row in np.flatnonzero(present):
                t_j = float(phase[row] + j[row] / f[row])
                frames.setdefault(int(row), []).insert(
                    0, ((t_j - float(t0[row])) / dt, t_j, int(self.frame_count[row]))
                )
                self.frame_count[row] += 1
        rows = list(frames)
        if self._pool is not None and len(rows) > 1:
            results = list(self._pool.map(lambda r: self._newest_detection(r, frames[r]), rows))
        else:
            results = [self._newest_detection(r, frames[r]) for r in rows]
        for r, (t_det, e_xy, read, in_view, proc_s) in zip(rows, results):
            self.frames_captured[r] += len(frames[r])
            self.frames_in_view[r] += in_view
            self.processing_sum_s[r] += proc_s
            if t_det is not None:
                self.frames_detected[r] += 1
                val[r] = e_xy
                # the age counts the detector's time too: fixed (deterministic) or as measured here
                t_cap[r] = t_det - (proc_s / max(read, 1) if self.processing_s < 0 else self.processing_s)
                ok[r] = True
        return self._deliver(t1, e_rel_W_m)

    def episode_fields(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Per-episode camera statistics of ``rows`` (for the episode table)."""
        in_view = self.frames_in_view[rows]
        det = self.frames_detected[rows]
        with np.errstate(invalid="ignore", divide="ignore"):
            dropout = np.where(in_view > 0, 1.0 - det / np.maximum(in_view, 1), math.nan)
            proc_ms = np.where(self.frames_captured[rows] > 0, 1e3 * self.processing_sum_s[rows] / in_view, math.nan)
        return {
            "camera_frames": self.frames_captured[rows].astype(np.float64),
            "camera_frames_in_view": in_view.astype(np.float64),
            "marker_detections": det.astype(np.float64),
            "marker_dropout_seen": dropout,
            "detector_ms_mean": proc_ms,
        }

    def dropout_seen(self) -> np.ndarray:
        """(N,) fraction of the frames with the marker possibly in view that the detector missed (NaN: none)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(
                self.frames_in_view > 0, 1.0 - self.frames_detected / np.maximum(self.frames_in_view, 1), math.nan
            )
