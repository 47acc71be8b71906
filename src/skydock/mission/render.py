"""An MP4 of one simulated mission: a chase view with the child's onboard camera as an inset.

:func:`render_trace` replays a :class:`~skydock.mission.trace.MissionTrace` in a one-pair
MuJoCo model built by :func:`skydock.sim.rigid.model.build_mjcf` (visual geoms on): for
every video frame it sets ``qpos`` (interpolated from the 20 Hz trace samples: position
linear, attitude normalised quaternion lerp on the short arc), calls ``mj_forward`` and
renders offscreen with :class:`mujoco.Renderer`. No dynamics run: the video shows exactly
the recorded states.

Each frame (the paper's video panels):

* the chase view, a free camera that follows the child (:class:`ChaseCamera`);
* top right, the child's downward camera ``child_cam0`` (the marker view of the terminal
  phase), ``inset_fraction`` of the frame width, same aspect ratio;
* top left, a text overlay: mission time, the carrier's and the child's phase
  (:data:`skydock.autonomy.mission.PHASE_NAMES`), the attempt number and the supervisor
  flags (gate open, ``q_C``, ``q_M``, docked, link up; lit when true);
* when the child is smaller than a few pixels in the chase view (far out on its sortie),
  a ring around it.

Offscreen OpenGL: the render path sets ``MUJOCO_GL=egl`` (``os.environ.setdefault``, so
an explicit ``MUJOCO_GL=osmesa`` or ``glfw`` wins) before it imports MuJoCo. Without a
GPU, EGL runs on Mesa's software rasteriser (llvmpipe). If MuJoCo was imported earlier in
the process with no ``MUJOCO_GL`` set, its GLFW context cannot open headless; the render
path then switches MuJoCo's offscreen context class to EGL.

Model-side additions made here, on a copy (:func:`build_render_model`): a gradient
skybox (the model has none, so the sky would be black) and an offscreen buffer at least
the video size. Text is drawn into the frame with a glyph atlas rasterised once by
matplotlib's Agg backend (DejaVu Sans Mono). The MP4 is H.264 (``libx264``, ``yuv420p``,
CRF 20, ``+faststart``) via ``imageio_ffmpeg.write_frames``, written to a temporary file
in the target folder and renamed (atomic).
"""

from __future__ import annotations

import contextlib
import inspect
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skydock.errors import InputFileError, SkydockError
from skydock.mission.trace import MissionTrace

if TYPE_CHECKING:
    from skydock.config import SkydockConfig

# Offscreen rendering without a display; set before MuJoCo is imported (an explicit MUJOCO_GL wins).
os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = [
    "QPOS_LAYOUT",
    "ChaseCamera",
    "GlyphAtlas",
    "build_render_model",
    "frame_count",
    "frame_times",
    "hold_samples",
    "interpolate_qpos",
    "render_trace",
    "validate_video_size",
]

# Columns of ``trace.qpos``: [carrier pos(3), quat wxyz(4), child pos(3), quat wxyz(4)].
QPOS_LAYOUT = {
    "carrier_pos": slice(0, 3),
    "carrier_quat": slice(3, 7),
    "child_pos": slice(7, 10),
    "child_quat": slice(10, 14),
}

MAX_VIDEO_SIDE_PX = 3840
MIN_VIDEO_SIDE_PX = 32
MAX_FPS = 240.0
NEAR_CLIP_M = 0.02  # near clipping plane of every view
SHADOW_HALF_WIDTH_M = 4.5  # half-width of the shadow frustum around the child
SHADOW_MAP_PX = 1024
LIGHT_MIN_HEIGHT_M = 30.0
LIGHT_DIRECTIONAL = 1  # mujoco.mjtLightType.mjLIGHT_DIRECTIONAL


# ---------------------------------------------------------------------------- sampling


def frame_count(t_s: np.ndarray, fps: float, max_seconds: float | None = None) -> int:
    """Number of video frames: one at ``t_s[0] + k / fps`` for every k up to the trace end (inclusive).

    ``max_seconds`` (s of mission time) cuts the video after that long.
    """
    duration = float(t_s[-1] - t_s[0])
    if max_seconds is not None:
        duration = min(duration, float(max_seconds))
    return math.floor(duration * fps + 1e-6) + 1


def frame_times(t_s: np.ndarray, fps: float, max_seconds: float | None = None) -> np.ndarray:
    """Mission times (s) of the video frames, ``t_s[0] + k / fps``, k = 0 .. :func:`frame_count` - 1."""
    return float(t_s[0]) + np.arange(frame_count(t_s, fps, max_seconds)) / float(fps)


def _bracket(t_s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index i of the sample at or before each t (clipped so i + 1 exists) and the fraction u in [0, 1] to i + 1."""
    n = t_s.shape[0]
    if n == 1:
        return np.zeros(t.shape, dtype=np.intp), np.zeros(t.shape)
    i = np.clip(np.searchsorted(t_s, t, side="right") - 1, 0, n - 2)
    u = np.clip((t - t_s[i]) / (t_s[i + 1] - t_s[i]), 0.0, 1.0)
    return i, u


def interpolate_qpos(t_s: np.ndarray, qpos: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``qpos`` (T, 14) sampled at ``t_s`` (s), evaluated at times ``t`` (s): (N, 14).

    Positions are interpolated linearly; each quaternion (wxyz) by normalised lerp on the
    short arc (the second sample's sign flipped where the two have a negative dot product),
    which at 20 Hz differs from slerp by far less than a pixel.
    """
    i, u = _bracket(t_s, t)
    if t_s.shape[0] == 1:
        return np.repeat(qpos[:1], t.shape[0], axis=0).astype(float)
    a, b = qpos[i].astype(float), qpos[i + 1].astype(float)
    w = u[:, None]
    out = a + w * (b - a)
    for key in ("carrier_quat", "child_quat"):
        s = QPOS_LAYOUT[key]
        qa, qb = a[:, s], b[:, s]
        sign = np.where(np.sum(qa * qb, axis=1, keepdims=True) < 0.0, -1.0, 1.0)
        q = (1.0 - w) * qa + w * sign * qb
        norm = np.linalg.norm(q, axis=1, keepdims=True)
        out[:, s] = q / np.where(norm > 0.0, norm, 1.0)
    return out


def hold_samples(t_s: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Zero-order hold: the last sample at or before each time ``t`` (s) (the first sample before ``t_s[0]``)."""
    i = np.clip(np.searchsorted(t_s, t, side="right") - 1, 0, t_s.shape[0] - 1)
    return values[i]


# ---------------------------------------------------------------------------- chase camera


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class ChaseCamera:
    """A free camera that follows the child and keeps the carrier in view while they are close.

    Framing, from the separation ``d = p_carrier_W - p_child_W`` (m, ENU):

    * look-at point ``p_child + o``, with the framing offset ``o = d * min(1/2, r_max / |d|)``:
      the midpoint of the pair while ``|d| <= 2 r_max``, then a point ``r_max`` from the
      child towards the carrier (the child stays in frame, the carrier may leave it);
    * distance ``max(d_min, (|o| + margin) / tan(fovy / 2))``: both vehicles fit while
      close, the camera zooms out as the child flies away (at most to frame ``r_max``);
    * azimuth: held while the pair is within ``near_m``; beyond ``far_m`` it turns to look
      across the separation (perpendicular to its horizontal direction, the side closer to
      the current view), so the two vehicles do not hide behind each other; blended with a
      smoothstep in between; elevation from ``elevation_near_deg`` to ``elevation_far_deg``
      on the same blend.

    The child's own position is used without lag; the framing offset, distance, azimuth and
    elevation follow their targets through a first-order low-pass of time constant
    ``time_const_s``, so cuts in the separation (release, capture) become smooth camera moves.
    Angles in degrees, MuJoCo's free-camera convention (azimuth about world z from +x,
    elevation negative looking down).
    """

    fovy_deg: float = 45.0
    min_distance_m: float = 4.5
    margin_m: float = 1.2
    frame_radius_max_m: float = 10.0
    near_m: float = 2.0
    far_m: float = 10.0
    azimuth0_deg: float = 135.0
    elevation_near_deg: float = -15.0
    elevation_far_deg: float = -28.0
    time_const_s: float = 0.8
    _state: dict[str, Any] = field(default_factory=dict, repr=False)

    def targets(self, p_carrier_W: np.ndarray, p_child_W: np.ndarray, azimuth_now_deg: float) -> dict[str, Any]:
        """Unsmoothed framing for one pair of positions (m, ENU): offset (3,), distance (m), azimuth, elevation (deg)."""
        d = np.asarray(p_carrier_W, float) - np.asarray(p_child_W, float)
        sep = float(np.linalg.norm(d))
        scale = min(0.5, self.frame_radius_max_m / sep) if sep > 1e-9 else 0.5
        offset = d * scale
        r = float(np.linalg.norm(offset))
        distance = max(self.min_distance_m, (r + self.margin_m) / math.tan(math.radians(0.5 * self.fovy_deg)))
        blend = _smoothstep((sep - self.near_m) / max(self.far_m - self.near_m, 1e-9))
        azimuth = azimuth_now_deg
        sep_h = float(np.hypot(d[0], d[1]))
        if blend > 0.0 and sep_h > 1e-6:
            phi = math.degrees(math.atan2(d[1], d[0]))
            perp = min((phi + 90.0, phi - 90.0), key=lambda a: abs(_wrap_deg(a - azimuth_now_deg)))
            azimuth = azimuth_now_deg + blend * _wrap_deg(perp - azimuth_now_deg)
        elevation = self.elevation_near_deg + blend * (self.elevation_far_deg - self.elevation_near_deg)
        return {"offset": offset, "distance": distance, "azimuth": azimuth, "elevation": elevation}

    def update(self, p_carrier_W: np.ndarray, p_child_W: np.ndarray, dt_s: float) -> dict[str, Any]:
        """Advance the camera by ``dt_s`` (s); returns lookat (3,), distance (m), azimuth and elevation (deg)."""
        st = self._state
        az_now = st.get("azimuth", self.azimuth0_deg)
        tgt = self.targets(p_carrier_W, p_child_W, az_now)
        if not st:  # first frame: start on target
            st.update(tgt)
        else:
            k = 1.0 - math.exp(-max(dt_s, 0.0) / self.time_const_s)
            st["offset"] = st["offset"] + k * (tgt["offset"] - st["offset"])
            st["distance"] += k * (tgt["distance"] - st["distance"])
            st["azimuth"] = _wrap_deg(az_now + k * _wrap_deg(tgt["azimuth"] - az_now))
            st["elevation"] += k * (tgt["elevation"] - st["elevation"])
        lookat = np.asarray(p_child_W, float) + st["offset"]
        return {"lookat": lookat, "distance": st["distance"], "azimuth": st["azimuth"], "elevation": st["elevation"]}

    @staticmethod
    def apply(view: dict[str, Any], cam: Any) -> None:
        """Copy a view from :meth:`update` into a free ``mujoco.MjvCamera``."""
        cam.lookat[:] = view["lookat"]
        cam.distance = float(view["distance"])
        cam.azimuth = float(view["azimuth"])
        cam.elevation = float(view["elevation"])


# ---------------------------------------------------------------------------- text


class GlyphAtlas:
    """Monospaced glyphs (printable ASCII) rasterised once by matplotlib's Agg backend; drawn into RGB frames.

    ``size_px`` is the font size in pixels; each character advances ``advance_px``, a line
    is ``line_px`` high.
    """

    def __init__(self, size_px: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.font_manager import FontProperties

        self.size_px = int(size_px)
        self.advance_px = max(1, round(0.602 * self.size_px))  # DejaVu Sans Mono: 1233/2048 em
        self.line_px = math.ceil(1.22 * self.size_px)
        baseline = round(0.93 * self.size_px)
        self._chars = [chr(c) for c in range(32, 127)]
        cell_w, cell_h = 2 * self.advance_px, self.line_px
        cols = 16
        rows = math.ceil(len(self._chars) / cols)
        fig = Figure(figsize=(cols * cell_w / 72.0, rows * cell_h / 72.0), dpi=72)
        fig.patch.set_facecolor("black")
        canvas = FigureCanvasAgg(fig)
        W, H = canvas.get_width_height()
        prop = FontProperties(family="DejaVu Sans Mono", size=self.size_px)
        for k, ch in enumerate(self._chars):
            x = (k % cols) * cell_w
            y = (k // cols) * cell_h + baseline
            fig.text(x / W, 1.0 - y / H, ch, fontproperties=prop, color="white", ha="left", va="baseline")
        canvas.draw()
        img = np.asarray(canvas.buffer_rgba())[..., 0].astype(np.float32) / 255.0
        self._glyphs: dict[str, np.ndarray] = {}
        for k, ch in enumerate(self._chars):
            x, y = (k % cols) * cell_w, (k // cols) * cell_h
            self._glyphs[ch] = img[y : y + cell_h, x : x + cell_w].copy()
        self._blank = np.zeros((cell_h, cell_w), np.float32)

    def width(self, text: str) -> int:
        """Pixel width of ``text`` on one line."""
        return len(text) * self.advance_px

    def mask(self, text: str) -> np.ndarray:
        """Coverage (0..1) of ``text`` on one line: (line_px, width + advance) float32."""
        out = np.zeros((self.line_px, self.width(text) + self.advance_px), np.float32)
        for k, ch in enumerate(text):
            g = self._glyphs.get(ch, self._glyphs["?"])
            x = k * self.advance_px
            np.maximum(out[:, x : x + g.shape[1]], g, out=out[:, x : x + g.shape[1]])
        return out

    def draw(self, frame: np.ndarray, x: int, y: int, text: str, color: Sequence[float] = (255, 255, 255)) -> int:
        """Blend ``text`` into ``frame`` (H, W, 3 uint8) with its top-left corner at pixel (x, y); returns the end x."""
        if not text:
            return x
        m = self.mask(text)
        H, W = frame.shape[:2]
        x0, y0 = max(x, 0), max(y, 0)
        x1, y1 = min(x + m.shape[1], W), min(y + m.shape[0], H)
        if x1 > x0 and y1 > y0:
            a = m[y0 - y : y1 - y, x0 - x : x1 - x, None]
            region = frame[y0:y1, x0:x1].astype(np.float32)
            frame[y0:y1, x0:x1] = (region * (1.0 - a) + np.asarray(color, np.float32) * a).astype(np.uint8)
        return x + self.width(text)


def _shade(frame: np.ndarray, x0: int, y0: int, x1: int, y1: int, factor: float = 0.45) -> None:
    """Darken a rectangle of ``frame`` (pixels, clipped) as a background for text."""
    H, W = frame.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    if x1 > x0 and y1 > y0:
        frame[y0:y1, x0:x1] = (frame[y0:y1, x0:x1].astype(np.float32) * factor).astype(np.uint8)


def _ring(frame: np.ndarray, cx: float, cy: float, radius: float, color: Sequence[int], thickness: float = 1.5) -> None:
    """Draw an anti-aliased-ish circle outline centred at pixel (cx, cy)."""
    H, W = frame.shape[:2]
    r_out = radius + thickness
    x0, x1 = max(int(cx - r_out) - 1, 0), min(int(cx + r_out) + 2, W)
    y0, y1 = max(int(cy - r_out) - 1, 0), min(int(cy + r_out) + 2, H)
    if x1 <= x0 or y1 <= y0:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    dist = np.hypot(xx - cx, yy - cy)
    a = np.clip(0.5 * thickness + 0.5 - np.abs(dist - radius), 0.0, 1.0)[..., None]
    region = frame[y0:y1, x0:x1].astype(np.float32)
    frame[y0:y1, x0:x1] = (region * (1.0 - a) + np.asarray(color, np.float32) * a).astype(np.uint8)


# ---------------------------------------------------------------------------- model and GL


def _import_mujoco() -> Any:
    """Import MuJoCo for offscreen rendering (``MUJOCO_GL=egl`` unless already set); see the module docstring."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    if os.environ.get("MUJOCO_GL", "").lower() == "egl" and sys.platform.startswith("linux"):
        try:  # MuJoCo imported before MUJOCO_GL was set picked GLFW, which cannot open without a display
            from mujoco.rendering.classic import gl_context

            if getattr(gl_context, "_MUJOCO_GL", "egl") != "egl":
                from mujoco.egl import GLContext

                gl_context.GLContext = GLContext
        except ImportError:  # another MuJoCo layout: leave its choice alone
            pass
    return mujoco


def build_render_model(cfg: SkydockConfig, width: int, height: int) -> Any:
    """One-pair ``MjModel`` as the mission world builds it, plus visual geoms, a skybox and a big enough buffer.

    The mission world's layout options of :func:`~skydock.sim.rigid.model.build_mjcf` (the
    carrier's landing gear, ``mission.spacing_m``) are passed where that function accepts
    them; the offscreen buffer is at least ``width`` x ``height`` (px); the near clip plane
    is ``NEAR_CLIP_M`` and the shadow map follows the child (:func:`follow_light`).
    """
    mujoco = _import_mujoco()
    from skydock.sim.rigid.model import build_mjcf, mjcf_assets
    from skydock.sim.rigid.vehicles import carrier_params, child_params

    options: dict[str, Any] = {}
    accepted = inspect.signature(build_mjcf).parameters
    if "ground_contact" in accepted:  # the mission world's model: the carrier's landing gear
        options["ground_contact"] = True
    spacing = getattr(getattr(cfg, "mission", None), "spacing_m", None)
    if "spacing_m" in accepted and spacing is not None:  # the mission world's ground-plane size
        options["spacing_m"] = float(spacing)
    xml = build_mjcf(
        1,
        carrier_params(cfg.rigid),
        child_params(cfg.rigid),
        cfg.rigid_world,
        cfg.timing.physics_dt_s,
        visuals=True,
        vision=cfg.vision,
        **options,
    )
    assets = mjcf_assets(cfg.vision)  # the deck's fiducial texture
    try:
        spec = mujoco.MjSpec.from_string(xml, assets=assets)
        spec.add_texture(
            name="render_sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=[0.50, 0.66, 0.88],
            rgb2=[0.92, 0.94, 0.98],
            width=256,
            height=256,
        )
        model = spec.compile()
    except (AttributeError, TypeError, ValueError):  # older MuJoCo without this MjSpec API: no skybox
        model = mujoco.MjModel.from_xml_string(xml, assets=assets)
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
    extent = float(model.stat.extent)
    model.vis.map.znear = NEAR_CLIP_M / extent  # the child camera sits ~0.1 m above the marker when seated
    model.vis.map.shadowclip = SHADOW_HALF_WIDTH_M / extent  # see follow_light
    model.vis.quality.shadowsize = SHADOW_MAP_PX
    return model


def follow_light(model: Any, p_W_m: np.ndarray) -> None:
    """Centre the first directional light's shadow map on ``p_W_m`` (m, ENU); call before ``mj_forward``.

    A directional light lights the same from anywhere; its position only places the
    orthographic shadow frustum (``SHADOW_HALF_WIDTH_M`` either side). A small frustum
    that follows the child gives sharp shadows of the child (and of the stack, while the
    child is on or near the deck) without the acne a scene-wide shadow map shows on the
    far ground.
    """
    directional = (
        np.asarray(model.light_type) == LIGHT_DIRECTIONAL
        if hasattr(model, "light_type")
        else np.asarray(model.light_directional).astype(bool)  # MuJoCo < 3.3
    )
    for j in range(int(model.nlight)):
        if directional[j]:
            model.light_pos[j] = (p_W_m[0], p_W_m[1], max(LIGHT_MIN_HEIGHT_M, float(p_W_m[2]) + 10.0))
            return


def _qpos_adr(model: Any, joint: str) -> int:
    return int(model.jnt_qposadr[model.joint(joint).id])


def _check_layout(model: Any) -> None:
    """The trace's qpos layout is the model's: carrier0 free joint at 0, child0 free joint at 7."""
    if model.nq != 14 or _qpos_adr(model, "carrier0_free") != 0 or _qpos_adr(model, "child0_free") != 7:
        raise SkydockError(
            f"render model: qpos layout (nq={model.nq}) is not [carrier0 free joint, child0 free joint]; "
            "the trace cannot be replayed in it"
        )


# ---------------------------------------------------------------------------- video file


def validate_video_size(width: int, height: int, fps: float, inset_fraction: float) -> None:
    """Raise :class:`SkydockError` (one line) unless the size, frame rate and inset are usable."""
    for name, v in (("width", width), ("height", height)):
        if not (MIN_VIDEO_SIDE_PX <= v <= MAX_VIDEO_SIDE_PX) or v % 2:
            raise SkydockError(
                f"video {name} {v} px: must be an even number from {MIN_VIDEO_SIDE_PX} to {MAX_VIDEO_SIDE_PX} (H.264 yuv420p)"
            )
    if not (math.isfinite(fps) and 1.0 <= fps <= MAX_FPS):
        raise SkydockError(f"video fps {fps}: must be from 1 to {MAX_FPS:g}")
    if not (0.0 <= inset_fraction <= 0.5):
        raise SkydockError(f"inset fraction {inset_fraction}: must be from 0 (no inset) to 0.5 of the frame width")


def _check_trace(trace: MissionTrace) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, qpos)`` of a replayable trace, or an :class:`InputFileError` naming what is wrong."""
    if trace.qpos is None:
        raise InputFileError("mission trace has no qpos (MuJoCo state) to replay")
    trace.check()
    t_s = np.asarray(trace.t_s, float)
    qpos = np.asarray(trace.qpos, float)
    if t_s.ndim != 1 or t_s.shape[0] == 0:
        raise InputFileError("mission trace: t_s is empty")
    if not np.all(np.isfinite(t_s)) or np.any(np.diff(t_s) <= 0.0):
        raise InputFileError("mission trace: t_s is not finite and strictly increasing")
    if not np.all(np.isfinite(qpos)):
        row = int(np.flatnonzero(~np.all(np.isfinite(qpos), axis=1))[0])
        raise InputFileError(f"mission trace: qpos has a non-finite value at row {row} (t = {t_s[row]:.2f} s)")
    return t_s, qpos


def _phase_name(value: int) -> str:
    from skydock.autonomy.mission import PHASE_NAMES

    return PHASE_NAMES[value] if 0 <= value < len(PHASE_NAMES) else f"phase {value}"


FLAG_LABELS = (("gate_open", "gate"), ("q_child", "qC"), ("q_carrier", "qM"), ("q_dock", "dock"), ("link_up", "link"))


def _atomic_video_path(out_path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{out_path.stem}.", suffix=".tmp.mp4", dir=out_path.parent)
    os.close(fd)
    return Path(tmp)


# ---------------------------------------------------------------------------- overlay

WHITE, GREY, GREEN, ORANGE, LIGHT_GREY = (
    (255, 255, 255),
    (150, 150, 150),
    (110, 235, 110),
    (255, 150, 40),
    (225, 225, 225),
)


@dataclass
class _Projector:
    """Pinhole projection of the chase view (MuJoCo's free camera after ``update_scene``): world point -> pixel."""

    pos: np.ndarray
    forward: np.ndarray
    up: np.ndarray
    right: np.ndarray
    tan_half_fovy: float
    width: int
    height: int

    @classmethod
    def from_scene(cls, scene: Any, fovy_deg: float, width: int, height: int) -> _Projector:
        c = scene.camera[0]
        fwd, up = np.asarray(c.forward, float), np.asarray(c.up, float)
        return cls(
            np.asarray(c.pos, float), fwd, up, np.cross(fwd, up), math.tan(math.radians(0.5 * fovy_deg)), width, height
        )

    def __call__(self, p_W_m: np.ndarray) -> tuple[float, float, float]:
        """Pixel (x right, y down) and depth (m) of ``p_W_m``; the pixel is meaningless when depth <= 0."""
        rel = np.asarray(p_W_m, float) - self.pos
        depth = float(rel @ self.forward)
        d = depth if depth > 1e-6 else 1e-6
        aspect = self.width / self.height
        x = 0.5 * self.width * (1.0 + float(rel @ self.right) / (d * self.tan_half_fovy * aspect))
        y = 0.5 * self.height * (1.0 - float(rel @ self.up) / (d * self.tan_half_fovy))
        return x, y, depth

    def radius_px(self, radius_m: float, depth: float) -> float:
        return radius_m / (max(depth, 1e-6) * self.tan_half_fovy) * 0.5 * self.height

    def to_border(self, p_W_m: np.ndarray, margin_px: float) -> tuple[float, float]:
        """The frame-border point (px) in the direction of an off-screen (or behind-camera) point."""
        rel = np.asarray(p_W_m, float) - self.pos
        dx, dy = float(rel @ self.right), -float(rel @ self.up)
        if float(rel @ self.forward) > 1e-6:
            x, y, _ = self(p_W_m)
            dx, dy = x - 0.5 * self.width, y - 0.5 * self.height
        n = math.hypot(dx, dy) or 1.0
        dx, dy = dx / n, dy / n
        hx, hy = 0.5 * self.width - margin_px, 0.5 * self.height - margin_px
        s = min(hx / abs(dx) if abs(dx) > 1e-9 else math.inf, hy / abs(dy) if abs(dy) > 1e-9 else math.inf)
        return 0.5 * self.width + s * dx, 0.5 * self.height + s * dy


def _label(frame: np.ndarray, font: GlyphAtlas, x: float, y: float, text: str, color: Sequence[int]) -> None:
    """Shaded one-line label with its top-left corner near pixel (x, y), kept inside the frame."""
    H, W = frame.shape[:2]
    tx = int(min(max(x, 2), W - font.width(text) - 4))
    ty = int(min(max(y, 2), H - font.line_px - 2))
    _shade(frame, tx - 1, ty, tx + font.width(text) + 2, ty + font.line_px, 0.55)
    font.draw(frame, tx, ty, text, color)


def _mark_vehicles(
    frame: np.ndarray,
    proj: _Projector,
    font: GlyphAtlas,
    p_carrier: np.ndarray,
    p_child: np.ndarray,
    radii_m: tuple[float, float],
) -> None:
    """Ring the child when it is only a few pixels across; point at the carrier when it is small or off-screen."""
    H, W = frame.shape[:2]
    small_px = max(6.0, 0.025 * H)
    ring_px = max(5.0, 0.02 * H)
    cx, cy, depth = proj(p_child)
    r = proj.radius_px(radii_m[1], depth)
    if depth > 0.1 and r < small_px and -r <= cx <= W + r and -r <= cy <= H + r:
        _ring(frame, cx, cy, max(r + 3.0, ring_px), ORANGE)
    sep = float(np.linalg.norm(p_carrier - p_child))
    mx, my, mdepth = proj(p_carrier)
    mr = proj.radius_px(radii_m[0], mdepth)
    inside = mdepth > 0.1 and 0 <= mx < W and 0 <= my < H
    if inside and mr < small_px:
        _ring(frame, mx, my, max(mr + 3.0, ring_px), LIGHT_GREY)
        _label(frame, font, mx + ring_px + 2, my - 0.5 * font.line_px, f"carrier {sep:.0f} m", LIGHT_GREY)
    elif not inside:
        margin = ring_px + 2
        bx, by = proj.to_border(p_carrier, margin)
        _ring(frame, bx, by, ring_px, LIGHT_GREY)
        text = f"carrier {sep:.0f} m"
        lx = bx - font.width(text) - ring_px - 4 if bx > 0.5 * W else bx + ring_px + 4
        _label(frame, font, lx, by - 0.5 * font.line_px, text, LIGHT_GREY)


def _status_lines(
    t_s: float, sep_m: float, carrier_phase: int, child_phase: int, attempt: int | None, flags: dict[str, bool]
) -> list[list[tuple[str, tuple[int, int, int]]]]:
    """The overlay's text: time, separation, attempt; both phases; the supervisor flags (lit when true)."""
    head = f"t {t_s:6.1f} s  sep {sep_m:5.1f} m"
    if attempt:
        head += f"  attempt {attempt}"
    lines = [
        [(head, WHITE)],
        [(f"carrier {_phase_name(carrier_phase)}", WHITE)],
        [(f"child   {_phase_name(child_phase)}", WHITE)],
    ]
    if flags:
        lines.append([(label + " ", GREEN if flags[key] else GREY) for key, label in FLAG_LABELS if key in flags])
    return lines


def _draw_status(
    frame: np.ndarray, font: GlyphAtlas, pad: int, lines: list[list[tuple[str, tuple[int, int, int]]]]
) -> None:
    text_w = max(sum(font.width(s) for s, _ in line) for line in lines)
    _shade(frame, pad - 2, pad - 2, pad + text_w + 2, pad + len(lines) * font.line_px + 2)
    for j, line in enumerate(lines):
        x = pad
        for s, color in line:
            x = font.draw(frame, x, pad + j * font.line_px, s, color)


def _paste_inset(frame: np.ndarray, img: np.ndarray, font: GlyphAtlas, pad: int) -> None:
    """Put the child-camera image in the top-right corner with a white border and a label."""
    W = frame.shape[1]
    h, w = img.shape[:2]
    x0, y0 = W - pad - w, pad
    b = 1 if W < 480 else 2
    frame[max(y0 - b, 0) : y0 + h + b, max(x0 - b, 0) : min(x0 + w + b, W)] = 255
    frame[y0 : y0 + h, x0 : x0 + w] = img
    label = "child cam"
    if font.line_px + 2 < h and font.width(label) + 4 < w:
        _shade(frame, x0, y0 + h - font.line_px, x0 + font.width(label) + 4, y0 + h)
        font.draw(frame, x0 + 2, y0 + h - font.line_px, label, WHITE)


# ---------------------------------------------------------------------------- render


def _per_frame(trace: MissionTrace, t_s: np.ndarray, t_frames: np.ndarray) -> dict[str, Any]:
    """Phases, flags and attempt held at each frame time (flags of the wrong length are ignored)."""
    out: dict[str, Any] = {
        "carrier_phase": hold_samples(t_s, np.asarray(trace.carrier.phase).astype(int), t_frames),
        "child_phase": hold_samples(t_s, np.asarray(trace.child.phase).astype(int), t_frames),
        "flags": {},
        "attempt": None,
    }
    for key, _ in FLAG_LABELS:
        arr = trace.flags.get(key)
        if arr is not None and np.asarray(arr).shape == t_s.shape:
            out["flags"][key] = hold_samples(t_s, np.asarray(arr).astype(bool), t_frames)
    arr = trace.flags.get("attempt")
    if arr is not None and np.asarray(arr).shape == t_s.shape:
        out["attempt"] = hold_samples(t_s, np.asarray(arr).astype(int), t_frames)
    return out


def _open_renderer(mujoco: Any, model: Any, height: int, width: int) -> Any:
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as exc:  # GL context errors come in many types
        first = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise SkydockError(
            f"cannot open an offscreen OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {first}"
        ) from None


def _vehicle_radii_m(cfg: SkydockConfig) -> tuple[float, float]:
    """Radius (m) of each vehicle's footprint seen from above (motor axis plus propeller radius): carrier, child."""
    from skydock.sim.rigid.vehicles import carrier_params, child_params

    out = []
    for p in (carrier_params(cfg.rigid), child_params(cfg.rigid)):
        out.append(float(np.max(np.linalg.norm(np.asarray(p.rotor_pos_B_m)[:, :2], axis=1)) + 0.5 * p.prop_diameter_m))
    return out[0], out[1]


def render_trace(
    trace: MissionTrace,
    out_path: str | Path,
    cfg: SkydockConfig,
    *,
    width: int = 640,
    height: int = 480,
    fps: float = 30,
    inset_fraction: float = 0.3,
    progress: bool = True,
    max_seconds: float | None = None,
    shadows: bool = True,
    antialias: bool = True,
    camera: ChaseCamera | None = None,
) -> dict[str, Any]:
    """Render ``trace`` to an H.264 MP4 at ``out_path`` (atomic); returns what was written and how fast.

    ``width`` x ``height`` (px, even), ``fps`` video frames per second of mission time,
    ``inset_fraction`` the child-camera inset's width over the frame width (0: no inset),
    ``max_seconds`` (s) renders only the start of the mission, ``shadows`` the chase view's
    shadows (the inset has none), ``antialias`` 4x multisampling (off: jagged edges, 1.5-2.5x
    faster in software rendering), ``camera`` the chase camera's framing parameters (a
    fresh :class:`ChaseCamera` by default).

    Returned dict: ``frames``, ``seconds`` (video length, frames / fps), ``fps``, ``size``
    [width, height], ``inset_size`` [w, h] or None, ``trace_seconds``, ``shadows``, ``antialias``,
    ``wall_s`` (model build, render and encode), ``render_fps`` (frames per wall-clock
    second), ``mujoco_gl``, ``path``.
    """
    validate_video_size(width, height, fps, inset_fraction)
    if max_seconds is not None and not (math.isfinite(max_seconds) and max_seconds >= 0.0):
        raise SkydockError(f"max seconds {max_seconds}: must be a finite number >= 0")
    t_s, qpos = _check_trace(trace)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)

    mujoco = _import_mujoco()
    import imageio_ffmpeg

    from skydock.progress import progress_bar

    wall0 = time.perf_counter()
    model = build_render_model(cfg, width, height)
    _check_layout(model)
    if not antialias:
        model.vis.quality.offsamples = 0
    data = mujoco.MjData(model)
    carrier_body, child_body = model.body("carrier0").id, model.body("child0").id

    inset_w = inset_h = 0
    if inset_fraction > 0.0:
        inset_w = max(16, 2 * round(0.5 * inset_fraction * width))
        inset_h = max(12, 2 * round(0.5 * inset_w * height / width))
    chase = _open_renderer(mujoco, model, height, width)
    inset = _open_renderer(mujoco, model, inset_h, inset_w) if inset_w else None
    chase.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
    if inset is not None:
        inset.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    opt = mujoco.MjvOption()
    opt.sitegroup[:] = 0  # range-sensor sites would show as spheres in the child's camera

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    chase_cam = camera or ChaseCamera()
    chase_cam.fovy_deg = float(model.vis.global_.fovy)

    t_frames = frame_times(t_s, fps, max_seconds)
    q_frames = interpolate_qpos(t_s, qpos, t_frames)
    held = _per_frame(trace, t_s, t_frames)
    font = GlyphAtlas(max(8, round(height / 30)))
    pad = max(2, round(0.012 * width))
    radii = _vehicle_radii_m(cfg)

    tmp = _atomic_video_path(out_path)
    writer = imageio_ffmpeg.write_frames(
        str(tmp),
        (width, height),
        fps=float(fps),
        codec="libx264",
        quality=6,  # CRF 20
        macro_block_size=2,
        pix_fmt_out="yuv420p",
        ffmpeg_log_level="error",
        output_params=["-movflags", "+faststart"],
    )
    n = t_frames.shape[0]
    dt = 1.0 / float(fps)
    bar = progress_bar(total=n, unit="frame", desc="render", enabled=progress)
    try:
        writer.send(None)  # start ffmpeg
        for k in range(n):
            data.qpos[:] = q_frames[k]
            data.qvel[:] = 0.0
            follow_light(model, q_frames[k, QPOS_LAYOUT["child_pos"]])
            mujoco.mj_forward(model, data)
            p_carrier, p_child = data.xpos[carrier_body].copy(), data.xpos[child_body].copy()
            ChaseCamera.apply(chase_cam.update(p_carrier, p_child, dt), cam)
            chase.update_scene(data, camera=cam, scene_option=opt)
            frame = chase.render().copy()
            proj = _Projector.from_scene(chase.scene, chase_cam.fovy_deg, width, height)
            _mark_vehicles(frame, proj, font, p_carrier, p_child, radii)
            if inset is not None:
                inset.update_scene(data, camera="child_cam0", scene_option=opt)
                _paste_inset(frame, inset.render(), font, pad)
            lines = _status_lines(
                float(t_frames[k]),
                float(np.linalg.norm(p_carrier - p_child)),
                int(held["carrier_phase"][k]),
                int(held["child_phase"][k]),
                None if held["attempt"] is None else int(held["attempt"][k]),
                {key: bool(v[k]) for key, v in held["flags"].items()},
            )
            _draw_status(frame, font, pad, lines)
            writer.send(np.ascontiguousarray(frame))
            bar.update(1)
        writer.close()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out_path)
    except BaseException:
        with contextlib.suppress(Exception):  # ffmpeg may have failed already: report the first error
            writer.close()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        bar.close()
        chase.close()
        if inset is not None:
            inset.close()
    wall = time.perf_counter() - wall0
    return {
        "path": str(out_path),
        "frames": int(n),
        "seconds": n / float(fps),
        "fps": float(fps),
        "size": [int(width), int(height)],
        "inset_size": [inset_w, inset_h] if inset_w else None,
        "trace_seconds": float(t_s[-1] - t_s[0]),
        "shadows": bool(shadows),
        "antialias": bool(antialias),
        "wall_s": wall,
        "render_fps": n / wall if wall > 0 else float("nan"),
        "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
    }
