"""Vision in the loop: the rigid world's marker measurements from rendered frames and the real detector."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.errors import SkydockError
from skydock.rng import SEED_SPACE_EVAL
from skydock.sim.worlds import make_world
from skydock.vision.in_loop import RenderedMarkerDetector
from skydock.vision.render import interpolate_rotation

PAIRS = 4
STEPS = 30


def _cfg(**extra: object) -> SkydockConfig:
    return with_overrides(
        SkydockConfig(),
        {
            "sensors.marker.model": "rendered",
            "vision.fiducial.family": "aruco",
            "rigid_world.shard_pairs": PAIRS,
            **extra,
        },
    )


def _run(cfg: SkydockConfig) -> tuple[list[np.ndarray], list[np.ndarray], RenderedMarkerDetector]:
    """Hover in place for STEPS control steps (zero action); per step the readings and the true e_xy at capture."""
    sim = make_world("rigid", PAIRS, cfg, 0, SEED_SPACE_EVAL, 0.0)
    try:
        sim.reset(seed=0, episodes=np.arange(PAIRS))
        marker = sim.loop.marker
        assert isinstance(marker, RenderedMarkerDetector)
        readings, truths = [], []
        for _ in range(STEPS):
            sim.step(np.zeros((PAIRS, 3), dtype=np.float32))
            readings.append(np.column_stack([sim.loop.estimator.s_v, sim.loop.estimator.tau_v]))
            truths.append((sim.p_M - sim.p_C)[:, :2])
        return readings, truths, marker
    finally:
        sim.close()


def test_rendered_frames_give_detections_that_reach_the_estimator() -> None:
    readings, _, marker = _run(_cfg())
    s_v = np.array([r[:, 0] for r in readings])
    assert marker.frames_captured.sum() >= PAIRS * STEPS  # 20-30 fps over 1.5 s: more than one per step
    assert marker.frames_detected.sum() > 0
    assert s_v.max() == 1.0  # fresh marker information arrived in the estimator
    fields = marker.episode_fields(np.arange(PAIRS))
    assert set(fields) == {
        "camera_frames",
        "camera_frames_in_view",
        "marker_detections",
        "marker_dropout_seen",
        "detector_ms_mean",
    }


def test_rendered_measurement_is_the_true_gear_to_deck_vector_within_centimetres() -> None:
    cfg = _cfg()
    sim = make_world("rigid", PAIRS, cfg, 0, SEED_SPACE_EVAL, 0.0)
    try:
        sim.reset(seed=0, episodes=np.arange(PAIRS))
        marker = sim.loop.marker
        assert isinstance(marker, RenderedMarkerDetector)
        errors = []
        for _ in range(STEPS):
            sim.step(np.zeros((PAIRS, 3), dtype=np.float32))
            # one frame at the end of the interval (lam = 1): the pose the world just set
            for row in range(PAIRS):
                seen, e_xy, _, _ = marker._frame(row, 1.0, 10_000)
                if seen:
                    errors.append(np.hypot(*(e_xy - (sim.p_M - sim.p_C)[row, :2])))
        assert len(errors) > 10
        assert float(np.median(errors)) < 0.03  # metres; the detector's error at 1.5-3.5 m
    finally:
        sim.close()


def test_rendered_loop_is_deterministic() -> None:
    a, _, ma = _run(_cfg())
    b, _, mb = _run(_cfg())
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(ma.frames_detected, mb.frames_detected)


def test_interpolated_rotation_is_the_geodesic_midpoint() -> None:
    c, s = np.cos(0.3), np.sin(0.3)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    half = interpolate_rotation(np.eye(3), Rz, 0.5)
    c2, s2 = np.cos(0.15), np.sin(0.15)
    np.testing.assert_allclose(half, [[c2, -s2, 0.0], [s2, c2, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)


def test_rendered_marker_needs_the_rigid_world() -> None:
    with pytest.raises(SkydockError, match="use the MuJoCo world"):
        make_world("terminal", 2, _cfg(), 0, SEED_SPACE_EVAL)


@pytest.mark.parametrize("family", ["aruco", "apriltag"])
def test_reading_the_marker_crop_gives_the_whole_frames_pose(family: str) -> None:
    """The ROI (crop + shifted principal point) is a speed path only: same detection, same pose (QR excluded)."""
    from skydock.autonomy.vision.detector import FiducialDetector
    from skydock.vision.render import FastRenderer, camera_pose

    cfg = _cfg(**{"vision.fiducial.family": family})
    renderer = FastRenderer(cfg)
    sim = make_world("rigid", PAIRS, cfg, 0, SEED_SPACE_EVAL, 0.0)
    try:
        marker = sim.loop.rendered
        full = FiducialDetector(cfg.vision, renderer.camera)
        crop = FiducialDetector(cfg.vision, renderer.camera)
        agreed = 0
        for x, y, z, roll in [
            (0.05, -0.02, 1.2, 0.05),
            (-0.1, 0.08, 1.8, -0.08),
            (0.2, 0.1, 2.4, 0.1),
            (0.0, 0.0, 0.9, 0.0),
        ]:
            R, p = camera_pose(x, y, z, roll, 0.03, 0.4)
            img = renderer.render(R, p)
            roi = marker._roi(R, p)
            if roi is None:  # the marker's crop would be most of the frame: read whole
                continue
            x0, y0, x1, y1 = roi
            crop.camera = marker._crop_camera(x0, y0, x1 - x0, y1 - y0)
            a = full.detect(img)
            b = crop.detect(np.ascontiguousarray(img[y0:y1, x0:x1]))
            assert (a is None) == (b is None)
            if a is None or b is None:
                continue
            pa, pb = full.estimate_pose(a), crop.estimate_pose(b)
            assert pa is not None and pb is not None
            np.testing.assert_allclose(pb.t_C_M_m, pa.t_C_M_m, atol=2e-3)
            agreed += 1
        assert agreed >= 3
    finally:
        sim.close()


def test_qr_frames_are_read_whole() -> None:
    from skydock.vision.render import camera_pose

    sim = make_world("rigid", PAIRS, _cfg(**{"vision.fiducial.family": "qr"}), 0, SEED_SPACE_EVAL, 0.0)
    try:
        R, p = camera_pose(0.0, 0.0, 2.0)
        assert sim.loop.rendered._roi(R, p) is None
    finally:
        sim.close()


def test_a_short_mission_docks_on_rendered_frames_with_the_invariants() -> None:
    """The mission world's terminal phase on rendered AprilTag frames (with the final approach below 0.35 m)."""
    from tests.mission.test_mission_e2e import SHORT

    from skydock.autonomy.mission import Phase
    from skydock.config import load_config
    from skydock.controllers.registry import make_controller
    from skydock.mission.campaign import check_invariants, simulate_missions

    cfg = load_config(
        None,
        [
            *SHORT,
            "sensors.marker.model=rendered",
            "vision.fiducial.family=apriltag",
            "autonomy.gate.final_approach_height_m=0.35",
        ],
    )
    (tr,) = simulate_missions(cfg, "near", 1, seed=3, controller=make_controller("teacher", cfg))
    assert Phase.DESCENT in set(tr.carrier.phase.tolist())  # docked and verified: the stack descends
    assert int(tr.flags["attempt"][-1]) == 1
    assert check_invariants(tr, cfg.autonomy.gate.gate_height_m, 0.5, cfg.mission.gate_invariant_allowance_s) == []
