"""Mission events from the logs: take-off, child release, docking, landing -- each with its evidence.

**Release and docking** are found in the carrier's thrust, as in the paper ("the carrier
thrust trace shows a clear transient around B"; "the increased stack mass after docking
produces a visible thrust step"):

1. The carrier's normalised thrust is made mass-proportional, ``s = T cos(tilt) / (1 - a_D/g)``
   (``a_D`` NED vertical acceleration), so climbs, descents and bank angles do not look like a
   payload change; bin means on a uniform grid (``detector_rate_hz``), rolling median
   (``smoothing_s``); samples with the carrier below ``min_airborne_agl_m`` are left out.
2. Step statistic ``r(t) = median(s, [t+g, t+g+W]) / median(s, [t-g-W, t-g]) - 1`` with
   ``W = step_window_s``, ``g = step_guard_s``. Release candidates are local minima with
   ``r <= -thrust_step_min_rel``, docking candidates local maxima with ``r >= +thrust_step_min_rel``
   (the child's weight leaves or joins the stack: -m_child/m_stack, +m_child/m_carrier).
3. Each candidate's time is refined to the best two-level split of ``s`` around it.
4. Corroboration from the child (when its log is given): its thrust rises at release and falls
   at docking (``child_thrust_change_min``); its downward range leaves / returns below
   ``docked_range_max_m``; its position relative to the carrier moves away by
   ``separation_confirm_m`` within ``confirm_window_s`` after release, and is docked after
   docking (horizontal separation <= ``docked_horizontal_max_m``, std <= ``docked_rel_std_max_m``).
   A candidate is accepted when ``min_corroborations`` of the available checks pass (capped at
   the number available).
5. Terminal attempts (:class:`Attempt`): release is the *first* accepted drop; every accepted
   rise at least ``min_independent_flight_s`` later is a touchdown; the next accepted drop or a
   restart of the child's motors (:func:`skydock.fieldlog.attempts.motor_transitions`) while
   the carrier is airborne is its lift-off (the attempt was aborted); docking is the last
   touchdown without a lift-off. A retried mission thus reports docking at its final
   touchdown, not its first.

**Take-off and landing** come from PX4's land detector (``vehicle_land_detected``: the first
landed -> flying, the last flying -> landed) when the log has it, else from the height rule
(the carrier's first rise above and last fall below ``takeoff_agl_m`` of its ground-referenced
AGL); ``takeoff_landing_source = "height"`` uses the height rule always. Both times are in the
evidence. Labels: ``labels[0..3]`` = take-off, release, docking, landing (paper: A-D, M-P).
Magnetic-field norm, carrier range, land detector and logged messages near an event are
recorded as information, not used for the decision.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.fieldlog.attempts import Touchdown, motor_transitions
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.sync import bin_mean, fill_short_gaps, interp_gapped, rolling_median, window_median
from skydock.fieldlog.tracks import RelativeGrid, Series, Track

G_M_S2 = 9.80665
KINDS = ("takeoff", "release", "docking", "landing")


@dataclass
class Event:
    """One detected event: kind, label, common time ``t_s`` (s), UTC and evidence."""

    kind: str
    label: str
    t_s: float
    utc: str | None
    confirmed: bool
    detected_by: str
    evidence: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "label": self.label,
            "t_s": self.t_s,
            "utc": self.utc,
            "confirmed": self.confirmed,
            "detected_by": self.detected_by,
            "evidence": self.evidence,
        }


@dataclass
class StepSignal:
    """The carrier's mass-proportional thrust on the detector grid and its step statistic."""

    t: np.ndarray
    raw: np.ndarray  # bin means (NaN where not airborne or no data)
    smooth: np.ndarray
    rel_step: np.ndarray  # r(t)
    before: np.ndarray
    after: np.ndarray
    compensation: list[str]


def _on_grid(series: Series | None, t: np.ndarray, dt: float) -> np.ndarray | None:
    if series is None:
        return None
    tt, v = series
    b = bin_mean(tt, v, float(t[0]), dt, t.size)
    b = fill_short_gaps(b, max_gap=round(1.0 / dt))
    return b


def mass_signal(carrier: Track, cfg: FieldLogConfig) -> StepSignal | None:
    """Mass-proportional carrier thrust on a uniform grid, and the step statistic r(t)."""
    if carrier.thrust is None or carrier.thrust[0].size < 10:
        return None
    ec, tc = cfg.events, cfg.thrust
    dt = 1.0 / ec.detector_rate_hz
    t_lo, t_hi = float(carrier.thrust[0][0]), float(carrier.thrust[0][-1])
    n = int(np.floor((t_hi - t_lo) / dt)) + 1
    if n < 10:
        return None
    t = t_lo + dt * np.arange(n)
    raw = _on_grid(carrier.thrust, t, dt)
    assert raw is not None
    comp: list[str] = []
    if tc.compensate_tilt and carrier.tilt is not None:
        tilt = _on_grid(carrier.tilt, t, dt)
        if tilt is not None and np.isfinite(tilt).mean() > 0.5:
            raw = raw * np.cos(np.where(np.isfinite(tilt), np.clip(tilt, 0.0, 1.2), 0.0))
            comp.append("tilt")
    if tc.compensate_vertical_accel and carrier.az is not None:
        az = _on_grid(carrier.az, t, dt)
        if az is not None and np.isfinite(az).mean() > 0.5:
            az = rolling_median(az, max(1, round(0.25 / dt)))
            denom = np.clip(1.0 - np.where(np.isfinite(az), az, 0.0) / G_M_S2, 0.3, 3.0)
            raw = raw / denom
            comp.append("vertical acceleration")
    if carrier.agl_t.size:
        agl = interp_gapped(carrier.agl_t, carrier.agl_m, t, max(cfg.gnss.max_gap_s, 2 * dt))
        raw = np.where(agl >= ec.min_airborne_agl_m, raw, np.nan)
    smooth = rolling_median(raw, max(1, round(ec.smoothing_s / dt)))
    w = max(1, round(ec.step_window_s / dt))
    g = round(ec.step_guard_s / dt)
    before = np.full(n, np.nan)
    after = np.full(n, np.nan)
    if n > w:
        win = np.lib.stride_tricks.sliding_window_view(smooth, w)
        valid = np.isfinite(win).sum(axis=1)
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med = np.nanmedian(win, axis=1)
        med[valid < 0.5 * w] = np.nan  # M[j] = median of smooth[j : j + w]
        idx = np.arange(n)
        jb, ja = idx - g - w, idx + g
        okb = jb >= 0
        oka = ja <= n - w
        before[okb] = med[jb[okb]]
        after[oka] = med[ja[oka]]
    with np.errstate(all="ignore"):
        rel = np.where(before > 0.02, after / before - 1.0, np.nan)
    return StepSignal(t, raw, smooth, rel, before, after, comp)


def _local_extrema(r: np.ndarray, threshold: float, sign: int, half_width: int) -> list[int]:
    """Indices where ``sign * r >= threshold`` and ``sign * r`` is the maximum within ``half_width``."""
    x = np.where(np.isfinite(r), sign * r, -np.inf)
    out: list[int] = []
    cand = np.flatnonzero(x >= threshold)
    for i in cand:
        lo, hi = max(0, i - half_width), min(x.size, i + half_width + 1)
        if x[i] >= x[lo:hi].max() and (not out or i - out[-1] > half_width):
            out.append(int(i))
    return out


def _refine(sig: StepSignal, i: int, half: int) -> float:
    """Time of the best two-level split of the raw signal within ``i +- half`` samples."""
    lo, hi = max(0, i - half), min(sig.t.size, i + half + 1)
    x = sig.raw[lo:hi]
    t = sig.t[lo:hi]
    ok = np.isfinite(x)
    x, t = x[ok], t[ok]
    if x.size < 6:
        return float(sig.t[i])
    c1 = np.cumsum(x)
    c2 = np.cumsum(x * x)
    k = np.arange(1, x.size)
    n1, n2 = k, x.size - k
    s1, s2 = c1[:-1], c1[-1] - c1[:-1]
    q1, q2 = c2[:-1], c2[-1] - c2[:-1]
    sse = (q1 - s1**2 / n1) + (q2 - s2**2 / n2)
    j = int(np.argmin(sse[2:-2])) + 3 if sse.size > 5 else int(np.argmin(sse)) + 1
    return float(0.5 * (t[j - 1] + t[j]))


def _check(value: float | None, threshold: float, passed: bool | None, unit: str, **extra: Any) -> dict[str, Any]:
    d: dict[str, Any] = {"value": value, "threshold": threshold, "unit": unit, "pass": passed}
    d.update(extra)
    return d


def _unavailable(reason: str) -> dict[str, Any]:
    return {"available": False, "reason": reason}


def _series_window_change(series: Series | None, t: float, w: float, g: float) -> tuple[float, float]:
    if series is None:
        return float("nan"), float("nan")
    tt, v = series
    return window_median(tt, v, t - g - w, t - g), window_median(tt, v, t + g, t + g + w)


def _child_checks(
    kind: str, t: float, child: Track | None, grid: RelativeGrid | None, cfg: FieldLogConfig
) -> dict[str, dict[str, Any]]:
    ec = cfg.events
    w, g = ec.step_window_s, ec.step_guard_s
    checks: dict[str, dict[str, Any]] = {}
    if child is None:
        return checks
    # 1. child thrust
    b, a = _series_window_change(child.thrust, t, w, g)
    if np.isfinite(a) and np.isfinite(b):
        change = a - b
        ok = change >= ec.child_thrust_change_min if kind == "release" else change <= -ec.child_thrust_change_min
        thr = ec.child_thrust_change_min if kind == "release" else -ec.child_thrust_change_min
        checks["child_thrust_change"] = _check(change, thr, bool(ok), "1 (normalised)", before=b, after=a)
    else:
        checks["child_thrust_change"] = _unavailable("child log has no thrust around the event")
    # 2. child downward range
    if child.distance is not None and child.distance[0].size:
        tt, d = child.distance
        if kind == "release":
            before = window_median(tt, d, t - g - w, t - g)
            k = (tt >= t + g) & (tt <= t + ec.confirm_window_s)
            after_max = float(np.max(d[k])) if k.any() else float("nan")
            if np.isfinite(before) and np.isfinite(after_max):
                ok = before <= ec.docked_range_max_m < after_max
                checks["child_range"] = _check(
                    before, ec.docked_range_max_m, bool(ok), "m", after_max_m=after_max, rule="before <= thr < after"
                )
            else:
                checks["child_range"] = _unavailable("no valid child range samples around the event")
        else:
            after = window_median(tt, d, t + g, t + g + w)
            k = (tt >= t - ec.confirm_window_s) & (tt <= t - g)
            before_max = float(np.max(d[k])) if k.any() else float("nan")
            if np.isfinite(after) and np.isfinite(before_max):
                ok = after <= ec.docked_range_max_m < before_max
                checks["child_range"] = _check(
                    after, ec.docked_range_max_m, bool(ok), "m", before_max_m=before_max, rule="after <= thr < before"
                )
            else:
                checks["child_range"] = _unavailable("no valid child range samples around the event")
    else:
        checks["child_range"] = _unavailable("child log has no distance_sensor")
    # 3. relative position (needs both vehicles in the shared GNSS frame)
    if grid is not None and grid.t.size:
        rel = grid.rel()
        sep = grid.horizontal_sep_m
        if kind == "release":
            kb = (grid.t >= t - g - w) & (grid.t <= t - g) & np.isfinite(rel).all(axis=1)
            ka = (grid.t >= t + g) & (grid.t <= t + ec.confirm_window_s) & np.isfinite(rel).all(axis=1)
            if kb.any() and ka.any():
                r0 = np.median(rel[kb], axis=0)
                departure = float(np.max(np.linalg.norm(rel[ka] - r0, axis=1)))
                sep0 = float(np.median(sep[kb]))
                ok = departure >= ec.separation_confirm_m and sep0 <= ec.docked_horizontal_max_m
                checks["relative_position"] = _check(
                    departure,
                    ec.separation_confirm_m,
                    bool(ok),
                    "m",
                    horizontal_separation_before_m=sep0,
                    rule="moves >= thr from its docked value; docked before",
                )
            else:
                checks["relative_position"] = _unavailable(
                    "no synchronised positions of both vehicles around the event"
                )
        else:
            ka = (grid.t >= t + g) & (grid.t <= t + g + w) & np.isfinite(sep)
            if ka.sum() >= 2:
                sep_a = float(np.median(sep[ka]))
                std_a = float(np.linalg.norm(np.std(rel[ka][:, :2], axis=0)))
                ok = sep_a <= ec.docked_horizontal_max_m and std_a <= ec.docked_rel_std_max_m
                checks["relative_position"] = _check(
                    sep_a,
                    ec.docked_horizontal_max_m,
                    bool(ok),
                    "m",
                    relative_std_m=std_a,
                    std_threshold_m=ec.docked_rel_std_max_m,
                    rule="horizontal separation and its std after docking below thresholds",
                )
            else:
                checks["relative_position"] = _unavailable("no synchronised positions of both vehicles after the event")
    else:
        checks["relative_position"] = _unavailable("no synchronised GNSS positions of both vehicles")
    return checks


def _information(t: float, carrier: Track, child: Track | None, cfg: FieldLogConfig) -> dict[str, Any]:
    """Signals recorded near an event but not used for the decision."""
    w, g = cfg.events.step_window_s, cfg.events.step_guard_s
    info: dict[str, Any] = {}
    for name, tr in (("carrier", carrier), ("child", child)):
        if tr is None:
            continue
        b, a = _series_window_change(tr.mag, t, w, g)
        if np.isfinite(a) and np.isfinite(b):
            info[f"{name}_mag_norm_change_ga"] = a - b
        if tr.landed is not None:
            b, a = _series_window_change(tr.landed, t, w, g)
            if np.isfinite(a) and np.isfinite(b):
                info[f"{name}_landed_before_after"] = [b, a]
    b, a = _series_window_change(carrier.distance, t, w, g)
    if np.isfinite(a) and np.isfinite(b):
        info["carrier_range_change_m"] = a - b
    return info


def _messages_near(track: Track, t: float, span_s: float = 5.0) -> list[str]:
    """Logged strings within ``span_s`` of common time ``t``."""
    if not track.log.messages:
        return []
    tm = track.common(np.array([m[0] for m in track.log.messages]))
    return [m[1] for m, tt in zip(track.log.messages, tm) if abs(tt - t) <= span_s][:5]


def _land_detector_transitions(track: Track) -> tuple[float | None, float | None]:
    """First landed -> flying and last flying -> landed transition of ``vehicle_land_detected``."""
    if track.landed is None or track.landed[0].size < 2:
        return None, None
    t, v = track.landed
    flying = v < 0.5
    ups = np.flatnonzero(~flying[:-1] & flying[1:]) + 1
    downs = np.flatnonzero(flying[:-1] & ~flying[1:]) + 1
    up = float(t[ups[0]]) if ups.size else None
    down = float(t[downs[-1]]) if downs.size else None
    return up, down


@dataclass
class Attempt:
    """One touchdown of the child on the deck (a terminal attempt that reached the deck) and its outcome.

    ``contact`` is the touchdown event (kind ``"docking"``; its evidence the carrier's thrust
    rise and the child-side checks); ``liftoff_t_s`` the time the child's weight left the deck
    again (None: it stayed); ``outcome`` ``"docked"`` (the last touchdown, no lift-off while the
    carrier is airborne) or ``"aborted"``.
    """

    index: int  # 1-based, in time order
    contact: Event
    outcome: str
    liftoff_t_s: float | None = None
    liftoff_by: str | None = None
    liftoff_evidence: dict[str, Any] = field(default_factory=dict)

    def touchdown(self) -> Touchdown:
        return Touchdown(self.contact.t_s, self.liftoff_t_s, self.outcome)

    def as_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "touchdown_t_s": self.contact.t_s,
            "touchdown_utc": self.contact.utc,
            "touchdown_confirmed": self.contact.confirmed,
            "touchdown_detected_by": self.contact.detected_by,
            "outcome": self.outcome,
            "liftoff_t_s": self.liftoff_t_s,
            "liftoff_detected_by": self.liftoff_by,
            "evidence": {"touchdown": self.contact.evidence, "liftoff": self.liftoff_evidence},
        }


@dataclass
class EventResult:
    """All events, the terminal attempts, the candidates that were considered, and the step signal."""

    events: list[Event]
    candidates: list[dict[str, Any]]
    step: StepSignal | None
    notes: list[str]
    attempts: list[Attempt] = field(default_factory=list)
    motor_transitions: list[tuple[float, str]] = field(default_factory=list)  # the child's (t, "stop"/"start")

    def get(self, kind: str) -> Event | None:
        for e in self.events:
            if e.kind == kind:
                return e
        return None


def _takeoff_landing(
    carrier: Track, cfg: FieldLogConfig
) -> tuple[tuple[float | None, str, dict[str, Any]], tuple[float | None, str, dict[str, Any]]]:
    """Take-off and landing ``(t, detected_by, evidence)``: the land detector first (config), the height rule as fallback."""
    ld_up, ld_down = _land_detector_transitions(carrier)
    h_up, h_down = carrier.takeoff_t, carrier.landing_t
    prefer_ld = cfg.events.takeoff_landing_source == "land_detector"
    has_ld = carrier.landed is not None and carrier.landed[0].size > 0
    ev_common = {
        "land_detector": "vehicle_land_detected.landed" if has_ld else "not in the log",
        "carrier_agl_threshold_m": cfg.height.takeoff_agl_m,
        "ground_reference": carrier.height.ground_reference if carrier.height else None,
    }
    ld_text = "PX4 land detector (vehicle_land_detected: {})"
    h_text = "carrier AGL {} takeoff_agl_m (height rule)"

    def pick(
        ld: float | None, h: float | None, ld_what: str, h_what: str, key: str
    ) -> tuple[float | None, str, dict[str, Any]]:
        ev = dict(ev_common, **{f"land_detector_{key}_t_s": ld, f"height_rule_{key}_t_s": h})
        if ld is not None and h is not None:
            ev[f"land_detector_minus_height_rule_{key}_s"] = ld - h
        if ld is not None and (prefer_ld or h is None):
            why = "" if prefer_ld else "; the height rule finds none"
            return ld, ld_text.format(ld_what) + why, ev
        if h is not None:
            why = (
                ""
                if not prefer_ld
                else ("; no land-detector transition" if has_ld else "; no land detector in the log")
            )
            return h, h_text.format(h_what) + why, ev
        return None, "", ev

    take = pick(ld_up, h_up, "landed -> flying", "rises above", "takeoff")
    land = pick(ld_down, h_down, "flying -> landed", "returns below", "landing")
    return take, land


def _airborne(carrier: Track, t: float, cfg: FieldLogConfig) -> bool:
    if not carrier.agl_t.size:
        return True
    h = float(interp_gapped(carrier.agl_t, carrier.agl_m, np.array([t]), 5.0)[0])
    return not np.isfinite(h) or h >= cfg.events.min_airborne_agl_m


def detect_events(carrier: Track, child: Track | None, grid: RelativeGrid | None, cfg: FieldLogConfig) -> EventResult:
    """Take-off, release, the terminal attempts with their outcomes, docking and landing, with their evidence."""
    ec = cfg.events
    labels = dict(zip(KINDS, ec.labels))
    events: list[Event] = []
    notes: list[str] = []
    candidates: list[dict[str, Any]] = []

    (take_t, take_src, take_ev), (land_t, land_src, land_ev) = _takeoff_landing(carrier, cfg)
    if take_t is not None:
        take_ev["logged_messages"] = _messages_near(carrier, take_t)
        events.append(Event("takeoff", labels["takeoff"], take_t, carrier.utc_iso(take_t), True, take_src, take_ev))
    else:
        notes.append("no take-off found: no land-detector transition and the carrier's AGL never exceeds takeoff_agl_m")

    motors: list[tuple[float, str]] = []
    if child is not None and child.thrust is not None and child.thrust[0].size:
        motors = motor_transitions(
            child.thrust[0], child.thrust[1], ec.child_motor_stopped_max, ec.child_motor_min_stop_s
        )

    step = mass_signal(carrier, cfg)
    release: Event | None = None
    attempts: list[Attempt] = []
    if step is None:
        notes.append("no carrier thrust to detect release and docking")
    else:
        dt = float(step.t[1] - step.t[0])
        half = round((ec.step_window_s + ec.step_guard_s) / dt)
        n_checks_required = ec.min_corroborations

        def evaluate(kind: str, i: int) -> tuple[Event, bool]:
            t_ev = _refine(step, i, half)
            r = float(step.rel_step[i])
            agl = (
                float(interp_gapped(carrier.agl_t, carrier.agl_m, np.array([t_ev]), 5.0)[0])
                if carrier.agl_t.size
                else float("nan")
            )
            ev: dict[str, Any] = {
                "carrier_thrust_step": _check(
                    r,
                    (-1 if kind == "release" else 1) * ec.thrust_step_min_rel,
                    True,
                    "relative",
                    before=float(step.before[i]),
                    after=float(step.after[i]),
                    compensated_for=step.compensation,
                    implied_payload_fraction_of_stack=(-r if kind == "release" else r / (1.0 + r)),
                ),
                "carrier_agl": _check(agl, ec.min_airborne_agl_m, bool(agl >= ec.min_airborne_agl_m), "m"),
            }
            checks = _child_checks(kind, t_ev, child, grid, cfg)
            avail = [c for c in checks.values() if c.get("available", True)]
            passed = sum(1 for c in avail if c["pass"])
            need = min(n_checks_required, len(avail))
            ev.update(checks)
            ev["corroboration"] = {"passed": passed, "available": len(avail), "required": need}
            ev["information"] = _information(t_ev, carrier, child, cfg)
            ok = bool(ev["carrier_agl"]["pass"]) and passed >= need
            confirmed = ok and child is not None and len(avail) > 0
            detected_by = "carrier thrust step" + (
                f" + {passed}/{len(avail)} child checks" if child is not None else " (no child log: unconfirmed)"
            )
            e = Event(kind, labels[kind], t_ev, carrier.utc_iso(t_ev), confirmed, detected_by, ev)
            return e, ok

        drops: list[Event] = []
        for i in _local_extrema(step.rel_step, ec.thrust_step_min_rel, -1, half):
            e, ok = evaluate("release", i)
            candidates.append({"kind": "drop", "t_s": e.t_s, "rel_step": float(step.rel_step[i]), "accepted": ok})
            if ok:
                drops.append(e)
        if drops:
            release = drops[0]  # the first accepted drop: later ones are lift-offs after aborted attempts
            events.append(release)
            rises: list[Event] = []
            for i in _local_extrema(step.rel_step, ec.thrust_step_min_rel, +1, half):
                if step.t[i] < release.t_s + ec.min_independent_flight_s:
                    continue
                e, ok = evaluate("docking", i)
                candidates.append({"kind": "rise", "t_s": e.t_s, "rel_step": float(step.rel_step[i]), "accepted": ok})
                if ok:
                    rises.append(e)
            attempts = _attempts(rises, drops[1:], motors, carrier, land_t, cfg, notes)
            if not attempts:
                notes.append("no docking found: no accepted rise of the carrier's thrust after release")
            elif attempts[-1].outcome == "docked":
                events.append(attempts[-1].contact)
            else:
                notes.append(
                    f"no docking: the last of {len(attempts)} touchdown(s) ended in a lift-off at "
                    f"{attempts[-1].liftoff_t_s:.2f} s ({attempts[-1].liftoff_by})"
                )
        else:
            notes.append("no release found: no accepted drop of the carrier's thrust while airborne")

    last = attempts[-1].contact if attempts and attempts[-1].outcome == "docked" else release
    if land_t is not None and take_t is not None and land_t <= take_t:
        land_t = None
    if land_t is not None and (last is None or land_t > last.t_s):
        land_ev["logged_messages"] = _messages_near(carrier, land_t)
        events.append(Event("landing", labels["landing"], land_t, carrier.utc_iso(land_t), True, land_src, land_ev))
    events.sort(key=lambda e: e.t_s)
    return EventResult(events, candidates, step, notes, attempts, motors)


def _attempts(
    rises: list[Event],
    drops: list[Event],
    motors: list[tuple[float, str]],
    carrier: Track,
    land_t: float | None,
    cfg: FieldLogConfig,
    notes: list[str],
) -> list[Attempt]:
    """Touchdowns in time order, each ended by the next lift-off (a carrier thrust drop or a child motor restart).

    Each accepted rise is a touchdown. Between a touchdown and the next (or the end of the log),
    an accepted drop of the carrier's thrust or a restart of the child's motors while the carrier
    is airborne is the lift-off that aborted it; a rise with neither before the next touchdown
    is counted aborted too (its lift-off was not seen). The last touchdown without a lift-off
    is the docking.
    """
    ec = cfg.events
    end_air = land_t if land_t is not None else float("inf")
    restarts = [t for t, kind in motors if kind == "start"]
    stops = [t for t, kind in motors if kind == "stop"]
    out: list[Attempt] = []
    for k, contact in enumerate(rises):
        nxt = rises[k + 1].t_s if k + 1 < len(rises) else end_air
        lo = contact.t_s + ec.step_guard_s
        drop = next((d for d in drops if lo < d.t_s < nxt), None)
        restart = next(
            (t for t in restarts if contact.t_s < t < nxt and t < end_air and _airborne(carrier, t, cfg)), None
        )
        stop = next((t for t in stops if abs(t - contact.t_s) <= ec.attempt_match_s), None)
        contact.evidence["child_motor_stop_t_s"] = stop
        att = Attempt(k + 1, contact, "docked")
        if drop is not None or restart is not None:
            att.outcome = "aborted"
            if drop is not None and (restart is None or abs(restart - drop.t_s) <= ec.attempt_match_s):
                att.liftoff_t_s, att.liftoff_by = (
                    drop.t_s,
                    "carrier thrust drop" + (" + child motors restart" if restart is not None else ""),
                )
                att.liftoff_evidence = dict(drop.evidence, child_motor_restart_t_s=restart)
            else:
                assert restart is not None
                att.liftoff_t_s, att.liftoff_by = restart, "child motors restart"
                att.liftoff_evidence = {"child_motor_restart_t_s": restart, "carrier_thrust_drop_t_s": None}
        elif k + 1 < len(rises):
            att.outcome = "aborted"
            att.liftoff_by = "not seen (another touchdown follows)"
            notes.append(
                f"touchdown {k + 1} at {contact.t_s:.2f} s is followed by touchdown {k + 2} without a lift-off "
                "in the carrier's thrust or the child's motors; counted as aborted"
            )
        out.append(att)
    for d in drops:
        if not out or d.t_s < out[0].contact.t_s:
            notes.append(f"carrier thrust drop at {d.t_s:.2f} s after release with the child not on the deck (ignored)")
    return out
