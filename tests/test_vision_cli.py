"""``skydock vision detect`` through the command-line entry: CSV rows per frame, --out, and one-line errors."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from skydock.cli import main
from skydock.config import SkydockConfig
from skydock.vision.render import FastRenderer, camera_pose

HEIGHTS_M = (0.8, 1.0, 1.2)


@pytest.fixture(scope="module")
def renderer() -> FastRenderer:
    return FastRenderer(SkydockConfig())


def _write_frames(folder: Path, r: FastRenderer) -> None:
    folder.mkdir()
    for i, z in enumerate(HEIGHTS_M):
        R_D_C, p_D_C = camera_pose(0.02, 0.01, z, math.radians(3.0), 0.0, 0.3 * (i + 1))
        cv2.imwrite(str(folder / f"f{i}.png"), r.render(R_D_C, p_D_C))


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run ``skydock argv``; assert exit 2 and one ``skydock: error:`` line; return that line."""
    capsys.readouterr()
    rc = main(list(argv))
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and lines[0].startswith("skydock: error: "), err
    assert "Traceback" not in err and not out
    return lines[0]


def test_images_give_one_row_per_frame_with_the_pose(
    tmp_path: Path, renderer: FastRenderer, capsys: pytest.CaptureFixture[str]
) -> None:
    _write_frames(tmp_path / "imgs", renderer)
    cv2.imwrite(str(tmp_path / "imgs" / "z_big.png"), np.full((480, 640), 128, np.uint8))
    (tmp_path / "imgs" / "notes.txt").write_text("not an image")
    assert main(["vision", "detect", "--images", str(tmp_path / "imgs")]) == 0
    out, err = capsys.readouterr()
    rows = _rows(out)
    assert [r["frame"] for r in rows] == ["f0.png", "f1.png", "f2.png", "z_big.png"]
    for row, z in zip(rows[:3], HEIGHTS_M, strict=True):
        assert row["valid"] == "1" and row["reason"] == "" and row["payload"] == "skydock-deck-0"
        # the marker centre from a camera tilted 3 deg, z above it: depth z / cos(3 deg) up to the offset
        assert float(row["z_m"]) == pytest.approx(z, abs=0.01)
        assert float(row["reprojection_px"]) < 2.0 and float(row["processing_ms"]) > 0.0
    assert rows[3]["valid"] == "0" and rows[3]["reason"] == "image size 640x480 differs from the camera model's 320x240"
    assert rows[3]["x_m"] == "" and "4 frames, 3 with a pose" in err


def test_out_is_written_and_not_overwritten_without_force(
    tmp_path: Path, renderer: FastRenderer, capsys: pytest.CaptureFixture[str]
) -> None:
    _write_frames(tmp_path / "imgs", renderer)
    target = tmp_path / "det.csv"
    argv = ["vision", "detect", "--images", str(tmp_path / "imgs"), "--out", str(target)]
    assert main(argv) == 0
    assert len(_rows(target.read_text())) == len(HEIGHTS_M)
    assert "use --force" in fails(capsys, *argv)
    target.write_text("old")
    assert main([*argv, "--force", "--family", "aruco"]) == 0
    rows = _rows(target.read_text())
    assert [r["reason"] for r in rows] == ["no ArUco marker"] * len(HEIGHTS_M)


def test_video_rows_carry_the_frame_time(
    tmp_path: Path, renderer: FastRenderer, capsys: pytest.CaptureFixture[str]
) -> None:
    video = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (320, 240))
    for i in range(4):
        vw.write(
            cv2.cvtColor(renderer.render(*camera_pose(0.01, 0.0, 1.0, 0.0, 0.05, 0.4 + 0.2 * i)), cv2.COLOR_GRAY2BGR)
        )
    vw.release()
    assert main(["vision", "detect", "--video", str(video), "--max-frames", "3"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert [r["frame"] for r in rows] == ["0", "1", "2"]
    assert [float(r["t_s"]) for r in rows] == pytest.approx([0.0, 0.1, 0.2])
    assert all(r["valid"] == "1" for r in rows)


def test_a_calibration_of_another_size_gives_a_reason_per_frame(
    tmp_path: Path, renderer: FastRenderer, capsys: pytest.CaptureFixture[str]
) -> None:
    _write_frames(tmp_path / "imgs", renderer)
    calib = tmp_path / "calib.json"
    K = [[450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]]
    calib.write_text(json.dumps({"image_width": 640, "image_height": 480, "camera_matrix": K}))
    assert main(["vision", "detect", "--images", str(tmp_path / "imgs"), "--calib", str(calib)]) == 0
    rows = _rows(capsys.readouterr().out)
    assert {r["reason"] for r in rows} == {"image size 320x240 differs from the camera model's 640x480"}


def test_bad_inputs_are_one_error_line(
    tmp_path: Path, renderer: FastRenderer, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "file.txt").write_text("x")
    bad_video = tmp_path / "bad.avi"
    bad_video.write_text("not a video")
    bad_calib = tmp_path / "bad.json"
    bad_calib.write_text(
        json.dumps({"image_width": 320, "image_height": 240, "camera_matrix": [[1.0, 0.0], [0.0, 1.0]]})
    )
    _write_frames(tmp_path / "imgs", renderer)
    imgs = str(tmp_path / "imgs")
    cases = [
        (["--images", str(tmp_path / "missing")], "does not exist"),
        (["--images", str(tmp_path / "file.txt")], "is not a folder"),
        (["--images", str(tmp_path / "empty")], "holds no png/jpg/jpeg/bmp images"),
        (["--video", str(tmp_path / "missing.avi")], "does not exist"),
        (["--video", str(bad_video)], "cannot be opened"),
        (["--camera", "97"], "camera 97: cannot be opened"),
        (["--camera", "-1"], "out of range"),
        (["--images", imgs, "--calib", str(tmp_path / "nocalib.yaml")], "does not exist"),
        (["--images", imgs, "--calib", str(bad_calib)], "camera_matrix must be 3x3"),
        (["--images", imgs, "--family", "barcode"], "invalid choice"),
        (["--images", imgs, "--video", str(bad_video)], "not allowed with argument"),
        ([], "one of the arguments --images --video --camera is required"),
        (["--images", imgs, "--set", "vision.detector.max_reprojection_px=0"], "vision.detector.max_reprojection_px"),
    ]
    for args, needle in cases:
        line = fails(capsys, "vision", "detect", *args)
        assert needle in line, (args, line)


def test_vision_without_a_sub_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["vision"]) == 2
    assert "detect" in capsys.readouterr().out


def test_an_interrupted_run_writes_the_rows_read_so_far(
    tmp_path: Path, renderer: FastRenderer, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from skydock.autonomy.vision.detector import FiducialDetector

    _write_frames(tmp_path / "imgs", renderer)
    calls = []
    original = FiducialDetector.detect_with_reason

    def stop_at_the_second(self: FiducialDetector, image: np.ndarray) -> tuple[object, str]:
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(self, image)

    monkeypatch.setattr(FiducialDetector, "detect_with_reason", stop_at_the_second)
    target = tmp_path / "det.csv"
    assert main(["vision", "detect", "--images", str(tmp_path / "imgs"), "--out", str(target)]) == 130
    assert [r["frame"] for r in _rows(target.read_text())] == ["f0.png"]
    assert "interrupted after 1 frames" in capsys.readouterr().out
