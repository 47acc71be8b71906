"""Calibrate a real camera from chessboard images with OpenCV (``skydock vision calibrate``).

The standard procedure: print a chessboard, take 15-30 sharp pictures of it from different
angles and distances filling the image, find the inner corners (``cv2.findChessboardCorners``,
refined by ``cv2.cornerSubPix``) and solve for the intrinsics and distortion
(``cv2.calibrateCamera``). The result is a :class:`~skydock.autonomy.vision.camera.CameraModel`,
saved in OpenCV's YAML format that ``skydock vision detect --calib`` and the companion read.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from skydock.autonomy.vision.camera import CameraModel
from skydock.errors import SkydockError

__all__ = ["CalibrationResult", "calibrate_chessboard", "chessboard_points"]


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted camera, its RMS reprojection error (px) and which images were used."""

    camera: CameraModel
    rms_px: float
    used: list[int]  # indices of the images whose board was found
    skipped: list[int]  # indices of the images without a board


def chessboard_points(inner_cols: int, inner_rows: int, square_m: float) -> np.ndarray:
    """(cols * rows, 3) inner-corner positions of the board in its own plane (z = 0), m, OpenCV's order."""
    grid = np.mgrid[0:inner_cols, 0:inner_rows].T.reshape(-1, 2)
    return np.hstack([grid * square_m, np.zeros((grid.shape[0], 1))]).astype(np.float32)


def calibrate_chessboard(
    images: Sequence[np.ndarray], inner_cols: int, inner_rows: int, square_m: float, min_views: int = 5
) -> CalibrationResult:
    """Intrinsics and distortion from chessboard views (gray or BGR images of one size).

    ``inner_cols`` x ``inner_rows`` inner corners, squares of ``square_m``. Fewer than
    ``min_views`` usable views, or images of different sizes, raise :class:`SkydockError`.
    """
    if inner_cols < 2 or inner_rows < 2:
        raise SkydockError(f"chessboard {inner_cols}x{inner_rows}: needs at least 2x2 inner corners")
    if not square_m > 0:
        raise SkydockError(f"chessboard square {square_m} m: must be positive")
    obj = chessboard_points(inner_cols, inner_rows, square_m)
    size: tuple[int, int] | None = None
    obj_pts: list[np.ndarray] = []
    img_pts: list[np.ndarray] = []
    used: list[int] = []
    skipped: list[int] = []
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    for i, img in enumerate(images):
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        hw = (gray.shape[1], gray.shape[0])
        if size is None:
            size = hw
        elif hw != size:
            raise SkydockError(f"calibration image {i} is {hw[0]}x{hw[1]}, the first was {size[0]}x{size[1]}")
        found, corners = cv2.findChessboardCorners(
            gray, (inner_cols, inner_rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not found:
            skipped.append(i)
            continue
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
        obj_pts.append(obj)
        img_pts.append(corners)
        used.append(i)
    if len(used) < min_views or size is None:
        raise SkydockError(
            f"chessboard {inner_cols}x{inner_rows} found in {len(used)} of {len(images)} images; "
            f"calibration needs at least {min_views}"
        )
    rms, K, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    camera = CameraModel.checked(K, dist.ravel(), size[0], size[1], "calibration")
    return CalibrationResult(camera=camera, rms_px=float(rms), used=used, skipped=skipped)
