"""End-to-end analysis of a carrier/child log pair (or a single log) and its run-folder outputs.

``analyze(carrier, child, cfg)`` reads both logs, fits each GNSS-UTC clock, checks that the
logs overlap in UTC, builds both tracks on the common axis (t = 0 at the UTC of the carrier
log's first sample) in one WGS-84 NED frame, detects the events and computes the metrics.
Whatever cannot be done is recorded as a problem (``error`` or ``warning``) and the affected
metrics are marked missing; only when no log can be read at all does it raise.

``write_outputs`` writes ``metrics.json``, ``report.md`` (the paper's table layout) and the
figures ``trajectory.png`` and ``thrust_mag.png``.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from skydock.errors import InputFileError
from skydock.fieldlog import figures as figs
from skydock.fieldlog import report
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.events import detect_events
from skydock.fieldlog.metrics import OUTCOMES, UNITS, Metrics, compute_metrics
from skydock.fieldlog.reader import Problem, VehicleLog, check_distinct_logs, read_log
from skydock.fieldlog.result import SCHEMA, Analysis
from skydock.fieldlog.sync import UtcClock, fit_utc_clock, height_track, make_reference, valid_fixes
from skydock.fieldlog.tracks import build_track, relative_grid

__all__ = ["SCHEMA", "Analysis", "analyze", "write_outputs"]


def _try_read(path: str | Path | None, role: str, cfg: FieldLogConfig, problems: list[Problem]) -> VehicleLog | None:
    if path is None:
        return None
    try:
        log = read_log(path, role, cfg)
    except InputFileError as exc:
        where, text = f"{role} log {Path(path)}", str(exc)
        problems.append(Problem("error", where, text[len(where) + 2 :] if text.startswith(where + ": ") else text))
        return None
    problems.extend(log.problems)
    return log


def _utc_span(log: VehicleLog, clock: UtcClock) -> tuple[float, float]:
    return float(clock.to_utc_s(log.start_s)), float(clock.to_utc_s(log.end_s))


def _iso(utc_s: float) -> str:
    import datetime as _dt

    return _dt.datetime.fromtimestamp(utc_s, tz=_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def analyze(carrier_path: str | Path, child_path: str | Path | None, cfg: FieldLogConfig) -> Analysis:
    """Analyse one trial; raise :class:`InputFileError` when no log is readable or the child log is the carrier's.

    The same file, or two files with the same bytes, given as carrier and child is refused
    (:func:`skydock.fieldlog.reader.check_distinct_logs`, the one check the CLI also uses).
    """
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return _analyze(carrier_path, child_path, cfg)


def _analyze(carrier_path: str | Path, child_path: str | Path | None, cfg: FieldLogConfig) -> Analysis:
    check_distinct_logs(carrier_path, child_path)  # a log paired with itself (or a copy) is not a trial
    problems: list[Problem] = []
    c_log = _try_read(carrier_path, "carrier", cfg, problems)
    ch_log = _try_read(child_path, "child", cfg, problems)
    mode = "pair" if child_path is not None else "single"
    inputs: dict[str, Any] = {
        "carrier": c_log.describe() if c_log else {"path": str(carrier_path), "readable": False},
    }
    if child_path is not None:
        inputs["child"] = ch_log.describe() if ch_log else {"path": str(child_path), "readable": False}
    if c_log is None and ch_log is None:
        raise InputFileError(problems[0].line() if problems else f"carrier log {carrier_path}: unreadable")
    res = Analysis(mode, cfg, inputs, problems=problems)

    clocks: dict[str, UtcClock | None] = {}
    sync: dict[str, Any] = {}
    for role, log in (("carrier", c_log), ("child", ch_log)):
        if log is None:
            continue
        clock, why = fit_utc_clock(log.gps, cfg)
        clocks[role] = clock
        sync[f"{role}_clock"] = clock.describe() if clock else {"available": False, "reason": why}
        if clock is None:
            needed = mode == "pair" or "utc" in cfg.required()
            if log.gps is not None or "gps" not in cfg.required():
                problems.append(
                    Problem(
                        "error" if needed else "warning",
                        f"{role} log {log.path}",
                        f"no GNSS UTC time ({why})" + ("; cannot synchronise the two logs" if mode == "pair" else ""),
                    )
                )
    # synchronisation of the pair
    synced = False
    if c_log is not None and ch_log is not None and clocks.get("carrier") and clocks.get("child"):
        cc, chc = clocks["carrier"], clocks["child"]
        assert cc is not None and chc is not None
        a0, a1 = _utc_span(c_log, cc)
        b0, b1 = _utc_span(ch_log, chc)
        overlap = min(a1, b1) - max(a0, b0)
        sync["overlap_s"] = max(0.0, overlap)
        sync["carrier_utc_span"] = [_iso(a0), _iso(a1)]
        sync["child_utc_span"] = [_iso(b0), _iso(b1)]
        if overlap < cfg.gnss.min_overlap_s:
            problems.append(
                Problem(
                    "error",
                    "logs",
                    f"the two logs do not overlap in GNSS UTC time (carrier {_iso(a0)} to {_iso(a1)}, "
                    f"child {_iso(b0)} to {_iso(b1)})",
                )
            )
        else:
            synced = True
            sync["overlap_utc"] = [_iso(max(a0, b0)), _iso(min(a1, b1))]
    sync["method"] = "GNSS UTC (time_utc_usec at timestamp + timestamp_time_relative)" if synced else "none"

    # time origin and NED reference
    base = c_log or ch_log
    assert base is not None
    base_clock = clocks.get(base.role)
    utc0 = float(base_clock.to_utc_s(base.start_s)) if base_clock else None
    sync["time_origin"] = (
        f"t = 0 at the UTC of the {base.role} log's first sample ({_iso(utc0)})"
        if utc0 is not None
        else f"t = 0 at the {base.role} log's first sample (boot clock; no UTC)"
    )

    heights = {
        log.role: height_track(log, cfg, cfg.height.child_deck_height_m if log.role == "child" else 0.0)
        for log in (c_log, ch_log)
        if log is not None
    }

    def reference_for(log: VehicleLog) -> Any:
        if log.gps is None:
            return None
        ok = valid_fixes(log.gps, cfg)
        if not ok.any():
            return None
        h = heights.get(log.role)
        return make_reference(log.gps, ok, h.takeoff_s if h else None, cfg.gnss.ned_reference)

    ref = reference_for(base)
    if ref is None and synced and ch_log is not None:
        ref = reference_for(ch_log)
    if ref is not None:
        sync["ned_reference"] = {
            "lat_deg": ref.lat_deg,
            "lon_deg": ref.lon_deg,
            "h_ellipsoid_m": ref.h_m,
            "source": ref.source,
        }
    for role, log in (("carrier", c_log), ("child", ch_log)):
        if log is None:
            continue
        if log.gps is not None and not valid_fixes(log.gps, cfg).any():
            problems.append(
                Problem(
                    "error" if "gps" in cfg.required() else "warning",
                    f"{role} log {log.path}",
                    f"no usable GNSS fix (fix_type >= {cfg.gnss.min_fix_type}, eph <= {cfg.gnss.max_eph_m} m)",
                )
            )

    # tracks
    if c_log is not None:
        res.carrier = build_track(c_log, cfg, clocks.get("carrier"), utc0, ref, height=heights.get("carrier"))
    if ch_log is not None:
        if synced:
            res.child = build_track(
                ch_log, cfg, clocks.get("child"), utc0, ref, cfg.height.child_deck_height_m, heights.get("child")
            )
        else:  # on its own axis and frame: single-vehicle parts only
            own_clock = clocks.get("child")
            own_utc0 = float(own_clock.to_utc_s(ch_log.start_s)) if own_clock else None
            own_ref = ref if c_log is None else reference_for(ch_log)
            res.child = build_track(
                ch_log, cfg, own_clock, own_utc0, own_ref, cfg.height.child_deck_height_m, heights.get("child")
            )
    for tr in (res.carrier, res.child):
        if tr is None:
            continue
        sync[f"{tr.role}_height"] = (
            {
                "source": tr.height.source,
                "ground_reference": tr.height.ground_reference,
                "ground_level_m": tr.height.ground_level_m,
            }
            if tr.height
            else {"available": False}
        )
        sync[f"{tr.role}_horizontal_frame"] = tr.pos_frame or None
    if (
        synced
        and res.carrier is not None
        and res.child is not None
        and res.carrier.pos_frame.startswith("WGS-84")
        and res.child.pos_frame.startswith("WGS-84")
    ):
        res.grid = relative_grid(res.carrier, res.child, cfg)
    res.sync = sync

    if res.carrier is not None:
        child_for_events = res.child if synced else None
        res.events = detect_events(res.carrier, child_for_events, res.grid, cfg)
        res.metrics = compute_metrics(res.carrier, child_for_events, res.grid, res.events, cfg)
        if res.child is not None and not synced:
            res.metrics.set("child_max_agl_m", float(np.nanmax(res.child.agl_m)) if res.child.agl_t.size else None)
    elif res.child is not None:
        res.metrics = Metrics()
        res.metrics.set("child_max_agl_m", float(np.nanmax(res.child.agl_m)) if res.child.agl_t.size else None)
        for key in (*UNITS, *OUTCOMES, "events_confirmed_by_child"):
            if key not in res.metrics.values:
                res.metrics.set(key, None, "carrier log unreadable")
    return res


# ---------------------------------------------------------------------------- outputs


def write_outputs(
    res: Analysis, out_dir: str | Path, *, figures: bool = True, config_toml: str | None = None
) -> list[Path]:
    """Write metrics.json, report.md, config.toml (when given) and the figures; returns the paths."""
    from skydock.runio import write_json_atomic, write_text_atomic

    out = Path(out_dir)
    written: list[Path] = []
    if figures:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for name, fn in (("trajectory.png", figs.trajectory_figure), ("thrust_mag.png", figs.thrust_mag_figure)):
                try:
                    path = fn(res, out / name)
                except Exception as exc:  # a figure must never cost the metrics
                    res.problems.append(
                        Problem("warning", "figures", f"{name} not drawn ({type(exc).__name__}: {exc})")
                    )
                    continue
                if path is not None:
                    res.figures.append(name)
                    written.append(path)
    if config_toml is not None:
        written.append(write_text_atomic(out / "config.toml", config_toml))
    written.append(write_text_atomic(out / "report.md", report.trial_report(res)))
    written.append(write_json_atomic(out / "metrics.json", res.to_json()))
    return written
