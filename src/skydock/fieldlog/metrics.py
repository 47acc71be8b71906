"""The paper's outdoor metrics from the tracks and events.

* ``independent_flight_s``: docking minus release time.
* ``max_horizontal_separation_m``: largest carrier-child horizontal distance on the common
  UTC grid, between release and docking (the whole overlap when either is missing).
* ``carrier_agl_at_deployment_m``: the carrier's AGL at release (median over +-0.5 s).
* ``post_deployment_max_agl_m``: the carrier's largest AGL between release and docking
  (or the end of the log).
* ``carrier_displacement_m``: horizontal distance of the carrier between release and docking.
* ``docking_attempts``, ``aborted_docking_attempts``: touchdowns of the child on the deck and
  those that ended in a lift-off (:class:`~skydock.fieldlog.events.Attempt`).
* Outcome flags: ``airborne_deployment``, ``redocking``, ``recovered_stack_descent``
  (the carrier lands after docking and the child stays docked: its horizontal separation
  stays within ``docked_horizontal_max_m`` at the 95th percentile) and ``mission_success``.

A metric that cannot be computed is ``None`` and its reason is in ``missing``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.events import EventResult
from skydock.fieldlog.sync import interp_gapped, window_median
from skydock.fieldlog.tracks import RelativeGrid, Track

UNITS: dict[str, str] = {
    "independent_flight_s": "s",
    "max_horizontal_separation_m": "m",
    "max_separation_t_s": "s",
    "carrier_agl_at_deployment_m": "m",
    "post_deployment_max_agl_m": "m",
    "carrier_displacement_m": "m",
    "carrier_max_agl_m": "m",
    "child_max_agl_m": "m",
    "flight_time_s": "s",
}

OUTCOMES = ("airborne_deployment", "redocking", "recovered_stack_descent", "mission_success")


@dataclass
class Metrics:
    values: dict[str, Any] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    evidence: dict[str, Any] = field(default_factory=dict)

    def set(self, key: str, value: Any, reason_if_none: str = "") -> None:
        if value is None or (isinstance(value, float) and not np.isfinite(value)):
            self.values[key] = None
            self.missing[key] = reason_if_none or "could not be computed"
        else:
            self.values[key] = value
            self.missing.pop(key, None)


def _at(t: np.ndarray, v: np.ndarray, t0: float, half_s: float = 0.5) -> float:
    val = window_median(t, v, t0 - half_s, t0 + half_s)
    if not np.isfinite(val) and t.size:
        val = float(interp_gapped(t, v, np.array([t0]), 5.0)[0])
    return val


def compute_metrics(
    carrier: Track, child: Track | None, grid: RelativeGrid | None, ev: EventResult, cfg: FieldLogConfig
) -> Metrics:
    """All metrics that the data allow; the rest are marked missing with a reason."""
    m = Metrics()
    rel, dock = ev.get("release"), ev.get("docking")
    take, land = ev.get("takeoff"), ev.get("landing")
    no_rel = "no child release detected"
    no_dock = "no docking detected"

    m.set(
        "independent_flight_s",
        (dock.t_s - rel.t_s) if (rel and dock) else None,
        no_rel if rel is None else no_dock,
    )
    # separation
    if grid is None:
        reason = "needs GNSS positions of both vehicles on a common UTC axis"
        m.set("max_horizontal_separation_m", None, reason)
        m.set("max_separation_t_s", None, reason)
    else:
        sep = grid.horizontal_sep_m
        lo, hi = (rel.t_s, dock.t_s) if (rel and dock) else (grid.t[0], grid.t[-1])
        k = (grid.t >= lo) & (grid.t <= hi) & np.isfinite(sep)
        if k.any():
            i = int(np.flatnonzero(k)[np.argmax(sep[k])])
            m.set("max_horizontal_separation_m", float(sep[i]))
            m.set("max_separation_t_s", float(grid.t[i]))
            m.evidence["separation_interval_s"] = [float(lo), float(hi)]
            m.evidence["separation_interval"] = "release to docking" if (rel and dock) else "whole overlap"
        else:
            m.set("max_horizontal_separation_m", None, "no synchronised positions in the interval")
            m.set("max_separation_t_s", None, "no synchronised positions in the interval")
    # carrier altitudes
    has_agl = carrier.agl_t.size > 0
    if rel and has_agl:
        m.set("carrier_agl_at_deployment_m", _at(carrier.agl_t, carrier.agl_m, rel.t_s), "no carrier AGL at release")
        end = dock.t_s if dock else carrier.agl_t[-1]
        k = (carrier.agl_t >= rel.t_s) & (carrier.agl_t <= end) & np.isfinite(carrier.agl_m)
        m.set("post_deployment_max_agl_m", float(np.max(carrier.agl_m[k])) if k.any() else None, "no AGL after release")
    else:
        reason = no_rel if rel is None else "no carrier height (local position or GNSS)"
        m.set("carrier_agl_at_deployment_m", None, reason)
        m.set("post_deployment_max_agl_m", None, reason)
    if rel and dock and carrier.has_position:
        n0, e0 = _at(carrier.pos_t, carrier.pos_n_m, rel.t_s), _at(carrier.pos_t, carrier.pos_e_m, rel.t_s)
        n1, e1 = _at(carrier.pos_t, carrier.pos_n_m, dock.t_s), _at(carrier.pos_t, carrier.pos_e_m, dock.t_s)
        m.set("carrier_displacement_m", float(np.hypot(n1 - n0, e1 - e0)), "no carrier position at release/docking")
        m.evidence["carrier_displacement_frame"] = carrier.pos_frame
    else:
        m.set(
            "carrier_displacement_m",
            None,
            no_rel if rel is None else (no_dock if dock is None else "no carrier position"),
        )
    m.set("carrier_max_agl_m", float(np.nanmax(carrier.agl_m)) if has_agl else None, "no carrier height")
    if child is None:
        m.set("child_max_agl_m", None, "no child log")
    else:
        m.set("child_max_agl_m", float(np.nanmax(child.agl_m)) if child.agl_t.size else None, "no child height")
    m.set(
        "flight_time_s",
        (land.t_s - take.t_s) if (take and land) else None,
        "needs both take-off and landing of the carrier",
    )
    # terminal attempts that reached the deck
    m.values["docking_attempts"] = len(ev.attempts)
    m.values["aborted_docking_attempts"] = sum(a.outcome == "aborted" for a in ev.attempts)
    # outcomes
    m.values["airborne_deployment"] = rel is not None
    m.values["redocking"] = dock is not None
    descent: bool | None = None
    if dock is not None:
        landed_after = land is not None and land.t_s > dock.t_s
        stays = None
        if landed_after and grid is not None and land is not None:
            k = (
                (grid.t >= dock.t_s + cfg.events.step_guard_s)
                & (grid.t <= land.t_s)
                & np.isfinite(grid.horizontal_sep_m)
            )
            if k.sum() >= 2:
                p95 = float(np.percentile(grid.horizontal_sep_m[k], 95))
                stays = p95 <= cfg.events.docked_horizontal_max_m
                m.evidence["descent_separation_p95_m"] = p95
        descent = bool(landed_after and (stays is None or stays))
        m.evidence["descent_landed_after_docking"] = bool(landed_after)
        m.evidence["descent_child_stays_docked"] = stays
    m.values["recovered_stack_descent"] = bool(descent) if descent is not None else False
    m.values["mission_success"] = bool(rel is not None and dock is not None and descent)
    m.values["events_confirmed_by_child"] = bool(
        child is not None and all(e.confirmed for e in (rel, dock) if e is not None)
    )
    return m
