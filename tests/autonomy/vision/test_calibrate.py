"""Chessboard calibration recovers a known camera from synthetic views."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from skydock.autonomy.vision.calibrate import calibrate_chessboard, chessboard_points
from skydock.errors import SkydockError

COLS, ROWS, SQUARE = 8, 6, 0.03
W, H = 640, 480
K_TRUE = np.array([[520.0, 0.0, 322.0], [0.0, 515.0, 238.0], [0.0, 0.0, 1.0]])


def _board_image(px_per_m: float = 4000.0) -> tuple[np.ndarray, float]:
    """A printed chessboard (COLS+1 x ROWS+1 squares) with a white margin; returns it and its margin (m)."""
    margin = SQUARE
    w_m, h_m = (COLS + 1) * SQUARE + 2 * margin, (ROWS + 1) * SQUARE + 2 * margin
    img = np.full((round(h_m * px_per_m), round(w_m * px_per_m)), 255, np.uint8)
    s = SQUARE * px_per_m
    for i in range(COLS + 1):
        for j in range(ROWS + 1):
            if (i + j) % 2 == 0:
                x0, y0 = round(margin * px_per_m + i * s), round(margin * px_per_m + j * s)
                img[y0 : y0 + round(s), x0 : x0 + round(s)] = 0
    return img, margin


def _view(board: np.ndarray, margin: float, rvec: np.ndarray, tvec: np.ndarray, px_per_m: float = 4000.0) -> np.ndarray:
    """The board seen by K_TRUE (no distortion) with board pose (rvec, tvec); the first inner corner at origin."""
    R, _ = cv2.Rodrigues(rvec)
    # board image pixel (u, v) -> board metres (x, y) with the first inner corner at 0
    A = np.array([[1 / px_per_m, 0, -(margin + SQUARE)], [0, 1 / px_per_m, -(margin + SQUARE)], [0, 0, 1]])
    Hm = K_TRUE @ np.column_stack([R[:, 0], R[:, 1], tvec])
    return cv2.warpPerspective(board, Hm @ A, (W, H), flags=cv2.INTER_AREA, borderValue=128)


def _views(n: int) -> list[np.ndarray]:
    board, margin = _board_image()
    rng = np.random.default_rng(3)
    out = []
    centre = np.array([COLS * SQUARE / 2, ROWS * SQUARE / 2, 0.0])
    for _ in range(n):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        R, _ = cv2.Rodrigues(rvec)
        t = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.35, 0.55)]) - R @ centre
        out.append(_view(board, margin, rvec, t))
    return out


def test_chessboard_points_are_a_metric_grid_in_opencv_order() -> None:
    p = chessboard_points(3, 2, 0.1)
    np.testing.assert_allclose(p[:4], [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0, 0.1, 0]], atol=1e-7)


def test_calibration_recovers_the_intrinsics_of_synthetic_views() -> None:
    res = calibrate_chessboard(_views(12), COLS, ROWS, SQUARE)
    K = res.camera.K
    assert res.rms_px < 0.5
    assert len(res.used) == 12
    assert math.isclose(K[0, 0], K_TRUE[0, 0], rel_tol=0.02)
    assert math.isclose(K[1, 1], K_TRUE[1, 1], rel_tol=0.02)
    assert abs(K[0, 2] - K_TRUE[0, 2]) < 5 and abs(K[1, 2] - K_TRUE[1, 2]) < 5
    assert (res.camera.width, res.camera.height) == (W, H)


def test_too_few_boards_and_mixed_sizes_are_one_line_errors() -> None:
    blank = [np.full((H, W), 200, np.uint8)] * 6
    with pytest.raises(SkydockError, match="found in 0 of 6 images"):
        calibrate_chessboard(blank, COLS, ROWS, SQUARE)
    with pytest.raises(SkydockError, match="is 320x240, the first was 640x480"):
        calibrate_chessboard([blank[0], np.zeros((240, 320), np.uint8)], COLS, ROWS, SQUARE)
