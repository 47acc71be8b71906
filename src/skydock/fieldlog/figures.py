"""Figures of one trial (PNG, matplotlib's Agg canvas; pyplot is never imported).

* ``trajectory.png``: (a) both vehicles' horizontal paths in the shared local NED frame (east
  right, north up, metres) with the event labels at the carrier's position; (b) each
  vehicle's ground-referenced AGL over time with the events marked.
* ``thrust_mag.png``: (a) normalised thrust of both vehicles (and the carrier's
  mass-proportional, smoothed thrust the detector uses), touchdowns that ended in a lift-off
  shaded; (b) magnetic-field norm (gauss); events marked.

Frames are never mixed under one title: when the two logs share no UTC time (or no GNSS
frame), each vehicle is drawn in its own row, its own frame and time axis named in the
panel title, the figure says so at the top, and a warning is added to the analysis'
problems. A panel without data says "no data" and why. Event letters are explained in
each figure. Lines are reduced to ``figure_max_points`` bin means for drawing only.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skydock.fieldlog.reader import Problem
from skydock.fieldlog.sync import interp_gapped

if TYPE_CHECKING:
    from skydock.fieldlog.result import Analysis
    from skydock.fieldlog.tracks import Track

COLORS = {"carrier": "tab:blue", "child": "tab:orange"}
KIND_NAMES = {"takeoff": "take-off", "release": "release", "docking": "docking", "landing": "landing"}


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


def _no_data(ax: Any, why: str) -> None:
    """Mark an empty panel: "no data" and the reason, centred."""
    ax.text(
        0.5,
        0.5,
        f"no data\n{why}",
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=10,
        color="0.35",
        bbox={"boxstyle": "round", "fc": "0.96", "ec": "0.7"},
    )
    ax.set_xticks([])
    ax.set_yticks([])


def _event_key(res: Analysis) -> str:
    """'A take-off, B release, ...' for the events present."""
    if not res.events or not res.events.events:
        return ""
    seen: dict[str, str] = {}
    for e in res.events.events:
        seen.setdefault(e.label, KIND_NAMES.get(e.kind, e.kind))
    return ", ".join(f"{k} {v}" for k, v in seen.items())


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


def _mark_attempts(ax: Any, res: Analysis) -> bool:
    """Shade each touchdown that ended in a lift-off; True when any was drawn."""
    drawn = False
    for a in res.events.attempts if res.events else []:
        if a.outcome != "aborted":
            continue
        t1 = a.liftoff_t_s if a.liftoff_t_s is not None else a.contact.t_s + 1.0
        ax.axvspan(a.contact.t_s, t1, color="tab:red", alpha=0.15, lw=0, zorder=0)
        ax.annotate(
            f"touchdown {a.index}\naborted",
            (0.5 * (a.contact.t_s + t1), 0.3),
            xycoords=("data", "axes fraction"),
            xytext=(0, 0),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=7,
            color="tab:red",
        )
        drawn = True
    return drawn


def _save(fig: Any, path: Path, dpi: int) -> Path:
    from skydock.runio import save_figure_atomic

    return save_figure_atomic(fig, path, dpi=dpi)


def _synced(res: Analysis) -> bool:
    """True when every track is on the common UTC axis (one log, or a pair synchronised by GNSS UTC)."""
    return res.mode == "single" or res.child is None or res.carrier is None or "overlap_utc" in res.sync


def _frame_name(tr: Track) -> str:
    return tr.pos_frame.split(" about ")[0].split(" (")[0] or "local NED"


def _own_axis(tr: Track) -> str:
    return "its own axis (t = 0 at its first sample)"


def _warn(res: Analysis, name: str, text: str) -> None:
    msg = f"{name}: {text}"
    if not any(p.where == "figures" and p.message == msg for p in res.problems):
        res.problems.append(Problem("warning", "figures", msg))


def trajectory_figure(res: Analysis, path: Path) -> Path | None:
    """Plan view and AGL history; None when neither vehicle has a position or height."""
    tracks = [t for t in (res.carrier, res.child) if t is not None]
    if not any(t.has_position or t.agl_t.size for t in tracks):
        return None
    n_max = res.cfg.figure_max_points
    positioned = [t for t in tracks if t.has_position]
    same_time = _synced(res)
    same_plane = len(positioned) < 2 or res.grid is not None
    key = _event_key(res)
    if same_time and same_plane:
        fig, axes = _new_figure(11.0, 4.8, 2)
        rows = [(tracks, axes[0, 0], axes[0, 1])]
        frame = (
            "shared WGS-84 local tangent NED"
            if res.grid is not None
            else _frame_name(positioned[0])
            if positioned
            else ""
        )
        plan_titles = [f"(a) horizontal trajectories, {frame}"]
        h_titles = ["(b) height above ground (each vehicle ground-referenced)"]
    else:
        fig, axes = _new_figure(11.0, 4.2 * len(tracks), 2, len(tracks))
        rows = [([tr], axes[i, 0], axes[i, 1]) for i, tr in enumerate(tracks)]
        letters = "abcdefgh"
        plan_titles = [f"({letters[2 * i]}) {tr.role} alone, {_frame_name(tr)}" for i, tr in enumerate(tracks)]
        h_titles = [
            f"({letters[2 * i + 1]}) {tr.role} AGL, t on {_own_axis(tr) if not same_time else 'the common axis'}"
            for i, tr in enumerate(tracks)
        ]
        why = "no common UTC time" if not same_time else "no common GNSS frame"
        fig.suptitle(f"Not synchronised ({why}): each vehicle in its own frame; not comparable", color="tab:red")
        _warn(res, "trajectory.png", f"{why}: each vehicle drawn in its own frame, not overlaid")
    for (group, ax_xy, ax_h), t_plan, t_h in zip(rows, plan_titles, h_titles):
        has_xy = has_h = False
        for tr in group:
            if tr.has_position:
                _, n = _decimate(tr.pos_t, tr.pos_n_m, n_max)
                _, e = _decimate(tr.pos_t, tr.pos_e_m, n_max)
                ax_xy.plot(e, n, color=COLORS[tr.role], lw=1.2, label=tr.role)
                ax_xy.plot(e[0], n[0], "o", color=COLORS[tr.role], ms=4)
                has_xy = True
            if tr.agl_t.size:
                t, h = _decimate(tr.agl_t, tr.agl_m, n_max)
                ax_h.plot(t, h, color=COLORS[tr.role], lw=1.2, label=tr.role)
                has_h = True
        with_events = res.carrier is not None and res.carrier in group
        if with_events and res.events and res.carrier is not None and res.carrier.has_position:
            c = res.carrier
            for i, ev in enumerate(res.events.events):
                n = interp_gapped(c.pos_t, c.pos_n_m, np.array([ev.t_s]), 5.0)[0]
                e = interp_gapped(c.pos_t, c.pos_e_m, np.array([ev.t_s]), 5.0)[0]
                if np.isfinite(n) and np.isfinite(e):
                    ax_xy.plot(e, n, "k^", ms=6)
                    off = (5, 4) if i % 2 == 0 else (-12, -12)  # neighbours (A/B, C/D) often coincide
                    ax_xy.annotate(ev.label, (e, n), xytext=off, textcoords="offset points", fontweight="bold")
        ax_xy.set_title(t_plan, fontsize=10)
        ax_h.set_title(t_h, fontsize=10)
        if has_xy:
            ax_xy.set_xlabel("east [m]")
            ax_xy.set_ylabel("north [m]")
            ax_xy.set_aspect("equal", adjustable="datalim")
            ax_xy.grid(True, alpha=0.3)
            ax_xy.legend(
                fontsize=8, title=("events at the carrier: " + key) if (key and with_events) else None, title_fontsize=7
            )
        else:
            _no_data(ax_xy, "no GNSS fix or local position in " + " / ".join(t.role for t in group) + " log")
        if has_h:
            ax_h.set_xlabel("t [s]")
            ax_h.set_ylabel("AGL [m]")
            ax_h.grid(True, alpha=0.3)
            if with_events:
                _mark_events(ax_h, res)
                if _mark_attempts(ax_h, res):
                    from matplotlib.patches import Patch

                    handles, labels = ax_h.get_legend_handles_labels()
                    handles.append(Patch(color="tab:red", alpha=0.15))
                    labels.append("child on the deck, attempt aborted")
                    ax_h.legend(handles, labels, fontsize=8)
            if ax_h.get_legend() is None:
                ax_h.legend(fontsize=8)
        else:
            _no_data(ax_h, "no height (local position or GNSS altitude)")
    return _save(fig, path, res.cfg.figure_dpi)


def thrust_mag_figure(res: Analysis, path: Path) -> Path | None:
    """Normalised thrust and magnetic-field norm; None when neither signal exists."""
    tracks = [t for t in (res.carrier, res.child) if t is not None]
    if not any(t.thrust is not None or t.mag is not None for t in tracks):
        return None
    n_max = res.cfg.figure_max_points
    same_time = _synced(res)
    groups = [tracks] if same_time else [[t] for t in tracks]
    fig, axes = _new_figure(11.0, 5.8 if same_time else 9.0, 1, 2 * len(groups))
    if not same_time:
        fig.suptitle("Not synchronised (no common UTC time): each vehicle on its own time axis", color="tab:red")
        _warn(res, "thrust_mag.png", "no common UTC time: each vehicle drawn on its own time axis, not overlaid")
    key = _event_key(res)
    letters = "abcdefgh"
    for gi, group in enumerate(groups):
        ax_t, ax_m = axes[2 * gi, 0], axes[2 * gi + 1, 0]
        who = "" if same_time else f" of the {group[0].role}; t on {_own_axis(group[0])}"
        with_events = res.carrier is not None and res.carrier in group
        has_t = has_m = False
        for tr in group:
            if tr.thrust is not None and tr.thrust[0].size:
                t, v = _decimate(tr.thrust[0], tr.thrust[1], n_max)
                src = tr.log.thrust.source if tr.log.thrust else ""
                ax_t.plot(t, v, color=COLORS[tr.role], lw=0.8, label=f"{tr.role} ({src})")
                has_t = True
            if tr.mag is not None and tr.mag[0].size:
                t, v = _decimate(tr.mag[0], tr.mag[1], n_max)
                src = tr.log.mag.source if tr.log.mag else ""
                ax_m.plot(t, v, color=COLORS[tr.role], lw=0.8, label=f"{tr.role} ({src})")
                has_m = True
        if with_events and res.events and res.events.step is not None and np.isfinite(res.events.step.smooth).any():
            st = res.events.step
            t, v = _decimate(st.t, st.smooth, n_max)
            ax_t.plot(t, v, color="k", lw=1.0, ls=":", label="carrier, mass-proportional (detector)")
        roles = "either" if len(group) > 1 else f"the {group[0].role}"
        for ax, attr, what in ((ax_t, "thrust", "thrust"), (ax_m, "mag", "magnetometer")):
            lacking = [tr.role for tr in group if getattr(tr, attr) is None or not getattr(tr, attr)[0].size]
            if lacking and len(lacking) < len(group):  # named in the legend: an empty entry
                for role in lacking:
                    ax.plot([], [], color=COLORS[role], ls=":", label=f"{role}: no data (no {what} in its log)")
        ax_t.set_title(f"({letters[2 * gi]}) normalised thrust{who}", fontsize=10)
        ax_m.set_title(f"({letters[2 * gi + 1]}) magnetic-field norm{who}", fontsize=10)
        for ax, has, ylabel, why in (
            (ax_t, has_t, "thrust [-]", f"no thrust topic in {roles} log"),
            (ax_m, has_m, "|B| [gauss]", f"no magnetometer (vehicle_magnetometer / sensor_mag) in {roles} log"),
        ):
            if not has:
                _no_data(ax, why)
                continue
            ax.set_ylabel(ylabel)
            ax.set_xlabel("t [s]")
            ax.grid(True, alpha=0.3)
            if with_events:
                _mark_events(ax, res)
        if has_t and with_events:
            shaded = _mark_attempts(ax_t, res)
            if shaded:
                from matplotlib.patches import Patch

                handles, labels = ax_t.get_legend_handles_labels()
                handles.append(Patch(color="tab:red", alpha=0.15))
                labels.append("child on the deck, attempt aborted (lift-off)")
                ax_t.legend(
                    handles,
                    labels,
                    fontsize=8,
                    loc="upper left",
                    bbox_to_anchor=(1.01, 1.0),
                    title=key or None,
                    title_fontsize=7,
                )
            else:
                ax_t.legend(
                    fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), title=key or None, title_fontsize=7
                )
        elif has_t:
            ax_t.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        if has_m:
            ax_m.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path, res.cfg.figure_dpi)
