"""Detector characterisation: sampling, truth of rendered frames, tables, the fit, the command and its bad inputs."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skydock.cli import main
from skydock.config import SkydockConfig, with_overrides
from skydock.evaluation.metrics import wilson_interval
from skydock.sensors.marker_fit import FittedMarkerModel, constant_model
from skydock.vision.characterize import (
    PRECHECK_REASON,
    SWEEP_RANGES,
    FrameRecords,
    _lhs,
    _photometric_variant,
    characterize,
    comparison_rows,
    condition_tables,
    fit_marker_model,
    grid_conditions,
    run_frames,
    sample_conditions,
)


@functools.cache
def _cfg(family: str) -> SkydockConfig:
    return with_overrides(SkydockConfig(), {"vision.fiducial.family": family})


@functools.cache
def _renderer(family: str) -> Any:
    from skydock.vision.render import FastRenderer

    return FastRenderer(_cfg(family))


def test_latin_hypercube_has_one_point_per_stratum() -> None:
    n = 50
    u = _lhs(n, 4, np.random.default_rng(0))
    for j in range(4):
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * n)), np.arange(n))


def test_sampled_conditions_cover_their_ranges_and_repeat_per_seed() -> None:
    a = sample_conditions(400, np.random.default_rng(1))
    b = sample_conditions(400, np.random.default_rng(1))
    for name, (lo, hi) in SWEEP_RANGES.items():
        np.testing.assert_array_equal(a[name], b[name])
        assert a[name].min() >= lo and a[name].max() <= hi
        assert a[name].min() < lo + 0.01 * (hi - lo) and a[name].max() > hi - 0.01 * (hi - lo)
    # illumination log-uniform: half the frames below the geometric mean of 0.3 and 2
    assert abs(np.mean(a["illumination"] < math.sqrt(0.3 * 2.0)) - 0.5) < 0.01
    assert 0.4 < a["shadow"].mean() < 0.6


def _one(**values: float) -> dict[str, np.ndarray]:
    """One frame's conditions: the grid's nominal ones, on axis, with ``values`` replaced."""
    c = grid_conditions(1, np.random.default_rng(0))
    c = {k: v[:1].copy() for k, v in c.items()}
    c["lateral_frac"][:] = 0.0
    for k, v in values.items():
        c[k] = np.array([v])
    return c


def _frames(family: str, rows: list[dict[str, float]]) -> FrameRecords:
    cond = {k: np.concatenate([_one(**r)[k] for r in rows]) for k in _one()}
    return run_frames(_cfg(family), cond, np.random.default_rng(3), _renderer(family))


def test_frame_truth_matches_the_detector_on_a_tilted_carrier() -> None:
    """On axis at 1.5 m, and 2 m above with a 10 deg carrier tilt plus a 5 deg child tilt: detected, within 2 cm.

    The truth (gear -> deck centre in world axes) is computed from the poses the frame was rendered at;
    a mistake in a frame convention would show as an error of decimetres in the tilted case.
    """
    rec = _frames(
        "aruco",
        [
            dict(height_m=1.5, lateral_frac=0.0, yaw_rad=0.3),
            dict(
                height_m=2.0,
                lateral_frac=0.0,
                carrier_tilt_deg=10.0,
                carrier_tilt_dir_rad=0.7,
                child_tilt_deg=5.0,
                child_tilt_dir_rad=-2.0,
                yaw_rad=1.1,
            ),
        ],
    )
    assert rec.detected.all(), rec.reason
    assert np.all(np.hypot(rec.err_xy_m[:, 0], rec.err_xy_m[:, 1]) < 0.02)
    assert np.all(np.abs(rec.err_z_m) < 0.05)
    assert np.all(rec.err_rot_deg < 6.0)  # a wrong frame convention gives tens of degrees
    assert rec.dist_m[0] == pytest.approx(1.5)
    assert rec.off_axis_rad[0] == pytest.approx(0.0, abs=1e-9)


def test_marker_outside_the_image_is_a_precheck_miss_without_rendering() -> None:
    rec = _frames("aruco", [dict(height_m=1.0, lateral_frac=1.4), dict(height_m=0.3, lateral_frac=0.0)])
    assert not rec.detected.any() and not rec.rendered.any()
    assert rec.reason == [PRECHECK_REASON, PRECHECK_REASON]


def test_blur_speed_enters_the_relative_velocity() -> None:
    """Hovering on axis: no relative velocity; 1 m/s lateral is across the line of sight, 0.5 m/s down along it."""
    rec = _frames(
        "aruco",
        [dict(height_m=2.0), dict(height_m=2.0, speed_lateral_m_s=1.0), dict(height_m=2.0, speed_vertical_m_s=-0.5)],
    )
    np.testing.assert_allclose(rec.v_perp_m_s, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rec.v_along_m_s, [0.0, 0.0, 0.5], atol=1e-12)


def test_photometric_variant_renders_as_a_renderer_built_with_that_config() -> None:
    """The shared-geometry copy with illumination 1.5, 2x noise and no shadow draws the same frame as a new one."""
    from skydock.vision.render import FastRenderer, camera_pose

    base = _renderer("aruco")
    cam = base.cfg.vision.camera
    cfg = with_overrides(
        base.cfg,
        {
            "vision.render.illumination": 1.5,
            "vision.camera.read_noise_dn": 2.0 * cam.read_noise_dn,
            "vision.camera.shot_noise_gain": 4.0 * cam.shot_noise_gain,
            "vision.render.shadow_illumination": 1.0,
        },
    )
    R, p = camera_pose(0.05, -0.02, 1.2, 0.02, 0.01, 0.4)
    a = _photometric_variant(base, 1.5, 2.0, False).render(R, p, np.random.default_rng(5))
    b = FastRenderer(cfg).render(R, p, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)


def _synthetic_records(n: int, seed: int) -> FrameRecords:
    """Frames whose detection falls with distance (p = 1 at 0.5 m ... ~0.1 at 3.5 m) and noise 3 mm/m x d."""
    g = np.random.default_rng(seed)
    cond = sample_conditions(n, g)
    d = cond["height_m"].copy()
    p = 1.0 / (1.0 + np.exp(2.5 * (d - 2.6)))
    det = g.random(n) < p
    err = np.where(det[:, None], g.normal(size=(n, 2)) * (0.003 * d)[:, None] + np.array([0.002, 0.0]), np.nan)
    z = np.zeros(n)
    return FrameRecords(
        conditions=cond,
        detected=det,
        reason=["" if k else "no ArUco marker" for k in det],
        err_xy_m=err,
        err_z_m=np.where(det, 0.0, np.nan),
        err_rot_deg=np.where(det, 0.5, np.nan),
        dist_m=d,
        off_axis_rad=z,
        v_perp_m_s=z,
        v_along_m_s=z,
        rendered=np.ones(n, dtype=bool),
    )


def test_fit_on_synthetic_frames_recovers_the_trend_noise_and_bias() -> None:
    rec = _synthetic_records(6000, 4)
    model = fit_marker_model(_cfg("aruco"), "aruco", rec)
    p = model.p_detect(np.array([0.8, 2.6, 3.4]), np.zeros(3))
    truth = 1.0 / (1.0 + np.exp(2.5 * (np.array([0.8, 2.6, 3.4]) - 2.6)))
    np.testing.assert_allclose(p, truth, atol=0.06)
    np.testing.assert_allclose(model.noise_sigma_m(np.array([1.0, 3.0])), [0.003, 0.009], atol=0.0008)
    assert model.bias_xy_m[0] == pytest.approx(0.002, abs=0.0005)
    assert model.frames == 6000


def test_condition_tables_count_every_frame_with_wilson_intervals() -> None:
    rec = _synthetic_records(2000, 5)
    tables = condition_tables(rec)
    for name in SWEEP_RANGES:
        rows = tables[name]
        assert sum(r["frames"] for r in rows) == rec.n
        assert sum(r["detected"] for r in rows) == int(rec.detected.sum())
        for r in rows:
            if r["frames"]:
                assert r["ci95"] == pytest.approx(list(wilson_interval(r["detected"], r["frames"])))
    h = tables["height_m"]
    assert h[0]["p_detect"] > 0.9 and h[-1]["p_detect"] < 0.3


def test_comparison_rows_of_a_constant_model_are_the_papers() -> None:
    rows = comparison_rows(constant_model(0.85, 0.015))
    for r in rows:
        assert r["fitted"] == pytest.approx(r["paper"], abs=1e-12), r["quantity"]
    assert "1.5 m above the deck" in rows[0]["quantity"]


# ---------------------------------------------------------------------------------------------- command


def test_characterize_refuses_unknown_family_and_no_frames() -> None:
    from skydock.errors import SkydockError

    with pytest.raises(SkydockError, match="unknown fiducial family"):
        characterize(SkydockConfig(), "datamatrix", 10, 0)
    with pytest.raises(SkydockError, match="must be >= 1"):
        characterize(SkydockConfig(), "qr", 0, 0)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--family", "datamatrix"], "unknown family 'datamatrix'"),
        (["--family", "qr", "--frames", "0"], "--frames: 0: must be >= 1"),
        (["--family", "qr", "--frames", "many"], "'many' is not an integer"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    code = main(["vision", "characterize", "--out", str(tmp_path / "run"), *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_existing_result_is_refused_without_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "fitted_model.json").write_text("{}")
    code = main(["vision", "characterize", "--family", "aruco", "--out", str(out), "--frames", "5"])
    err = capsys.readouterr().err
    assert code == 2 and "use --force" in err and err.count("\n") == 1
    assert (out / "fitted_model.json").read_text() == "{}"


@pytest.mark.slow
def test_command_writes_the_run_folder(tmp_path: Path) -> None:
    """A small ArUco run: metrics, model (loadable), report with the table, both figures; --force reruns."""
    out = tmp_path / "run"
    argv = [
        "vision",
        "characterize",
        "--family",
        "aruco",
        "--out",
        str(out),
        "--frames",
        "400",
        "--grid-per-height",
        "2",
        "--quiet",
    ]
    assert main(argv) == 0
    for name in (
        "metrics.json",
        "fitted_model.json",
        "report.md",
        "detection_vs_height.png",
        "pose_error_vs_height.png",
        "frames.npz",
        "config.toml",
    ):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == {"sweep": 400, "grid": 34, "total": 434}
    assert sum(r["frames"] for r in metrics["conditions"]["height_m"]) == 400
    frames = np.load(out / "frames.npz")
    assert frames["sweep/detected"].shape == (400,) and frames["grid/height_m"].shape == (34,)
    assert int(frames["sweep/detected"].sum()) == sum(r["detected"] for r in metrics["conditions"]["height_m"])
    model = FittedMarkerModel.load(out / "fitted_model.json")
    assert model.family == "aruco" and model.frames == 400
    assert "| noise sigma per axis at 1 m |" in (out / "report.md").read_text()
    assert main(argv) == 2
    assert main([*argv, "--force"]) == 0
