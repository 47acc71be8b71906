"""The fast renderer against MuJoCo's: the same detections and the same marker poses from both frames.

Both frames of a pose are read by the real detector. Where the marker is far from the detection
limit (its resolution in px per module, or its quiet zone at the image edge), both must give the
same outcome; where both give a pose, the poses must agree within tolerances propagated from how
well two renderers can agree on a marker corner (delta, px) for a marker of side S at range Z
seen with focal length f (px): position 1 cm + 1 % of range, which at 3 m is the depth error
Z^2 delta / (f S) of a 0.4 px disagreement on the marker's apparent side; rotation 1.5 deg +
4 Z^2 delta / (f S^2) rad with delta = 0.25 px, the tilt that moves the corners of a nearly
frontal square by delta (IPPE's two mirror solutions differ by about that much).

Measured (default config, QVGA, 63 random poses 0.4-3 m, offsets up to 0.35 x height, tilt up to
15 deg; 50 more per family near the limit): the two frames' detected corners differ by 0.03-0.36 px
(tags) and up to 1.04 px (QR, whose corners come from the finder patterns); the positions by up
to 1.9 cm at 2.9 m; the rotations by up to 6.3 deg at 1.9 m, where IPPE's two mirror solutions of
a small, nearly frontal square are within the corner noise of each other. Detection limits
(px per module of the projected symbol, where some frames of a family are read and others not):
QR 1.7-3.0 (OpenCV's decoder), AprilTag 1.3-2.0, ArUco 1.7-3.0; outside these bands the two
renderers agreed on every pose.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from skydock.autonomy.vision.camera import CameraModel
from skydock.autonomy.vision.detector import FiducialDetector
from skydock.autonomy.vision.fiducial import marker_corners_M, marker_image, marker_pose_deck
from skydock.config import SkydockConfig
from skydock.errors import SkydockError
from skydock.vision.render import FastRenderer, camera_pose
from skydock.vision.render_mujoco import MujocoCameraRenderer

Pose = tuple[float, float, float, float, float, float]  # camera x, y, z in the deck frame (m); roll, pitch, yaw (rad)

FAMILIES = ("qr", "apriltag", "aruco")
# detection-limit bands, px per module of the projected symbol (measured, see the module docstring)
LIMIT_BAND_PX = {"qr": (1.7, 3.0), "apriltag": (1.3, 2.0), "aruco": (1.7, 3.0)}
# how far the detected corners of the two frames may differ, px: both renderers place edges to ~0.1 px
# (MuJoCo's 4x multisampling, the fast path's prefiltered texture); QR corners are fitted to finder patterns
CORNER_TOL_PX = {"qr": 1.5, "apriltag": 0.5, "aruco": 0.5}
TYPICAL_CORNER_DIFF_PX = 0.25  # 90th percentile of the measured per-corner differences (tags)


def _config(family: str) -> SkydockConfig:
    cfg = SkydockConfig()
    fid = dataclasses.replace(cfg.vision.fiducial, family=family)
    return dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, fiducial=fid))


class _MarkerGeometry:
    """Where a family's marker falls in the frame (no renderer)."""

    def __init__(self, family: str) -> None:
        self.family = family
        self.cfg = _config(family)
        self.camera = CameraModel.from_config(self.cfg.vision.camera)
        self.R_D_M, self.p_D_M = marker_pose_deck(self.cfg.vision.fiducial)
        self.size_m = self.cfg.vision.fiducial.size_m
        self.modules = marker_image(self.cfg.vision.fiducial).modules
        self.quiet_modules = self.cfg.vision.fiducial.quiet_zone_modules

    def corners_px(self, pose: Pose) -> np.ndarray | None:
        """The symbol's corners in the image, px, or None when one is not in front of the camera."""
        R_D_C, p_D_C = camera_pose(*pose)
        corners_C = (marker_corners_M(self.size_m) @ self.R_D_M.T + self.p_D_M - p_D_C) @ R_D_C
        return None if np.any(corners_C[:, 2] <= 0.05) else self.camera.project(corners_C)

    def module_px(self, corners: np.ndarray) -> float:
        """The projected symbol's shortest side over its modules: how finely the frame resolves a cell."""
        return float(np.min(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1))) / self.modules

    def in_view(self, pose: Pose) -> str:
        """``"in"``: the symbol and its quiet zone (plus a module) inside the image; ``"out"``: a symbol corner
        more than a module outside it (or behind the camera), which no detector can read; ``"edge"``: between."""
        corners = self.corners_px(pose)
        if corners is None:
            return "out"
        module = self.module_px(corners)
        w, h = self.camera.width, self.camera.height
        outside = max(-corners.min(), corners[:, 0].max() - (w - 1), corners[:, 1].max() - (h - 1))
        if outside > module:
            return "out"
        return "in" if outside <= -(self.quiet_modules + 1) * module else "edge"


class _Renderers:
    """One family's marker geometry, its two renderers and the detector."""

    def __init__(self, family: str) -> None:
        self.geometry = _MarkerGeometry(family)
        cfg = self.geometry.cfg
        try:
            self.mujoco = MujocoCameraRenderer(cfg)
        except SkydockError as exc:  # no offscreen OpenGL on this machine
            pytest.skip(str(exc))
        self.fast = FastRenderer(cfg)
        self.detector = FiducialDetector(cfg.vision, self.fast.camera)


@pytest.fixture(scope="module")
def renderers() -> Iterator[Callable[[str], _Renderers]]:
    made: dict[str, _Renderers] = {}

    def of(family: str) -> _Renderers:
        if family not in made:
            made[family] = _Renderers(family)
        return made[family]

    yield of
    for r in made.values():
        r.mujoco.close()


def _poses(n: int, seed: int) -> list[Pose]:
    """``n`` camera poses: heights 0.4-3 m (evenly spread), lateral offsets up to 0.3 x height, child tilt up to
    15 deg in any direction, any yaw."""
    rng = np.random.default_rng(seed)
    out: list[Pose] = []
    for z in np.linspace(0.4, 3.0, n):
        lateral, direction = rng.uniform(0.0, 0.3 * z), rng.uniform(0.0, 2.0 * math.pi)
        tilt, tilt_dir = math.radians(rng.uniform(0.0, 15.0)), rng.uniform(0.0, 2.0 * math.pi)
        yaw = rng.uniform(-math.pi, math.pi)
        out.append(
            (
                lateral * math.cos(direction),
                lateral * math.sin(direction),
                float(z),
                tilt * math.cos(tilt_dir),
                tilt * math.sin(tilt_dir),
                yaw,
            )
        )
    return out


def _rotation_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip(0.5 * (np.trace(Ra.T @ Rb) - 1.0), -1.0, 1.0))))


def _check(pair: _Renderers, pose: Pose) -> str:
    """Compare the two renderers at ``pose``; returns what was compared."""
    g = pair.geometry
    R_D_C, p_D_C = camera_pose(*pose)
    corners = g.corners_px(pose)
    module = 0.0 if corners is None else g.module_px(corners)
    lo, hi = LIMIT_BAND_PX[g.family]
    view = g.in_view(pose)
    marginal = view == "edge" or (view == "in" and lo <= module <= hi)
    results = []
    for renderer in (pair.mujoco, pair.fast):
        found = pair.detector.detect(renderer.render(R_D_C, p_D_C))
        results.append((found, pair.detector.estimate_pose(found) if found is not None else None))
    (det_m, pose_m), (det_f, pose_f) = results
    where = f"{g.family} pose {np.round(pose, 3).tolist()} ({view}, {module:.2f} px/module)"
    if not marginal:
        assert (det_m is None) == (det_f is None), f"{where}: detected by one renderer only"
        assert (pose_m is None) == (pose_f is None), f"{where}: a pose from one renderer only"
    if det_m is None or det_f is None:
        return f"{where}: detections {det_m is not None}, {det_f is not None}"
    corner_diff = float(np.abs(det_m.corners_px - det_f.corners_px).max())
    assert corner_diff <= CORNER_TOL_PX[g.family], f"{where}: corners differ by {corner_diff:.2f} px"
    if pose_m is None or pose_f is None:
        return f"{where}: poses {pose_m is not None}, {pose_f is not None}"
    distance = float(np.linalg.norm(pose_f.t_C_M_m))
    f_px = float(g.camera.K[1, 1])
    position_tol = 0.01 + 0.01 * distance
    # the tilt of a square of side S at range Z moves its corners by ~ f S^2 theta / (4 Z^2) px
    rotation_tol = 1.5 + math.degrees(4.0 * distance**2 * TYPICAL_CORNER_DIFF_PX / (f_px * g.size_m**2))
    dp = float(np.linalg.norm(pose_m.t_C_M_m - pose_f.t_C_M_m))
    dr = _rotation_deg(pose_m.R_C_M, pose_f.R_C_M)
    assert dp <= position_tol, f"{where}: positions differ by {100 * dp:.2f} cm > {100 * position_tol:.2f} cm"
    assert dr <= rotation_tol, f"{where}: rotations differ by {dr:.2f} deg > {rotation_tol:.2f} deg"
    return f"{where}: corners {corner_diff:.2f} px, position {100 * dp:.2f} cm, rotation {dr:.2f} deg"


# one pose per family at mid height: the quick check of the default suite
QUICK_POSES = {
    "qr": (0.05, -0.04, 0.9, math.radians(5.0), math.radians(-8.0), 0.7),
    "apriltag": (-0.1, 0.12, 1.6, math.radians(-6.0), math.radians(4.0), -2.0),
    "aruco": (0.2, 0.05, 2.2, math.radians(3.0), math.radians(8.0), 2.5),
}


@pytest.mark.parametrize("family", FAMILIES)
def test_renderers_agree_at_one_pose_per_family(renderers: Callable[[str], _Renderers], family: str) -> None:
    pair = renderers(family)
    pose = QUICK_POSES[family]
    assert pair.geometry.in_view(pose) == "in"
    corners = pair.geometry.corners_px(pose)
    assert corners is not None and pair.geometry.module_px(corners) > LIMIT_BAND_PX[family][1]  # both must read it
    outcome = _check(pair, pose)
    assert "rotation" in outcome, outcome  # both frames detected and gave a pose


@pytest.mark.slow
def test_renderers_agree_over_heights_offsets_and_tilts(renderers: Callable[[str], _Renderers]) -> None:
    compared, outcomes = 0, []
    for k, family in enumerate(FAMILIES):
        poses = _poses(8, seed=k)
        assert poses[0][2] == pytest.approx(0.4) and poses[-1][2] == pytest.approx(3.0)
        outcomes += [_check(renderers(family), pose) for pose in poses]
    compared = sum("rotation" in o for o in outcomes)
    assert len(outcomes) >= 20 and compared >= 12, outcomes  # most poses are compared down to the pose
