"""Characterisation of the fiducial detector on rendered frames, and the fit of the statistical marker model.

:func:`characterize` renders child-camera frames of the deck with
:class:`~skydock.vision.render.FastRenderer`, reads them with
:class:`~skydock.autonomy.vision.detector.FiducialDetector` and measures, per condition bin, the
detection probability (Wilson 95 % interval) and the error of the measured gear-to-deck vector
against the truth. Two sets of frames:

* the sweep: ``frames`` random conditions, one per frame, a Latin hypercube (each of the swept
  quantities stratified into ``frames`` equal-probability strata, randomly paired) over
  camera height above the deck 0.3-3.5 m (along the deck normal); lateral offset of the camera
  from the marker centre 0-1.4 x h tan(horizontal half field of view) (1: the marker centre at the
  image's side edge for a level child, beyond 1: outside the image), in a uniform direction;
  carrier (deck) tilt 0-10 deg about a uniform horizontal axis; child tilt 0-5 deg likewise and a
  uniform yaw; child speed relative to the deck 0-1 m/s lateral (uniform direction) and -0.5..0.5 m/s
  vertical, over the exposure ``vision.camera.exposure_s`` (motion blur); illumination 0.3-2,
  log-uniform (above ~1.1 white saturates); sensor noise 0.5-4 x the configured read and shot noise,
  log-uniform; the child's shadow on the deck in half of the frames (the sun behind the child)
  and absent in the other half. Uniform directions and the shadow are drawn independently.
* the height grid (for the figures and as frames the fit has not seen): heights 0.3, 0.5, ..., 3.5 m,
  ``grid_per_height`` frames each at nominal conditions (level vehicles, hovering, nominal
  illumination and noise, shadow as configured), lateral offset 0-0.5 of the half field of view.

A frame whose marker cannot be fully inside the image (:meth:`FastRenderer.marker_in_frame`) is
not rendered: it is a miss with the reason "marker not fully in the image (geometric pre-check)".
The fit (:mod:`skydock.sensors.marker_fit`) uses the sweep's frames: a logistic detection
probability on the geometry features, sigma(d) = a + b d on the planar errors of the detections,
and their median as the constant bias.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.config import SkydockConfig, with_overrides
from skydock.errors import SkydockError
from skydock.evaluation.metrics import wilson_interval
from skydock.rng import SEED_SPACE_TUNE, component_rng
from skydock.sensors.marker_fit import (
    PAPER_CONSTANTS,
    FittedMarkerModel,
    fit_logistic,
    fit_noise_line,
    geometry_features,
)
from skydock.vision_config import FAMILIES

__all__ = [
    "GRID_HEIGHTS_M",
    "SWEEP_RANGES",
    "TYPICAL_GEOMETRY",
    "Characterization",
    "FrameRecords",
    "characterize",
    "comparison_markdown",
    "comparison_rows",
    "sample_conditions",
    "save_frames",
]

SWEEP_RANGES: dict[str, tuple[float, float]] = {
    "height_m": (0.3, 3.5),
    "lateral_frac": (0.0, 1.4),
    "carrier_tilt_deg": (0.0, 10.0),
    "child_tilt_deg": (0.0, 5.0),
    "speed_lateral_m_s": (0.0, 1.0),
    "speed_vertical_m_s": (-0.5, 0.5),
    "illumination": (0.3, 2.0),
    "noise_scale": (0.5, 4.0),
}
_LOG_UNIFORM = ("illumination", "noise_scale")
GRID_HEIGHTS_M: tuple[float, ...] = tuple(round(0.3 + 0.2 * k, 2) for k in range(17))
# the paper's terminal region (child 1.5-3.5 m above the deck, 0.3-1.8 m off it): its typical geometry for the
# fitted-vs-paper table: camera 1.5 m above the deck, marker 0.3 m off the optical axis, hovering, nominal light
TYPICAL_GEOMETRY: dict[str, float] = {"height_m": 1.5, "lateral_m": 0.3, "speed_m_s": 0.0, "illumination": 1.0}
PRECHECK_REASON = "marker not fully in the image (geometric pre-check)"


def _lhs(n: int, dims: int, rng: np.random.Generator) -> np.ndarray:
    """Latin hypercube in [0, 1)^dims: each column has one point in each of n equal strata, columns paired at random."""
    u = (np.arange(n)[:, None] + rng.random((n, dims))) / n
    for j in range(dims):
        u[:, j] = u[rng.permutation(n), j]
    return u


def sample_conditions(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """``n`` random frame conditions (the module doc's sweep): a Latin hypercube plus uniform directions."""
    names = list(SWEEP_RANGES)
    u = _lhs(n, len(names), rng)
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        lo, hi = SWEEP_RANGES[name]
        if name in _LOG_UNIFORM:
            out[name] = np.exp(math.log(lo) + u[:, j] * (math.log(hi) - math.log(lo)))
        else:
            out[name] = lo + u[:, j] * (hi - lo)
    for name in ("lateral_dir_rad", "carrier_tilt_dir_rad", "child_tilt_dir_rad", "yaw_rad", "speed_dir_rad"):
        out[name] = rng.uniform(-math.pi, math.pi, n)
    out["shadow"] = rng.random(n) < 0.5
    return out


def grid_conditions(per_height: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Nominal conditions at each of :data:`GRID_HEIGHTS_M`, ``per_height`` frames each."""
    h = np.repeat(np.array(GRID_HEIGHTS_M), per_height)
    n = h.size
    zeros = np.zeros(n)
    return {
        "height_m": h,
        "lateral_frac": rng.uniform(0.0, 0.5, n),
        "carrier_tilt_deg": zeros,
        "child_tilt_deg": zeros,
        "speed_lateral_m_s": zeros,
        "speed_vertical_m_s": zeros,
        "illumination": np.ones(n),
        "noise_scale": np.ones(n),
        "lateral_dir_rad": rng.uniform(-math.pi, math.pi, n),
        "carrier_tilt_dir_rad": zeros,
        "child_tilt_dir_rad": zeros,
        "yaw_rad": rng.uniform(-math.pi, math.pi, n),
        "speed_dir_rad": zeros,
        "shadow": np.ones(n, dtype=bool),
    }


def _axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about the unit ``axis`` (Rodrigues)."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * (K @ K)


def _tilt(angle_deg: float, dir_rad: float) -> np.ndarray:
    return _axis_angle(np.array([math.cos(dir_rad), math.sin(dir_rad), 0.0]), math.radians(angle_deg))


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _reason_class(reason: str) -> str:
    """A reason without its numbers (``"pose rejected (reprojection 2.31 px > 2 px)"`` -> ``"pose rejected"``)."""
    return reason.split(" (")[0].strip() if reason else ""


@dataclass
class FrameRecords:
    """Per-frame conditions, truth-derived features and detector results (arrays of one length)."""

    conditions: dict[str, np.ndarray]
    detected: np.ndarray  # (N,) bool: a pose was measured
    reason: list[str]  # why not ("" when detected)
    err_xy_m: np.ndarray  # (N, 2) measured - true gear->deck vector, world x, y; NaN when missed
    err_z_m: np.ndarray  # (N,)
    err_rot_deg: np.ndarray  # (N,) angle between the estimated and true marker attitude in the camera
    dist_m: np.ndarray  # (N,) camera optical centre to marker centre
    off_axis_rad: np.ndarray  # (N,) marker centre off the optical axis
    v_perp_m_s: np.ndarray  # (N,) marker velocity relative to the camera, across the line of sight
    v_along_m_s: np.ndarray  # (N,) ... along it
    rendered: np.ndarray  # (N,) bool: passed the geometric pre-check and was rendered
    render_s: float = 0.0
    detect_s: float = 0.0
    wall_s: float = 0.0

    @property
    def n(self) -> int:
        return int(self.detected.size)


def _photometric_variant(renderer: Any, illumination: float, noise_scale: float, shadow: bool) -> Any:
    """``renderer`` with another illumination, sensor noise and shadow (:meth:`FastRenderer.photometric_variant`).

    A frame drawn with ``shadow`` gets the child's shadow at ``vision.render.shadow_illumination``
    (1, the default, is no shadow: set it below 1 to characterise under a shadow).
    """
    cam = renderer.cfg.vision.camera
    return renderer.photometric_variant(
        illumination=illumination,
        read_noise_dn=noise_scale * cam.read_noise_dn,
        shot_noise_gain=noise_scale**2 * cam.shot_noise_gain,  # std sqrt(gain s) scales with noise_scale
        shadow_illumination=renderer.cfg.vision.render.shadow_illumination if shadow else 1.0,
    )


def run_frames(
    cfg: SkydockConfig,
    conditions: dict[str, np.ndarray],
    noise_rng: np.random.Generator,
    renderer: Any = None,
    detector: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> FrameRecords:
    """Render and detect one frame per condition row; the truth and the features of each frame."""
    from skydock.autonomy.vision.detector import FiducialDetector
    from skydock.vision.render import FastRenderer

    t_start = time.perf_counter()
    if renderer is None:
        renderer = FastRenderer(cfg)
    if detector is None:
        detector = FiducialDetector(cfg.vision, renderer.camera)
    mount = renderer.mount
    cam = renderer.camera
    exposure = cfg.vision.camera.exposure_s
    half_fov_x = math.radians(0.5 * cam.fovx_deg)
    R_D_M, p_D_M = renderer.R_D_M, renderer.p_D_M
    n = int(conditions["height_m"].size)
    detected = np.zeros(n, dtype=bool)
    rendered = np.zeros(n, dtype=bool)
    reasons = [""] * n
    err_xy = np.full((n, 2), np.nan)
    err_z = np.full(n, np.nan)
    err_rot = np.full(n, np.nan)
    dist = np.zeros(n)
    off = np.zeros(n)
    v_perp = np.zeros(n)
    v_along = np.zeros(n)
    t_render = t_detect = 0.0
    c = conditions
    for i in range(n):
        h = float(c["height_m"][i])
        r = float(c["lateral_frac"][i]) * h * math.tan(half_fov_x)
        phi = float(c["lateral_dir_rad"][i])
        R_W_D = _tilt(float(c["carrier_tilt_deg"][i]), float(c["carrier_tilt_dir_rad"][i]))
        R_W_B = _tilt(float(c["child_tilt_deg"][i]), float(c["child_tilt_dir_rad"][i])) @ _rot_z(float(c["yaw_rad"][i]))
        R_D_C = R_W_D.T @ R_W_B @ mount.R_B_C
        p_D_C = p_D_M + np.array([r * math.cos(phi), r * math.sin(phi), h])
        psi = float(c["speed_dir_rad"][i])
        v_D = float(c["speed_lateral_m_s"][i]) * np.array([math.cos(psi), math.sin(psi), 0.0])
        v_D[2] = float(c["speed_vertical_m_s"][i])
        # truth: the marker in the camera, its velocity relative to the camera, the gear -> deck-centre vector
        t_C = R_D_C.T @ (p_D_M - p_D_C)
        d = float(np.linalg.norm(t_C))
        dist[i] = d
        off[i] = math.acos(max(-1.0, min(1.0, t_C[2] / d)))
        v_C = -(R_D_C.T @ v_D)
        va = float(v_C @ t_C) / d
        v_along[i] = abs(va)
        v_perp[i] = math.sqrt(max(float(v_C @ v_C) - va * va, 0.0))
        if not renderer.marker_in_frame(R_D_C, p_D_C):
            reasons[i] = PRECHECK_REASON
            continue
        rendered[i] = True
        variant = _photometric_variant(
            renderer, float(c["illumination"][i]), float(c["noise_scale"][i]), bool(c["shadow"][i])
        )
        blur_px = cam.K[0, 0] * exposure * v_perp[i] / d
        t0 = time.perf_counter()
        if blur_px >= 0.25:  # a quarter pixel or more: average the poses over the exposure
            image = variant.render(R_D_C, p_D_C, noise_rng, p_D_C_end_m=p_D_C + exposure * v_D)
        else:  # less is invisible: one pose, at mid-exposure
            image = variant.render(R_D_C, p_D_C + 0.5 * exposure * v_D, noise_rng)
        t1 = time.perf_counter()
        m = detector.measure(image, 0.0, R_W_B, mount, R_W_D)
        t_detect += time.perf_counter() - t1
        t_render += t1 - t0
        if not m.valid:
            reasons[i] = _reason_class(m.reason) or "not detected"
        else:
            p_W_C = R_W_D @ (p_D_C + 0.5 * exposure * v_D)
            p_W_com = p_W_C - R_W_B @ mount.p_B_m
            e_true = -(p_W_com - np.array([0.0, 0.0, mount.gear_below_com_m]))  # deck centre at the world origin
            e = m.e_rel_W_m - e_true
            detected[i] = True
            err_xy[i] = e[:2]
            err_z[i] = e[2]
            R_C_M_true = R_D_C.T @ R_D_M
            cos_rot = 0.5 * (float(np.trace(m.pose.R_C_M.T @ R_C_M_true)) - 1.0)
            err_rot[i] = math.degrees(math.acos(max(-1.0, min(1.0, cos_rot))))
        if progress is not None and (i + 1) % 200 == 0:
            progress(i + 1, n)
    if progress is not None:
        progress(n, n)
    return FrameRecords(
        conditions=c,
        detected=detected,
        reason=reasons,
        err_xy_m=err_xy,
        err_z_m=err_z,
        err_rot_deg=err_rot,
        dist_m=dist,
        off_axis_rad=off,
        v_perp_m_s=v_perp,
        v_along_m_s=v_along,
        rendered=rendered,
        render_s=t_render,
        detect_s=t_detect,
        wall_s=time.perf_counter() - t_start,
    )


# ---------------------------------------------------------------------------------------------- statistics


def _error_stats(rec: FrameRecords, sel: np.ndarray) -> dict[str, Any]:
    """Pose-error statistics of the detected frames in ``sel`` (m, deg)."""
    ok = sel & rec.detected
    k = int(ok.sum())
    if k == 0:
        return {"detections": 0}
    exy = rec.err_xy_m[ok]
    planar = np.hypot(exy[:, 0], exy[:, 1])
    ez, er = rec.err_z_m[ok], rec.err_rot_deg[ok]
    return {
        "detections": k,
        "bias_x_m": float(exy[:, 0].mean()),
        "bias_y_m": float(exy[:, 1].mean()),
        "std_x_m": float(exy[:, 0].std(ddof=1)) if k > 1 else math.nan,
        "std_y_m": float(exy[:, 1].std(ddof=1)) if k > 1 else math.nan,
        "planar_median_m": float(np.median(planar)),
        "planar_p95_m": float(np.quantile(planar, 0.95)),
        "vertical_bias_m": float(ez.mean()),
        "vertical_std_m": float(ez.std(ddof=1)) if k > 1 else math.nan,
        "rotation_median_deg": float(np.median(er)),
        "rotation_p95_deg": float(np.quantile(er, 0.95)),
    }


def _bin_row(rec: FrameRecords, sel: np.ndarray, lo: float, hi: float) -> dict[str, Any]:
    n = int(sel.sum())
    k = int((sel & rec.detected).sum())
    ci = wilson_interval(k, n) if n else (math.nan, math.nan)
    row: dict[str, Any] = {
        "lo": float(lo),
        "hi": float(hi),
        "frames": n,
        "detected": k,
        "p_detect": k / n if n else math.nan,
        "ci95": [ci[0], ci[1]],
        "prechecked_out": int(sum(1 for i in np.flatnonzero(sel) if rec.reason[i] == PRECHECK_REASON)),
    }
    row.update(_error_stats(rec, sel))
    return row


def condition_tables(rec: FrameRecords, bins: int = 8) -> dict[str, list[dict[str, Any]]]:
    """Per swept quantity, equal-width bins over its range: frames, detections, p with Wilson CI, pose errors."""
    tables: dict[str, list[dict[str, Any]]] = {}
    for name, (lo, hi) in SWEEP_RANGES.items():
        x = rec.conditions[name]
        if name in _LOG_UNIFORM:
            edges = np.exp(np.linspace(math.log(lo), math.log(hi), bins + 1))
        else:
            edges = np.linspace(lo, hi, bins + 1)
        rows = []
        for j in range(bins):
            sel = (x >= edges[j]) & ((x < edges[j + 1]) | (j == bins - 1))
            rows.append(_bin_row(rec, sel, edges[j], edges[j + 1]))
        tables[name] = rows
    shadow = rec.conditions["shadow"]
    tables["shadow"] = [_bin_row(rec, ~shadow, 0, 0), _bin_row(rec, shadow, 1, 1)]
    return tables


def height_table(rec: FrameRecords) -> list[dict[str, Any]]:
    """The grid's frames per height (nominal conditions)."""
    h = rec.conditions["height_m"]
    return [_bin_row(rec, np.isclose(h, hv), hv, hv) | {"height_m": hv} for hv in np.unique(h)]


def reason_counts(rec: FrameRecords) -> dict[str, int]:
    return dict(Counter(r for r in rec.reason if r).most_common())


# ---------------------------------------------------------------------------------------------- fit


def model_geometry(model: FittedMarkerModel) -> dict[str, float]:
    """The camera and marker constants a fit's features are computed with."""
    return {
        "focal_px": model.focal_px,
        "marker_size_m": model.marker_size_m,
        "exposure_s": model.exposure_s,
        "fov_ref_deg": model.fov_ref_deg,
        "fov_diag_deg": model.fov_diag_deg,
    }


def record_features(rec: FrameRecords, fit_geometry: dict[str, float]) -> np.ndarray:
    """The fit's raw feature matrix of the frames in ``rec`` (their truth geometry and illumination)."""
    return geometry_features(
        rec.dist_m,
        rec.off_axis_rad,
        rec.v_perp_m_s,
        rec.v_along_m_s,
        rec.conditions["illumination"],
        **fit_geometry,
    )


def fit_marker_model(cfg: SkydockConfig, family: str, rec: FrameRecords) -> FittedMarkerModel:
    """Fit p_detect (logistic), sigma(d) and the constant bias to the sweep's frames."""
    cam = cfg.vision.camera
    from skydock.autonomy.vision.camera import CameraModel

    K = CameraModel.from_config(cam).K
    geom = {
        "focal_px": float(K[1, 1]),
        "marker_size_m": float(cfg.vision.fiducial.size_m),
        "exposure_s": float(cam.exposure_s),
        "fov_ref_deg": 0.5 * float(cam.fovy_deg),
        # the image corner's angle off the optical axis (principal point at the centre)
        "fov_diag_deg": math.degrees(math.atan(math.hypot(0.5 * cam.width_px, 0.5 * cam.height_px) / float(K[1, 1]))),
    }
    X = record_features(rec, geom)
    y = rec.detected.astype(np.float64)
    if y.sum() < 10 or (1.0 - y).sum() < 10:
        raise SkydockError(
            f"{family}: {int(y.sum())} detections in {y.size} frames: too few detections or misses to fit p_detect; "
            "use more --frames"
        )
    coef, mean, scale, info = fit_logistic(X, y)
    ok = rec.detected
    a, b, noise_rows = fit_noise_line(rec.dist_m[ok], rec.err_xy_m[ok])
    bias = np.median(rec.err_xy_m[ok], axis=0)
    ranges: dict[str, Any] = {k: list(v) for k, v in SWEEP_RANGES.items()}
    ranges["distance_m"] = [float(rec.dist_m.min()), float(rec.dist_m.max())]
    ranges["distance_detected_m"] = [float(rec.dist_m[ok].min()), float(rec.dist_m[ok].max())]
    model = FittedMarkerModel(
        family=family,
        coef=coef,
        feature_mean=mean,
        feature_scale=scale,
        focal_px=geom["focal_px"],
        marker_size_m=geom["marker_size_m"],
        exposure_s=geom["exposure_s"],
        fov_ref_deg=geom["fov_ref_deg"],
        fov_diag_deg=geom["fov_diag_deg"],
        noise_a_m=a,
        noise_b_m_per_m=b,
        bias_xy_m=bias,
        frames=rec.n,
        fitted_ranges=ranges,
    )
    p_hat = model.p_detect_features(X)
    summary = {
        "logistic": info,
        "observed_detection_rate": float(y.mean()),
        "predicted_detection_rate": float(p_hat.mean()),
        "noise_bins": noise_rows,
        "detections": int(ok.sum()),
        "outlier_fraction_5sigma": float(
            np.mean(np.hypot(*(rec.err_xy_m[ok] - bias).T) > 5.0 * model.noise_sigma_m(rec.dist_m[ok]))
        ),
    }
    return dataclasses.replace(model, summary=summary)


def _typical_p(model: FittedMarkerModel, height_m: float, lateral_m: float) -> float:
    d = math.hypot(height_m, lateral_m)
    off = math.atan2(lateral_m, height_m)
    return float(model.p_detect(np.array([d]), np.array([off]))[0])


def comparison_rows(model: FittedMarkerModel) -> list[dict[str, Any]]:
    """Fitted vs paper: dropout at the typical geometry and over height, noise at 1 m and 3 m, bias."""
    g = TYPICAL_GEOMETRY
    paper_drop = PAPER_CONSTANTS["dropout_prob"]
    paper_sigma = PAPER_CONSTANTS["noise_sigma_m"]
    rows: list[dict[str, Any]] = [
        {
            "quantity": f"dropout at the typical geometry (camera {g['height_m']:g} m above the deck, marker "
            f"{g['lateral_m']:g} m off axis, hovering, nominal light)",
            "fitted": 1.0 - _typical_p(model, g["height_m"], g["lateral_m"]),
            "paper": paper_drop,
            "unit": "1",
        }
    ]
    for h in (0.5, 1.0, 2.5, 3.5):
        rows.append(
            {
                "quantity": f"dropout, camera {h:g} m above the marker, on axis, hovering",
                "fitted": 1.0 - _typical_p(model, h, 0.0),
                "paper": paper_drop,
                "unit": "1",
            }
        )
    for d in (1.0, 3.0):
        rows.append(
            {
                "quantity": f"noise sigma per axis at {d:g} m",
                "fitted": float(model.noise_sigma_m(np.array([d]))[0]),
                "paper": paper_sigma,
                "unit": "m",
            }
        )
    rows.append({"quantity": "constant bias x", "fitted": float(model.bias_xy_m[0]), "paper": 0.0, "unit": "m"})
    rows.append({"quantity": "constant bias y", "fitted": float(model.bias_xy_m[1]), "paper": 0.0, "unit": "m"})
    return rows


def comparison_markdown(model: FittedMarkerModel) -> str:
    lines = ["| quantity | fitted | paper |", "|---|---:|---:|"]
    for r in comparison_rows(model):
        if r["unit"] == "m":
            lines.append(f"| {r['quantity']} | {100 * r['fitted']:.2f} cm | {100 * r['paper']:.2f} cm |")
        else:
            lines.append(f"| {r['quantity']} | {r['fitted']:.3f} | {r['paper']:.3f} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- driver


@dataclass
class Characterization:
    """Everything :func:`characterize` measured and fitted."""

    family: str
    seed: int
    sweep: FrameRecords
    grid: FrameRecords
    model: FittedMarkerModel
    timing: dict[str, float] = field(default_factory=dict)

    def metrics(self) -> dict[str, Any]:
        """The JSON-ready summary (per-condition tables, grid, reasons, fit, timing)."""
        return {
            "family": self.family,
            "seed": self.seed,
            "frames": {"sweep": self.sweep.n, "grid": self.grid.n, "total": self.sweep.n + self.grid.n},
            "sampling": {
                "sweep": "Latin hypercube over " + ", ".join(SWEEP_RANGES) + " (illumination and noise_scale "
                "log-uniform); directions, yaw and shadow (p = 0.5) independent uniform",
                "ranges": {k: list(v) for k, v in SWEEP_RANGES.items()},
                "grid_heights_m": list(GRID_HEIGHTS_M),
            },
            "detection_rate": {
                "sweep": float(self.sweep.detected.mean()),
                "sweep_ci95": list(wilson_interval(int(self.sweep.detected.sum()), self.sweep.n)),
                "sweep_rendered": float(self.sweep.detected[self.sweep.rendered].mean())
                if self.sweep.rendered.any()
                else math.nan,
                "grid": float(self.grid.detected.mean()),
            },
            "reasons": {"sweep": reason_counts(self.sweep), "grid": reason_counts(self.grid)},
            "conditions": condition_tables(self.sweep),
            "height_grid": height_table(self.grid),
            "pose_error_sweep": _error_stats(self.sweep, np.ones(self.sweep.n, dtype=bool)),
            "fit": {
                "model_file": "fitted_model.json",
                "comparison": comparison_rows(self.model),
                "summary": self.model.summary,
                "grid_predicted_vs_observed": self._grid_calibration(),
            },
            "timing": self.timing,
        }

    def _grid_calibration(self) -> list[dict[str, float]]:
        p = self.model.p_detect_features(record_features(self.grid, model_geometry(self.model)))
        h = self.grid.conditions["height_m"]
        out = []
        for hv in np.unique(h):
            sel = np.isclose(h, hv)
            out.append(
                {
                    "height_m": float(hv),
                    "observed": float(self.grid.detected[sel].mean()),
                    "predicted": float(p[sel].mean()),
                }
            )
        return out


def save_frames(result: Characterization, path: Any) -> None:
    """Every frame of the sweep and the grid (conditions, truth geometry, detected, reason, errors) as .npz."""
    import io

    from skydock.runio import write_bytes_atomic

    arrays: dict[str, np.ndarray] = {}
    for label, rec in (("sweep", result.sweep), ("grid", result.grid)):
        for k, v in rec.conditions.items():
            arrays[f"{label}/{k}"] = np.asarray(v)
        for k in (
            "detected",
            "err_xy_m",
            "err_z_m",
            "err_rot_deg",
            "dist_m",
            "off_axis_rad",
            "v_perp_m_s",
            "v_along_m_s",
            "rendered",
        ):
            arrays[f"{label}/{k}"] = getattr(rec, k)
        arrays[f"{label}/reason"] = np.array(rec.reason, dtype=str)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    write_bytes_atomic(path, buf.getvalue())


def characterize(
    cfg: SkydockConfig,
    family: str,
    frames: int,
    seed: int,
    grid_per_height: int = 60,
    progress: Callable[[str, int, int], None] | None = None,
) -> Characterization:
    """Render and detect ``frames`` random frames and the height grid for ``family``; fit the marker model.

    ``cfg``'s ``vision.fiducial.family`` is replaced by ``family``; everything else (marker size,
    camera, renderer) is used as configured.
    """
    if family not in FAMILIES:
        raise SkydockError(f"unknown fiducial family {family!r}; choose from {', '.join(FAMILIES)}")
    if frames < 1:
        raise SkydockError(f"frames {frames}: must be >= 1")
    from skydock.autonomy.vision.detector import FiducialDetector
    from skydock.vision.render import FastRenderer

    cfg = with_overrides(cfg, {"vision.fiducial.family": family})
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    renderer = FastRenderer(cfg)
    detector = FiducialDetector(cfg.vision, renderer.camera)
    t_setup = time.perf_counter() - t0
    name = f"vision/characterize/{family}"
    cond = sample_conditions(frames, component_rng(seed, "vision/characterize/conditions", SEED_SPACE_TUNE))
    grid = grid_conditions(grid_per_height, component_rng(seed, "vision/characterize/grid", SEED_SPACE_TUNE))

    def report(label: str) -> Callable[[int, int], None] | None:
        if progress is None:
            return None
        return lambda i, n: progress(label, i, n)

    sweep = run_frames(
        cfg, cond, component_rng(seed, name + "/noise", SEED_SPACE_TUNE), renderer, detector, report("sweep")
    )
    grid_rec = run_frames(
        cfg, grid, component_rng(seed, name + "/grid_noise", SEED_SPACE_TUNE), renderer, detector, report("grid")
    )
    t1 = time.perf_counter()
    model = fit_marker_model(cfg, family, sweep)
    t_fit = time.perf_counter() - t1
    total = sweep.n + grid_rec.n
    wall = time.perf_counter() - t0
    timing = {
        "setup_s": t_setup,
        "sweep_s": sweep.wall_s,
        "grid_s": grid_rec.wall_s,
        "fit_s": t_fit,
        "total_s": wall,
        "cpu_s": time.process_time() - cpu0,
        "render_s": sweep.render_s + grid_rec.render_s,
        "detect_s": sweep.detect_s + grid_rec.detect_s,
        "frames": total,
        "rendered_frames": int(sweep.rendered.sum() + grid_rec.rendered.sum()),
        "ms_per_frame": 1e3 * wall / total,
        "ms_per_rendered_frame_render": 1e3
        * (sweep.render_s + grid_rec.render_s)
        / max(1, int(sweep.rendered.sum() + grid_rec.rendered.sum())),
        "ms_per_rendered_frame_detect": 1e3
        * (sweep.detect_s + grid_rec.detect_s)
        / max(1, int(sweep.rendered.sum() + grid_rec.rendered.sum())),
    }
    return Characterization(family=family, seed=seed, sweep=sweep, grid=grid_rec, model=model, timing=timing)
