"""Synchronisation by GNSS UTC, the common local tangent NED frame, ground-referenced AGL.

* **Clock.** Each GNSS row carries ``time_utc_usec``, the UTC time at boot time
  ``timestamp + timestamp_time_relative``. Rows with UTC below ``utc_min_valid_s`` (0 before
  the receiver knows the time) are dropped; a robust fit (median, outlier rejection at
  ``utc_outlier_s``, optional linear drift) gives ``utc = t_boot + offset + drift (t_boot - t_ref)``.
  Rows need UTC, not a position fix: time is valid before the fix.
* **Common time axis.** ``t`` (s) = UTC minus the UTC of the carrier log's first sample; a
  single log without UTC uses its boot clock minus its first sample.
* **Horizontal frame.** Fixes with ``fix_type >= min_fix_type`` and ``eph <= max_eph_m`` are
  mapped with pymap3d ``geodetic2ned`` (WGS-84) about one reference: the carrier's median fix
  before take-off (or its first fix). Only N and E are used across vehicles.
* **Height.** Each vehicle's height (``-z`` of its estimator, or GNSS altitude) minus its own
  ground level (median before take-off) is its AGL; estimator z of two vehicles is never
  subtracted, as the paper prescribes.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.reader import GpsTrack, LocalPosition, VehicleLog


@dataclass(frozen=True)
class UtcClock:
    """``utc_s = t_boot_s + offset_s + drift (t_boot_s - t_ref_s)``; UTC in s since 1970."""

    offset_s: float
    t_ref_s: float
    drift: float  # dimensionless (1e-6 = 1 ppm)
    n_used: int
    n_rejected: int
    residual_rms_s: float

    def to_utc_s(self, t_boot_s: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t_boot_s, dtype=np.float64)
        return np.asarray(t + self.offset_s + self.drift * (t - self.t_ref_s))

    def to_boot_s(self, utc_s: np.ndarray | float) -> np.ndarray:
        u = np.asarray(utc_s, dtype=np.float64)
        return np.asarray((u - self.offset_s + self.drift * self.t_ref_s) / (1.0 + self.drift))

    def describe(self) -> dict[str, float | int]:
        return {
            "offset_s": self.offset_s,
            "drift_ppm": self.drift * 1e6,
            "rows_used": self.n_used,
            "rows_rejected": self.n_rejected,
            "residual_rms_s": self.residual_rms_s,
        }


def fit_utc_clock(gps: GpsTrack | None, cfg: FieldLogConfig) -> tuple[UtcClock | None, str]:
    """Fit the boot-to-UTC map from the GNSS rows; ``(None, reason)`` if it cannot be done."""
    if gps is None:
        return None, "no GNSS topic"
    gc = cfg.gnss
    utc_s = gps.utc_us * 1e-6
    ok = np.isfinite(utc_s) & np.isfinite(gps.t_utc_ref_s) & (utc_s >= gc.utc_min_valid_s) & (utc_s < 4.0e9)
    n_total = int(np.count_nonzero(gps.utc_us > 0))
    if np.count_nonzero(ok) < 2:
        return None, "no GNSS row carries a valid UTC time (time_utc_usec is 0 or implausible)"
    t = gps.t_utc_ref_s[ok]
    off = utc_s[ok] - t
    m = float(np.median(off))
    keep = np.abs(off - m) <= gc.utc_outlier_s
    t_ref = float(np.median(t[keep]))
    offset, drift = float(np.median(off[keep])), 0.0
    for _ in range(2):
        if gc.fit_clock_drift and np.count_nonzero(keep) >= 10 and np.ptp(t[keep]) > 10.0:
            tk, ok_off = t[keep] - t_ref, off[keep]
            a = np.vstack([np.ones_like(tk), tk]).T
            (offset, drift), *_ = np.linalg.lstsq(a, ok_off, rcond=None)
            offset, drift = float(offset), float(drift)
        else:
            offset = float(np.median(off[keep]))
        resid = off - (offset + drift * (t - t_ref))
        keep = np.abs(resid) <= gc.utc_outlier_s
        if not keep.any():
            return None, "GNSS UTC times are inconsistent with the log clock"
    resid = off[keep] - (offset + drift * (t[keep] - t_ref))
    clock = UtcClock(
        offset_s=offset,
        t_ref_s=t_ref,
        drift=drift,
        n_used=int(np.count_nonzero(keep)),
        n_rejected=int(n_total - np.count_nonzero(keep)),
        residual_rms_s=float(np.sqrt(np.mean(resid**2))) if resid.size else 0.0,
    )
    return clock, ""


# ---------------------------------------------------------------------------- series helpers


def interp_gapped(t_src: np.ndarray, v_src: np.ndarray, t_q: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Linear interpolation; NaN outside the samples or between samples more than ``max_gap_s`` apart."""
    t_q = np.asarray(t_q, dtype=np.float64)
    out = np.full(t_q.shape, np.nan)
    ok = np.isfinite(v_src) & np.isfinite(t_src)
    t_src, v_src = t_src[ok], v_src[ok]
    if t_src.size == 0:
        return out
    if t_src.size == 1:
        hit = np.abs(t_q - t_src[0]) <= 0.5 * max_gap_s
        out[hit] = v_src[0]
        return out
    idx = np.searchsorted(t_src, t_q)
    lo = np.clip(idx - 1, 0, t_src.size - 1)
    hi = np.clip(idx, 0, t_src.size - 1)
    exact = (t_src[hi] == t_q) | (t_src[lo] == t_q)
    inside = (t_q >= t_src[0]) & (t_q <= t_src[-1]) & (((t_src[hi] - t_src[lo]) <= max_gap_s) | exact)
    out[inside] = np.interp(t_q[inside], t_src, v_src)
    return out


def bin_mean(t: np.ndarray, v: np.ndarray, t0: float, dt: float, n: int) -> np.ndarray:
    """Mean of ``v`` in bins ``[t0 + k dt, t0 + (k+1) dt)``; NaN for empty bins."""
    ok = np.isfinite(v) & np.isfinite(t)
    k = np.floor((t[ok] - t0) / dt).astype(np.int64)
    inb = (k >= 0) & (k < n)
    k, vv = k[inb], v[ok][inb]
    s = np.bincount(k, weights=vv, minlength=n)
    c = np.bincount(k, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, s / np.maximum(c, 1), np.nan)


def fill_short_gaps(x: np.ndarray, max_gap: int) -> np.ndarray:
    """Linearly fill NaN runs of at most ``max_gap`` samples that have data on both sides."""
    x = x.copy()
    ok = np.isfinite(x)
    if ok.all() or not ok.any():
        return x
    idx = np.arange(x.size)
    filled = np.interp(idx, idx[ok], x[ok])
    # run length of each NaN run
    nan = ~ok
    starts = np.flatnonzero(nan & np.concatenate([[True], ~nan[:-1]]))
    ends = np.flatnonzero(nan & np.concatenate([~nan[1:], [True]]))
    for s, e in zip(starts, ends):
        if s > 0 and e < x.size - 1 and e - s + 1 <= max_gap:
            x[s : e + 1] = filled[s : e + 1]
    return x


def rolling_median(x: np.ndarray, w: int) -> np.ndarray:
    """Centred rolling median over ``w`` samples (edges replicate the end values; NaN ignored).

    ``w <= 1`` returns a copy. Without NaN the fast ``np.median`` path is used.
    """
    if w <= 1 or x.size == 0:
        return x.copy()
    pad = w // 2
    has_nan = bool(np.isnan(x).any())
    if has_nan:
        xp = np.pad(x, (pad, w - 1 - pad), mode="constant", constant_values=np.nan)
    else:
        xp = np.pad(x, (pad, w - 1 - pad), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(xp, w)
    if not has_nan:
        return np.asarray(np.median(win, axis=1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(np.nanmedian(win, axis=1))


def window_median(t: np.ndarray, v: np.ndarray, lo: float, hi: float) -> float:
    """Median of ``v`` over ``lo <= t <= hi`` (NaN if empty)."""
    k = (t >= lo) & (t <= hi) & np.isfinite(v)
    return float(np.median(v[k])) if k.any() else float("nan")


# ---------------------------------------------------------------------------- geodesy


@dataclass(frozen=True)
class NedReference:
    """WGS-84 origin of the local tangent NED frame."""

    lat_deg: float
    lon_deg: float
    h_m: float
    source: str


def valid_fixes(gps: GpsTrack, cfg: FieldLogConfig) -> np.ndarray:
    """Rows usable as positions: fix type, accuracy and plausible coordinates."""
    gc = cfg.gnss
    ok = (gps.fix_type >= gc.min_fix_type) & np.isfinite(gps.lat_deg) & np.isfinite(gps.lon_deg)
    ok &= (np.abs(gps.lat_deg) <= 90.0) & (np.abs(gps.lon_deg) <= 180.0)
    ok &= ~((gps.lat_deg == 0.0) & (gps.lon_deg == 0.0))
    ok &= ~(np.isfinite(gps.eph_m) & (gps.eph_m > gc.max_eph_m))
    h = gnss_height(gps)
    ok &= np.isfinite(h) & (np.abs(h) < 1.0e5)
    if ok.sum() >= 5:  # drop fixes far from the bulk (damaged rows): > 50 km from the median
        lat0, lon0 = np.median(gps.lat_deg[ok]), np.median(gps.lon_deg[ok])
        far = (np.abs(gps.lat_deg - lat0) > 0.5) | (np.abs(gps.lon_deg - lon0) > 0.5)
        ok &= ~far
    return np.asarray(ok)


def gnss_height(gps: GpsTrack) -> np.ndarray:
    """Ellipsoidal height where the log has it (non-zero), else MSL altitude (m)."""
    e = gps.alt_ellipsoid_m
    if np.count_nonzero(np.isfinite(e) & (e != 0.0)) >= 0.9 * max(1, e.size):
        return e
    return gps.alt_msl_m


def make_reference(gps: GpsTrack, ok: np.ndarray, t_takeoff_s: float | None, mode: str) -> NedReference:
    """The NED origin from the carrier's fixes (``ok`` rows)."""
    h = gnss_height(gps)
    if mode == "carrier_takeoff" and t_takeoff_s is not None:
        pre = ok & (gps.t_s <= t_takeoff_s)
        if pre.sum() >= 1:
            return NedReference(
                float(np.median(gps.lat_deg[pre])),
                float(np.median(gps.lon_deg[pre])),
                float(np.median(h[pre])),
                "carrier median fix before take-off",
            )
    i = int(np.flatnonzero(ok)[0])
    return NedReference(float(gps.lat_deg[i]), float(gps.lon_deg[i]), float(h[i]), "carrier first fix")


def to_ned(gps: GpsTrack, ok: np.ndarray, ref: NedReference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """North, east, down (m) of the ``ok`` fixes about ``ref`` (WGS-84, pymap3d)."""
    import pymap3d

    n, e, d = pymap3d.geodetic2ned(
        gps.lat_deg[ok], gps.lon_deg[ok], gnss_height(gps)[ok], ref.lat_deg, ref.lon_deg, ref.h_m
    )
    return np.asarray(n, dtype=np.float64), np.asarray(e, dtype=np.float64), np.asarray(d, dtype=np.float64)


# ---------------------------------------------------------------------------- height


@dataclass
class HeightTrack:
    """AGL (m) of one vehicle on its boot clock, with how it was ground-referenced."""

    t_s: np.ndarray
    agl_m: np.ndarray
    source: str
    ground_level_m: float
    ground_reference: str
    takeoff_s: float | None
    landing_s: float | None


def _height_signal(log: VehicleLog, cfg: FieldLogConfig) -> tuple[np.ndarray, np.ndarray, str] | None:
    local: LocalPosition | None = log.local
    want = cfg.height.source
    if want == "local_z" and local is not None and np.count_nonzero(local.z_valid) >= 2:
        k = local.z_valid
        return local.t_s[k], -local.z_m[k], "estimator local z (ground-referenced)"
    if log.gps is not None:
        ok = valid_fixes(log.gps, cfg)
        if ok.sum() >= 2:
            src = "GNSS altitude (ground-referenced)"
            return log.gps.t_s[ok], gnss_height(log.gps)[ok], src if want == "gnss" else src + " (no local z)"
    if local is not None and local.t_s.size >= 2:
        return local.t_s, -local.z_m, "estimator local z (ground-referenced; validity flags unset)"
    return None


def _crossings(t: np.ndarray, h: np.ndarray, level: float) -> tuple[float | None, float | None]:
    """Take-off and landing times of a smoothed height ``h`` (ground = 0).

    Take-off: the first rise above ``level``, moved back to the last sample at or below
    ``0.2 level`` before it (where the climb began); landing: the last fall below ``level``,
    moved forward to the first sample at or below ``0.2 level`` after it.
    """
    above = h > level
    if not above.any():
        return None, None
    low = h <= 0.2 * level
    i_up = int(np.argmax(above))
    up: float | None = None
    if i_up > 0:
        k = np.flatnonzero(low[:i_up])
        up = float(t[k[-1]]) if k.size else float(t[i_up])
    i_last = int(above.size - 1 - np.argmax(above[::-1]))
    down: float | None = None
    if i_last + 1 < above.size:
        k = np.flatnonzero(low[i_last + 1 :])
        down = float(t[i_last + 1 + k[0]]) if k.size else float(t[i_last + 1])
    return up, down


def height_track(log: VehicleLog, cfg: FieldLogConfig, deck_height_m: float = 0.0) -> HeightTrack | None:
    """Ground-referenced AGL: height minus the median height before take-off (or after landing)."""
    sig = _height_signal(log, cfg)
    if sig is None:
        return None
    t, h, source = sig
    hc = cfg.height
    if t.size < 2:
        return None
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
    w = max(1, round(1.0 / max(dt, 1e-3)))
    hs = rolling_median(h, w) if t.size > w else h
    g0 = float(np.nanmedian(h[t <= t[0] + hc.ground_window_s]))
    up, _ = _crossings(t, hs - g0, hc.takeoff_agl_m)
    ground, ref = g0, "median over the first part of the log"
    starts_airborne = log.landed is not None and log.landed.v.size > 0 and log.landed.v[0] < 0.5
    if up is not None:
        pre = t <= up - hc.ground_margin_s
        if pre.sum() >= 3:
            ground, ref = float(np.median(h[pre])), "take-off level (median before take-off)"
    elif starts_airborne and log.landed is not None and np.any(log.landed.v > 0.5):
        t_land = float(log.landed.t_s[np.flatnonzero(log.landed.v > 0.5)[-1]])
        post = t >= t_land
        if post.sum() >= 3:
            ground, ref = float(np.median(h[post])), "landing level (log starts airborne)"
    up, down = _crossings(t, hs - ground, hc.takeoff_agl_m)
    agl = h - ground + deck_height_m
    return HeightTrack(t, agl, source, ground, ref, up, down)
