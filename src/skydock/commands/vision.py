"""``skydock vision``: the fiducial detector on images, a video or a camera (``detect``) and its sub-commands.

::

    skydock vision detect --images DIR [--calib FILE] [--family qr|apriltag|aruco] [--out FILE [--force]]
    skydock vision detect --video FILE ...
    skydock vision detect --camera N [--max-frames N] ...

``detect`` runs :class:`~skydock.autonomy.vision.detector.FiducialDetector` with the calibration
(default: the config's camera model, ``vision.camera.*``) on every frame and prints one CSV row
per frame (or writes them to ``--out``, atomically, refusing to overwrite without ``--force``):
``frame`` (image file name, or frame index), ``t_s`` (video: the container's timestamp; camera:
seconds since the first frame; images: empty), ``valid`` (1 with a pose), ``reason`` (why not),
``id`` / ``payload``, the four corners TL, TR, BR, BL (px), the marker pose in the camera frame
(``t_C_M`` x/y/z in m, ZYX roll/pitch/yaw of ``R_C_M`` in deg: a marker facing the camera has
roll near 180), the RMS reprojection (px) and the processing time (ms). A frame that cannot be
used (another size than the calibration, an unreadable image file, no contrast) is a row with
its reason, not an error: the run goes on. A camera runs until ``--max-frames`` or Ctrl-C; an
interrupted run keeps (and with ``--out`` writes) the rows read so far and exits with 130.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import io
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from skydock.errors import SkydockError

# Further ``skydock vision`` sub-commands: modules with ``register(sub)`` adding their parser to the group.
SUBCOMMAND_MODULES: tuple[str, ...] = ("skydock.commands.vision_characterize", "skydock.commands.vision_calibrate")

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
COLUMNS = (
    ["frame", "t_s", "valid", "reason", "id", "payload"]
    + [f"{c}_{a}_px" for c in ("tl", "tr", "br", "bl") for a in ("x", "y")]
    + ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg", "reprojection_px", "processing_ms"]
)


def _image_frames(folder: str) -> Iterator[tuple[str, float | None, Any, str]]:
    import cv2

    p = Path(folder)
    if not p.exists():
        raise SkydockError(f"image folder {p} does not exist")
    if not p.is_dir():
        raise SkydockError(f"image folder {p} is not a folder")
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file())
    if not files:
        raise SkydockError(f"image folder {p} holds no {'/'.join(s[1:] for s in IMAGE_SUFFIXES)} images")

    def frames() -> Iterator[tuple[str, float | None, Any, str]]:
        for f in files:
            image = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
            yield f.name, None, image, "" if image is not None else "cannot read the image file"

    return frames()


def _capture_frames(
    source: str | int, what: str, max_frames: int | None
) -> Iterator[tuple[str, float | None, Any, str]]:
    import cv2

    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # the error below says it in one line
    try:
        cap = cv2.VideoCapture(source)
    finally:
        cv2.utils.logging.setLogLevel(level)
    if not cap.isOpened():
        cap.release()
        raise SkydockError(f"{what}: cannot be opened")
    ok, first = cap.read()
    if not ok or first is None:
        cap.release()
        raise SkydockError(f"{what}: no frame can be read")
    live = isinstance(source, int)
    start = time.perf_counter()

    def frames() -> Iterator[tuple[str, float | None, Any, str]]:
        image, index = first, 0
        try:
            while image is not None and (max_frames is None or index < max_frames):
                t = time.perf_counter() - start if live else cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                yield str(index), t, image, ""
                index += 1
                ok, image = cap.read()
                if not ok:
                    break
        finally:
            cap.release()

    return frames()


def _fmt(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else ""


def _row(frame: str, t_s: float | None, result: tuple[Any, Any, str], elapsed_s: float) -> list[str]:
    from skydock.autonomy.vision.detector import rpy_deg

    detection, pose, reason = result
    row = [frame, "" if t_s is None else f"{t_s:.6f}", "1" if pose is not None else "0", reason]
    row += ["" if detection is None or detection.marker_id is None else str(detection.marker_id)]
    row += ["" if detection is None or detection.payload is None else detection.payload]
    row += [""] * 8 if detection is None else [f"{v:.3f}" for v in detection.corners_px.ravel()]
    if pose is None:
        row += [""] * 7
    else:
        row += [_fmt(float(v)) for v in pose.t_C_M_m] + [f"{v:.3f}" for v in rpy_deg(pose.R_C_M)]
        row += [f"{pose.reprojection_px:.3f}"]
    return [*row, f"{1000.0 * elapsed_s:.3f}"]


def _detect(args: argparse.Namespace) -> int:
    from skydock.autonomy.vision.camera import CameraModel
    from skydock.autonomy.vision.detector import FiducialDetector
    from skydock.config import load_config
    from skydock.runio import write_text_atomic

    overrides = list(args.overrides) + ([f"vision.fiducial.family={args.family}"] if args.family else [])
    cfg = load_config(args.config, overrides)
    out = None if args.out in (None, "-") else Path(args.out)
    if out is not None:
        if out.is_dir():
            raise SkydockError(f"--out {out} is a folder; give a file name")
        if out.exists() and not args.force:
            raise SkydockError(f"--out {out} already exists; use --force to overwrite")
    camera = CameraModel.load(args.calib) if args.calib else CameraModel.from_config(cfg.vision.camera)
    detector = FiducialDetector(cfg.vision, camera)
    if args.images is not None:
        frames = _image_frames(args.images)
    elif args.video is not None:
        frames = _capture_frames(args.video, f"video {args.video}", args.max_frames)
    else:
        frames = _capture_frames(int(args.camera), f"camera {args.camera}", args.max_frames)

    buffer = io.StringIO()
    writer = csv.writer(buffer if out is not None else sys.stdout, lineterminator="\n")
    writer.writerow(COLUMNS)
    n_frames = n_valid = 0
    interrupted = False
    try:
        for name, t_s, image, unreadable in frames:
            start = time.perf_counter()
            if unreadable:
                result: tuple[Any, Any, str] = (None, None, unreadable)
            else:
                detection, reason = detector.detect_with_reason(image)
                pose = None
                if detection is not None:
                    pose, reason = detector.estimate_pose_with_reason(detection)
                result = (detection, pose, reason)
            writer.writerow(_row(name, t_s, result, time.perf_counter() - start))
            n_frames += 1
            n_valid += result[1] is not None
            if out is None:
                sys.stdout.flush()
    except KeyboardInterrupt:  # a camera runs until stopped: keep the frames read so far
        interrupted = True
    summary = f"{n_frames} frames, {n_valid} with a pose ({cfg.vision.fiducial.family}, {camera.width}x{camera.height})"
    if interrupted:
        summary = f"interrupted after {summary}"
    if out is not None:
        write_text_atomic(out, buffer.getvalue())
        print(f"wrote {out}: {summary}")
    else:
        print(summary, file=sys.stderr)
    return 130 if interrupted else 0


def register(subparsers: Any) -> None:
    """Add the ``vision`` group (``detect`` and the modules of :data:`SUBCOMMAND_MODULES`) to the parser."""
    from skydock.cli import add_config_arguments
    from skydock.commands.argtypes import input_file, int_in
    from skydock.vision_config import FAMILIES

    vision = subparsers.add_parser("vision", help="the fiducial detector on images, video or a camera")
    sub = vision.add_subparsers(dest="vision_command", metavar="SUBCOMMAND")

    def _help(_: argparse.Namespace) -> int:
        vision.print_help()
        return 2

    vision.set_defaults(func=_help)

    d = sub.add_parser(
        "detect",
        help="detect the deck's fiducial and its pose in each frame; one CSV row per frame",
        description="Run the fiducial detector on a folder of images (png/jpg/bmp, sorted by name), a video "
        "file or a camera, with a calibration file (default: the config's camera model), and print one CSV row "
        "per frame (or write it to --out). A frame of another size than the calibration gives a row with the "
        "reason, not an error.",
    )
    source = d.add_mutually_exclusive_group(required=True)
    source.add_argument("--images", metavar="DIR", help="folder of images, read in name order")
    source.add_argument("--video", metavar="FILE", type=input_file("video file"), help="video file (OpenCV)")
    source.add_argument("--camera", metavar="N", type=int_in(0, 99), help="camera index (cv2.VideoCapture(N))")
    d.add_argument(
        "--calib", metavar="FILE", type=input_file("calibration file"), help="OpenCV YAML/XML or JSON calibration"
    )
    d.add_argument("--family", choices=FAMILIES, help="fiducial family (default: vision.fiducial.family)")
    d.add_argument("--max-frames", metavar="N", type=int_in(1, None), help="stop after N frames (video, camera)")
    d.add_argument("--out", metavar="FILE", help="write the CSV to FILE (atomic) instead of printing it")
    d.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    add_config_arguments(d)
    d.set_defaults(func=_detect)

    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
