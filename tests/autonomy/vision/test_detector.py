"""The fiducial detector on frames of known pose from the fast renderer: ids, corner order, pose, measurement.

The truth of each frame is the pose it was rendered at: ``R_C_M = R_D_C^T R_D_M`` and
``t_C_M = R_D_C^T (p_D_M - p_D_C)``. The renderer's child shadow is switched off here
(``vision.render.shadow_illumination = 1``): it darkens the middle of the marker at 1 m and
is a renderer matter, not the detector's geometry.
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from skydock.autonomy.vision.camera import CameraMount
from skydock.autonomy.vision.detector import Detection, FiducialDetector, rpy_deg
from skydock.autonomy.vision.fiducial import marker_corners_M
from skydock.config import SkydockConfig, with_overrides
from skydock.vision.render import FastRenderer, camera_pose

FAMILIES = ("qr", "apriltag", "aruco")
NO_SHADOW = (("vision.render.shadow_illumination", 1.0),)


@functools.cache
def _setup(overrides: tuple[tuple[str, object], ...]) -> tuple[SkydockConfig, FastRenderer, FiducialDetector]:
    cfg = with_overrides(SkydockConfig(), dict(NO_SHADOW + overrides))
    renderer = FastRenderer(cfg)
    return cfg, renderer, FiducialDetector(cfg.vision, renderer.camera)


def setup(family: str, *more: tuple[str, object]) -> tuple[SkydockConfig, FastRenderer, FiducialDetector]:
    return _setup((("vision.fiducial.family", family), *more))


def truth(r: FastRenderer, R_D_C: np.ndarray, p_D_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return R_D_C.T @ r.R_D_M, R_D_C.T @ (r.p_D_M - p_D_C)


def rotation_error_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(R_a.T @ R_b) - 1.0) / 2.0, -1.0, 1.0))))


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# 1 m above the deck, offset from the marker centre, tilted 10 deg
KNOWN_POSE = camera_pose(0.06, -0.04, 1.0, math.radians(10.0), 0.0, math.radians(25.0))


@pytest.mark.parametrize("family", FAMILIES)
def test_known_pose_gives_the_marker_and_its_pose_within_1cm_and_1deg(family: str) -> None:
    cfg, r, det = setup(family)
    img = r.render(*KNOWN_POSE)  # no sensor noise: one pose; the noisy median is the next test
    found = det.detect(img)
    assert found is not None and found.family == family
    if family == "qr":
        assert found.payload == cfg.vision.fiducial.qr_text and found.marker_id is None
    else:
        assert found.marker_id == cfg.vision.fiducial.marker_id and found.payload is None
    pose = det.estimate_pose(found)
    assert pose is not None
    R_true, t_true = truth(r, *KNOWN_POSE)
    assert np.linalg.norm(pose.t_C_M_m - t_true) < 0.01
    assert rotation_error_deg(pose.R_C_M, R_true) < 1.0
    assert pose.reprojection_px <= cfg.vision.detector.max_reprojection_px


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("yaw_deg", [0.0, 100.0, -150.0])
def test_corners_come_in_the_order_of_marker_corners_M(family: str, yaw_deg: float) -> None:
    cfg, r, det = setup(family)
    R_D_C, p_D_C = camera_pose(0.03, 0.02, 1.0, 0.0, math.radians(5.0), math.radians(yaw_deg))
    found = det.detect(r.render(R_D_C, p_D_C))
    assert found is not None
    R_C_M, t = truth(r, R_D_C, p_D_C)
    expected = r.camera.project(marker_corners_M(cfg.vision.fiducial.size_m) @ R_C_M.T + t)
    # a corner list rotated by one place is a marker side (~90 px) away, a mirrored one too
    assert np.max(np.linalg.norm(found.corners_px - expected, axis=1)) < 1.0


@pytest.mark.parametrize("pose", [(0.0, 0.0, 1.0, 0.0, 0.0, 0.0), (0.03, -0.02, 0.8, 0.05, 0.0, 0.02)])
def test_qr_aligned_with_the_image_axes_is_read(pose: tuple[float, ...]) -> None:
    # the child flying with the carrier's heading: cv2.QRCodeDetector alone reads neither of these
    # frames (OpenCV 4.14), the cv2.QRCodeDetectorAruco fallback does
    cfg, r, det = setup("qr")
    R_D_C, p_D_C = camera_pose(*pose)
    found = det.detect(r.render(R_D_C, p_D_C))
    assert found is not None and found.payload == cfg.vision.fiducial.qr_text
    R_C_M, t = truth(r, R_D_C, p_D_C)
    expected = r.camera.project(marker_corners_M(cfg.vision.fiducial.size_m) @ R_C_M.T + t)
    assert np.max(np.linalg.norm(found.corners_px - expected, axis=1)) < 1.0


@pytest.mark.parametrize("family", FAMILIES)
def test_median_pose_error_over_50_poses_at_1m_is_under_1cm_and_1deg(family: str) -> None:
    _, r, det = setup(family)
    rng = np.random.default_rng(11)
    pos_err, rot_err = [], []
    for _ in range(50):
        xy = rng.uniform(-0.1, 0.1, 2)
        tilt = np.radians(rng.uniform(-10.0, 10.0, 2))
        R_D_C, p_D_C = camera_pose(xy[0], xy[1], 1.0, tilt[0], tilt[1], rng.uniform(-math.pi, math.pi))
        found = det.detect(r.render(R_D_C, p_D_C, rng=rng))
        pose = None if found is None else det.estimate_pose(found)
        if pose is None:
            continue
        R_true, t_true = truth(r, R_D_C, p_D_C)
        pos_err.append(np.linalg.norm(pose.t_C_M_m - t_true))
        rot_err.append(rotation_error_deg(pose.R_C_M, R_true))
    assert len(pos_err) >= 40
    assert np.median(pos_err) < 0.01 and np.median(rot_err) < 1.0


@pytest.mark.parametrize("height_m", [0.9, 1.6, 2.8])
def test_apriltag_roi_read_at_full_resolution_gives_the_two_pass_corners(height_m: float) -> None:
    from skydock.autonomy.vision.camera import CameraModel

    _cfg, r, det = setup("apriltag")
    R, p = camera_pose(0.05, -0.03, height_m, 0.04, 0.02, 0.4)
    image = r.render(R, p, rng=np.random.default_rng(2))
    px = r.camera.project((R.T @ (r._corners_D - p).T).T)
    lo, hi = px.min(axis=0), px.max(axis=0)
    pad = 0.3 * (hi - lo) + 8.0
    x0, y0 = (max(0, math.floor(v)) for v in lo - pad)
    x1, y1 = min(320, math.ceil(hi[0] + pad[0]) + 1), min(240, math.ceil(hi[1] + pad[1]) + 1)
    K = r.camera.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    crop_det = FiducialDetector(det.vision, CameraModel(x1 - x0, y1 - y0, K, r.camera.dist))
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    two_pass, direct = crop_det.detect(crop), crop_det.detect(crop, roi=True)
    assert two_pass is not None and direct is not None
    assert np.allclose(direct.corners_px, two_pass.corners_px, atol=1e-9)
    # a crop without the tag: nothing, by either path (the direct one falls back to the decimated search)
    blank = np.ascontiguousarray(image[:40, :40]) if x0 > 40 or y0 > 40 else np.full((40, 40), 128, np.uint8)
    small = FiducialDetector(det.vision, CameraModel(40, 40, r.camera.K, r.camera.dist))
    assert small.detect(blank, roi=True) is None


@pytest.mark.parametrize("family", FAMILIES)
def test_marker_out_of_view_is_not_detected(family: str) -> None:
    _, r, det = setup(family)
    pose = camera_pose(1.2, 0.3, 1.0)
    assert not r.marker_in_frame(*pose)
    assert det.detect(r.render(*pose)) is None


@pytest.mark.parametrize("family", FAMILIES)
def test_half_covered_marker_is_not_detected(family: str) -> None:
    cfg, r, det = setup(family)
    R_D_C, p_D_C = KNOWN_POSE
    img = r.render(R_D_C, p_D_C)
    assert det.detect(img) is not None
    R_C_M, t = truth(r, R_D_C, p_D_C)
    h = 0.5 * cfg.vision.fiducial.size_m * 1.3  # the top half, quiet zone included
    top_half_M = np.array([[-h, h, 0.0], [h, h, 0.0], [h, 0.0, 0.0], [-h, 0.0, 0.0]])
    poly = r.camera.project(top_half_M @ R_C_M.T + t)
    covered = img.copy()
    cv2.fillPoly(covered, [np.round(poly).astype(np.int32)], int(np.median(img)))
    assert det.detect(covered) is None


@pytest.mark.parametrize(
    ("shown", "looked_for", "reason"),
    [
        ((("vision.fiducial.family", "apriltag"),), (("vision.fiducial.family", "aruco"),), "ArUco"),
        ((("vision.fiducial.family", "apriltag"),), (("vision.fiducial.family", "qr"),), "QR"),
        ((("vision.fiducial.family", "aruco"),), (("vision.fiducial.family", "apriltag"),), "AprilTag"),
        ((("vision.fiducial.family", "aruco"),), (("vision.fiducial.family", "qr"),), "QR"),
        ((("vision.fiducial.family", "qr"),), (("vision.fiducial.family", "aruco"),), "ArUco"),
        ((("vision.fiducial.family", "qr"),), (("vision.fiducial.family", "apriltag"),), "AprilTag"),
        (
            (("vision.fiducial.family", "aruco"), ("vision.fiducial.marker_id", 3)),
            (("vision.fiducial.family", "aruco"),),
            "no ArUco marker with id 0 (saw [3])",
        ),
        (
            (("vision.fiducial.family", "apriltag"), ("vision.fiducial.marker_id", 5)),
            (("vision.fiducial.family", "apriltag"),),
            "no AprilTag with id 0 (saw [5])",
        ),
        (
            (("vision.fiducial.family", "qr"), ("vision.fiducial.qr_text", "another-deck")),
            (("vision.fiducial.family", "qr"), ("vision.detector.qr_require_payload", False)),
            "QR payload 'another-deck' is not 'skydock-deck-0'",
        ),
    ],
)
def test_another_family_id_or_payload_is_not_detected(
    shown: tuple[tuple[str, object], ...], looked_for: tuple[tuple[str, object], ...], reason: str
) -> None:
    _, r, _ = _setup(shown)
    _, _, det = _setup(looked_for)
    found, why = det.detect_with_reason(r.render(*KNOWN_POSE))
    assert found is None and reason in why


def test_undecoded_qr_counts_only_when_the_payload_is_not_required() -> None:
    _, r, strict = setup("qr")
    _, _, lenient = setup("qr", ("vision.detector.qr_require_payload", False))
    # 2 m up, blurred, the 0.4 m code (~46 px, 2.2 px per module) is located by its finder patterns, not read
    pose = camera_pose(0.05, 0.0, 2.0, 0.0, math.radians(4.0), math.radians(30.0))
    img = cv2.GaussianBlur(r.render(*pose), (0, 0), 0.8)
    found, why = strict.detect_with_reason(img)
    assert found is None and why == "QR code located but not decoded"
    loose = lenient.detect(img)
    assert loose is not None and loose.payload is None
    R_C_M, t = truth(r, *pose)
    expected = r.camera.project(marker_corners_M(0.4) @ R_C_M.T + t)
    # in order (one place off would be a side, ~46 px, away), from the finder patterns to within 1.5 modules
    module_px = np.linalg.norm(expected[1] - expected[0]) / 21.0
    assert np.max(np.linalg.norm(loose.corners_px - expected, axis=1)) < 1.5 * module_px
    pose_est = lenient.estimate_pose(loose)
    # the position holds; at ~50 px the tilt is ambiguous (IPPE's two solutions lie within the pixel noise)
    assert pose_est is not None and np.linalg.norm(pose_est.t_C_M_m - t) < 0.05


def _frames(height: int, width: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    return {
        "blank": np.zeros((height, width), np.uint8),
        "saturated": np.full((height, width), 255, np.uint8),
        "noise-only": rng.integers(0, 256, (height, width), dtype=np.uint8),
        "wrong-sized": np.full((2 * height, 2 * width), 128, np.uint8),
        "float": np.zeros((height, width), np.float32),
        "4-d": np.zeros((1, height, width, 3), np.uint8),
        "not an array": [[0, 1], [2, 3]],  # type: ignore[dict-item]
    }


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("kind", list(_frames(2, 2)))
def test_unusable_frames_give_no_detection_and_an_invalid_measurement_with_a_reason(family: str, kind: str) -> None:
    _, r, det = setup(family)
    frame = _frames(r.camera.height, r.camera.width)[kind]
    assert det.detect(frame) is None
    m = det.measure(frame, 1.5, np.eye(3), r.mount)
    assert not m.valid and m.reason and m.pose is None and np.all(np.isnan(m.e_rel_W_m))
    assert m.t_capture_s == 1.5 and m.processing_s >= 0.0
    if kind == "wrong-sized":
        assert m.reason == "image size 640x480 differs from the camera model's 320x240"


@pytest.mark.parametrize("family", FAMILIES)
def test_bgr_frame_gives_the_gray_frame_detection(family: str) -> None:
    _, r, det = setup(family)
    gray = r.render(*KNOWN_POSE)
    a = det.detect(gray)
    b = det.detect(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))
    assert a is not None and b is not None
    np.testing.assert_allclose(b.corners_px, a.corners_px, atol=1e-6)


def test_a_pose_with_a_large_reprojection_error_is_rejected() -> None:
    _, r, det = setup("aruco")
    found = det.detect(r.render(*KNOWN_POSE))
    assert found is not None
    bent = found.corners_px.copy()
    bent[2] += (8.0, -6.0)  # not the image of a square any more
    pose, why = det.estimate_pose_with_reason(Detection("aruco", 0, None, bent))
    assert pose is None and why.startswith("pose rejected (reprojection")


@pytest.mark.parametrize("family", FAMILIES)
def test_measure_gives_the_gear_to_deck_vector_of_a_tilted_child(family: str) -> None:
    over = (
        ("vision.fiducial.offset_x_m", 0.08),
        ("vision.fiducial.offset_y_m", -0.05),
        ("vision.fiducial.yaw_deg", 30.0),
    )
    _, r, det = setup(family, *over)
    mount = CameraMount(r.mount.R_B_C, r.mount.p_B_m, gear_below_com_m=0.12)
    # the carrier rolled 4 deg and yawed 20 deg in the world; the child above the deck, tilted
    R_W_D = rot_z(math.radians(20.0)) @ rot_x(math.radians(4.0))
    R_D_B, _ = camera_pose(0.0, 0.0, 0.0, math.radians(8.0), math.radians(-6.0), math.radians(40.0))
    R_D_B = R_D_B @ r.mount.R_B_C.T
    p_D_com = np.array([0.05, -0.02, 1.05])
    R_D_C = R_D_B @ mount.R_B_C
    p_D_C = p_D_com + R_D_B @ mount.p_B_m
    # truth, deck centre at the world origin: e = p_deck - (p_com - (0, 0, gear))
    e_true_W = -(R_W_D @ p_D_com) + np.array([0.0, 0.0, mount.gear_below_com_m])
    m = det.measure(r.render(R_D_C, p_D_C, rng=np.random.default_rng(1)), 2.0, R_W_D @ R_D_B, mount, R_W_D)
    assert m.valid and m.reason == "" and m.detection is not None and m.pose is not None
    assert np.linalg.norm(m.e_rel_W_m - e_true_W) < 0.01
    assert m.t_capture_s == 2.0 and 0.0 < m.processing_s < 1.0
    # without R_W_D the deck is taken level and unrotated: the marker offset is then wrong by its rotation
    level = det.measure(r.render(R_D_C, p_D_C), 2.0, R_D_B, mount)
    assert level.valid
    np.testing.assert_allclose(level.e_rel_W_m, -p_D_com + (0.0, 0.0, 0.12), atol=0.01)


def test_rpy_deg_inverts_zyx_euler_angles() -> None:
    R_D_B, _ = camera_pose(0.0, 0.0, 0.0, math.radians(12.0), math.radians(-7.0), math.radians(135.0))
    np.testing.assert_allclose(rpy_deg(R_D_B @ np.diag([1.0, -1.0, -1.0])), [12.0, -7.0, 135.0], atol=1e-9)


_PROBE = r"""
import json, sys
import skydock.autonomy.vision.detector
print(json.dumps(sorted(sys.modules)))
"""


def test_importing_the_detector_loads_no_simulator_renderer_mujoco_or_torch() -> None:
    proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    forbidden = ("skydock.sim", "skydock.mission", "skydock.vision", "mujoco", "torch")
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in forbidden)]
    assert not bad, f"the detector loaded {bad}"
    assert "cv2" in loaded and "skydock.vision_config" in loaded
