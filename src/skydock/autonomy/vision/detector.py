"""The deck's fiducial in a camera frame: detection (QR, ArUco, AprilTag 36h11), pose, the estimator's measurement.

Runs on the vehicle as on rendered frames: OpenCV and pupil-apriltags only, no simulator.

* QR: ``cv2.QRCodeDetector`` (the classic detector), then ``cv2.QRCodeDetectorAruco`` when the
  classic one reads no matching payload. Measured on fast-rendered QVGA frames (40 poses each,
  tilt up to 8 deg): at any heading the classic detector reads 37/40 at 1 m and 36/40 at 1.5 m,
  the ArUco-based one 26 and 21 (it is ~3x faster but loses small, blurred codes first); with
  the code nearly aligned with the image axes the classic one reads only 11/40 at 0.8 m and 21/40
  at 1 m, the ArUco-based one 39 and 29; one after the other 39 and 34. A code counts when it decodes to ``vision.fiducial.qr_text``; with
  ``vision.detector.qr_require_payload = false`` a located code whose payload cannot be read
  counts too (its corners and orientation come from the finder patterns), a code that decodes
  to another payload never does.
* ArUco: ``cv2.aruco.ArucoDetector`` with the configured dictionary; AprilTag 36h11:
  ``pupil_apriltags.Detector``. Only the configured ``marker_id`` counts.

Corners are returned in the order of :func:`~skydock.autonomy.vision.fiducial.marker_corners_M`
(top-left, top-right, bottom-right, bottom-left of the printed marker): OpenCV's QR and ArUco
detectors already give that order, pupil-apriltags gives (TR, TL, BL, BR) of the OpenCV-generated
36h11 image and is reordered. The pose is ``cv2.solvePnP(..., SOLVEPNP_IPPE_SQUARE)``; a pose
whose RMS corner reprojection exceeds ``vision.detector.max_reprojection_px`` is rejected.

A frame that cannot hold the marker (another size than the camera model, not an 8-bit image,
no contrast) gives no detection and, from :meth:`FiducialDetector.measure`, an invalid
measurement with the reason; nothing here raises on a bad frame.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import zxingcpp

from skydock.autonomy.vision.camera import CameraModel, CameraMount
from skydock.autonomy.vision.fiducial import marker_corners_M, marker_image, marker_pose_deck
from skydock.vision_config import VisionConfig

__all__ = ["Detection", "FiducialDetector", "MarkerMeasurement", "MarkerPose", "rpy_deg"]

# our corner i (TL, TR, BR, BL) is pupil-apriltags' corner _APRILTAG_ORDER[i] of an OpenCV-generated 36h11 tag
# (measured on rendered frames of known pose: pupil-apriltags starts at the printed top-right, counter-clockwise)
_APRILTAG_ORDER = np.array([1, 0, 3, 2])


@dataclass(frozen=True)
class Detection:
    """One marker in the image: family, tag id (None for QR), QR payload (None for tags or when unread),
    ``corners_px`` (4, 2) float64 pixel coordinates in the order TL, TR, BR, BL of the printed marker."""

    family: str
    marker_id: int | None
    payload: str | None
    corners_px: np.ndarray
    # further points of the marker the pose is refined on (QR: the finder patterns' 12 outer corners),
    # (N, 3) in the marker frame, m, and (N, 2) in the image, px; None when there are none
    points_M: np.ndarray | None = None
    points_px: np.ndarray | None = None


@dataclass(frozen=True)
class MarkerPose:
    """The marker frame M in the camera frame C (OpenCV axes): ``R_C_M`` (3, 3; columns: marker axes in C),
    ``t_C_M_m`` (3,) the marker centre in C, m, and the RMS corner reprojection error, px."""

    R_C_M: np.ndarray
    t_C_M_m: np.ndarray
    reprojection_px: float


@dataclass(frozen=True)
class MarkerMeasurement:
    """What the estimator consumes from one frame.

    ``e_rel_W_m`` (3,): the child's landing-gear reference point to the deck centre, world ENU, m
    (NaN when not ``valid``); ``t_capture_s``: the frame's capture time as given; ``processing_s``:
    the wall time spent on detection and pose for this frame; ``reason``: why the frame gave no
    measurement ("" when valid).
    """

    valid: bool
    e_rel_W_m: np.ndarray
    t_capture_s: float
    processing_s: float
    detection: Detection | None
    pose: MarkerPose | None
    reason: str


def rpy_deg(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw), deg, of a rotation matrix: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return np.degrees([roll, pitch, yaw])


_APRILTAG_CLASS: Any = None


def _apriltag_detector_class() -> Any:
    """``pupil_apriltags.Detector`` with its destructor in the right order.

    pupil-apriltags (1.0.4) frees the tag families before the detector that still points at them,
    so destroying a detector segfaults now and then (pupil-labs/apriltags#46; the fix of
    duckietown/lib-dt-apriltags#26): here the detector goes first, then its families.
    """
    global _APRILTAG_CLASS
    if _APRILTAG_CLASS is None:
        import pupil_apriltags

        class SafeDetector(pupil_apriltags.Detector):
            def __del__(self) -> None:
                ptr = getattr(self, "tag_detector_ptr", None)
                if ptr is None:
                    return
                self.tag_detector_ptr = None
                self.libc.apriltag_detector_destroy.restype = None
                self.libc.apriltag_detector_destroy(ptr)
                for family, tf in self.tag_families.items():
                    destroy = getattr(self.libc, f"{family}_destroy")
                    destroy.restype = None
                    destroy(tf)

        _APRILTAG_CLASS = SafeDetector
    return _APRILTAG_CLASS


class FiducialDetector:
    """Finds the configured marker in a frame and estimates its pose with the camera model ``camera``.

    Holds OpenCV / pupil-apriltags detector objects, which are not thread-safe: one instance per thread.
    """

    def __init__(self, vision: VisionConfig, camera: CameraModel) -> None:
        self.vision = vision
        self.camera = camera
        self.family = vision.fiducial.family
        self.corners_M = marker_corners_M(vision.fiducial.size_m)
        self.R_D_M, self.p_D_M = marker_pose_deck(vision.fiducial)
        self._backend: Any
        if self.family == "qr":
            self._backend = cv2.QRCodeDetector()
            self._qr_fallback = cv2.QRCodeDetectorAruco()
            m = marker_image(vision.fiducial).modules
            self._qr_modules = self._cells = m
            # symbol and finder-pattern outer corners in module units (x right, y down from the symbol's TL)
            self._qr_symbol_mod = np.array([[0, 0], [m, 0], [m, m], [0, m]], dtype=np.float64)
            finder = ((0, 0), (m - 7, 0), (0, m - 7))
            self._qr_finder_mod = np.array(
                [(ox + dx, oy + dy) for ox, oy in finder for dx, dy in ((0, 0), (7, 0), (7, 7), (0, 7))],
                dtype=np.float64,
            )
            size = vision.fiducial.size_m
            fm = self._qr_finder_mod / m
            self._qr_finder_M = np.column_stack([(fm[:, 0] - 0.5) * size, (0.5 - fm[:, 1]) * size, np.zeros(12)])
        elif self.family == "aruco":
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, vision.fiducial.aruco_dictionary))
            self._backend = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
            self._cells = int(dictionary.markerSize) + 2
        else:
            self._cells = 8  # 6 x 6 data bits in the black border (unused: pupil-apriltags refines its own edges)
            self._backend = _apriltag_detector_class()(
                families="tag36h11",
                nthreads=1,
                quad_decimate=vision.detector.apriltag_decimate,
                quad_sigma=vision.detector.apriltag_quad_sigma,
                refine_edges=True,
            )
            self._apriltag_full: Any = None
            if vision.detector.apriltag_full_resolution_pass and vision.detector.apriltag_decimate > 1.0:
                self._apriltag_full = _apriltag_detector_class()(
                    families="tag36h11",
                    nthreads=1,
                    quad_decimate=1.0,
                    quad_sigma=vision.detector.apriltag_quad_sigma,
                    refine_edges=True,
                )

    # ------------------------------------------------------------------ frames

    def gray(self, image: Any) -> tuple[np.ndarray | None, str]:
        """The frame as (H, W) uint8 gray (BGR / BGRA converted), or None and why it cannot be used."""
        if not isinstance(image, np.ndarray):
            return None, f"not an image ({type(image).__name__})"
        if image.dtype != np.uint8:
            return None, f"not an 8-bit image (dtype {image.dtype})"
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
            return None, f"not a gray or BGR image (shape {image.shape})"
        h, w = image.shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            return None, f"image size {w}x{h} differs from the camera model's {self.camera.width}x{self.camera.height}"
        if image.ndim == 3:
            code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
            image = cv2.cvtColor(image, code)
        lo, hi = cv2.minMaxLoc(image)[:2]
        if hi - lo < self.vision.detector.min_contrast_dn:
            return None, f"no contrast (pixel values {lo:.0f}..{hi:.0f}: blank or saturated frame)"
        return np.ascontiguousarray(image), ""

    # --------------------------------------------------------------- detection

    def detect(self, image: np.ndarray, roi: bool = False) -> Detection | None:
        """The configured marker in ``image`` (gray or BGR uint8), or None (not seen, or an unusable frame).

        ``roi``: the image is a crop around where the marker is expected (a tracker's region of
        interest; the camera model is the crop's): AprilTag reads it at full resolution at once.
        """
        return self.detect_with_reason(image, roi)[0]

    def detect_with_reason(self, image: np.ndarray, roi: bool = False) -> tuple[Detection | None, str]:
        """:meth:`detect` and, when it finds nothing, why ("" when found)."""
        gray, why = self.gray(image)
        if gray is None:
            return None, why
        if self.family == "qr":
            det, why = self._detect_qr(gray)
        elif self.family == "aruco":
            det, why = self._detect_aruco(gray)
        elif roi and self._apriltag_full is not None:
            det, why = self._detect_apriltag_roi(gray)
        else:
            det, why = self._detect_apriltag(gray)
        if det is not None and self.vision.detector.refine_corners:
            if self.family == "qr":
                det = self._refine_qr(gray, det)
            elif self.family == "aruco":
                det = Detection(det.family, det.marker_id, det.payload, self._refine(gray, det.corners_px))
        return det, why

    def _detect_qr(self, gray: np.ndarray) -> tuple[Detection | None, str]:
        """zxing-cpp first; OpenCV's classic detector, then ``cv2.QRCodeDetectorAruco``, when it reads no match.

        zxing-cpp reads the 0.40 m code in 73 of 80 noisy QVGA frames at 0.6-2.2 m in 0.3 ms a frame,
        OpenCV's pair 63 of 80 in about 50 ms; OpenCV's two each miss codes the other reads
        (near-axis-aligned codes defeat the classic detector at 0.8 to 1 m, small codes the ArUco-based
        one). The corners of whichever reads the code are refined the same way (:meth:`_refine_qr`).
        """
        want = self.vision.fiducial.qr_text
        located: np.ndarray | None = None
        other: str | None = None
        failure = ""
        for code in zxingcpp.read_barcodes(gray, formats=zxingcpp.BarcodeFormats(zxingcpp.BarcodeFormat.QRCode)):
            if code.text == want:
                p = code.position
                corners = np.array(
                    [[c.x, c.y] for c in (p.top_left, p.top_right, p.bottom_right, p.bottom_left)], dtype=np.float64
                )
                return Detection("qr", None, code.text, corners), ""
            if code.text:
                other = other or code.text
        for backend in (self._backend, self._qr_fallback):
            try:
                text, points, _ = backend.detectAndDecode(gray)
            except cv2.error as exc:  # a degenerate quad inside OpenCV's decoder
                failure = f"QR detector failed ({str(exc).strip().splitlines()[-1]})"
                continue
            if points is None or np.asarray(points).size != 8:
                continue
            corners = np.asarray(points, dtype=np.float64).reshape(4, 2)
            if text == want:
                return Detection("qr", None, text, corners), ""
            if text:
                other = other or text
            elif located is None:
                located = corners
        if other is not None:
            return None, f"QR payload {other!r} is not {want!r}"
        if located is None:
            return None, failure or "no QR code"
        if self.vision.detector.qr_require_payload:
            return None, "QR code located but not decoded"
        return Detection("qr", None, None, located), ""

    def _detect_aruco(self, gray: np.ndarray) -> tuple[Detection | None, str]:
        corners, ids, _ = self._backend.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return None, "no ArUco marker"
        want = self.vision.fiducial.marker_id
        ours = [np.asarray(c, dtype=np.float64).reshape(4, 2) for c, i in zip(corners, ids.ravel()) if i == want]
        if not ours:
            return None, f"no ArUco marker with id {want} (saw {sorted({int(i) for i in ids.ravel()})})"
        best = max(ours, key=lambda c: cv2.contourArea(c.astype(np.float32)))
        return Detection("aruco", want, None, best), ""

    def _detect_apriltag(self, gray: np.ndarray) -> tuple[Detection | None, str]:
        found = self._backend.detect(gray)
        if not found:
            return None, "no AprilTag"
        want = self.vision.fiducial.marker_id
        ours = [d for d in found if d.tag_id == want and d.hamming == 0]
        if not ours:
            return None, f"no AprilTag with id {want} (saw {sorted({int(d.tag_id) for d in found})})"
        best = max(ours, key=lambda d: d.decision_margin)
        # pupil-apriltags puts the origin at the top-left pixel's outer corner, OpenCV at its centre
        corners = np.asarray(best.corners, dtype=np.float64).reshape(4, 2)[_APRILTAG_ORDER] - 0.5
        if self._apriltag_full is not None:
            corners = self._apriltag_full_resolution(gray, corners, want)
        return Detection("apriltag", want, None, corners), ""

    def _detect_apriltag_roi(self, gray: np.ndarray) -> tuple[Detection | None, str]:
        """A crop around the expected tag read at full resolution straight away (the second pass of
        :meth:`_apriltag_full_resolution` without the decimated search that only locates the tag);
        the decimated search runs when the full-resolution pass finds nothing."""
        want = self.vision.fiducial.marker_id
        ours = [d for d in self._apriltag_full.detect(gray) if d.tag_id == want and d.hamming == 0]
        if not ours:
            return self._detect_apriltag(gray)
        best = max(ours, key=lambda d: d.decision_margin)
        corners = np.asarray(best.corners, dtype=np.float64).reshape(4, 2)[_APRILTAG_ORDER] - 0.5
        return Detection("apriltag", want, None, corners), ""

    def _apriltag_full_resolution(self, gray: np.ndarray, corners: np.ndarray, want: int) -> np.ndarray:
        """The tag found on the decimated image, read again at full resolution in the crop around it.

        The decimated pass finds the tag fast; the full-resolution pass on the crop (30 % of the tag's
        extent plus 8 px around it) gives the tilt: median rotation error at 1 m 0.75 instead of 1.04 deg
        on near-frontal noisy QVGA frames, 6.8 instead of 3.4 ms a frame. The decimated corners stay
        when the second pass does not find the tag.
        """
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        pad = 0.3 * (hi - lo) + 8.0
        x0, y0 = (max(0, int(v)) for v in lo - pad)
        x1, y1 = min(gray.shape[1], int(hi[0] + pad[0]) + 1), min(gray.shape[0], int(hi[1] + pad[1]) + 1)
        found = self._apriltag_full.detect(np.ascontiguousarray(gray[y0:y1, x0:x1]))
        ours = [d for d in found if d.tag_id == want and d.hamming == 0]
        if not ours:
            return corners
        best = max(ours, key=lambda d: d.decision_margin)
        return np.asarray(best.corners, dtype=np.float64).reshape(4, 2)[_APRILTAG_ORDER] - 0.5 + np.array([x0, y0])

    def _refine_qr(self, gray: np.ndarray, det: Detection) -> Detection:
        """QR: the 12 outer corners of the three finder patterns refined, the symbol corners from their homography.

        The symbol's bottom-right corner has no finder pattern (OpenCV extrapolates it, ~0.9 px RMS
        at 1 m against ~0.2 px for the others); a homography through the 12 refined finder corners
        puts it within ~0.3 px, and the pose is refined on all 12 (median rotation error 0.4 instead
        of 2.5 deg at 1 m, 50 noisy frames).
        """
        m = self._qr_modules
        module_px = math.sqrt(cv2.contourArea(det.corners_px.astype(np.float32))) / m
        # the window must stay inside one module: a finder corner borders a one-module white separator
        w = int(max(1, min(self.vision.detector.refine_window_px, round(0.4 * module_px))))
        H0 = cv2.getPerspectiveTransform(self._qr_symbol_mod.astype(np.float32), det.corners_px.astype(np.float32))
        pred = cv2.perspectiveTransform(self._qr_finder_mod.reshape(-1, 1, 2), H0).reshape(-1, 2)
        h, wd = gray.shape
        if not np.all((pred >= w + 1) & (pred <= np.array([wd - w - 2, h - w - 2]))):
            return Detection(det.family, det.marker_id, det.payload, self._refine(gray, det.corners_px))
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        ref = cv2.cornerSubPix(gray, pred.astype(np.float32).reshape(-1, 1, 2).copy(), (w, w), (-1, -1), crit)
        ref = ref.reshape(-1, 2).astype(np.float64)
        H, _ = cv2.findHomography(self._qr_finder_mod, ref, 0)
        if H is None or np.max(np.linalg.norm(ref - pred, axis=1)) > 2.0 * module_px:
            return det
        corners = cv2.perspectiveTransform(self._qr_symbol_mod.reshape(-1, 1, 2), H).reshape(4, 2)
        return Detection(det.family, det.marker_id, det.payload, corners, self._qr_finder_M, ref)

    def _refine(self, gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
        """Sub-pixel corners (``cv2.cornerSubPix``); a corner that moves more than the window keeps its place.

        The half-window is ``refine_window_px``, at most 0.4 of a cell of the marker: a window reaching
        past the first cell sees the edges of the next ones, which do not pass through the corner.
        """
        cell_px = math.sqrt(abs(cv2.contourArea(corners.astype(np.float32)))) / self._cells
        w = int(max(1, min(self.vision.detector.refine_window_px, round(0.4 * cell_px))))
        h, wd = gray.shape
        inside = np.all((corners >= w + 1) & (corners <= np.array([wd - w - 2, h - w - 2])), axis=1)
        if not np.any(inside):
            return corners
        pts = corners[inside].astype(np.float32).reshape(-1, 1, 2).copy()
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        refined = cv2.cornerSubPix(gray, pts, (w, w), (-1, -1), crit).reshape(-1, 2).astype(np.float64)
        out = corners.copy()
        moved = np.linalg.norm(refined - corners[inside], axis=1) <= w
        idx = np.flatnonzero(inside)
        out[idx[moved]] = refined[moved]
        return out

    # -------------------------------------------------------------------- pose

    def estimate_pose(self, detection: Detection) -> MarkerPose | None:
        """The marker pose in the camera frame from the detection's corners, or None (rejected)."""
        return self.estimate_pose_with_reason(detection)[0]

    def estimate_pose_with_reason(self, detection: Detection) -> tuple[MarkerPose | None, str]:
        """:meth:`estimate_pose` and, when rejected, why ("" when accepted).

        IPPE_SQUARE on the four corners; with further marker points (QR finder corners) the pose is
        then refined on them (``cv2.solvePnPRefineLM``) and the RMS reprojection is over those points.
        """
        img = np.asarray(detection.corners_px, dtype=np.float64).reshape(4, 1, 2)
        obj = self.corners_M.reshape(4, 1, 3)
        try:
            ok, rvec, tvec = cv2.solvePnP(obj, img, self.camera.K, self.camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        except cv2.error as exc:
            return None, f"pose failed ({str(exc).strip().splitlines()[-1]})"
        if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            return None, "pose failed (solvePnP found no solution)"
        if detection.points_M is not None and detection.points_px is not None:
            obj = np.asarray(detection.points_M, dtype=np.float64).reshape(-1, 1, 3)
            img = np.asarray(detection.points_px, dtype=np.float64).reshape(-1, 1, 2)
            rvec, tvec = cv2.solvePnPRefineLM(obj, img, self.camera.K, self.camera.dist, rvec, tvec)
        t = tvec.reshape(3)
        if t[2] <= 0.0:
            return None, "pose failed (marker behind the camera)"
        proj, _ = cv2.projectPoints(obj, rvec, tvec, self.camera.K, self.camera.dist)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
        limit = self.vision.detector.max_reprojection_px
        if not rms <= limit:
            return None, f"pose rejected (reprojection {rms:.2f} px > {limit:g} px)"
        R, _ = cv2.Rodrigues(rvec)
        return MarkerPose(R_C_M=R, t_C_M_m=t.copy(), reprojection_px=rms), ""

    # ------------------------------------------------------------- measurement

    def relative_position(
        self, pose: MarkerPose, R_W_B: np.ndarray, mount: CameraMount, R_W_D: np.ndarray | None = None
    ) -> np.ndarray:
        """``e_rel_W`` (3,), m: the landing-gear point to the deck centre in the world from a marker pose.

        ``p_deck - p_gear = R_W_B (p_B_m + R_B_C t_C_M) + (0, 0, gear_below_com) - R_W_D p_D_M``:
        the marker from the CoM through the camera, the gear below the CoM along the world vertical,
        the deck centre from the marker by its offset on the deck (``R_W_D`` identity when not given).
        """
        R_W_B = np.asarray(R_W_B, dtype=np.float64)
        R_W_D = np.eye(3) if R_W_D is None else np.asarray(R_W_D, dtype=np.float64)
        marker_from_com_W = R_W_B @ (mount.p_B_m + mount.R_B_C @ pose.t_C_M_m)
        return marker_from_com_W + np.array([0.0, 0.0, mount.gear_below_com_m]) - R_W_D @ self.p_D_M

    def measure(
        self,
        image: np.ndarray,
        t_capture_s: float,
        R_W_B: np.ndarray,
        mount: CameraMount,
        R_W_D: np.ndarray | None = None,
        roi: bool = False,
    ) -> MarkerMeasurement:
        """Detect, estimate the pose and convert it to ``e_rel_W`` for one frame; timed with ``time.perf_counter``.

        ``roi``: as in :meth:`detect`.
        """
        start = time.perf_counter()
        detection, why = self.detect_with_reason(image, roi)
        pose = None
        if detection is not None:
            pose, why = self.estimate_pose_with_reason(detection)
        e = np.full(3, np.nan)
        if pose is not None:
            e = self.relative_position(pose, R_W_B, mount, R_W_D)
        elapsed = time.perf_counter() - start
        return MarkerMeasurement(
            valid=pose is not None,
            e_rel_W_m=e,
            t_capture_s=float(t_capture_s),
            processing_s=elapsed,
            detection=detection,
            pose=pose,
            reason=why,
        )
