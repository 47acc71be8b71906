"""Fast renderer: geometry against cv2.projectPoints, photometry, noise, blur, occluders, every family."""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import pytest

from skydock.autonomy.vision.camera import CameraModel
from skydock.autonomy.vision.fiducial import marker_corners_M, marker_image, marker_pose_deck
from skydock.config import SkydockConfig, with_overrides
from skydock.vision.render import LEG_GRAY, NOMINAL_WHITE_DN, FastRenderer, camera_pose
from skydock.vision_config import FAMILIES

WHITE = NOMINAL_WHITE_DN  # reflectance 1 at illumination 1


@functools.cache
def _cfg(**overrides: object) -> SkydockConfig:
    return with_overrides(SkydockConfig(), {f"vision.{k.replace('__', '.')}": v for k, v in overrides.items()})


@functools.cache
def _renderer(**overrides: object) -> FastRenderer:
    return FastRenderer(_cfg(**overrides))


def _project(cam: CameraModel, R_D_C: np.ndarray, p_D_C: np.ndarray, points_D: np.ndarray) -> np.ndarray:
    """Pixel coordinates of deck-frame points, by cv2.projectPoints with the camera's extrinsics."""
    R_C_D = R_D_C.T
    rvec, _ = cv2.Rodrigues(R_C_D)
    px, _ = cv2.projectPoints(points_D.reshape(-1, 1, 3), rvec, -R_C_D @ p_D_C, cam.K, cam.dist)
    return px.reshape(-1, 2)


def _marker_corners_D(cfg: SkydockConfig) -> np.ndarray:
    R_D_M, p_D_M = marker_pose_deck(cfg.vision.fiducial)
    return (R_D_M @ marker_corners_M(cfg.vision.fiducial.size_m).T).T + p_D_M


def _sample(image: np.ndarray, xy: np.ndarray) -> float:
    """Bilinear value of ``image`` at pixel coordinates ``xy`` (OpenCV convention: integers at centres)."""
    return float(cv2.getRectSubPix(image.astype(np.float32), (1, 1), (float(xy[0]), float(xy[1])))[0, 0])


def _crossing(profile: np.ndarray, level: float) -> float:
    """First sub-pixel index where ``profile`` crosses ``level`` (linear interpolation)."""
    above = profile > level
    k = int(np.flatnonzero(above[1:] != above[:-1])[0])
    a, b = float(profile[k]), float(profile[k + 1])
    return k + (level - a) / (b - a)


def test_camera_pose_is_the_body_attitude_times_the_mount() -> None:
    R, p = camera_pose(0.1, -0.2, 1.5)
    assert np.allclose(R, np.diag([1.0, -1.0, -1.0])) and np.allclose(p, [0.1, -0.2, 1.5])
    R, _ = camera_pose(0.0, 0.0, 1.0, yaw_rad=math.pi / 2)
    # yawed 90 deg: image x (body x) points along deck +y, the optical axis still down
    assert np.allclose(R[:, 0], [0.0, 1.0, 0.0]) and np.allclose(R[:, 2], [0.0, 0.0, -1.0])
    R, _ = camera_pose(0.0, 0.0, 1.0, roll_rad=0.3)
    # rolled right-wing-down by 0.3 rad: the optical axis (body -z) tips towards deck +y
    assert np.allclose(R[:, 2], [0.0, math.sin(0.3), -math.cos(0.3)])


@pytest.mark.parametrize("dist", [None, (-0.25, 0.05, 0.0, 0.0, 0.0)])
def test_projected_marker_corners_bound_the_black_square(dist: tuple[float, ...] | None) -> None:
    cfg = _cfg(fiducial__family="apriltag")  # a black border all round the square
    base = CameraModel.from_config(cfg.vision.camera)
    cam = base if dist is None else CameraModel(base.width, base.height, base.K, np.array(dist))
    renderer = _renderer(fiducial__family="apriltag") if dist is None else FastRenderer(cfg, camera=cam)
    R, p = camera_pose(0.02, -0.03, 1.0)
    image = renderer.render(R, p)
    corners_D = _marker_corners_D(cfg)
    centre = _project(cam, R, p, corners_D.mean(axis=0, keepdims=True))[0]
    for k in range(4):
        a, b = corners_D[k], corners_D[(k + 1) % 4]
        for f in (0.25, 0.5, 0.75):
            on_edge = _project(cam, R, p, (a + f * (b - a))[None, :])[0]  # a straight edge bends with distortion
            inward = (centre - on_edge) / np.linalg.norm(centre - on_edge)
            assert _sample(image, on_edge + 1.5 * inward) < 0.1 * WHITE  # black border module
            assert _sample(image, on_edge - 1.5 * inward) > 0.95 * WHITE  # white quiet zone
    # the square's edge on the image's left (bent by any distortion) at its middle row, to a fraction of a pixel
    row = round(float(centre[1]))
    edges = [(corners_D[k], corners_D[(k + 1) % 4]) for k in range(4)]
    a, b = min(edges, key=lambda e: _project(cam, R, p, 0.5 * (e[0] + e[1])[None, :])[0, 0])  # leftmost in the image
    edge = _project(cam, R, p, a + np.linspace(0.0, 1.0, 201)[:, None] * (b - a))
    order = np.argsort(edge[:, 1])
    x_left = float(np.interp(row, edge[order, 1], edge[order, 0]))
    x0 = int(x_left) - 6
    found = x0 + _crossing(image[row, x0 : x0 + 12].astype(float), 0.5 * WHITE)
    assert found == pytest.approx(x_left, abs=0.3)


def test_deck_edge_lies_where_the_disc_projects_and_off_deck_is_background() -> None:
    cfg = _cfg()
    renderer = _renderer()
    R, p = camera_pose(0.0, 0.0, 1.0)
    image = renderer.render(R, p).astype(float)
    deck_dn, ground_dn = cfg.vision.render.deck_gray * WHITE, cfg.vision.render.background_gray * WHITE
    r_m = 0.5 * cfg.vehicles.deck_diameter_m
    edge = _project(renderer.camera, R, p, np.array([[r_m, 0.0, 0.0], [0.0, r_m, 0.0]]))
    # along the image row through the centre: deck inside, background outside, the edge at 50 %
    cx, cy = renderer.camera.K[0, 2], renderer.camera.K[1, 2]
    assert edge[0] == pytest.approx([cx + renderer.camera.K[0, 0] * r_m, cy], abs=1e-9)
    x_edge = float(edge[0, 0])
    assert abs(image[int(cy), int(x_edge) - 4] - deck_dn) <= 1.0
    assert abs(image[int(cy), int(x_edge) + 5] - ground_dn) <= 1.0
    x0 = int(x_edge) - 4
    found = x0 + _crossing(image[int(cy), x0 : x0 + 10], 0.5 * (deck_dn + ground_dn))
    assert found == pytest.approx(x_edge, abs=0.3)
    # deck +y is image up (image y = -body y): the disc's +y edge, up the centre column
    y_edge = float(edge[1, 1])
    assert y_edge < cy
    assert (
        abs(image[int(y_edge) - 4, int(cx)] - ground_dn) <= 1.0
        and abs(image[int(y_edge) + 5, int(cx)] - deck_dn) <= 1.0
    )
    # far from the deck every pixel is the ground
    off = renderer.render(*camera_pose(3.0, 0.0, 1.0)).astype(float)
    assert np.all(np.abs(off - ground_dn) <= 1.0) and off.std() == 0.0


def test_translation_moves_the_marker_by_f_dx_over_z() -> None:
    renderer = _renderer(fiducial__family="apriltag")
    fx, z, dx = renderer.camera.K[0, 0], 1.2, 0.07
    crossings = []
    for x in (0.0, dx):
        image = renderer.render(*camera_pose(x, 0.0, z)).astype(float)
        row = image[int(renderer.camera.K[1, 2])]
        x0 = int(renderer.camera.K[0, 2] - fx * (0.5 * 0.4 + x) / z) - 6  # in the quiet zone, left of the black
        crossings.append(x0 + _crossing(row[x0:], 0.5 * WHITE))  # quiet zone -> black border, left edge
    # the camera moves +x (image x is body x = deck x): the marker moves left in the image
    assert crossings[1] - crossings[0] == pytest.approx(-fx * dx / z, abs=0.2)


def test_noiseless_frames_are_deterministic() -> None:
    R, p = camera_pose(0.05, 0.1, 0.8, 0.1, -0.05, 0.3)
    first = _renderer().render(R, p)
    assert first.dtype == np.uint8 and first.shape == (240, 320)
    assert np.array_equal(first, _renderer().render(R, p))
    assert np.array_equal(first, FastRenderer(_cfg()).render(R, p))


@pytest.mark.parametrize("blur", [False, True])
def test_a_window_is_the_crop_of_the_whole_frame(blur: bool) -> None:
    # with legs in view (a wide lens) and motion blur: every part of the frame but the noise, windowed
    renderer = _renderer(camera__fovy_deg=150.0)
    R, p = camera_pose(0.05, 0.1, 0.6, 0.1, -0.05, 0.3)
    end = {"R_D_C_end": R, "p_D_C_end_m": p + np.array([0.01, 0.0, -0.004])} if blur else {}
    whole = renderer.render(R, p, **end)
    for window in ((0, 0, 320, 240), (40, 30, 200, 170), (300, 200, 320, 240)):
        x0, y0, x1, y1 = window
        assert np.array_equal(renderer.render(R, p, window=window, **end), whole[y0:y1, x0:x1])
    # the window's noise is a draw of the same distribution: its mean and spread match the crop's
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(4)
    crop = np.stack([renderer.render(R, p, rng=rng_a, **end)[30:170, 40:200] for _ in range(8)]).astype(float)
    win = np.stack([renderer.render(R, p, rng=rng_b, window=(40, 30, 200, 170), **end) for _ in range(8)])
    assert win.astype(float).mean() == pytest.approx(crop.mean(), abs=0.3)
    assert win.astype(float).std(axis=0).mean() == pytest.approx(crop.std(axis=0).mean(), rel=0.05)
    for bad in ((0, 0, 321, 240), (10, 10, 10, 20), (-1, 0, 5, 5)):
        with pytest.raises(ValueError, match="window"):
            renderer.render(R, p, window=bad)


def test_sensor_noise_std_follows_read_and_shot_noise() -> None:
    cfg = _cfg()
    renderer = _renderer()
    read, gain = cfg.vision.camera.read_noise_dn, cfg.vision.camera.shot_noise_gain
    rng = np.random.default_rng(7)
    # a frame filled by the bare deck (low over its rim, off the marker), and one filled by the ground
    for pose in (camera_pose(0.4, 0.0, 0.05), camera_pose(3.0, 0.0, 1.0)):
        clean = renderer.render(*pose).astype(float)
        signal = float(clean[0, 0])
        assert np.all(clean == signal)
        frames = np.stack([renderer.render(*pose, rng=rng) for _ in range(12)]).astype(float)
        expected = math.sqrt(read**2 + gain * signal)
        assert frames.std(axis=0).mean() * math.sqrt(12 / 11) == pytest.approx(expected, rel=0.1)
        assert frames.mean() == pytest.approx(signal, abs=0.6)  # the noiseless frame is rounded
    with_rng = renderer.render(*camera_pose(0.0, 0.0, 1.0), rng=np.random.default_rng(1))
    again = renderer.render(*camera_pose(0.0, 0.0, 1.0), rng=np.random.default_rng(1))
    assert np.array_equal(with_rng, again)


def test_motion_blur_spreads_an_edge_over_the_image_motion() -> None:
    cfg = _cfg()
    renderer = _renderer()
    fx, z, dx = renderer.camera.K[0, 0], 1.0, 0.05
    R0, p0 = camera_pose(0.0, 0.0, z)
    R1, p1 = camera_pose(dx, 0.0, z)
    motion_px = fx * dx / z  # the deck edge moves this far left over the exposure
    row = int(renderer.camera.K[1, 2])
    r_m = 0.5 * cfg.vehicles.deck_diameter_m
    x_mid = renderer.camera.K[0, 2] + fx * (r_m - 0.5 * dx) / z  # right deck edge at mid-exposure
    deck_dn, ground_dn = cfg.vision.render.deck_gray * WHITE, cfg.vision.render.background_gray * WHITE
    profile = renderer.render(R0, p0, R_D_C_end=R1, p_D_C_end_m=p1)[row].astype(float)
    step = deck_dn - ground_dn
    between = (profile < deck_dn - 0.05 * step) & (profile > ground_dn + 0.05 * step)
    between[: int(x_mid) - 20] = False
    assert between.sum() == pytest.approx(0.9 * motion_px, abs=2.0)  # the 5..95 % part of a linear ramp
    x0 = int(x_mid) - 15
    assert x0 + _crossing(profile[x0:], 0.5 * (deck_dn + ground_dn)) == pytest.approx(x_mid, abs=0.5)
    sharp = renderer.render(R0, p0)[row].astype(float)
    sharp_between = (sharp < deck_dn - 0.05 * step) & (sharp > ground_dn + 0.05 * step)
    sharp_between[: int(x_mid) - 20] = False
    assert sharp_between.sum() <= 2
    # the exposure integral: the average of many sharp frames at evenly spread instants
    n = 48
    frames = [renderer.render(*camera_pose(dx * (k + 0.5) / n, 0.0, z)).astype(float) for k in range(n)]
    blurred = renderer.render(R0, p0, R_D_C_end=R1, p_D_C_end_m=p1).astype(float)
    diff = np.abs(blurred - np.mean(frames, axis=0))
    assert diff.max() <= 4.0 and diff.mean() <= 0.2


def test_a_rotating_exposure_is_the_average_of_frames_along_it() -> None:
    renderer = _renderer()
    n = renderer.cfg.vision.render.blur_samples
    yaw0, yaw1 = 0.0, 0.25  # image corners move ~50 px, the centre not: not a translation
    R0, p0 = camera_pose(0.0, 0.0, 0.9, yaw_rad=yaw0)
    R1, p1 = camera_pose(0.0, 0.0, 0.9, yaw_rad=yaw1)
    frames = [
        renderer.render(*camera_pose(0.0, 0.0, 0.9, yaw_rad=yaw0 + (yaw1 - yaw0) * (k + 0.5) / n)) for k in range(n)
    ]
    blurred = renderer.render(R0, p0, R_D_C_end=R1, p_D_C_end_m=p1).astype(float)
    assert np.abs(blurred - np.mean(np.stack(frames).astype(float), axis=0)).max() <= 1.0


def test_one_blur_sample_is_the_sharp_frame_at_mid_exposure() -> None:
    renderer = _renderer(render__blur_samples=1)
    R0, p0 = camera_pose(0.0, 0.0, 1.0, yaw_rad=0.0)
    R1, p1 = camera_pose(0.1, 0.02, 0.9, yaw_rad=0.2)
    blurred = renderer.render(R0, p0, R_D_C_end=R1, p_D_C_end_m=p1)
    assert np.array_equal(blurred, renderer.render(*camera_pose(0.05, 0.01, 0.95, yaw_rad=0.1)))
    assert np.array_equal(renderer.render(R0, p0), _renderer().render(R0, p0))


def test_illumination_two_saturates_white_but_not_black() -> None:
    cfg = _cfg(render__illumination=2.0, fiducial__family="apriltag")
    renderer = _renderer(render__illumination=2.0, fiducial__family="apriltag")
    R, p = camera_pose(0.0, 0.0, 1.0)
    image = renderer.render(R, p)
    corners = _project(renderer.camera, R, p, _marker_corners_D(cfg))
    cx, cy = renderer.camera.K[0, 2], renderer.camera.K[1, 2]
    r_px = renderer.camera.K[0, 0] * 0.5 * cfg.vehicles.deck_diameter_m
    assert image[int(cy), int(cx + r_px) - 4] == 255  # deck: 0.85 x 2 x 230 > 255
    assert image[int(cy), int(corners[:, 0].max()) + 4] == 255  # quiet zone
    inward = corners.mean(axis=0) - corners[0]
    assert _sample(image, corners[0] + 3.0 * inward / np.linalg.norm(inward)) < 2.0  # black stays black
    ground = 2.0 * cfg.vision.render.background_gray * WHITE
    assert abs(float(image[0, 0]) - ground) <= 1.0  # not saturated: scales with the illumination


@pytest.mark.parametrize(
    "pose",
    [
        (0.0, 0.0, 1.0, 0.0, 0.0, 0.0),
        (0.2, -0.1, 1.5, 0.1, 0.0, 0.4),
        (0.0, 0.0, 0.3, 0.0, 0.0, 0.0),  # too close: the marker overfills the image
        (0.6, 0.0, 1.0, 0.0, 0.0, 0.0),  # beside it
        (0.0, 0.0, 1.0, 1.6, 0.0, 0.0),  # looking at the horizon
        (0.0, 0.0, -0.5, 0.0, 0.0, 0.0),  # below the deck
        (0.5, 0.0, 1.0, 0.0, 0.4, 0.0),  # pitched towards it
    ],
)
def test_marker_in_frame_matches_the_projected_corners(pose: tuple[float, ...]) -> None:
    cfg = _cfg()
    renderer = _renderer()
    R, p = camera_pose(*pose)
    corners_D = _marker_corners_D(cfg)
    in_front = np.all((corners_D - p) @ R[:, 2] > 0.0) and p[2] > 0.0
    px = _project(renderer.camera, R, p, corners_D)
    inside = np.all((px >= -0.5) & (px <= np.array([cfg.vision.camera.width_px, cfg.vision.camera.height_px]) - 0.5))
    assert renderer.marker_in_frame(R, p) == bool(in_front and inside)


def test_marker_in_frame_true_and_false_cases_exist() -> None:
    renderer = _renderer()
    assert renderer.marker_in_frame(*camera_pose(0.0, 0.0, 1.0))
    assert not renderer.marker_in_frame(*camera_pose(0.6, 0.0, 1.0))
    assert not renderer.marker_in_frame(*camera_pose(0.0, 0.0, 1.0, 1.6, 0.0, 0.0))


def test_rays_above_the_horizon_see_the_background() -> None:
    cfg = _cfg()
    renderer = _renderer()
    R, p = camera_pose(0.0, -1.0, 1.0, roll_rad=1.2)  # rolled 69 deg: the upper image looks above the horizon
    image = renderer.render(R, p).astype(float)
    K_inv = np.linalg.inv(renderer.camera.K)
    ground = cfg.vision.render.background_gray * WHITE
    up = [(u, v) for v in range(0, 240, 7) for u in range(0, 320, 9) if (R @ K_inv @ [u, v, 1.0])[2] >= 0.0]
    assert len(up) > 100
    assert all(abs(image[v, u] - ground) <= 1.0 for u, v in up)
    assert image.max() > ground + 50  # the deck is in the lower part


def test_legs_occlude_only_with_a_wide_field_of_view() -> None:
    cfg = _cfg()
    g = cfg.rigid_world
    default = _renderer()
    # independent check that the default lens cannot see a foot: its ray is outside the image corner's cone
    foot_C = np.array([g.foot_offset_m, -g.foot_offset_m, cfg.vision.camera.position_z_B_m + g.leg_length_m])
    half_diag = math.atan(math.hypot(160.0, 120.0) / default.camera.K[0, 0])
    assert (
        math.atan2(math.hypot(foot_C[0], foot_C[1]), foot_C[2]) - math.asin(g.foot_radius_m / np.linalg.norm(foot_C))
        > half_diag
    )
    assert not default.leg_coverage.any()
    wide = _renderer(camera__fovy_deg=150.0)
    R, p = camera_pose(0.0, 0.0, 0.5)
    image = wide.render(R, p).astype(float)
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        foot_B = np.array([sx * g.foot_offset_m, sy * g.foot_offset_m, -g.leg_length_m])
        foot_C = np.diag([1.0, -1.0, -1.0]) @ (foot_B - [0.0, 0.0, cfg.vision.camera.position_z_B_m])
        u, v = wide.camera.project(foot_C[None, :])[0]
        assert 0 <= u < 320 and 0 <= v < 240
        # the leg runs out from beside the lens to the foot: it is seen end-on, in front of its foot's centre
        assert wide.leg_coverage[round(v), round(u)] == 1.0
        assert image[round(v), round(u)] == pytest.approx(LEG_GRAY * WHITE, abs=1.0)
    bare = _renderer(camera__fovy_deg=150.0, render__legs_in_view=False).render(R, p).astype(float)
    free = wide.leg_coverage == 0.0
    assert np.array_equal(image[free], bare[free]) and not np.array_equal(image, bare)
    assert 0.005 < wide.leg_coverage.mean() < 0.2
    assert not _renderer(camera__fovy_deg=150.0, render__legs_in_view=False).leg_coverage.any()


def test_shadow_darkens_the_deck_under_the_child() -> None:
    cfg = _cfg(render__shadow_illumination=0.4)
    shaded = _renderer(render__shadow_illumination=0.4)
    R, p = camera_pose(0.35, 0.0, 0.5)  # over the deck rim, off the marker: the shadow falls on bare deck
    image = shaded.render(R, p).astype(float)
    lit = _renderer().render(R, p).astype(float)
    cx, cy = shaded.camera.K[0, 2], shaded.camera.K[1, 2]
    deck_dn = cfg.vision.render.deck_gray * WHITE
    assert lit[int(cy), int(cx)] == pytest.approx(deck_dn, abs=1.0)
    assert image[int(cy), int(cx)] == pytest.approx(0.4 * deck_dn, abs=1.0)  # straight below the child
    # the box (0.2 x 0.15 m in body x, y) seen from its centre 0.5 m above the deck: ~45 x 34 px
    assert image[int(cy) + 60, int(cx)] == pytest.approx(deck_dn, abs=1.0)  # deck beyond the shadow


def test_photometric_variant_matches_a_renderer_built_with_that_photometry() -> None:
    overrides = {"render__illumination": 1.5, "render__shadow_illumination": 0.5, "camera__read_noise_dn": 3.0}
    built = _renderer(**overrides)
    variant = _renderer().photometric_variant(illumination=1.5, shadow_illumination=0.5, read_noise_dn=3.0)
    pose = camera_pose(0.3, 0.1, 0.6, 0.1, 0.0, 0.2)
    assert np.array_equal(built.render(*pose), variant.render(*pose))
    rngs = np.random.default_rng(3), np.random.default_rng(3)
    assert np.array_equal(built.render(*pose, rng=rngs[0]), variant.render(*pose, rng=rngs[1]))
    assert not np.array_equal(_renderer().render(*pose), variant.render(*pose))


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_renders_its_modules(family: str) -> None:
    cfg = _cfg(fiducial__family=family)
    renderer = _renderer(fiducial__family=family)
    R, p = camera_pose(0.0, 0.0, 0.8, yaw_rad=0.3)
    image = renderer.render(R, p)
    mi = marker_image(cfg.vision.fiducial)
    m, size = mi.modules, cfg.vision.fiducial.size_m
    n = mi.image.shape[0]
    per = n / (m + 2 * cfg.vision.fiducial.quiet_zone_modules)
    q = cfg.vision.fiducial.quiet_zone_modules
    R_D_M, p_D_M = marker_pose_deck(cfg.vision.fiducial)
    agree = 0
    for r in range(m):
        for c in range(m):
            bit = mi.image[int((q + r + 0.5) * per), int((q + c + 0.5) * per)] > 127
            x_M, y_M = -0.5 * size + (c + 0.5) * size / m, 0.5 * size - (r + 0.5) * size / m
            u, v = _project(renderer.camera, R, p, (R_D_M @ [x_M, y_M, 0.0] + p_D_M)[None, :])[0]
            agree += bit == (_sample(image, np.array([u, v])) > 0.5 * WHITE)
    assert agree == m * m


def test_a_distant_marker_is_prefiltered_not_a_moire() -> None:
    cfg = _cfg()
    renderer = _renderer()
    mi = marker_image(cfg.vision.fiducial)
    n = mi.image.shape[0]
    R, p = camera_pose(0.01, 0.02, 6.0)  # QR modules ~0.5 px
    R_D_M, p_D_M = marker_pose_deck(cfg.vision.fiducial)
    h = 0.5 * mi.side_m
    texture_corners_D = (R_D_M @ np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]]).T).T + p_D_M
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], dtype=np.float32)
    K, s = renderer.camera.K, 8
    # reference: the texture drawn 8x finer, each pixel the mean of its 8 x 8 sub-pixels (a box-filtered pixel)
    K8 = np.array(
        [[s * K[0, 0], 0.0, s * K[0, 2] + (s - 1) / 2], [0.0, s * K[1, 1], s * K[1, 2] + (s - 1) / 2], [0, 0, 1]]
    )
    fine_px = _project(CameraModel(320 * s, 240 * s, K8, np.zeros(5)), R, p, texture_corners_D)
    fine = cv2.warpPerspective(
        mi.image.astype(np.float32), cv2.getPerspectiveTransform(src, fine_px.astype(np.float32)), (320 * s, 240 * s)
    )
    reference = cv2.resize(fine, (320, 240), interpolation=cv2.INTER_AREA) * WHITE / 255.0
    px = _project(renderer.camera, R, p, texture_corners_D)
    H = cv2.getPerspectiveTransform(src, px.astype(np.float32))
    nearest = cv2.warpPerspective(mi.image, H, (320, 240), flags=cv2.INTER_NEAREST).astype(float) * WHITE / 255.0
    inside = (
        slice(math.ceil(px[:, 1].min()) + 1, math.floor(px[:, 1].max())),
        slice(math.ceil(px[:, 0].min()) + 1, math.floor(px[:, 0].max())),
    )
    image = renderer.render(R, p).astype(float)
    err = np.abs(image[inside] - reference[inside]).mean()
    err_nearest = np.abs(nearest[inside] - reference[inside]).mean()
    assert err < 25.0 and err < 0.4 * err_nearest


def test_frames_rendered_on_threads_equal_the_serial_ones() -> None:
    from concurrent.futures import ThreadPoolExecutor

    renderer = _renderer()
    poses = [camera_pose(0.02 * k, -0.01 * k, 0.6 + 0.1 * k, 0.02 * k, 0.0, 0.1 * k) for k in range(8)]
    ends = [camera_pose(0.02 * k + 0.004, -0.01 * k, 0.6 + 0.1 * k, 0.02 * k, 0.01, 0.1 * k) for k in range(8)]

    def frame(k: int) -> np.ndarray:
        return renderer.render(*poses[k], rng=np.random.default_rng(k), R_D_C_end=ends[k][0], p_D_C_end_m=ends[k][1])

    serial = [frame(k) for k in range(8)]
    with ThreadPoolExecutor(max_workers=4) as pool:
        threaded = list(pool.map(frame, range(8)))
    assert all(np.array_equal(a, b) for a, b in zip(serial, threaded, strict=True))
