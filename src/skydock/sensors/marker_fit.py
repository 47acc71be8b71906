"""The fitted statistical marker model: detection probability and noise fitted to the real detector's frames.

``skydock vision characterize`` renders camera frames over a sweep of geometry and conditions,
runs the fiducial detector on them and fits this model (``sensors.marker.model = "fitted"``):

* detection probability per frame, a logistic regression on features that every simulator can
  compute from its state (camera-to-marker vector, camera axis, relative velocity):

  - ``log2_size_px``: log2 of the marker's apparent side, size_m * f_px / distance (px);
  - ``log2_size_px_sq``, ``log2_size_px_cu``: its square and cube (a cubic logit in log size: the
    decoder's cliff below a few pixels per module is steeper than a quadratic allows; the held-out
    height grid's log-loss fell from 0.34 to 0.27 on a QR run);
  - ``edge_margin_deg``: min(0, fov_ref - (off-axis angle + the marker's angular half-diagonal))
    in degrees, fov_ref the camera's vertical half field of view: 0 while the whole marker fits
    inside the image's inscribed cone, negative as it leaves the image;
  - ``edge_margin_diag_deg``: the same against the half field of view of the image diagonal
    (negative: the marker cannot be inside the image at any yaw); with the first, a piecewise-linear
    logit between the inscribed and the circumscribed cone (the simulators do not know the
    marker's rotation in the image);
  - ``blur_px``: image-plane motion during the exposure, f_px * exposure_s * |v_perp| / distance
    plus the scale change of the marker's half side, (size_px / 2) * exposure_s * |v_along| / distance;
  - ``log_illum`` and ``log_illum_sq``: natural log of the scene illumination (1 nominal) and its
    square (dark and saturated frames both fail).

  Features are standardised with the fit's mean and scale (stored) before the coefficients apply.
* planar noise std as a function of the camera-to-marker distance, sigma(d) = a + b d (m),
  least squares on the per-distance-bin std of the planar error (per axis, 4-sigma clipped: the
  Gaussian core; the fraction of gross outliers is reported in the summary);
* a constant planar bias (median planar error per axis, m).

The frame rate, latency and bias walk stay the paper's (the fit is of the detector; latency
is the pipeline's). The JSON file carries a schema version, the family, the feature definitions,
the coefficients, the ranges it was fitted on, the frame count and the paper's constants.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from skydock.errors import InputFileError, SkydockError

FIT_SCHEMA_VERSION = 1
FIT_KIND = "skydock.marker_fit"
FEATURES: tuple[str, ...] = (
    "log2_size_px",
    "log2_size_px_sq",
    "log2_size_px_cu",
    "edge_margin_deg",
    "edge_margin_diag_deg",
    "blur_px",
    "log_illum",
    "log_illum_sq",
)
FEATURE_DOC: dict[str, str] = {
    "log2_size_px": "log2(size_m * focal_px / distance_m): the marker's apparent side in px",
    "log2_size_px_sq": "log2_size_px squared",
    "log2_size_px_cu": "log2_size_px cubed",
    "edge_margin_deg": "min(0, fov_ref_deg - (off_axis_deg + atan(size_m / sqrt(2) / distance_m) in deg))",
    "edge_margin_diag_deg": "min(0, fov_diag_deg - (off_axis_deg + atan(size_m / sqrt(2) / distance_m) in deg))",
    "blur_px": "focal_px * exposure_s * |v_perp| / distance_m + (size_px / 2) * exposure_s * |v_along| / distance_m",
    "log_illum": "ln(illumination), 1 = nominal exposure",
    "log_illum_sq": "log_illum squared",
}
PAPER_CONSTANTS: dict[str, float] = {
    "dropout_prob": 0.15,
    "noise_sigma_m": 0.015,
    "bias_walk_sigma_m_s": 0.005,
    "latency_min_steps": 1,
    "latency_max_steps": 8,
}


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # overflow-free logistic


def geometry_features(
    dist_m: np.ndarray,
    off_axis_rad: np.ndarray | float,
    v_perp_m_s: np.ndarray | float,
    v_along_m_s: np.ndarray | float,
    illumination: np.ndarray | float,
    *,
    focal_px: float,
    marker_size_m: float,
    exposure_s: float,
    fov_ref_deg: float,
    fov_diag_deg: float,
) -> np.ndarray:
    """The raw feature matrix (N, len(FEATURES)) from the camera-to-marker geometry (see the module doc)."""
    d = np.maximum(np.asarray(dist_m, dtype=np.float64), 1e-6)
    size_px = marker_size_m * focal_px / d
    log_size = np.log2(size_px)
    half_diag = np.arctan(marker_size_m / math.sqrt(2.0) / d)
    extent_deg = np.degrees(np.asarray(off_axis_rad) + half_diag)
    margin = np.minimum(0.0, fov_ref_deg - extent_deg)
    margin_diag = np.minimum(0.0, fov_diag_deg - extent_deg)
    blur = focal_px * exposure_s * np.abs(v_perp_m_s) / d + 0.5 * size_px * exposure_s * np.abs(v_along_m_s) / d
    log_il = np.log(np.broadcast_to(np.maximum(np.asarray(illumination, dtype=np.float64), 1e-6), d.shape))
    return np.stack([log_size, log_size**2, log_size**3, margin, margin_diag, blur, log_il, log_il**2], axis=-1)


def fit_logistic(
    X: np.ndarray, y: np.ndarray, ridge: float = 1e-4, max_iter: int = 100, tol: float = 1e-10
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, float]]:
    """Maximum-likelihood logistic regression by Newton's method (IRLS) with a small ridge on the slopes.

    ``X`` (N, F) raw features, ``y`` (N,) 0/1. Returns ``(coef, mean, scale, info)``: ``coef``
    (F + 1,) intercept first, for the features standardised by ``(X - mean) / scale``; ``info``
    holds the iterations and the mean log-loss. The ridge keeps the Newton step defined when a
    feature separates the classes (e.g. frames out of view are never detected).
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale < 1e-12] = 1.0
    Z = np.column_stack([np.ones(len(X)), (X - mean) / scale])
    n, k = Z.shape
    pen = np.full(k, ridge * n)
    pen[0] = 0.0

    def objective(b: np.ndarray) -> float:
        eta = Z @ b
        # log(1 + exp(eta)) - y eta, stable
        return float(np.sum(np.logaddexp(0.0, eta) - y * eta) + 0.5 * np.sum(pen * b * b))

    beta = np.zeros(k)
    beta[0] = math.log((y.mean() + 1e-9) / (1.0 - y.mean() + 1e-9))
    obj = objective(beta)
    iterations = 0
    for iterations in range(1, max_iter + 1):  # noqa: B007 - the count is reported
        p = _sigmoid(Z @ beta)
        w = p * (1.0 - p)
        grad = Z.T @ (y - p) - pen * beta
        hess = (Z * w[:, None]).T @ Z + np.diag(pen) + 1e-9 * np.eye(k)
        step = np.linalg.solve(hess, grad)
        t = 1.0
        while True:  # backtracking: Newton on a convex objective, halve until it decreases
            cand = beta + t * step
            cand_obj = objective(cand)
            if cand_obj <= obj or t < 1e-6:
                break
            t *= 0.5
        beta, prev = cand, obj
        obj = cand_obj
        if abs(prev - obj) <= tol * max(1.0, abs(obj)):
            break
    p = _sigmoid(Z @ beta)
    eps = 1e-12
    logloss = float(-np.mean(y * np.log(p + eps) + (1.0 - y) * np.log(1.0 - p + eps)))
    return beta, mean, scale, {"iterations": iterations, "mean_log_loss": logloss}


def robust_sigma(x: np.ndarray) -> float:
    """Normal-consistent std from the median absolute deviation (outliers, e.g. a flipped pose, do not dominate)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return math.nan
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def clipped_sigma(x: np.ndarray, k: float = 4.0, iterations: int = 10) -> float:
    """Std after iterative ``k``-sigma clipping about the median: the Gaussian core of a heavy-tailed error.

    The detector's planar errors are mostly Gaussian-like with a few gross outliers (a wrong corner,
    the mirror pose of IPPE): a plain std is dominated by those, the MAD underestimates the
    shoulders; clipping at 4 sigma keeps the core and its shoulders (the outliers are reported apart).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.size < 2:
        return math.nan
    keep = np.ones(x.size, dtype=bool)
    sigma = float(x.std(ddof=1))
    for _ in range(iterations):
        centre = float(np.median(x[keep]))
        new_keep = np.abs(x - centre) <= k * sigma
        if new_keep.sum() < 2:
            break
        sigma = float(x[new_keep].std(ddof=1))
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return sigma


def fit_noise_line(
    dist_m: np.ndarray, err_xy_m: np.ndarray, bins: int = 12, min_count: int = 20
) -> tuple[float, float, list[dict[str, float]]]:
    """sigma(d) = a + b d: weighted least squares on per-distance-bin per-axis std of the planar error.

    ``err_xy_m`` (N, 2) planar errors (measured - true) of the detected frames; per bin and axis the
    std after 4-sigma clipping about the median (:func:`clipped_sigma`). Bins are distance quantiles,
    at most ``bins`` and at least ``min_count`` frames each (fewer bins when there are few detections).
    Returns ``(a_m, b_m_per_m, table)``, constrained to a >= 0 and b >= 0 (a negative slope gives the
    weighted mean as a constant, a negative intercept the weighted line through the origin).
    """
    d = np.asarray(dist_m, dtype=np.float64)
    e = np.asarray(err_xy_m, dtype=np.float64)
    if d.size < 2 * min_count:
        raise SkydockError(f"too few detections ({d.size}) to fit the marker noise; need at least {2 * min_count}")
    bins = max(1, min(bins, d.size // min_count))
    edges = np.unique(np.quantile(d, np.linspace(0.0, 1.0, bins + 1)))
    rows: list[dict[str, float]] = []
    for lo, hi in itertools.pairwise(edges):
        sel = (d >= lo) & ((d < hi) | (hi == edges[-1]))
        if sel.sum() < min_count:
            continue
        s = math.sqrt(0.5 * (clipped_sigma(e[sel, 0]) ** 2 + clipped_sigma(e[sel, 1]) ** 2))
        rows.append(
            {
                "d_lo_m": float(lo),
                "d_hi_m": float(hi),
                "d_mean_m": float(d[sel].mean()),
                "sigma_m": s,
                "count": int(sel.sum()),
            }
        )
    if not rows:  # pragma: no cover - the bins hold >= min_count frames by construction
        raise SkydockError("no distance bin holds enough detections to fit the marker noise")
    dm = np.array([r["d_mean_m"] for r in rows])
    sm = np.array([r["sigma_m"] for r in rows])
    wt = np.array([r["count"] for r in rows], dtype=np.float64)
    if len(rows) == 1:
        return float(sm[0]), 0.0, rows
    A = np.column_stack([np.ones_like(dm), dm]) * np.sqrt(wt)[:, None]
    (a, b), *_ = np.linalg.lstsq(A, sm * np.sqrt(wt), rcond=None)
    if b < 0.0:  # noise does not grow with distance: a constant
        a, b = float(np.average(sm, weights=wt)), 0.0
    elif a < 0.0:  # sigma >= 0 at every distance: the line through the origin
        a, b = 0.0, float(np.sum(wt * dm * sm) / np.sum(wt * dm * dm))
    return float(a), float(b), rows


@dataclass(frozen=True)
class FittedMarkerModel:
    """Detection probability and planar noise fitted to rendered frames read by the real detector."""

    family: str
    coef: np.ndarray  # (len(FEATURES) + 1,) intercept first, on standardised features
    feature_mean: np.ndarray  # (len(FEATURES),)
    feature_scale: np.ndarray  # (len(FEATURES),)
    focal_px: float
    marker_size_m: float
    exposure_s: float
    fov_ref_deg: float
    fov_diag_deg: float
    noise_a_m: float
    noise_b_m_per_m: float
    bias_xy_m: np.ndarray  # (2,)
    illumination_nominal: float = 1.0
    frames: int = 0
    fitted_ranges: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    noise_min_m: float = 1e-4

    # ------------------------------------------------------------------ evaluation

    def features(
        self,
        dist_m: np.ndarray,
        off_axis_rad: np.ndarray,
        v_perp_m_s: np.ndarray | float = 0.0,
        v_along_m_s: np.ndarray | float = 0.0,
        illumination: np.ndarray | float | None = None,
    ) -> np.ndarray:
        d = np.asarray(dist_m, dtype=np.float64)
        return geometry_features(
            d,
            np.broadcast_to(np.asarray(off_axis_rad, dtype=np.float64), d.shape),
            np.broadcast_to(np.asarray(v_perp_m_s, dtype=np.float64), d.shape),
            np.broadcast_to(np.asarray(v_along_m_s, dtype=np.float64), d.shape),
            self.illumination_nominal if illumination is None else illumination,
            focal_px=self.focal_px,
            marker_size_m=self.marker_size_m,
            exposure_s=self.exposure_s,
            fov_ref_deg=self.fov_ref_deg,
            fov_diag_deg=self.fov_diag_deg,
        )

    def p_detect_features(self, X: np.ndarray) -> np.ndarray:
        """Detection probability from a raw feature matrix (N, F)."""
        Z = (np.asarray(X, dtype=np.float64) - self.feature_mean) / self.feature_scale
        return _sigmoid(self.coef[0] + Z @ self.coef[1:])

    def p_detect(
        self,
        dist_m: np.ndarray,
        off_axis_rad: np.ndarray,
        v_perp_m_s: np.ndarray | float = 0.0,
        v_along_m_s: np.ndarray | float = 0.0,
        illumination: np.ndarray | float | None = None,
    ) -> np.ndarray:
        """Per-frame detection probability at camera-to-marker distance ``dist_m`` and off-axis angle (rad)."""
        return self.p_detect_features(self.features(dist_m, off_axis_rad, v_perp_m_s, v_along_m_s, illumination))

    def noise_sigma_m(self, dist_m: np.ndarray) -> np.ndarray:
        """Planar noise std per axis (m) at camera-to-marker distance ``dist_m``."""
        return np.maximum(
            self.noise_a_m + self.noise_b_m_per_m * np.asarray(dist_m, dtype=np.float64), self.noise_min_m
        )

    def relative_geometry(
        self, cam_to_marker_W_m: np.ndarray, cam_axis_W: np.ndarray | None, v_rel_W_m_s: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(distance m, off-axis angle rad, |v_perp| m/s, |v_along| m/s) from world vectors (N, 3).

        ``cam_axis_W`` unit optical axis (default straight down); ``v_rel_W_m_s`` the marker's velocity
        relative to the camera (default 0).
        """
        c = np.asarray(cam_to_marker_W_m, dtype=np.float64)
        axis = np.broadcast_to(np.array([0.0, 0.0, -1.0]), c.shape) if cam_axis_W is None else cam_axis_W
        d = np.sqrt(np.einsum("ij,ij->i", c, c))
        along = np.einsum("ij,ij->i", c, axis)
        off = np.arccos(np.clip(along / np.maximum(d, 1e-9), -1.0, 1.0))
        if v_rel_W_m_s is None:
            z = np.zeros_like(d)
            return d, off, z, z
        v = np.asarray(v_rel_W_m_s, dtype=np.float64)
        u = c / np.maximum(d, 1e-9)[:, None]
        v_al = np.einsum("ij,ij->i", v, u)
        v_pe = np.sqrt(np.maximum(np.einsum("ij,ij->i", v, v) - v_al**2, 0.0))
        return d, off, v_pe, np.abs(v_al)

    # ------------------------------------------------------------------ files

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": FIT_KIND,
            "version": FIT_SCHEMA_VERSION,
            "family": self.family,
            "features": [{"name": n, "definition": FEATURE_DOC[n]} for n in FEATURES],
            "p_detect": {
                "form": "p = 1 / (1 + exp(-(coef[0] + sum_i coef[i+1] * (x_i - mean_i) / scale_i)))",
                "coef": [float(v) for v in self.coef],
                "feature_mean": [float(v) for v in self.feature_mean],
                "feature_scale": [float(v) for v in self.feature_scale],
            },
            "geometry": {
                "focal_px": self.focal_px,
                "marker_size_m": self.marker_size_m,
                "exposure_s": self.exposure_s,
                "fov_ref_deg": self.fov_ref_deg,
                "fov_diag_deg": self.fov_diag_deg,
                "illumination_nominal": self.illumination_nominal,
            },
            "noise": {
                "form": "sigma_m = max(a_m + b_m_per_m * distance_m, min_m), per planar axis",
                "a_m": self.noise_a_m,
                "b_m_per_m": self.noise_b_m_per_m,
                "min_m": self.noise_min_m,
            },
            "bias_xy_m": [float(v) for v in self.bias_xy_m],
            "frames": int(self.frames),
            "fitted_ranges": self.fitted_ranges,
            "paper": dict(PAPER_CONSTANTS),
            "summary": self.summary,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "fitted marker model") -> FittedMarkerModel:
        """Parse and check a fitted-model dict; a wrong kind, version or shape gives one SkydockError line."""
        try:
            if d.get("kind") != FIT_KIND:
                raise ValueError(f"kind is {d.get('kind')!r}, expected {FIT_KIND!r}")
            if d.get("version") != FIT_SCHEMA_VERSION:
                raise ValueError(f"schema version {d.get('version')!r}, this skydock reads {FIT_SCHEMA_VERSION}")
            names = [f["name"] for f in d["features"]]
            if tuple(names) != FEATURES:
                raise ValueError(f"features {names} differ from {list(FEATURES)}")
            pd, g, nz = d["p_detect"], d["geometry"], d["noise"]
            coef = np.asarray(pd["coef"], dtype=np.float64)
            mean = np.asarray(pd["feature_mean"], dtype=np.float64)
            scale = np.asarray(pd["feature_scale"], dtype=np.float64)
            bias = np.asarray(d["bias_xy_m"], dtype=np.float64)
            if coef.shape != (len(FEATURES) + 1,) or mean.shape != (len(FEATURES),) or scale.shape != mean.shape:
                raise ValueError("p_detect coefficient shapes do not match the features")
            if bias.shape != (2,):
                raise ValueError("bias_xy_m must hold 2 numbers")
            model = cls(
                family=str(d["family"]),
                coef=coef,
                feature_mean=mean,
                feature_scale=scale,
                focal_px=float(g["focal_px"]),
                marker_size_m=float(g["marker_size_m"]),
                exposure_s=float(g["exposure_s"]),
                fov_ref_deg=float(g["fov_ref_deg"]),
                fov_diag_deg=float(g["fov_diag_deg"]),
                illumination_nominal=float(g.get("illumination_nominal", 1.0)),
                noise_a_m=float(nz["a_m"]),
                noise_b_m_per_m=float(nz["b_m_per_m"]),
                noise_min_m=float(nz.get("min_m", 1e-4)),
                bias_xy_m=bias,
                frames=int(d.get("frames", 0)),
                fitted_ranges=dict(d.get("fitted_ranges", {})),
                summary=dict(d.get("summary", {})),
            )
            numbers = np.concatenate([coef, mean, scale, bias])
            if not np.all(np.isfinite(numbers)) or np.any(scale <= 0.0):
                raise ValueError("non-finite coefficients or non-positive feature scale")
            if not (model.focal_px > 0.0 and model.marker_size_m > 0.0 and model.exposure_s >= 0.0):
                raise ValueError("focal_px and marker_size_m must be > 0, exposure_s >= 0")
        except (KeyError, TypeError, ValueError) as exc:
            what = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
            raise InputFileError(f"{where}: not a valid fitted marker model ({what})") from None
        return model

    def save(self, path: str | Path) -> Path:
        from skydock.runio import write_json_atomic

        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> FittedMarkerModel:
        """Read a fitted-model JSON file; a missing, unreadable or corrupt file gives one line naming it."""
        from skydock.runio import check_input_file

        p = check_input_file(path, "fitted marker model")
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputFileError(f"fitted marker model {p}: cannot be read as JSON ({exc})") from None
        if not isinstance(d, dict):
            raise InputFileError(f"fitted marker model {p}: not a JSON object")
        return cls.from_dict(d, where=f"fitted marker model {p}")


def shipped_fit_path(family: str) -> Path:
    """The fit shipped with skydock for ``family`` (``skydock/data/vision/fitted_<family>.json``)."""
    return Path(str(resources.files("skydock") / "data" / "vision" / f"fitted_{family}.json"))


def load_fitted_model(fitted_file: str, family: str) -> FittedMarkerModel:
    """``fitted_file`` when given (``sensors.marker.fitted_file``), else the shipped fit of ``family``."""
    return FittedMarkerModel.load(fitted_file if fitted_file else shipped_fit_path(family))


def constant_model(
    p_detect: float, sigma_m: float, family: str = "qr", bias_xy_m: tuple[float, float] = (0.0, 0.0)
) -> FittedMarkerModel:
    """A fitted model with a constant detection probability and noise (tests, comparisons with the paper's)."""
    if not 0.0 < p_detect < 1.0:
        raise ValueError("p_detect must be in (0, 1)")
    k = len(FEATURES)
    coef = np.zeros(k + 1)
    coef[0] = math.log(p_detect / (1.0 - p_detect))
    return FittedMarkerModel(
        family=family,
        coef=coef,
        feature_mean=np.zeros(k),
        feature_scale=np.ones(k),
        focal_px=227.7,
        marker_size_m=0.4,
        exposure_s=0.004,
        fov_ref_deg=27.8,
        fov_diag_deg=41.7,
        noise_a_m=float(sigma_m),
        noise_b_m_per_m=0.0,
        bias_xy_m=np.asarray(bias_xy_m, dtype=np.float64),
        noise_min_m=0.0,
    )
