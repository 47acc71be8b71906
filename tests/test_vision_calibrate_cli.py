"""``skydock vision calibrate`` and ``skydock vision marker`` through the command line."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from tests.autonomy.vision.test_calibrate import COLS, ROWS, SQUARE, _views

from skydock.autonomy.vision.camera import CameraModel
from skydock.cli import main


def test_calibrate_writes_a_calibration_that_detect_reads(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "board"
    folder.mkdir()
    for i, img in enumerate(_views(8)):
        cv2.imwrite(str(folder / f"view{i:02d}.png"), img)
    out = tmp_path / "cam.yaml"
    argv = ["vision", "calibrate", "--images", str(folder), "--board", f"{COLS}x{ROWS}", "--square", str(SQUARE)]
    assert main([*argv, "--out", str(out)]) == 0
    cam = CameraModel.load(out)
    assert (cam.width, cam.height) == (640, 480)
    assert abs(cam.K[0, 0] - 520.0) / 520.0 < 0.03
    assert "from 8 of 8 images" in capsys.readouterr().out
    assert main([*argv, "--out", str(out)]) == 2  # exists: --force needed
    assert main([*argv, "--out", str(out), "--force"]) == 0


@pytest.mark.parametrize(
    "extra",
    [
        ["--board", "9", "--square", "0.03"],
        ["--board", "1x6", "--square", "0.03"],
        ["--board", "9x6", "--square", "-1"],
        ["--board", "9x6", "--square", "abc"],
    ],
)
def test_calibrate_bad_arguments_are_one_line_errors(
    tmp_path: Path, extra: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main(["vision", "calibrate", "--images", str(tmp_path), *extra, "--out", str(tmp_path / "c.yaml")])
    except SystemExit as exc:  # argparse's own exit
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("skydock: error:")


def test_calibrate_without_boards_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "imgs").mkdir()
    for i in range(5):
        cv2.imwrite(str(tmp_path / "imgs" / f"{i}.png"), np.full((240, 320), 128, np.uint8))
    argv = ["vision", "calibrate", "--images", str(tmp_path / "imgs"), "--board", "9x6", "--square", "0.025"]
    assert main([*argv, "--out", str(tmp_path / "c.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["skydock: error: chessboard 9x6 found in 0 of 5 images; calibration needs at least 5"]


def test_marker_png_is_the_configured_fiducial_at_its_printed_size(tmp_path: Path) -> None:
    out = tmp_path / "deck.png"
    assert main(["vision", "marker", "--out", str(out), "--dpi", "100", "--set", "vision.fiducial.family=aruco"]) == 0
    info = json.loads(out.with_suffix(".json").read_text())
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert info["family"] == "aruco" and info["symbol_side_m"] == 0.4
    assert img.shape[0] == img.shape[1] == info["pixels"]
    assert abs(info["dpi_at_printed_side"] - 100) < 5
    _corners, ids, _ = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)).detectMarkers(
        cv2.resize(img, (400, 400), interpolation=cv2.INTER_AREA)
    )
    assert ids is not None and ids.ravel().tolist() == [0]
    assert main(["vision", "marker", "--out", str(tmp_path / "deck.jpg")]) == 2
