"""Mission-video render speed: frames per wall-clock second of ``render_trace`` at 640x480 with the inset.

Renders ``--seconds`` of a kinematic 60 s mission (:mod:`skydock.mission.kinematic`: takeoff,
release, a 44 m sortie, return, terminal, descent) at ``--fps`` three ways: the default
(chase-view shadows, 4x multisampling), ``no_shadows``, and ``fast`` (neither); prints one
JSON object. ``render_fps`` covers the model build, the offscreen renders of both views,
the overlay and the H.264 encode. Offscreen OpenGL is EGL (``MUJOCO_GL=egl``), on Mesa's
software rasteriser where there is no GPU.

    .venv/bin/python benchmarks/bench_render.py [--width 640 --height 480 --fps 30 --seconds 20]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from skydock.bench import machine_info
from skydock.config import SkydockConfig
from skydock.mission.kinematic import kinematic_mission_trace
from skydock.mission.render import render_trace


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=20.0, help="mission seconds rendered (from t = 0)")
    args = ap.parse_args()
    cfg = SkydockConfig()
    trace = kinematic_mission_trace(cfg, duration_s=60.0)
    report: dict = {"machine": machine_info(), "width": args.width, "height": args.height, "fps": args.fps}
    with tempfile.TemporaryDirectory() as tmp:
        for key, shadows, antialias in (("default", True, True), ("no_shadows", False, True), ("fast", False, False)):
            info = render_trace(
                trace,
                Path(tmp) / "bench.mp4",
                cfg,
                width=args.width,
                height=args.height,
                fps=args.fps,
                max_seconds=args.seconds,
                shadows=shadows,
                antialias=antialias,
                progress=False,
            )
            report[key] = {k: info[k] for k in ("frames", "wall_s", "render_fps", "inset_size", "mujoco_gl")}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
