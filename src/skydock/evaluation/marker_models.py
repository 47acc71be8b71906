"""Rendered vision against the statistical marker model on the same episodes (``evaluate --marker rendered``).

Each controller runs the same held-out episodes twice: with camera frames rendered and read by
the detector (``sensors.marker.model = rendered``) and with the paper's statistical model. The
comparison pairs them per episode: success (McNemar), median planar error, time to dock, and
the marker dropout the detector actually produced (frames with the marker possibly in view that
it missed) beside the paper model's nominal dropout.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from skydock.config import SkydockConfig
from skydock.evaluation.metrics import controller_metrics, paired_comparison
from skydock.evaluation.report import fmt_p

__all__ = ["PAPER_SUFFIX", "marker_comparison_section", "marker_model_comparison"]

PAPER_SUFFIX = "@paper-model"


def _nanmean(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


def marker_model_comparison(
    rendered: Mapping[str, Mapping[str, np.ndarray]],
    statistical: Mapping[str, Mapping[str, np.ndarray]],
    cfg: SkydockConfig,
) -> dict[str, Any]:
    """Per controller: rendered vs statistical marker model on the same episodes (``metrics.json`` entry)."""
    mk = cfg.sensors.marker
    rows: dict[str, Any] = {}
    for name, tr in rendered.items():
        ts = statistical[name]
        mr, ms = controller_metrics(tr), controller_metrics(ts)
        pair = paired_comparison("rendered", tr, "statistical", ts)
        lo, hi = ms["success_ci95"]
        rate = mr["success_rate"]
        rows[name] = {
            "rendered": {
                k: mr[k] for k in ("success_rate", "success_ci95", "median_planar_error_m", "median_time_to_dock_s")
            },
            "statistical": {
                k: ms[k] for k in ("success_rate", "success_ci95", "median_planar_error_m", "median_time_to_dock_s")
            },
            "rendered_within_statistical_ci95": rate is not None and lo <= rate <= hi,
            "mcnemar": pair,
            "camera_frames_mean": _nanmean(tr.get("camera_frames", np.array([]))),
            "marker_dropout_seen_mean": _nanmean(tr.get("marker_dropout_seen", np.array([]))),
            "detector_ms_mean": _nanmean(tr.get("detector_ms_mean", np.array([]))),
        }
    return {
        "renderer": cfg.vision.render.renderer,
        "family": cfg.vision.fiducial.family,
        "marker_size_m": cfg.vision.fiducial.size_m,
        "statistical_dropout_nominal": mk.dropout_prob,
        "statistical_dropout_spread": mk.dropout_prob_spread,
        "processing_time_s": cfg.vision.detector.processing_time_s,
        "controllers": rows,
    }


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _cm(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.2f} cm"


def _s(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f} s"


def marker_comparison_section(comp: Mapping[str, Any]) -> str:
    """Markdown for the report: the table of :func:`marker_model_comparison`."""
    lines = [
        f"Camera frames rendered by the {comp['renderer']} renderer ({comp['family']} fiducial, "
        f"{100 * comp['marker_size_m']:.0f} cm) and read by the detector, against the paper's statistical "
        f"marker model (dropout {comp['statistical_dropout_nominal']:.2f} +- {comp['statistical_dropout_spread']:.2f}"
        " per episode) on the same episodes. *Dropout seen*: frames with the marker possibly in view that the "
        "detector missed.",
        "",
        "| controller | success rendered | success statistical [95 % CI] | within CI | rendered-only / statistical-only"
        " | McNemar p | median error r / s | time to dock r / s | dropout seen | detector ms |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in comp["controllers"].items():
        ren, sta, mc = r["rendered"], r["statistical"], r["mcnemar"]
        lo, hi = sta["success_ci95"]
        ms = r["detector_ms_mean"]
        lines.append(
            f"| {name} | {_pct(ren['success_rate'])} | {_pct(sta['success_rate'])} [{100 * lo:.1f}, {100 * hi:.1f}] | "
            f"{'yes' if r['rendered_within_statistical_ci95'] else 'no'} | {mc['a_only_success']} / {mc['b_only_success']}"
            f" | {fmt_p(mc['mcnemar_exact_p'])} | {_cm(ren['median_planar_error_m'])} / {_cm(sta['median_planar_error_m'])}"
            f" | {_s(ren['median_time_to_dock_s'])} / {_s(sta['median_time_to_dock_s'])} | "
            f"{_pct(r['marker_dropout_seen_mean'])} | {'n/a' if ms is None else f'{ms:.2f}'} |"
        )
    return "\n".join(lines) + "\n"
