"""``skydock render`` and :func:`skydock.mission.render.render_trace`: video contents, sampling, camera, errors."""

from __future__ import annotations

import json
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from skydock.autonomy.mission import Phase
from skydock.cli import main
from skydock.config import SkydockConfig
from skydock.mission.render import (
    ChaseCamera,
    GlyphAtlas,
    frame_count,
    frame_times,
    hold_samples,
    interpolate_qpos,
    render_trace,
)
from skydock.mission.trace import MissionTrace, VehicleTrace

W, H = 160, 120
SEAT_DZ = 0.30 + 0.155  # child CoM above the carrier CoM when seated: deck height + seated CoM height (defaults)


def _vehicle(p: np.ndarray, phase: np.ndarray, n_rotors: int) -> VehicleTrace:
    T = p.shape[0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    return VehicleTrace(
        p_W_m=p,
        v_W_m_s=np.gradient(p, 0.05, axis=0),
        quat_wxyz=quat,
        omega_B_rad_s=np.zeros((T, 3)),
        motor_thrust_frac=np.full((T, n_rotors), 0.45),
        armed=np.ones(T, bool),
        range_m=np.full(T, 1.0),
        range_valid=np.ones(T, bool),
        phase=phase.astype(np.uint8),
    )


def small_trace(seconds: float = 3.0) -> MissionTrace:
    """The carrier hovering at 5 m; the child lifts 1 m off the deck (first half), then moves 2 m east."""
    t = np.arange(round(seconds * 20) + 1) * 0.05
    u = np.clip(t / (0.5 * seconds), 0.0, 1.0)
    v = np.clip(t / (0.5 * seconds) - 1.0, 0.0, 1.0)
    p_carrier = np.tile([0.0, 0.0, 5.0], (t.size, 1))
    p_child = p_carrier + np.column_stack([2.0 * v, np.zeros_like(t), SEAT_DZ + 1.0 * u])
    child_phase = np.where(t < 0.5 * seconds, int(Phase.RELEASE), int(Phase.SORTIE))
    carrier_phase = np.full(t.size, int(Phase.SORTIE))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    return MissionTrace(
        t_s=t,
        carrier=_vehicle(p_carrier, carrier_phase, 6),
        child=_vehicle(p_child, child_phase, 4),
        flags={
            "gate_open": np.zeros(t.size, bool),
            "q_child": t < 0.1,
            "q_carrier": t < 0.1,
            "q_dock": np.zeros(t.size, bool),
            "link_up": np.ones(t.size, bool),
            "attempt": np.zeros(t.size, np.int32),
        },
        qpos=np.column_stack([p_carrier, q, p_child, q]),
        meta={"scenario": "test", "seed": 0},
    )


def read_video(path: Path) -> tuple[dict, np.ndarray]:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = np.stack([np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen])
    return meta, frames


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("skydock: error: ") and "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def cfg() -> SkydockConfig:
    return SkydockConfig()


@pytest.fixture(scope="module")
def trace_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return small_trace().save(tmp_path_factory.mktemp("render") / "small.npz")


# ---------------------------------------------------------------------------- sampling (no rendering)


def test_frame_times_cover_the_trace_inclusive() -> None:
    t = np.arange(61) * 0.05  # 0 .. 3 s
    assert frame_count(t, 30) == 91
    assert frame_count(t, 10, max_seconds=1.0) == 11
    ft = frame_times(t, 30)
    assert ft[0] == 0.0 and math.isclose(ft[-1], 3.0)


def test_interpolation_hits_samples_and_normalises_quaternions() -> None:
    t = np.array([0.0, 0.05, 0.10])
    yaw = np.array([0.0, 0.4, 0.8])
    quat = np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])
    quat[1] *= -1.0  # the same attitude with the other sign: interpolation must take the short arc
    pos = np.column_stack([np.arange(3.0), np.zeros(3), np.ones(3)])
    qpos = np.column_stack([pos, quat, pos + 1.0, quat])
    out = interpolate_qpos(t, qpos, np.array([0.0, 0.025, 0.05, 0.075, 0.10]))
    for row, k in ((0, 0), (4, 2)):  # the samples themselves; a quaternion up to its sign
        assert np.allclose(out[row, :3], qpos[k, :3]) and np.allclose(out[row, 7:10], qpos[k, 7:10])
        assert np.isclose(abs(out[row, 3:7] @ qpos[k, 3:7]), 1.0) and np.isclose(abs(out[row, 10:] @ qpos[k, 10:]), 1.0)
    assert np.allclose(out[1, :3], [0.5, 0.0, 1.0])
    for s in (slice(3, 7), slice(10, 14)):
        q = out[:, s]
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
        half_yaw = np.arctan2(q[:, 3] * np.sign(q[:, 0]), np.abs(q[:, 0]))
        assert np.allclose(2 * half_yaw, [0.0, 0.2, 0.4, 0.6, 0.8], atol=1e-3)
    assert np.array_equal(hold_samples(t, np.array([3, 4, 5]), np.array([-1.0, 0.049, 0.05, 0.2])), [3, 3, 4, 5])


def _child_angle_off_axis_deg(view: dict, p_child: np.ndarray) -> tuple[float, float]:
    """Horizontal and vertical angle (deg) of the child from the free camera's optical axis."""
    az, el = math.radians(view["azimuth"]), math.radians(view["elevation"])
    fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    right = np.cross(fwd, up)
    rel = p_child - (view["lookat"] - view["distance"] * fwd)
    depth = rel @ fwd
    return math.degrees(math.atan2(rel @ right, depth)), math.degrees(math.atan2(rel @ up, depth))


@pytest.mark.parametrize("sep_m", [0.5, 3.0, 12.0, 44.0])
def test_chase_camera_keeps_the_child_in_view(sep_m: float) -> None:
    cam = ChaseCamera()
    p_carrier = np.array([0.0, 0.0, 7.6])
    p_child = p_carrier + np.array([sep_m * 0.8, sep_m * 0.6, 0.5])
    for _ in range(200):  # settle on the target
        view = cam.update(p_carrier, p_child, 1 / 30)
    h, v = _child_angle_off_axis_deg(view, p_child)
    half_v = 0.5 * cam.fovy_deg
    half_h = math.degrees(math.atan(math.tan(math.radians(half_v)) * 4 / 3))
    assert abs(h) < 0.9 * half_h and abs(v) < 0.9 * half_v
    assert view["distance"] >= cam.min_distance_m
    if sep_m <= 2 * cam.frame_radius_max_m:  # both vehicles framed: the look-at point is the midpoint
        assert np.allclose(view["lookat"], 0.5 * (p_carrier + p_child), atol=1e-3)
    else:  # the camera looks across the separation once far apart
        d = p_carrier - p_child
        az = math.radians(view["azimuth"])
        assert abs(math.cos(az) * d[0] + math.sin(az) * d[1]) < 1e-2 * np.linalg.norm(d)


def test_chase_camera_moves_smoothly_when_the_pair_separates() -> None:
    cam = ChaseCamera()
    p_carrier = np.zeros(3)
    d0 = cam.update(p_carrier, np.array([0.0, 0.0, 0.5]), 1 / 30)["distance"]
    d1 = cam.update(p_carrier, np.array([40.0, 0.0, 0.5]), 1 / 30)["distance"]  # a jump in separation
    target = cam.targets(p_carrier, np.array([40.0, 0.0, 0.5]), 0.0)["distance"]
    assert d0 < d1 < d0 + 0.1 * (target - d0)


def test_glyph_atlas_draws_text() -> None:
    font = GlyphAtlas(10)
    frame = np.zeros((20, 80, 3), np.uint8)
    end = font.draw(frame, 2, 2, "t 1.5 s", (255, 255, 255))
    assert end == 2 + font.width("t 1.5 s")
    assert frame.max() > 200 and frame[:, end + 2 :].max() == 0


# ---------------------------------------------------------------------------- rendering


@pytest.fixture(scope="module")
def small_video(tmp_path_factory: pytest.TempPathFactory, cfg: SkydockConfig) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("render") / "small.mp4"
    info = render_trace(small_trace(), out, cfg, width=W, height=H, fps=10, progress=False)
    return info, out


def test_render_writes_an_h264_mp4_with_every_frame(small_video: tuple[dict, Path]) -> None:
    info, path = small_video
    assert path.is_file() and path.stat().st_size > 1000
    assert not list(path.parent.glob(".*.tmp*")), "temporary file left behind"
    assert info["frames"] == 31 and info["size"] == [W, H] and info["seconds"] == pytest.approx(3.1)
    assert info["render_fps"] > 0 and info["inset_size"] == [48, 36]
    meta, frames = read_video(path)
    assert meta["size"] == (W, H) and meta["fps"] == pytest.approx(10.0)
    assert "h264" in meta["codec"]
    assert frames.shape == (31, H, W, 3)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0  # the child moved


def test_inset_shows_the_child_camera_not_the_chase_view(small_video: tuple[dict, Path], cfg: SkydockConfig) -> None:
    info, path = small_video
    bare = path.with_name("bare.mp4")
    render_trace(
        small_trace(), bare, cfg, width=W, height=H, fps=10, inset_fraction=0.0, max_seconds=0.0, progress=False
    )
    _, with_inset = read_video(path)
    _, without = read_video(bare)
    assert without.shape[0] == 1
    iw, ih = info["inset_size"]
    pad = 2
    box = (slice(pad, pad + ih), slice(W - pad - iw, W - pad))
    a, b = with_inset[0].astype(int), without[0].astype(int)
    assert np.abs(a[box] - b[box]).mean() > 20.0  # the inset replaces the chase view there
    assert np.abs(a[H // 2 :] - b[H // 2 :]).mean() < 3.0  # the chase view elsewhere is the same
    # seated on the deck the child camera looks at the black-and-white marker from ~10 cm
    grey = a[box].mean(axis=2)
    assert (grey < 60).mean() > 0.1 and (grey > 190).mean() > 0.1


def test_render_rejects_a_trace_without_qpos(tmp_path: Path, cfg: SkydockConfig) -> None:
    from skydock.errors import InputFileError

    tr = small_trace()
    tr.qpos = None
    with pytest.raises(InputFileError, match="no qpos"):
        render_trace(tr, tmp_path / "x.mp4", cfg, width=W, height=H, progress=False)
    tr = small_trace()
    assert tr.qpos is not None
    tr.qpos[5, 2] = np.nan
    with pytest.raises(InputFileError, match="non-finite value at row 5"):
        render_trace(tr, tmp_path / "x.mp4", cfg, width=W, height=H, progress=False)
    assert not (tmp_path / "x.mp4").exists()


# ---------------------------------------------------------------------------- command line


def test_cli_renders_a_trace_into_a_run_folder(
    tmp_path: Path, trace_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = ["render", "--trace", str(trace_file), "--out", str(out), "--width", "96", "--height", "72"]
    argv += ["--fps", "5", "--max-seconds", "1", "--quiet"]
    rc, stdout, err = run(capsys, *argv)
    assert rc == 0 and err == "", err
    assert "6 frames" in stdout
    report = json.loads((out / "render.json").read_text())
    assert report["video"]["frames"] == 6 and report["video"]["path"] == "mission.mp4"
    assert report["source"]["trace"] == str(trace_file) and report["trace_meta"]["scenario"] == "test"
    assert (out / "mission.mp4").stat().st_size > 0 and (out / "config.toml").is_file()
    rc, _, err = run(capsys, *argv)  # no overwrite without --force
    assert rc == 2 and "--force" in one_error_line(err)
    rc, _, err = run(capsys, *argv, "--force")
    assert rc == 0, err


def test_cli_scenario_simulates_saves_the_trace_and_renders(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []

    def record_mission(cfg: SkydockConfig, scenario: str, seed: int, trial: int = 0) -> MissionTrace:
        calls.append((scenario, seed, trial))
        return small_trace(1.0)

    fake = types.ModuleType("skydock.mission.campaign")
    fake.record_mission = record_mission  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "skydock.mission.campaign", fake)
    out = tmp_path / "run"
    rc, _, err = run(
        capsys, "render", "--scenario", "near", "--seed", "7", "--trial", "3", "--out", str(out), "--width", "64",
        "--height", "48", "--fps", "4", "--quiet",
    )  # fmt: skip
    assert rc == 0, err
    assert calls == [("near", 7, 3)]
    saved = MissionTrace.load(out / "trace.npz")
    assert saved.qpos is not None and saved.qpos.shape == (21, 14)
    report = json.loads((out / "render.json").read_text())
    assert report["source"]["scenario"] == "near" and report["source"]["seed"] == 7
    assert report["video"]["frames"] == 5


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--trace", "{missing}"], "no such file"),
        (["--trace", "{garbage}"], "not a readable .npz"),
        (["--trace", "{noqpos}"], "no qpos"),
        (["--scenario", "far"], "unknown scenario 'far'"),
        ([], "exactly one source"),
        (["--trace", "{good}", "--scenario", "near"], "exactly one source"),
        (["--trace", "{good}", "--width", "161"], "width 161 px"),
        (["--trace", "{good}", "--height", "abc"], "--height 'abc'"),
        (["--trace", "{good}", "--fps", "0"], "fps"),
        (["--trace", "{good}", "--inset-fraction", "0.9"], "inset fraction"),
    ],
)
def test_cli_errors_are_one_line_exit_2(
    tmp_path: Path, trace_file: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    noqpos = small_trace()
    noqpos.qpos = None
    files = {
        "missing": str(tmp_path / "missing.npz"),
        "garbage": str(garbage),
        "noqpos": str(noqpos.save(tmp_path / "noqpos.npz")),
        "good": str(trace_file),
    }
    args = [a.format(**files) for a in argv]
    rc, _, err = run(capsys, "render", *args, "--out", str(tmp_path / "run"), "--quiet")
    assert rc == 2
    assert needle in one_error_line(err)
    assert not (tmp_path / "run" / "mission.mp4").exists()


@pytest.mark.slow
def test_render_a_simulated_mission(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("skydock.mission.campaign")
    out = tmp_path / "run"
    rc, _, err = run(
        capsys, "render", "--scenario", "near", "--seed", "0", "--out", str(out), "--width", "160", "--height", "120",
        "--fps", "4", "--no-shadows", "--no-antialias", "--quiet",
    )  # fmt: skip
    assert rc == 0, err
    trace = MissionTrace.load(out / "trace.npz")
    report = json.loads((out / "render.json").read_text())
    assert report["video"]["frames"] == frame_count(trace.t_s, 4)
    _, frames = read_video(out / "mission.mp4")
    assert frames.shape[0] == report["video"]["frames"]


def test_render_says_quiet_and_keeps_no_progress_as_a_hidden_alias(capsys: pytest.CaptureFixture[str]) -> None:
    """`--quiet` as on every other command; the old `--no-progress` still parses, but is not advertised."""
    from skydock.cli import build_parser

    parser = build_parser()
    base = ["render", "--scenario", "near", "--out", "x"]
    assert parser.parse_args([*base, "--quiet"]).quiet is True
    assert parser.parse_args([*base, "--no-progress"]).quiet is True
    assert parser.parse_args(base).quiet is False
    rc, text, _ = run(capsys, "render", "--help")
    assert rc == 0
    assert "--quiet" in text and "--no-progress" not in text
