"""Per-vehicle tracks on the common time axis, and the carrier-child relative grid.

A :class:`Track` holds one vehicle's signals with times ``t`` (s) on the common axis (see
:mod:`skydock.fieldlog.sync`): horizontal position (N, E in m; the shared WGS-84 NED frame
when GNSS is available, else the vehicle's own estimator frame), ground-referenced AGL (m),
normalised thrust, magnetic-field norm (gauss), tilt (rad), NED vertical acceleration
(m/s^2), downward range (m) and the land-detector flag.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.reader import VehicleLog
from skydock.fieldlog.sync import (
    HeightTrack,
    NedReference,
    UtcClock,
    height_track,
    interp_gapped,
    to_ned,
    valid_fixes,
)

Series = tuple[np.ndarray, np.ndarray]


@dataclass
class Track:
    """One vehicle on the common time axis (``t`` in s)."""

    role: str
    log: VehicleLog
    clock: UtcClock | None
    utc0_s: float | None  # UTC of t = 0 (s since 1970), when known
    pos_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pos_n_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pos_e_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pos_frame: str = ""
    height: HeightTrack | None = None
    agl_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    agl_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    takeoff_t: float | None = None
    landing_t: float | None = None
    thrust: Series | None = None
    mag: Series | None = None
    tilt: Series | None = None
    az: Series | None = None
    distance: Series | None = None
    landed: Series | None = None
    start_t: float = 0.0
    end_t: float = 0.0
    t0_boot_s: float = 0.0

    def common(self, t_boot_s: np.ndarray) -> np.ndarray:
        """Boot seconds of this vehicle -> common time axis (s)."""
        return boot_to_common(self.clock, self.utc0_s, self.t0_boot_s)(t_boot_s)

    @property
    def has_position(self) -> bool:
        return self.pos_t.size > 0

    def utc_iso(self, t: float | None) -> str | None:
        """ISO-8601 UTC of common time ``t`` (None without UTC)."""
        if t is None or self.utc0_s is None or not np.isfinite(t):
            return None
        import datetime as _dt

        stamp = _dt.datetime.fromtimestamp(self.utc0_s + t, tz=_dt.UTC)
        return stamp.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def boot_to_common(clock: UtcClock | None, utc0_s: float | None, t0_boot_s: float) -> Callable[[Any], np.ndarray]:
    """Map boot seconds to the common axis: via UTC when both are known, else relative to ``t0_boot_s``."""
    if clock is not None and utc0_s is not None:
        c, u0 = clock, utc0_s
        return lambda t: np.asarray(c.to_utc_s(t) - u0)
    return lambda t: np.asarray(t, dtype=np.float64) - t0_boot_s


def build_track(
    log: VehicleLog,
    cfg: FieldLogConfig,
    clock: UtcClock | None,
    utc0_s: float | None,
    ref: NedReference | None,
    deck_height_m: float = 0.0,
    height: HeightTrack | None = None,
) -> Track:
    """Put one vehicle's signals on the common axis; GNSS N/E about ``ref`` when given."""
    conv = boot_to_common(clock, utc0_s, log.start_s)
    tr = Track(log.role, log, clock, utc0_s, t0_boot_s=log.start_s)
    tr.start_t, tr.end_t = float(conv(log.start_s)), float(conv(log.end_s))
    if ref is not None and log.gps is not None:
        ok = valid_fixes(log.gps, cfg)
        if ok.any():
            n, e, _ = to_ned(log.gps, ok, ref)
            tr.pos_t, tr.pos_n_m, tr.pos_e_m = conv(log.gps.t_s[ok]), n, e
            tr.pos_frame = f"WGS-84 local tangent NED about lat {ref.lat_deg:.7f}, lon {ref.lon_deg:.7f} ({ref.source})"
    if not tr.has_position and log.local is not None and log.local.t_s.size:
        k = log.local.xy_valid if log.local.xy_valid.any() else np.ones(log.local.t_s.size, dtype=bool)
        if k.any():
            tr.pos_t, tr.pos_n_m, tr.pos_e_m = conv(log.local.t_s[k]), log.local.x_m[k], log.local.y_m[k]
            tr.pos_frame = "estimator local NED (this vehicle's own origin; not comparable across vehicles)"
    tr.height = height if height is not None else height_track(log, cfg, deck_height_m)
    if tr.height is not None:
        tr.agl_t, tr.agl_m = conv(tr.height.t_s), tr.height.agl_m
        tr.takeoff_t = float(conv(tr.height.takeoff_s)) if tr.height.takeoff_s is not None else None
        tr.landing_t = float(conv(tr.height.landing_s)) if tr.height.landing_s is not None else None
    if log.thrust is not None:
        tr.thrust = (conv(log.thrust.t_s), log.thrust.v)
    if log.mag is not None:
        tr.mag = (conv(log.mag.t_s), log.mag.v)
    if log.attitude is not None:
        tr.tilt = (conv(log.attitude.t_s), log.attitude.tilt_rad)
    if log.local is not None:
        az = log.local.az_m_s2
        if np.isfinite(az).mean() > 0.5:
            tr.az = (conv(log.local.t_s), az)
        elif log.local.t_s.size > 5:
            t = log.local.t_s
            vz = log.local.vz_m_s
            if np.isfinite(vz).mean() > 0.5:
                dt = np.gradient(t)
                with np.errstate(invalid="ignore", divide="ignore"):
                    a = np.gradient(np.nan_to_num(vz)) / np.where(dt > 0, dt, np.nan)
                tr.az = (conv(t), a)
    if log.distance is not None:
        tr.distance = (conv(log.distance.t_s), log.distance.v)
    if log.landed is not None:
        tr.landed = (conv(log.landed.t_s), log.landed.v)
    return tr


@dataclass
class RelativeGrid:
    """Carrier and child on one uniform grid (``sync_rate_hz``) over the overlap of their positions."""

    t: np.ndarray
    carrier_n: np.ndarray
    carrier_e: np.ndarray
    child_n: np.ndarray
    child_e: np.ndarray
    carrier_agl: np.ndarray
    child_agl: np.ndarray

    @property
    def horizontal_sep_m(self) -> np.ndarray:
        return np.asarray(np.hypot(self.child_n - self.carrier_n, self.child_e - self.carrier_e))

    def rel(self) -> np.ndarray:
        """Child minus carrier: (N, E, AGL difference) per grid point, shape (n, 3)."""
        return np.stack(
            [self.child_n - self.carrier_n, self.child_e - self.carrier_e, self.child_agl - self.carrier_agl], axis=1
        )


def relative_grid(carrier: Track, child: Track, cfg: FieldLogConfig) -> RelativeGrid | None:
    """The relative grid, or None when the two tracks share no positioned time."""
    if not (carrier.has_position and child.has_position):
        return None
    lo = max(carrier.pos_t[0], child.pos_t[0])
    hi = min(carrier.pos_t[-1], child.pos_t[-1])
    if hi <= lo:
        return None
    dt = 1.0 / cfg.gnss.sync_rate_hz
    t = lo + dt * np.arange(int(np.floor((hi - lo) / dt)) + 1)
    g = cfg.gnss.max_gap_s

    def on(tt: np.ndarray, v: np.ndarray) -> np.ndarray:
        return interp_gapped(tt, v, t, g)

    return RelativeGrid(
        t,
        on(carrier.pos_t, carrier.pos_n_m),
        on(carrier.pos_t, carrier.pos_e_m),
        on(child.pos_t, child.pos_n_m),
        on(child.pos_t, child.pos_e_m),
        on(carrier.agl_t, carrier.agl_m) if carrier.agl_t.size else np.full(t.size, np.nan),
        on(child.agl_t, child.agl_m) if child.agl_t.size else np.full(t.size, np.nan),
    )
