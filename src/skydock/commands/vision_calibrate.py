"""``skydock vision calibrate`` (a real camera from chessboard images) and ``skydock vision marker`` (the deck's fiducial).

``calibrate`` writes the OpenCV YAML calibration that ``skydock vision detect --calib`` reads;
``marker`` writes the configured fiducial as a PNG at a printing resolution, with its physical
size in the file name's companion JSON, for the real deck.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from skydock.errors import SkydockError

__all__ = ["register"]

_BOARD = re.compile(r"^(\d+)x(\d+)$")


def _board(text: str) -> tuple[int, int]:
    m = _BOARD.match(text.strip())
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not COLSxROWS (inner corners, e.g. 9x6)")
    cols, rows = int(m.group(1)), int(m.group(2))
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: a chessboard needs at least 2x2 inner corners")
    return cols, rows


def _positive_m(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (metres)") from None
    if not 0.0 < v < 10.0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be in (0, 10) m")
    return v


def _check_out(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise SkydockError(f"{path} exists; use --force to replace it")
    if not path.parent.is_dir():
        raise SkydockError(f"folder {path.parent} does not exist")


def _calibrate(args: argparse.Namespace) -> int:
    from skydock.autonomy.vision.calibrate import calibrate_chessboard
    from skydock.commands.vision import _image_frames

    out = Path(args.out)
    _check_out(out, args.force)
    images, names = [], []
    for name, _, image, why in _image_frames(args.images):
        if image is None:
            raise SkydockError(f"{name}: {why}")
        images.append(image)
        names.append(name)
    cols, rows = args.board
    res = calibrate_chessboard(images, cols, rows, args.square)
    tmp = out.with_name(out.name + ".tmp" + out.suffix)
    res.camera.save(tmp)
    tmp.replace(out)
    K = res.camera.K
    print(
        f"calibrated {res.camera.width}x{res.camera.height} from {len(res.used)} of {len(images)} images: "
        f"fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} cx {K[0, 2]:.1f} cy {K[1, 2]:.1f} px, RMS reprojection {res.rms_px:.3f} px"
    )
    for i in res.skipped:
        print(f"no chessboard found in {names[i]}", file=sys.stderr)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _marker(args: argparse.Namespace) -> int:
    import cv2

    from skydock.autonomy.vision.fiducial import marker_image
    from skydock.config import load_config

    cfg = load_config(args.config, args.overrides).vision.fiducial
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise SkydockError(f"{out}: the marker is written as a .png file")
    _check_out(out, args.force)
    m = marker_image(cfg)
    px = max(1, round(m.side_m / 0.0254 * args.dpi))
    per = max(1, px // m.image.shape[0])
    img = cv2.resize(m.image, (m.image.shape[1] * per, m.image.shape[0] * per), interpolation=cv2.INTER_NEAREST)
    ok, png = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise SkydockError(f"{out}: OpenCV could not encode the marker")
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_bytes(png.tobytes())
    tmp.replace(out)
    info = {
        "family": cfg.family,
        "marker_id": cfg.marker_id if cfg.family != "qr" else None,
        "qr_text": cfg.qr_text if cfg.family == "qr" else None,
        "symbol_side_m": m.symbol_m,
        "printed_side_m": m.side_m,
        "pixels": img.shape[0],
        "dpi_at_printed_side": img.shape[0] / (m.side_m / 0.0254),
    }
    out.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n")
    print(
        f"wrote {out}: {cfg.family} marker, print it {100 * m.side_m:.1f} cm wide (black square "
        f"{100 * m.symbol_m:.1f} cm = vision.fiducial.size_m)"
    )
    return 0


def register(sub: Any) -> None:
    """Add ``calibrate`` and ``marker`` to the ``skydock vision`` group."""
    from skydock.cli import add_config_arguments

    c = sub.add_parser(
        "calibrate",
        help="calibrate a real camera from chessboard images (OpenCV); writes an OpenCV YAML calibration",
        description="Find the chessboard's inner corners in every image of DIR (png/jpg/bmp), refine them and solve "
        "for the camera matrix and distortion with cv2.calibrateCamera. Take 15-30 sharp views of a flat board from "
        "different angles and distances, covering the whole image. The YAML file is what --calib reads.",
    )
    c.add_argument("--images", metavar="DIR", required=True, help="folder of chessboard images")
    c.add_argument("--board", metavar="COLSxROWS", type=_board, required=True, help="inner corners, e.g. 9x6")
    c.add_argument("--square", metavar="M", type=_positive_m, required=True, help="square side, m")
    c.add_argument("--out", metavar="FILE", required=True, help="calibration file to write (.yaml, .xml or .json)")
    c.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    c.set_defaults(func=_calibrate)

    k = sub.add_parser(
        "marker",
        help="write the deck's fiducial (vision.fiducial) as a PNG to print",
        description="The configured fiducial with its quiet zone, at --dpi for its printed size, and a JSON "
        "beside it with the family, ID/payload and sizes. Print it at exactly printed_side_m: the pose is scaled "
        "by vision.fiducial.size_m.",
    )
    k.add_argument("--out", metavar="FILE.png", required=True, help="image to write")
    k.add_argument("--dpi", type=int, default=150, help="print resolution (default 150)")
    k.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_config_arguments(k)
    k.set_defaults(func=_marker)
