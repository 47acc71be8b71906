"""Vision in the loop: the rigid world's marker measurements from rendered frames and the real detector."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.errors import SkydockError
from skydock.rng import SEED_SPACE_EVAL
from skydock.sim.worlds import make_world
from skydock.vision.in_loop import RenderedMarkerDetector, interpolate_rotation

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
