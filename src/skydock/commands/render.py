"""``skydock render``: an MP4 of one simulated mission, the chase view with the child's camera inset.

Two sources::

    skydock render --trace FILE.npz --out DIR      # a saved MissionTrace
    skydock render --scenario near --seed 0 --trial 3 --out DIR   # simulate trial 3 of campaign 0 first

Writes into the run folder ``DIR``: ``mission.mp4`` (H.264), ``render.json`` (frames,
size, timing, source; written last, it marks a complete run), ``config.toml`` (the
resolved config) and, with ``--scenario``, the simulated ``trace.npz``. An existing
result is not overwritten without ``--force``. Rendering is offscreen
(``MUJOCO_GL=egl`` unless set; see :mod:`skydock.mission.render`).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import config_int, config_int_from, float_in, input_file, output_dir
from skydock.errors import SkydockError

VIDEO_NAME = "mission.mp4"
REPORT_NAME = "render.json"
TRACE_NAME = "trace.npz"
DEFAULT_SCENARIOS = ("near", "translating")

_T = TypeVar("_T", int, float)


def _scenarios() -> tuple[str, ...]:
    """The mission scenarios: the mission config's list where it exists, else the paper's two."""
    try:
        from skydock.mission.config import SCENARIOS
    except ImportError:
        return DEFAULT_SCENARIOS
    return tuple(SCENARIOS)


def _number(text: str | None, option: str, kind: Callable[[str], _T]) -> _T | None:
    """Parse an option's value (one-line :class:`SkydockError` when it is not a number of that kind)."""
    if text is None:
        return None
    try:
        return kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise SkydockError(f"{option} {text!r}: must be {what}") from None


def _simulate(cfg: Any, scenario: str, seed: int, trial: int = 0) -> Any:
    """Trial ``trial`` of mission campaign ``seed`` (the same mission as in ``skydock mission --seed S``)."""
    try:
        from skydock.mission.campaign import record_mission
    except ImportError as exc:
        raise SkydockError(f"cannot simulate a mission: skydock.mission.campaign is not available ({exc})") from None
    return record_mission(cfg, scenario, seed, trial=trial)


def _render(args: argparse.Namespace) -> int:
    from skydock.config import load_config, to_toml
    from skydock.mission.render import render_trace, validate_video_size  # sets MUJOCO_GL before MuJoCo loads
    from skydock.mission.trace import MissionTrace
    from skydock.runio import prepare_run_dir, write_json_atomic, write_text_atomic

    if (args.trace is None) == (args.scenario is None):
        raise SkydockError("give exactly one source: --trace FILE.npz or --scenario " + "|".join(_scenarios()))
    if args.scenario is not None and args.scenario not in _scenarios():
        raise SkydockError(f"unknown scenario {args.scenario!r}; choose from {', '.join(_scenarios())}")
    width = _number(args.width, "--width", int)
    height = _number(args.height, "--height", int)
    fps = _number(args.fps, "--fps", float)
    inset = _number(args.inset_fraction, "--inset-fraction", float)
    seed = _number(args.seed, "--seed", int)
    max_seconds = _number(args.max_seconds, "--max-seconds", float)
    assert width is not None and height is not None and fps is not None and inset is not None and seed is not None
    validate_video_size(width, height, fps, inset)
    if max_seconds is not None and not max_seconds >= 0.0:
        raise SkydockError(f"--max-seconds {args.max_seconds}: must be >= 0")
    if seed < 0:
        raise SkydockError(f"--seed {seed}: must be >= 0")
    trace_path = None
    if args.trace is not None:
        trace_path = Path(args.trace)
        if not trace_path.is_file():
            raise SkydockError(f"mission trace {trace_path}: no such file")

    cfg = load_config(args.config, args.overrides)
    out = Path(args.out)
    if (out / VIDEO_NAME).exists() and not args.force:
        raise SkydockError(f"output folder {out} already holds {VIDEO_NAME}; use --force to overwrite")
    out = prepare_run_dir(out, force=args.force, marker=REPORT_NAME)

    source: dict[str, Any]
    t0 = time.perf_counter()
    if args.scenario is not None:
        trace = _simulate(cfg, args.scenario, seed, args.trial)
        trace.save(out / TRACE_NAME)
        source = {
            "scenario": args.scenario,
            "seed": seed,
            "trial": args.trial,
            "trace": TRACE_NAME,
            "simulate_wall_s": time.perf_counter() - t0,
        }
    else:
        assert trace_path is not None
        trace = MissionTrace.load(trace_path)
        source = {"trace": str(trace_path)}
    write_text_atomic(out / "config.toml", to_toml(cfg))
    info = render_trace(
        trace,
        out / VIDEO_NAME,
        cfg,
        width=width,
        height=height,
        fps=fps,
        inset_fraction=inset,
        progress=not args.quiet,
        max_seconds=max_seconds,
        shadows=not args.no_shadows,
        antialias=not args.no_antialias,
    )
    info["path"] = VIDEO_NAME
    report = {"video": info, "source": source, "trace_meta": trace.meta}
    write_json_atomic(out / REPORT_NAME, report)  # last: its presence marks a complete run
    print(
        f"wrote {out / VIDEO_NAME}: {info['frames']} frames, {info['seconds']:.1f} s at {info['fps']:g} fps, "
        f"{info['size'][0]}x{info['size'][1]}; rendered at {info['render_fps']:.1f} frames/s"
    )
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "render",
        help="MP4 of one simulated mission (chase view + child camera inset); writes mission.mp4 and render.json",
        description="Render a mission trace (--trace) or simulate one mission and render it (--scenario).",
    )
    src = p.add_argument_group("source (exactly one)")
    src.add_argument("--trace", metavar="FILE.npz", type=input_file("mission trace"), help="a saved MissionTrace")
    src.add_argument("--scenario", metavar="NAME", help="simulate one mission first: " + " | ".join(DEFAULT_SCENARIOS))
    p.add_argument(
        "--seed",
        type=config_int("evaluation.seed"),
        default=0,
        metavar="N",
        help="mission campaign seed with --scenario (default 0), as skydock mission --seed",
    )
    p.add_argument(
        "--trial",
        type=config_int_from("mission.trials", 0),
        default=0,
        metavar="K",
        help="with --scenario: simulate trial K of that campaign, exactly the mission skydock mission logs as "
        "trialK (default 0)",
    )
    p.add_argument(
        "--out", required=True, metavar="DIR", type=output_dir, help="run folder for mission.mp4 and render.json"
    )
    p.add_argument("--width", default="640", metavar="PX", help="video width, even (default 640)")
    p.add_argument("--height", default="480", metavar="PX", help="video height, even (default 480)")
    p.add_argument("--fps", default="30", metavar="HZ", help="video frames per second of mission time (default 30)")
    p.add_argument(
        "--inset-fraction", default="0.3", metavar="F", help="child-camera inset width / frame width, 0 for none"
    )
    p.add_argument(
        "--max-seconds",
        default=None,
        metavar="S",
        type=float_in(0.0, None),
        help="render only the first S seconds of the mission",
    )
    p.add_argument("--no-shadows", action="store_true", help="no shadows in the chase view (~2x faster on CPU)")
    p.add_argument("--no-antialias", action="store_true", help="no 4x multisampling (jagged edges, faster on CPU)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    # the old spelling, kept working but hidden (deprecated: every command says --quiet)
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--force", action="store_true", help="overwrite an existing result in --out")
    add_config_arguments(p)
    p.set_defaults(func=_render)
