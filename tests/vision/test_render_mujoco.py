"""MuJoCo child-camera frames: the deck texture's placement and orientation, the camera pose, the photometry."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

import cv2
import mujoco
import numpy as np
import pytest

from skydock.autonomy.vision.camera import R_B_C, CameraModel
from skydock.autonomy.vision.fiducial import marker_image, marker_pose_deck
from skydock.config import SkydockConfig
from skydock.errors import SkydockError
from skydock.sim.rigid.model import MARKER_ASSET, build_mjcf, compile_mjcf, mjcf_assets
from skydock.sim.rigid.vehicles import carrier_params, child_params
from skydock.vision.render_mujoco import WHITE_DN, MujocoCameraRenderer


def _cfg(family: str = "apriltag", **fiducial: Any) -> SkydockConfig:
    cfg = SkydockConfig()
    fid = dataclasses.replace(cfg.vision.fiducial, family=family, **fiducial)
    return dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, fiducial=fid))


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(pitch: float) -> np.ndarray:
    c, s = np.cos(pitch), np.sin(pitch)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(roll: float) -> np.ndarray:
    c, s = np.cos(roll), np.sin(roll)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _camera(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R_D_C of a child with ZYX Euler angles relative to the deck."""
    return _rz(yaw) @ _ry(pitch) @ _rx(roll) @ R_B_C


def _renderer(cfg: SkydockConfig) -> MujocoCameraRenderer:
    try:
        return MujocoCameraRenderer(cfg)
    except SkydockError as exc:  # a machine without any offscreen OpenGL
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def apriltag_renderer() -> Iterator[MujocoCameraRenderer]:
    r = _renderer(_cfg("apriltag", yaw_deg=30.0, offset_x_m=0.05, offset_y_m=-0.03))
    yield r
    r.close()


def _expected_marker(
    cfg: SkydockConfig, cam: CameraModel, R_D_C: np.ndarray, p_D_C: np.ndarray, mirror: bool = False
) -> np.ndarray:
    """The marker texture warped into the image by the pinhole homography (independent of MuJoCo), NaN outside.

    ``mirror``: the texture flipped left-right first (what a wrongly mapped texture would show).
    """
    tex = marker_image(cfg.vision.fiducial)
    image = tex.image[:, ::-1].copy() if mirror else tex.image
    S, L = image.shape[0], tex.side_m
    R_D_M, p_D_M = marker_pose_deck(cfg.vision.fiducial)
    # texture pixel edges (-0.5 .. S - 0.5, OpenCV) -> marker frame (x right, y towards the printed top)
    edges_px = np.array([[-0.5, -0.5], [S - 0.5, -0.5], [S - 0.5, S - 0.5], [-0.5, S - 0.5]])
    corners_M = np.column_stack(
        [(edges_px[:, 0] + 0.5) / S * L - 0.5 * L, 0.5 * L - (edges_px[:, 1] + 0.5) / S * L, np.zeros(4)]
    )
    corners_C = (corners_M @ R_D_M.T + p_D_M - p_D_C) @ R_D_C
    uv = cam.project(corners_C)
    H = cv2.getPerspectiveTransform(edges_px.astype(np.float32), uv.astype(np.float32))
    size = (cam.width, cam.height)
    warped = cv2.warpPerspective(image.astype(np.float32), H, size, flags=cv2.INTER_AREA)
    inside = cv2.warpPerspective(np.ones_like(image, dtype=np.float32), H, size, flags=cv2.INTER_NEAREST)
    # keep pixels well inside the texture (MuJoCo's edges are antialiased against the deck)
    inside = cv2.erode(inside, np.ones((5, 5), np.uint8))
    return np.where(inside > 0.5, warped * (WHITE_DN / 255.0), np.nan)


def test_model_places_the_camera_and_the_marker_from_the_vision_config() -> None:
    cfg = _cfg("qr", yaw_deg=-40.0, offset_x_m=0.04)
    carrier, child = carrier_params(cfg.rigid), child_params(cfg.rigid)
    m = compile_mjcf(build_mjcf(2, carrier, child, cfg.rigid_world, visuals=True, vision=cfg.vision), cfg.vision)
    cam = CameraModel.from_config(cfg.vision.camera)
    for i in range(2):
        c = m.camera(f"child_cam{i}")
        np.testing.assert_allclose(c.pos, [0.0, 0.0, cfg.vision.camera.position_z_B_m])
        np.testing.assert_allclose(c.quat, [1.0, 0.0, 0.0, 0.0])
        assert c.fovy[0] == pytest.approx(cfg.vision.camera.fovy_deg, abs=1e-4)
        # MuJoCo's own focal length in pixels: f = resolution * focal / sensorsize
        cid = c.id
        focal_px = m.cam_intrinsic[cid, :2] / m.cam_sensorsize[cid] * m.cam_resolution[cid]
        np.testing.assert_allclose(focal_px, [cam.K[0, 0], cam.K[1, 1]], rtol=1e-6)
        np.testing.assert_array_equal(m.cam_resolution[cid], [cam.width, cam.height])
        g = m.geom(f"marker{i}")
        tex = marker_image(cfg.vision.fiducial)
        np.testing.assert_allclose(g.size[:2], [0.5 * tex.side_m, 0.5 * tex.side_m])
        top = g.pos[2] + g.size[2]
        assert top == pytest.approx(carrier.deck_height_m, abs=1e-12)  # the texture lies in the deck's top surface
        plate = m.geom(f"deck_plate{i}")
        assert plate.pos[2] + plate.size[1] <= g.pos[2] - g.size[2] + 1e-12  # plate top below the marker box
        assert plate.rgba[0] == pytest.approx(cfg.vision.render.deck_gray)
        np.testing.assert_allclose(g.pos[:2], [0.04, 0.0])
        yaw = np.degrees(2.0 * np.arctan2(g.quat[3], g.quat[0]))
        assert yaw == pytest.approx(-40.0 - 90.0)  # marker x = -deck y at yaw 0 (printed top edge along deck +x)
    tid = m.texture("marker_tex").id
    assert (m.tex_width[tid], m.tex_height[tid]) == tex.image.shape[::-1]


def test_mjcf_without_a_vision_config_compiles_on_its_own() -> None:
    cfg = SkydockConfig()
    xml = build_mjcf(1, carrier_params(cfg.rigid), child_params(cfg.rigid), cfg.rigid_world, visuals=True)
    assert MARKER_ASSET not in xml
    assert mujoco.MjModel.from_xml_string(xml).ngeom > 10
    with_vision = build_mjcf(
        1, carrier_params(cfg.rigid), child_params(cfg.rigid), cfg.rigid_world, visuals=True, vision=cfg.vision
    )
    assert MARKER_ASSET in with_vision
    png = cv2.imdecode(np.frombuffer(mjcf_assets(cfg.vision)[MARKER_ASSET], np.uint8), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(png, marker_image(cfg.vision.fiducial).image)


@pytest.mark.parametrize(
    "pose",
    [
        (0.0, 0.0, 0.9, 0.0, 0.0, 0.0),
        (0.12, -0.08, 1.3, np.radians(9.0), np.radians(-12.0), np.radians(50.0)),
    ],
)
def test_rendered_marker_matches_the_pinhole_warp_of_its_texture(
    apriltag_renderer: MujocoCameraRenderer, pose: tuple[float, ...]
) -> None:
    """Placement, orientation (not mirrored, top edge along the marker's +y) and the camera model in one check."""
    r = apriltag_renderer
    x, y, z, roll, pitch, yaw = pose
    R_D_C, p_D_C = _camera(roll, pitch, yaw), np.array([x, y, z])
    img = r.render(R_D_C, p_D_C)
    assert img.shape == (r.camera.height, r.camera.width) and img.dtype == np.uint8
    expected = _expected_marker(r.cfg, r.camera, R_D_C, p_D_C)
    mask = np.isfinite(expected)
    assert mask.sum() > 2000
    diff = np.abs(img[mask] - expected[mask])
    assert np.median(diff) < 3.0  # flat cells agree to the DN
    assert np.mean(diff > 60.0) < 0.03  # a misplaced or turned texture would differ by ~230 DN in many cells
    # the texture mirrored left-right (as a wrong texture mapping would show it) does not match
    mirrored = _expected_marker(r.cfg, r.camera, R_D_C, p_D_C, mirror=True)
    assert np.mean(np.abs(img[mask] - mirrored[mask]) > 60.0) > 0.15


def test_photometry_matches_the_configured_reflectances(apriltag_renderer: MujocoCameraRenderer) -> None:
    r = apriltag_renderer
    R_D_C, p_D_C = _camera(0.0, 0.0, 0.0), np.array([0.0, 0.0, 1.0])
    img = r.render(R_D_C, p_D_C).astype(float)
    rc = r.cfg.vision.render
    f = r.camera.K[0, 0]
    cx, cy = r.camera.K[0, 2], r.camera.K[1, 2]

    def pixel(x_D: float, y_D: float) -> float:  # camera frame: x = deck x, y = -deck y, z = 1 m
        return float(img[round(cy - f * y_D), round(cx + f * x_D)])

    deck_r = 0.5 * carrier_params(r.cfg.rigid).deck_diameter_m
    half_side = 0.5 * marker_image(r.cfg.vision.fiducial).side_m
    R_D_M, p_D_M = marker_pose_deck(r.cfg.vision.fiducial)
    # bare deck beyond the middle of each marker edge, halfway to the deck's rim
    for u in (R_D_M[:, 0], -R_D_M[:, 0], R_D_M[:, 1], -R_D_M[:, 1]):
        s = 0.5 * (half_side + deck_r - float(np.hypot(*p_D_M[:2])))
        q = p_D_M + s * u
        assert s > half_side + 0.02 and np.hypot(*q[:2]) < deck_r - 0.02
        assert pixel(q[0], q[1]) == pytest.approx(rc.deck_gray * WHITE_DN, abs=1.5)
    corner_x, corner_y = 0.45 * r.camera.width / f, 0.45 * r.camera.height / f
    assert np.hypot(corner_x, corner_y) > deck_r + 0.05
    assert pixel(corner_x, corner_y) == pytest.approx(rc.background_gray * WHITE_DN, abs=1.5)
    # the quiet zone is white and the tag's border black, without highlights
    assert img.max() == pytest.approx(WHITE_DN, abs=1.0)
    assert img.min() <= 2.0


def test_the_child_body_shadows_the_deck_by_the_configured_illumination() -> None:
    cfg = _cfg("apriltag")
    cfg = dataclasses.replace(
        cfg,
        vision=dataclasses.replace(cfg.vision, render=dataclasses.replace(cfg.vision.render, shadow_illumination=0.5)),
    )
    r = _renderer(cfg)
    try:
        half_side = 0.5 * marker_image(cfg.vision.fiducial).side_m
        y_c, h = half_side + 0.08, 0.5  # the camera 0.5 m over bare deck beside the marker, level
        img = r.render(_camera(0.0, 0.0, 0.0), np.array([0.0, y_c, h])).astype(float)
    finally:
        r.close()
    f, cx, cy = r.camera.K[0, 0], r.camera.K[0, 2], r.camera.K[1, 2]
    body = child_params(cfg.rigid)
    half_x = 0.5 * float(body.body_size_m[0])
    lit = cfg.vision.render.deck_gray * WHITE_DN
    assert img[round(cy), round(cx)] == pytest.approx(0.5 * lit, abs=1.5)  # under the body box: in its shadow
    # beside the box (straight-down light: the shadow is the box's footprint), still bare deck
    beside = half_x + 0.04
    assert img[round(cy), round(cx + f * beside / h)] == pytest.approx(lit, abs=1.5)


def test_no_gl_context_is_one_line_skydock_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_context(*_: object, **__: object) -> None:
        raise RuntimeError("Failed to initialize OpenGL\nsecond line")

    monkeypatch.setattr(mujoco, "Renderer", no_context)
    with pytest.raises(SkydockError) as err:
        MujocoCameraRenderer(SkydockConfig())
    assert "\n" not in str(err.value) and "Failed to initialize OpenGL" in str(err.value)
