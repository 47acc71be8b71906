"""``skydock vision characterize``: measure the fiducial detector on rendered frames and fit the marker model.

::

    skydock vision characterize --family qr --out runs/vision/qr [--frames 10000] [--seed 0] [--force]

Writes into the run folder ``DIR``: ``fitted_model.json`` (the fit that ``sensors.marker.model =
"fitted"`` reads through ``sensors.marker.fitted_file``), ``report.md`` (fitted vs paper),
``detection_vs_height.png``, ``pose_error_vs_height.png``, ``frames.npz`` (every frame's conditions,
truth geometry, result and errors, to refit or re-bin), ``config.toml`` (the resolved config)
and ``metrics.json`` (per-condition tables, the height grid, the fit summary, timing; written last,
it marks a complete run). An existing result is not overwritten without ``--force``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from skydock.errors import SkydockError

MODEL_NAME = "fitted_model.json"
METRICS_NAME = "metrics.json"
REPORT_NAME = "report.md"
DETECTION_FIGURE = "detection_vs_height.png"
POSE_FIGURE = "pose_error_vs_height.png"
FRAMES_NAME = "frames.npz"
DEFAULT_FRAMES = 10_000


def _positive_frames(text: str) -> int:
    try:
        value = int(str(text).strip(), 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be >= 1")
    return value


def _family(text: str) -> str:
    from skydock.vision_config import FAMILIES

    if text not in FAMILIES:
        raise argparse.ArgumentTypeError(f"unknown family {text!r}; choose from {', '.join(FAMILIES)}")
    return text


def _sigma_ci(s: float, n: int) -> tuple[float, float]:
    """Approximate 95 % interval of a std estimated from n normal draws (normal approximation, n > 2)."""
    if n < 3 or not math.isfinite(s):
        return (math.nan, math.nan)
    half = 1.96 / math.sqrt(2.0 * (n - 1))
    return (s * max(0.0, 1.0 - half), s * (1.0 + half))


def _figures(result: Any, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from skydock.evaluation.metrics import wilson_interval
    from skydock.runio import save_figure_atomic
    from skydock.sensors.marker_fit import PAPER_CONSTANTS, clipped_sigma
    from skydock.vision.characterize import SWEEP_RANGES, model_geometry, record_features

    fam = result.family
    grid, sweep, model = result.grid, result.sweep, result.model
    # --- detection probability vs height
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    h = grid.conditions["height_m"]
    hs = np.unique(h)
    p, lo, hi = [], [], []
    for hv in hs:
        sel = np.isclose(h, hv)
        k, n = int(grid.detected[sel].sum()), int(sel.sum())
        ci = wilson_interval(k, n)
        p.append(k / n)
        lo.append(k / n - ci[0])
        hi.append(ci[1] - k / n)
    ax.errorbar(
        hs,
        p,
        yerr=[lo, hi],
        fmt="o",
        capsize=3,
        color="C0",
        label=f"measured, nominal-conditions grid ({grid.n} frames), 95 % Wilson CI",
    )
    calib = result.metrics()["fit"]["grid_predicted_vs_observed"]
    ax.plot(
        [c["height_m"] for c in calib],
        [c["predicted"] for c in calib],
        "-",
        color="C0",
        alpha=0.7,
        label="fitted model, nominal-conditions grid",
    )
    edges = np.linspace(*SWEEP_RANGES["height_m"], 9)
    sh = sweep.conditions["height_m"]
    p_sweep = model.p_detect_features(record_features(sweep, model_geometry(model)))
    subsets = (
        (np.ones(sweep.n, dtype=bool), "s", "C1", f"random sweep ({sweep.n} frames)"),
        (
            sweep.rendered,
            "^",
            "C2",
            f"sweep frames with the whole marker in the image ({int(sweep.rendered.sum())})",
        ),
    )
    for subset, marker, color, label in subsets:
        centres, ps, slo, shi, pred = [], [], [], [], []
        for a, b in itertools.pairwise(edges):
            sel = subset & (sh >= a) & (sh <= b)
            k, n = int(sweep.detected[sel].sum()), int(sel.sum())
            if n == 0:
                continue
            ci = wilson_interval(k, n)
            centres.append(0.5 * (a + b))
            ps.append(k / n)
            slo.append(k / n - ci[0])
            shi.append(ci[1] - k / n)
            pred.append(float(p_sweep[sel].mean()))
        ax.errorbar(
            centres, ps, yerr=[slo, shi], fmt=marker, capsize=3, color=color, label=f"measured, {label}, 95 % Wilson CI"
        )
        ax.plot(centres, pred, "-", color=color, alpha=0.7, label=f"fitted model, {label.split(' (')[0]}")
    ax.axhline(
        1.0 - PAPER_CONSTANTS["dropout_prob"],
        ls="--",
        color="k",
        lw=1,
        label="paper: 1 - dropout 0.15 (inside the 35 deg cone)",
    )
    ax.set_xlabel("camera height above the deck (m)")
    ax.set_ylabel("detection probability per frame")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{fam}: detection vs height ({model.marker_size_m:g} m marker, QVGA)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    save_figure_atomic(fig, out / DETECTION_FIGURE)
    plt.close(fig)

    # --- pose error vs height (sweep, binned by height)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10.0, 4.2))
    rows = []
    for a, b in itertools.pairwise(edges):
        sel = (sh >= a) & (sh <= b) & sweep.detected
        n = int(sel.sum())
        if n < 5:
            continue
        e = sweep.err_xy_m[sel]
        planar = np.hypot(e[:, 0], e[:, 1])
        rows.append(
            {
                "h": 0.5 * (a + b),
                "n": n,
                "sx": clipped_sigma(e[:, 0]),
                "sy": clipped_sigma(e[:, 1]),
                "med": float(np.median(planar)),
                "p95": float(np.quantile(planar, 0.95)),
                "sz": clipped_sigma(sweep.err_z_m[sel]),
                "d": float(sweep.dist_m[sel].mean()),
            }
        )
    if rows:
        hh = np.array([r["h"] for r in rows])
        for key, label, color, dx in (("sx", "x", "C0", -0.03), ("sy", "y", "C1", 0.03)):
            s = np.array([r[key] for r in rows])
            band = np.array([_sigma_ci(r[key], r["n"]) for r in rows])
            ax1.errorbar(
                hh + dx,
                100 * s,
                yerr=[100 * (s - band[:, 0]), 100 * (band[:, 1] - s)],
                fmt="o",
                capsize=3,
                color=color,
                label=f"measured std, world {label} (4-sigma clipped, approx. 95 % CI)",
            )
        ax1.plot(
            hh,
            100 * model.noise_sigma_m(np.array([r["d"] for r in rows])),
            "-",
            color="C2",
            label=f"fitted sigma(d) = {100 * model.noise_a_m:.2f} cm + {100 * model.noise_b_m_per_m:.2f} cm/m d",
        )
        ax2.plot(hh, 100 * np.array([r["med"] for r in rows]), "o-", label="planar error, median")
        ax2.plot(hh, 100 * np.array([r["p95"] for r in rows]), "s-", label="planar error, 95th percentile")
        ax2.plot(hh, 100 * np.array([r["sz"] for r in rows]), "^-", label="vertical error std (4-sigma clipped)")
    ax1.axhline(100 * PAPER_CONSTANTS["noise_sigma_m"], ls="--", color="k", lw=1, label="paper: 1.5 cm")
    ax1.set_xlabel("camera height above the deck (m)")
    ax1.set_ylabel("planar measurement noise std per axis (cm)")
    ax1.set_title(f"{fam}: planar noise (random sweep)")
    ax2.set_xlabel("camera height above the deck (m)")
    ax2.set_ylabel("error (cm)")
    ax2.set_title(f"{fam}: error percentiles (random sweep)")
    for a_ in (ax1, ax2):
        a_.grid(alpha=0.3)
        a_.legend(fontsize=7, loc="upper left")
        a_.set_ylim(bottom=0.0)
    ax1.set_ylim(top=max(1.8, ax1.get_ylim()[1]))
    save_figure_atomic(fig, out / POSE_FIGURE)
    plt.close(fig)


def _report(result: Any, metrics: dict[str, Any]) -> str:
    from skydock.vision.characterize import TYPICAL_GEOMETRY, comparison_markdown

    t = metrics["timing"]
    dr = metrics["detection_rate"]
    pe = metrics["pose_error_sweep"]
    m = result.model
    g = TYPICAL_GEOMETRY
    lines = [
        f"# Marker detector characterisation: {result.family}",
        "",
        f"{metrics['frames']['total']} frames ({metrics['frames']['sweep']} random sweep, {metrics['frames']['grid']} "
        f"height grid), seed {result.seed}: {t['total_s']:.1f} s wall, {t['cpu_s']:.1f} s CPU in one process "
        f"({t['ms_per_frame']:.1f} ms per frame; render {t['ms_per_rendered_frame_render']:.1f} ms and detect "
        f"{t['ms_per_rendered_frame_detect']:.1f} ms per rendered frame, {t['rendered_frames']} rendered).",
        "",
        f"Sweep detection rate {dr['sweep']:.3f} (95 % CI {dr['sweep_ci95'][0]:.3f}-{dr['sweep_ci95'][1]:.3f}); "
        f"{dr['sweep_rendered']:.3f} of the frames with the whole marker in the image.",
        "",
        "## Fitted vs paper",
        "",
        f"Typical geometry (the paper's terminal region starts 1.5-3.5 m above the deck): camera {g['height_m']:g} m "
        f"above the deck, marker {g['lateral_m']:g} m off the optical axis, hovering, nominal illumination. "
        "The fitted dropout is 1 - p_detect of the logistic fit at that geometry.",
        "",
        comparison_markdown(m),
        "",
        f"Measured over the sweep's {pe.get('detections', 0)} detections: planar error median "
        f"{100 * pe.get('planar_median_m', math.nan):.2f} cm, 95th percentile {100 * pe.get('planar_p95_m', math.nan):.2f}"
        f" cm; vertical bias {100 * pe.get('vertical_bias_m', math.nan):.2f} cm, std "
        f"{100 * pe.get('vertical_std_m', math.nan):.2f} cm; rotation median {pe.get('rotation_median_deg', math.nan):.2f}"
        f" deg. Outliers (> 5 sigma(d)): {100 * m.summary.get('outlier_fraction_5sigma', math.nan):.2f} %.",
        "",
        "## Why frames were missed (sweep)",
        "",
        "| reason | frames |",
        "|---|---:|",
    ]
    for reason, count in metrics["reasons"]["sweep"].items():
        lines.append(f"| {reason} | {count} |")
    lines += ["", f"Figures: {DETECTION_FIGURE}, {POSE_FIGURE}. Model: {MODEL_NAME}.", ""]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """The command: check the arguments and the output folder, characterise, fit, write the run folder."""
    from skydock.config import load_config, to_toml
    from skydock.runio import prepare_run_dir, write_json_atomic, write_text_atomic
    from skydock.vision.characterize import characterize, save_frames

    if args.frames < 1:
        raise SkydockError(f"--frames {args.frames}: must be >= 1")
    if args.seed < 0:
        raise SkydockError(f"--seed {args.seed}: must be >= 0")
    cfg = load_config(args.config, args.overrides)
    out = Path(args.out)
    if (out / MODEL_NAME).exists() and not args.force:
        raise SkydockError(f"output folder {out} already holds {MODEL_NAME}; use --force to overwrite")
    out = prepare_run_dir(out, force=args.force, marker=METRICS_NAME)

    def progress(label: str, i: int, n: int) -> None:
        if not args.quiet:
            print(f"\r{args.family} {label}: {i}/{n} frames", end="" if i < n else "\n", file=sys.stderr, flush=True)

    result = characterize(
        cfg, args.family, args.frames, args.seed, grid_per_height=args.grid_per_height, progress=progress
    )
    write_text_atomic(out / "config.toml", to_toml(cfg))
    result.model.save(out / MODEL_NAME)
    save_frames(result, out / FRAMES_NAME)
    metrics = result.metrics()
    _figures(result, out)
    write_text_atomic(out / REPORT_NAME, _report(result, metrics))
    write_json_atomic(out / METRICS_NAME, metrics)  # last: its presence marks a complete run
    t = metrics["timing"]
    print(
        f"wrote {out}: {metrics['frames']['total']} frames in {t['total_s']:.1f} s "
        f"({t['ms_per_frame']:.1f} ms/frame), sweep detection rate {metrics['detection_rate']['sweep']:.3f}; "
        f"fit in {out / MODEL_NAME}"
    )
    return 0


def register(sub: Any) -> None:
    """Add ``characterize`` to the ``skydock vision`` sub-command group ``sub``."""
    from skydock.cli import add_config_arguments
    from skydock.commands.argtypes import config_int

    p = sub.add_parser(
        "characterize",
        help="measure the fiducial detector on rendered frames and fit the statistical marker model",
        description="Render child-camera frames over a sweep of height, offset, tilt, speed, light and noise, "
        "read them with the detector, tabulate detection probability and pose error, fit the marker model.",
    )
    p.add_argument("--family", required=True, type=_family, help="fiducial family: qr | apriltag | aruco")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument(
        "--frames",
        type=_positive_frames,
        default=DEFAULT_FRAMES,
        help=f"random-sweep frames (default {DEFAULT_FRAMES}; the height grid comes on top)",
    )
    p.add_argument(
        "--grid-per-height",
        type=_positive_frames,
        default=60,
        help="frames per height of the nominal-conditions grid (17 heights, default 60)",
    )
    p.add_argument(
        "--seed",
        type=config_int("evaluation.seed"),
        default=0,
        help="seed of the conditions and the sensor noise (default 0)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing result in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_config_arguments(p)
    p.set_defaults(func=run)
