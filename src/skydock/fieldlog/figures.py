"""Figures of one trial (PNG, matplotlib's Agg canvas; pyplot is never imported).

* ``trajectory.png``: (a) both vehicles' horizontal paths in the local NED frame (east
  right, north up, metres) with the event labels at the carrier's position; (b) each
  vehicle's ground-referenced AGL over time with the events marked.
* ``thrust_mag.png``: (a) normalised thrust of both vehicles (and the carrier's
  mass-proportional, smoothed thrust the detector uses); (b) magnetic-field norm (gauss);
  events marked.

Lines are reduced to ``figure_max_points`` bin means for drawing only.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skydock.fieldlog.sync import interp_gapped

if TYPE_CHECKING:
    from skydock.fieldlog.result import Analysis

COLORS = {"carrier": "tab:blue", "child": "tab:orange"}


def _new_figure(w: float, h: float, ncols: int, nrows: int = 1) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _decimate(t: np.ndarray, v: np.ndarray, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    if t.size <= n_max:
        return t, v
    edges = np.linspace(t[0], t[-1], n_max + 1)
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n_max - 1)
    ok = np.isfinite(v)
    cnt = np.bincount(k[ok], minlength=n_max)
    s = np.bincount(k[ok], weights=v[ok], minlength=n_max)
    st = np.bincount(k[ok], weights=t[ok], minlength=n_max)
    has = cnt > 0
    tt = np.where(has, st / np.maximum(cnt, 1), 0.5 * (edges[:-1] + edges[1:]))
    vv = np.where(has, s / np.maximum(cnt, 1), np.nan)
    return tt, vv


def _mark_events(ax: Any, res: Analysis) -> None:
    if not res.events:
        return
    for e in res.events.events:
        ax.axvline(e.t_s, color="0.35", lw=0.8, ls="--", zorder=0)
        ax.annotate(
            e.label,
            (e.t_s, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -2),
            textcoords="offset points",
            va="top",
            fontsize=9,
            fontweight="bold",
        )


def _save(fig: Any, path: Path, dpi: int) -> Path:
    from skydock.runio import save_figure_atomic

    return save_figure_atomic(fig, path, dpi=dpi)


def trajectory_figure(res: Analysis, path: Path) -> Path | None:
    """Plan view and AGL history; None when neither vehicle has a position or height."""
    tracks = [t for t in (res.carrier, res.child) if t is not None]
    if not any(t.has_position or t.agl_t.size for t in tracks):
        return None
    n_max = res.cfg.figure_max_points
    fig, axes = _new_figure(11.0, 4.6, 2)
    ax_xy, ax_h = axes[0, 0], axes[0, 1]
    shared = res.grid is not None
    for tr in tracks:
        if tr.has_position:
            t, n = _decimate(tr.pos_t, tr.pos_n_m, n_max)
            _, e = _decimate(tr.pos_t, tr.pos_e_m, n_max)
            ax_xy.plot(e, n, color=COLORS[tr.role], lw=1.2, label=tr.role)
            ax_xy.plot(e[0], n[0], "o", color=COLORS[tr.role], ms=4)
        if tr.agl_t.size:
            t, h = _decimate(tr.agl_t, tr.agl_m, n_max)
            ax_h.plot(t, h, color=COLORS[tr.role], lw=1.2, label=tr.role)
    if res.events and res.carrier is not None and res.carrier.has_position:
        c = res.carrier
        for ev in res.events.events:
            n = interp_gapped(c.pos_t, c.pos_n_m, np.array([ev.t_s]), 5.0)[0]
            e = interp_gapped(c.pos_t, c.pos_e_m, np.array([ev.t_s]), 5.0)[0]
            if np.isfinite(n) and np.isfinite(e):
                ax_xy.plot(e, n, "k^", ms=6)
                ax_xy.annotate(ev.label, (e, n), xytext=(4, 4), textcoords="offset points", fontweight="bold")
    frame = (
        "shared WGS-84 local tangent NED"
        if shared
        else (tracks[0].pos_frame.split(" about ")[0].split(" (")[0] or "local NED")
    )
    ax_xy.set_title(f"(a) horizontal trajectories, {frame}", fontsize=10)
    ax_xy.set_xlabel("east [m]")
    ax_xy.set_ylabel("north [m]")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.grid(True, alpha=0.3)
    ax_xy.legend(fontsize=8)
    ax_h.set_title("(b) height above ground (each vehicle ground-referenced)", fontsize=10)
    ax_h.set_xlabel("t [s]")
    ax_h.set_ylabel("AGL [m]")
    ax_h.grid(True, alpha=0.3)
    ax_h.legend(fontsize=8)
    _mark_events(ax_h, res)
    return _save(fig, path, res.cfg.figure_dpi)


def thrust_mag_figure(res: Analysis, path: Path) -> Path | None:
    """Normalised thrust and magnetic-field norm; None when neither signal exists."""
    tracks = [t for t in (res.carrier, res.child) if t is not None]
    if not any(t.thrust is not None or t.mag is not None for t in tracks):
        return None
    n_max = res.cfg.figure_max_points
    fig, axes = _new_figure(11.0, 5.6, 1, 2)
    ax_t, ax_m = axes[0, 0], axes[1, 0]
    for tr in tracks:
        if tr.thrust is not None:
            t, v = _decimate(tr.thrust[0], tr.thrust[1], n_max)
            ax_t.plot(
                t,
                v,
                color=COLORS[tr.role],
                lw=0.8,
                label=f"{tr.role} ({tr.log.thrust.source if tr.log.thrust else ''})",
            )
        if tr.mag is not None:
            t, v = _decimate(tr.mag[0], tr.mag[1], n_max)
            ax_m.plot(
                t, v, color=COLORS[tr.role], lw=0.8, label=f"{tr.role} ({tr.log.mag.source if tr.log.mag else ''})"
            )
    if res.events and res.events.step is not None:
        st = res.events.step
        t, v = _decimate(st.t, st.smooth, n_max)
        ax_t.plot(t, v, color="k", lw=1.0, ls=":", label="carrier, mass-proportional (detector)")
    ax_t.set_title("(a) normalised thrust", fontsize=10)
    ax_t.set_ylabel("thrust [-]")
    ax_t.grid(True, alpha=0.3)
    ax_t.legend(fontsize=8, loc="upper right")
    ax_m.set_title("(b) magnetic-field norm", fontsize=10)
    ax_m.set_xlabel("t [s]")
    ax_m.set_ylabel("|B| [gauss]")
    ax_m.grid(True, alpha=0.3)
    ax_m.legend(fontsize=8, loc="upper right")
    _mark_events(ax_t, res)
    _mark_events(ax_m, res)
    return _save(fig, path, res.cfg.figure_dpi)
