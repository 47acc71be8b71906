"""Synthetic carrier/child PX4 log pairs with known events and positions (tests, benchmark).

A kinematic deploy-mission-recover trial in the paper's shape: coupled take-off, climb to
the deployment altitude, airborne release, the carrier climbs and (optionally) translates,
the child flies a sortie relative to the carrier and docks at a known time, the recovered
stack descends and lands. All times ``tau`` (s) are relative to the carrier log's first
sample, which is also t = 0 of the analysis' common axis, so detected events compare
directly with :attr:`SyntheticTrial.release_s` etc.

Physics, enough for the analysis to be tested honestly:

* carrier thrust ``T = T_hover (m_eff / m_stack) (1 + a_up/g) / cos(tilt)`` with ``m_eff`` the
  stack mass (child on or off) through a first-order lag (the altitude controller), plus
  white noise and a slow wind wander; idle/disarmed on the ground;
* the child's motors: disarmed (NaN) on the deck, idle, spool-up at release, hover thrust
  in flight, spool-down and disarm after docking; four motors in ``actuator_motors``;
* tilt from horizontal acceleration; magnetic field = Earth field rotated to body + motor
  interference proportional to thrust + a docked-neighbour offset;
* downward range: deck gap when docked, height above the deck when over it, else AGL;
* each vehicle's estimator has its own NED origin (different x/y/z offsets), so only a
  ground-referenced AGL and the GNSS frame make the two comparable;
* GNSS with RTK noise, rows without fix / with UTC = 0 at the start, either PX4 layout, a
  child clock with drift and a non-zero ``timestamp_time_relative``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skydock.fieldlog import px4_topics
from skydock.fieldlog.ulog_writer import ULogWriter

G = 9.80665


@dataclass(frozen=True)
class SyntheticTrial:
    """One trial's timeline, vehicles, sensors and log formats (times in s since the carrier log start)."""

    duration_s: float = 240.0
    takeoff_s: float = 15.0
    deploy_agl_m: float = 7.6
    release_s: float = 45.0
    post_deploy_agl_m: float = 8.2
    independent_flight_s: float = 87.1
    carrier_displacement_ne_m: tuple[float, float] = (1.2, 1.13)
    child_excursion_ne_m: tuple[float, float] = (30.0, -31.0)
    child_cruise_above_m: float = 4.0
    descent_rate_m_s: float = 0.8
    release: bool = True
    docking: bool = True
    # vehicles
    carrier_mass_kg: float = 14.0
    child_mass_kg: float = 1.9
    carrier_hover_thrust: float = 0.55  # at stack mass
    child_hover_thrust: float = 0.45
    deck_height_m: float = 0.45  # child reference above the carrier reference when docked
    thrust_lag_s: float = 0.4
    # clocks and formats
    utc_start_us: int = 1_718_000_000_000_000
    carrier_boot_at_start_s: float = 4.2
    child_boot_at_start_s: float = 33.7
    child_log_start_s: float = -12.0
    child_log_end_s: float | None = None
    child_clock_drift_ppm: float = 25.0
    child_time_relative_us: int = -40_000
    carrier_gps_topic: str = "vehicle_gps_position"
    carrier_gps_layout: str = "legacy"
    child_gps_topic: str = "sensor_gps"
    child_gps_layout: str = "v115"
    carrier_thrust_topic: str = "vehicle_thrust_setpoint"
    child_thrust_topic: str = "actuator_motors"
    carrier_mag_topic: str = "vehicle_magnetometer"
    child_mag_topic: str = "sensor_mag"
    no_fix_s: float = 3.0
    # extra steps of the carrier's thrust that are not the child: (start s, end s, relative change), e.g. a
    # payload-like rise in a gust; the child's log does not show them (corroboration tests)
    carrier_thrust_steps: tuple[tuple[float, float, float], ...] = ()
    carrier_omit: tuple[str, ...] = ()  # topics not written (bad-input tests)
    child_omit: tuple[str, ...] = ()
    child_utc: bool = True  # False: the child's GNSS never reports UTC
    child_utc_shift_s: float = 0.0  # error of the child's UTC (non-overlap tests)
    # rates (Hz)
    gps_hz: float = 10.0
    attitude_hz: float = 100.0
    thrust_hz: float = 100.0
    mag_hz: float = 50.0
    local_hz: float = 50.0
    range_hz: float = 20.0
    child_range: bool = True
    carrier_range: bool = True
    # noise
    rtk_sigma_m: float = 0.01
    thrust_sigma: float = 0.008
    mag_sigma_ga: float = 0.002
    # site
    lat0_deg: float = 36.3720
    lon0_deg: float = 127.3620
    h0_m: float = 85.0  # ground ellipsoidal height
    geoid_m: float = 25.0
    seed: int = 1

    @property
    def docking_s(self) -> float:
        return self.release_s + self.independent_flight_s

    def replace(self, **kw: Any) -> SyntheticTrial:
        return dataclasses.replace(self, **kw)


def _smooth_path(tau: np.ndarray, knots: list[tuple[float, Any]]) -> np.ndarray:
    """Piecewise smoothstep between knots ``(tau_k, value_k)``; held outside."""
    vals = [np.atleast_1d(np.asarray(v, dtype=np.float64)) for _, v in knots]
    out = np.empty((tau.size, vals[0].size))
    out[:] = vals[0]
    for (t0, _), (t1, _), v0, v1 in zip(knots[:-1], knots[1:], vals[:-1], vals[1:]):
        if t1 <= t0:
            continue
        s = np.clip((tau - t0) / (t1 - t0), 0.0, 1.0)
        s = s * s * (3.0 - 2.0 * s)
        k = tau >= t0
        out[k] = v0 + (v1 - v0) * s[k, None]
    return out


def _lag(x: np.ndarray, dt: float, tau_s: float) -> np.ndarray:
    if tau_s <= 0:
        return x
    a = dt / (tau_s + dt)
    y = np.empty_like(x)
    acc = x[0]
    for i in range(x.size):  # short loop over the internal grid only
        acc += a * (x[i] - acc)
        y[i] = acc
    return y


def _ou(rng: np.random.Generator, n: int, dt: float, sigma: float, tau_s: float) -> np.ndarray:
    """Ornstein-Uhlenbeck wander (stationary std ``sigma``, correlation time ``tau_s``)."""
    a = np.exp(-dt / tau_s)
    w = rng.normal(0.0, sigma * np.sqrt(1 - a * a), n)
    y = np.empty(n)
    acc = 0.0
    for i in range(n):
        acc = a * acc + w[i]
        y[i] = acc
    return y


@dataclass
class _Truth:
    tau: np.ndarray
    n: np.ndarray
    e: np.ndarray
    agl: np.ndarray
    vn: np.ndarray
    ve: np.ndarray
    vd: np.ndarray
    an: np.ndarray
    ae: np.ndarray
    ad: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: float
    thrust: np.ndarray  # NaN = disarmed
    docked: np.ndarray  # child on the deck (bool)
    range_m: np.ndarray
    mag_extra: np.ndarray  # (n, 3) body-frame interference (gauss)


def _kinematics(tau: np.ndarray, ne: np.ndarray, agl: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    vn, ve = np.gradient(ne[:, 0], dt), np.gradient(ne[:, 1], dt)
    vu = np.gradient(agl, dt)
    an, ae, au = np.gradient(vn, dt), np.gradient(ve, dt), np.gradient(vu, dt)
    return {"vn": vn, "ve": ve, "vd": -vu, "an": an, "ae": ae, "ad": -au}


def simulate(trial: SyntheticTrial, dt: float = 0.01) -> tuple[_Truth, _Truth]:
    """Truth of carrier and child on an internal grid (``tau`` in s)."""
    tr = trial
    rng = np.random.default_rng(tr.seed)
    t_lo = min(0.0, tr.child_log_start_s) - 1.0
    t_hi = max(tr.duration_s, tr.child_log_end_s or tr.duration_s) + 1.0
    tau = np.arange(t_lo, t_hi + dt, dt)
    rel_s, dock_s = tr.release_s, tr.docking_s
    climb_T = max(4.0, tr.deploy_agl_m / 1.0)
    end_air = dock_s if (tr.release and tr.docking) else (rel_s + tr.independent_flight_s if tr.release else rel_s + 40)
    land_start = end_air + 5.0
    land_T = max(4.0, tr.post_deploy_agl_m / tr.descent_rate_m_s)
    # carrier height and horizontal path
    c_agl = _smooth_path(
        tau,
        [
            (tr.takeoff_s, 0.0),
            (tr.takeoff_s + climb_T, tr.deploy_agl_m),
            (rel_s + 5.0, tr.deploy_agl_m),
            (rel_s + 10.0, tr.post_deploy_agl_m),
            (land_start, tr.post_deploy_agl_m),
            (land_start + land_T, 0.0),
        ],
    )[:, 0]
    disp = np.asarray(tr.carrier_displacement_ne_m, dtype=np.float64)
    move_T = max(10.0, 1.5 * float(np.hypot(*disp)) / 2.0)
    c_ne = _smooth_path(tau, [(rel_s + 10.0, (0.0, 0.0)), (rel_s + 10.0 + move_T, tuple(disp))])
    # child relative to the carrier: N, E, up
    deck = tr.deck_height_m
    exc = np.asarray(tr.child_excursion_ne_m, dtype=np.float64)
    if tr.release:
        t_out0 = rel_s + 4.0
        t_back = (dock_s if tr.docking else end_air) - 8.0
        span = max(6.0, t_back - t_out0)
        knots: list[tuple[float, Any]] = [
            (rel_s, (0.0, 0.0, deck)),
            (t_out0, (0.0, 0.0, deck + 3.0)),
            (t_out0 + 0.35 * span, (exc[0], exc[1], tr.child_cruise_above_m)),
            (t_out0 + 0.65 * span, (exc[0], exc[1], tr.child_cruise_above_m)),
            (t_back, (0.0, 0.0, deck + 2.5)),
        ]
        if tr.docking:
            knots.append((dock_s, (0.0, 0.0, deck)))
        else:
            knots += [(end_air + 3.0, (4.0, 4.0, deck + 2.5))]
        rel = _smooth_path(tau, knots)
    else:
        rel = np.tile([0.0, 0.0, deck], (tau.size, 1))
    ch_ne = c_ne + rel[:, :2]
    ch_agl = c_agl + rel[:, 2]
    if tr.release and not tr.docking:
        # the child lands on the ground beside the carrier instead
        ground_T = 10.0
        k = tau >= end_air + 3.0
        fall = _smooth_path(tau, [(end_air + 3.0, 0.0), (end_air + 3.0 + ground_T, 1.0)])[:, 0]
        h_at = np.interp(end_air + 3.0, tau, ch_agl)
        ch_agl = np.where(k, h_at * (1 - fall), ch_agl)
    docked = np.ones(tau.size, dtype=bool)
    if tr.release:
        docked = tau < rel_s
        if tr.docking:
            docked |= tau >= dock_s
    # carrier thrust
    kc = _kinematics(tau, c_ne, c_agl, dt)
    kch = _kinematics(tau, ch_ne, ch_agl, dt)
    m_stack = tr.carrier_mass_kg + tr.child_mass_kg
    m = tr.carrier_mass_kg + tr.child_mass_kg * docked
    m_eff = _lag(m.astype(np.float64), dt, tr.thrust_lag_s)

    def attitude(k: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        pitch = -np.arctan2(k["an"], G - k["ad"])
        roll = np.arctan2(k["ae"], G - k["ad"])
        return roll, pitch

    c_roll, c_pitch = attitude(kc)
    c_roll = c_roll + np.deg2rad(0.4) * np.sin(2 * np.pi * 0.7 * tau)
    ch_roll, ch_pitch = attitude(kch)
    ch_roll = np.where(docked, c_roll, ch_roll)
    ch_pitch = np.where(docked, c_pitch, ch_pitch)
    cos_c = np.cos(c_roll) * np.cos(c_pitch)
    airborne_c = c_agl > 0.02
    extra = np.ones(tau.size)
    for t0, t1, rel_change in tr.carrier_thrust_steps:
        extra = extra * np.where((tau >= t0) & (tau < t1), 1.0 + rel_change, 1.0)
    extra = _lag(extra, dt, tr.thrust_lag_s)
    t_c = tr.carrier_hover_thrust * (m_eff / m_stack) * extra * (1.0 - kc["ad"] / G) / np.maximum(cos_c, 0.5)
    t_c = t_c + rng.normal(0.0, tr.thrust_sigma, tau.size) + _ou(rng, tau.size, dt, 0.004, 5.0)
    idle = 0.10
    land_end = land_start + land_T
    pre = (tau >= tr.takeoff_s - 6.0) & (tau < tr.takeoff_s)
    ramp = np.clip((tau - (tr.takeoff_s - 1.0)) / 1.0, 0.0, 1.0)
    ground_thr = np.where(pre, idle + (tr.carrier_hover_thrust - idle) * ramp, np.nan)
    post = (tau >= land_end) & (tau < land_end + 4.0)
    ground_thr = np.where(post, idle, ground_thr)
    t_c = np.where(airborne_c | ((tau > tr.takeoff_s) & (tau < land_end)), t_c, ground_thr)
    # child thrust
    cos_ch = np.cos(ch_roll) * np.cos(ch_pitch)
    t_ch = tr.child_hover_thrust * (1.0 - kch["ad"] / G) / np.maximum(cos_ch, 0.5) + rng.normal(0.0, 0.01, tau.size)
    t_ch = np.where(docked, np.nan, t_ch)
    if tr.release:
        k_idle = (tau >= rel_s - 8.0) & (tau < rel_s - 1.0)
        k_spool = (tau >= rel_s - 1.0) & (tau < rel_s)
        t_ch = np.where(k_idle, 0.08, t_ch)
        t_ch = np.where(k_spool, 0.08 + (tr.child_hover_thrust - 0.08) * (tau - (rel_s - 1.0)), t_ch)
        if tr.docking:
            k_down = (tau >= dock_s) & (tau < dock_s + 1.0)
            k_id2 = (tau >= dock_s + 1.0) & (tau < dock_s + 3.0)
            t_ch = np.where(k_down, tr.child_hover_thrust - (tr.child_hover_thrust - 0.08) * (tau - dock_s), t_ch)
            t_ch = np.where(k_id2, 0.08, t_ch)
        else:
            grounded = (tau > end_air + 13.0) & (ch_agl < 0.05)
            t_ch = np.where(grounded, np.nan, t_ch)
    # ranges
    over_deck = np.hypot(rel[:, 0], rel[:, 1]) < 0.45
    r_ch = np.where(over_deck & (rel[:, 2] >= deck - 1e-6), rel[:, 2] - deck + 0.12, ch_agl + 0.12)
    r_ch = np.where(docked, 0.12, r_ch) + rng.normal(0.0, 0.004, tau.size)
    r_c = c_agl + 0.30 + rng.normal(0.0, 0.01, tau.size)
    # magnetic interference (body frame, gauss)
    mag_c = np.zeros((tau.size, 3))
    mag_c[:, 2] = 0.02 * np.nan_to_num(t_c)
    mag_c[:, 0] = 0.012 * docked
    mag_ch = np.zeros((tau.size, 3))
    mag_ch[:, 2] = 0.03 * np.nan_to_num(t_ch) + 0.05 * docked
    carrier = _Truth(
        tau, c_ne[:, 0], c_ne[:, 1], c_agl, kc["vn"], kc["ve"], kc["vd"], kc["an"], kc["ae"], kc["ad"],
        c_roll, c_pitch, 0.5, t_c, docked, r_c, mag_c,
    )  # fmt: skip
    child = _Truth(
        tau, ch_ne[:, 0], ch_ne[:, 1], ch_agl, kch["vn"], kch["ve"], kch["vd"], kch["an"], kch["ae"], kch["ad"],
        ch_roll, ch_pitch, 0.9, t_ch, docked, r_ch, mag_ch,
    )  # fmt: skip
    return carrier, child


def _quat(roll: np.ndarray, pitch: np.ndarray, yaw: float) -> np.ndarray:
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


def _rot_ned_to_body(roll: np.ndarray, pitch: np.ndarray, yaw: float, v_ned: np.ndarray) -> np.ndarray:
    cy, sy = np.cos(yaw), np.sin(yaw)
    x = cy * v_ned[0] + sy * v_ned[1]
    y = -sy * v_ned[0] + cy * v_ned[1]
    z = np.full(roll.shape, v_ned[2])
    cp, sp = np.cos(pitch), np.sin(pitch)
    x, z = cp * x - sp * z, sp * x + cp * z
    cr, sr = np.cos(roll), np.sin(roll)
    y, z = cr * y + sr * z, -sr * y + cr * z
    return np.stack([x, y, z], axis=1)


def _write_vehicle(
    truth: _Truth,
    path: Path,
    tr: SyntheticTrial,
    *,
    role: str,
    tau_start: float,
    tau_end: float,
    boot_of_tau: Any,
    gps_topic: str,
    gps_layout: str,
    thrust_topic: str,
    mag_topic: str,
    time_relative_us: int,
    omit: tuple[str, ...],
    utc_valid: bool,
    utc_shift_s: float,
    origin: tuple[float, float, float],
    antenna_m: float,
    with_range: bool,
    rng: np.random.Generator,
) -> Path:
    w = ULogWriter(
        int(boot_of_tau(tau_start) * 1e6),
        info={"sys_name": "PX4", "ver_sw": "skydock-synthetic", "ver_hw": "SKYDOCK_SYNTH", "ver_sw_branch": role},
        parameters={"MAV_TYPE": 13 if role == "carrier" else 2, "MPC_THR_HOVER": 0.5},
    )

    def put(topic: str, cols: dict[str, Any]) -> None:
        if topic not in omit:
            w.append(topic, cols)

    def stamps(hz: float) -> tuple[np.ndarray, np.ndarray]:
        tau = tau_start + np.arange(0.0, tau_end - tau_start, 1.0 / hz)
        jitter = rng.uniform(-4e-4, 4e-4, tau.size)
        jitter[0] = 0.0
        tau = tau + jitter
        return tau, np.round(boot_of_tau(tau) * 1e6).astype(np.uint64)

    def at(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.interp(tau, truth.tau, x)

    # local position (own estimator origin)
    tau, ts = stamps(tr.local_hz)
    put(
        "vehicle_local_position",
        {
            "timestamp": ts,
            "timestamp_sample": ts,
            "xy_valid": 1,
            "z_valid": 1,
            "v_xy_valid": 1,
            "v_z_valid": 1,
            "x": at(truth.n, tau) - origin[0],
            "y": at(truth.e, tau) - origin[1],
            "z": -at(truth.agl, tau) + origin[2],
            "vx": at(truth.vn, tau),
            "vy": at(truth.ve, tau),
            "vz": at(truth.vd, tau),
            "ax": at(truth.an, tau),
            "ay": at(truth.ae, tau),
            "az": at(truth.ad, tau),
            "heading": truth.yaw,
            "xy_global": 1,
            "z_global": 1,
            "ref_lat": tr.lat0_deg,
            "ref_lon": tr.lon0_deg,
            "ref_alt": tr.h0_m - tr.geoid_m,
            "dist_bottom": at(truth.agl, tau),
            "eph": 0.05,
            "epv": 0.08,
        },
    )
    # attitude
    tau, ts = stamps(tr.attitude_hz)
    q = _quat(at(truth.roll, tau), at(truth.pitch, tau), truth.yaw)
    put("vehicle_attitude", {"timestamp": ts, "timestamp_sample": ts, "q": q})
    # thrust
    tau, ts = stamps(tr.thrust_hz)
    thr = np.interp(tau, truth.tau, np.nan_to_num(truth.thrust, nan=-1.0))
    disarmed = np.interp(tau, truth.tau, np.isnan(truth.thrust).astype(float)) > 0.5
    if thrust_topic == "vehicle_thrust_setpoint":
        xyz = np.zeros((tau.size, 3))
        xyz[:, 2] = np.where(disarmed, 0.0, -thr)
        put("vehicle_thrust_setpoint", {"timestamp": ts, "timestamp_sample": ts, "xyz": xyz})
    elif thrust_topic == "actuator_motors":
        n_m = 4 if role == "child" else 6
        ctrl = np.full((tau.size, 12), np.nan)
        bias = rng.normal(0.0, 0.02, n_m)
        for i in range(n_m):
            ctrl[:, i] = np.clip(thr + bias[i] + rng.normal(0.0, 0.01, tau.size), 0.0, 1.0)
        ctrl[disarmed, :n_m] = np.nan
        put("actuator_motors", {"timestamp": ts, "timestamp_sample": ts, "control": ctrl})
    elif thrust_topic == "actuator_outputs":
        n_m = 6 if role == "carrier" else 4
        out = np.zeros((tau.size, 16))
        pwm = 1000.0 + 1000.0 * np.clip(thr, 0.0, 1.0)
        for i in range(n_m):
            out[:, i] = np.where(disarmed, 900.0, pwm + rng.normal(0.0, 5.0, tau.size))
        put("actuator_outputs", {"timestamp": ts, "noutputs": n_m, "output": out})
    else:
        raise ValueError(f"unsupported synthetic thrust topic {thrust_topic!r}")
    # magnetometer (gauss): Earth field in NED rotated to body, plus interference
    tau, ts = stamps(tr.mag_hz)
    earth = np.array([0.21, -0.03, 0.44])
    b = _rot_ned_to_body(at(truth.roll, tau), at(truth.pitch, tau), truth.yaw, earth)
    extra = np.stack([at(truth.mag_extra[:, i], tau) for i in range(3)], axis=1)
    b = b + extra + rng.normal(0.0, tr.mag_sigma_ga, b.shape)
    if mag_topic == "vehicle_magnetometer":
        put("vehicle_magnetometer", {"timestamp": ts, "timestamp_sample": ts, "device_id": 1, "magnetometer_ga": b})
    else:
        put(
            "sensor_mag",
            {
                "timestamp": ts,
                "timestamp_sample": ts,
                "device_id": 2,
                "x": b[:, 0],
                "y": b[:, 1],
                "z": b[:, 2],
                "is_external": 1,
            },
        )
    # downward range
    if with_range:
        tau, ts = stamps(tr.range_hz)
        r = at(truth.range_m, tau)
        put(
            "distance_sensor",
            {
                "timestamp": ts,
                "device_id": 3,
                "min_distance": 0.05,
                "max_distance": 12.0,
                "current_distance": np.where(r > 12.0, 12.5, r),
                "variance": 1e-4,
                "signal_quality": np.where(r > 12.0, 0, 100),
                "type": 0,
                "q": np.tile([1.0, 0.0, 0.0, 0.0], (tau.size, 1)),
                "orientation": px4_topics.ROTATION_DOWNWARD_FACING,
            },
        )
    # GNSS
    import pymap3d

    tau, ts = stamps(tr.gps_hz)
    n = at(truth.n, tau) + rng.normal(0.0, tr.rtk_sigma_m, tau.size)
    e = at(truth.e, tau) + rng.normal(0.0, tr.rtk_sigma_m, tau.size)
    up = at(truth.agl, tau) + antenna_m + rng.normal(0.0, 2 * tr.rtk_sigma_m, tau.size)
    lat, lon, h = pymap3d.ned2geodetic(n, e, -up, tr.lat0_deg, tr.lon0_deg, tr.h0_m)
    lat, lon, h = np.asarray(lat), np.asarray(lon), np.asarray(h)
    ref_boot = ts.astype(np.float64) * 1e-6 + time_relative_us * 1e-6
    utc = np.round(tr.utc_start_us + (tau_of_boot(boot_of_tau, ref_boot) + utc_shift_s) * 1e6).astype(np.uint64)
    since = tau - tau_start
    nofix = since < tr.no_fix_s
    no_utc = since < 0.5 * tr.no_fix_s
    fix = np.where(nofix, 0, 6)
    utc = np.where(no_utc | (not utc_valid), 0, utc).astype(np.uint64)
    lat = np.where(nofix, 0.0, lat)
    lon = np.where(nofix, 0.0, lon)
    h = np.where(nofix, 0.0, h)
    cols: dict[str, Any] = {
        "timestamp": ts,
        "time_utc_usec": utc,
        "fix_type": fix,
        "eph": np.where(nofix, 99.0, 0.02),
        "epv": np.where(nofix, 99.0, 0.03),
        "satellites_used": np.where(nofix, 3, 24),
        "timestamp_time_relative": time_relative_us,
        "vel_n_m_s": at(truth.vn, tau),
        "vel_e_m_s": at(truth.ve, tau),
        "vel_d_m_s": at(truth.vd, tau),
        "vel_ned_valid": 1,
    }
    gps_fields, pos = px4_topics.gps_position_columns(gps_layout, lat, lon, h, np.where(nofix, 0.0, h - tr.geoid_m))
    w.add_topic(gps_topic, gps_fields)
    cols.update(pos)
    if gps_layout == "v115":
        cols["timestamp_sample"] = ts
    put(gps_topic, cols)
    # land detector and log strings
    tau, ts = stamps(1.0)
    landed = at(truth.agl, tau) < 0.05 if role == "carrier" else at(np.isnan(truth.thrust).astype(float), tau) > 0.5
    put("vehicle_land_detected", {"timestamp": ts, "landed": landed.astype(np.uint8), "ground_contact": landed})
    if role == "carrier":
        w.add_logged_message("[commander] Takeoff detected", int(boot_of_tau(tr.takeoff_s + 0.5) * 1e6))
    return w.write(path)


def tau_of_boot(boot_of_tau: Any, boot: np.ndarray) -> np.ndarray:
    """Invert the (affine) boot clock: tau for each boot time."""
    b0, b1 = float(boot_of_tau(0.0)), float(boot_of_tau(1.0))
    return (boot - b0) / (b1 - b0)


def write_pair(
    trial: SyntheticTrial, out_dir: str | Path, names: tuple[str, str] = ("carrier.ulg", "child.ulg")
) -> tuple[Path, Path]:
    """Write the carrier and child logs of ``trial`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    carrier, child = simulate(trial)
    rng = np.random.default_rng(trial.seed + 1000)
    drift = 1.0 + trial.child_clock_drift_ppm * 1e-6

    def carrier_boot(tau: Any) -> Any:
        return np.asarray(tau) + trial.carrier_boot_at_start_s

    def child_boot(tau: Any) -> Any:
        return trial.child_boot_at_start_s + (np.asarray(tau) - trial.child_log_start_s) * drift

    pc = _write_vehicle(
        carrier,
        out / names[0],
        trial,
        role="carrier",
        tau_start=0.0,
        tau_end=trial.duration_s,
        boot_of_tau=carrier_boot,
        gps_topic=trial.carrier_gps_topic,
        gps_layout=trial.carrier_gps_layout,
        thrust_topic=trial.carrier_thrust_topic,
        mag_topic=trial.carrier_mag_topic,
        time_relative_us=0,
        omit=trial.carrier_omit,
        utc_valid=True,
        utc_shift_s=0.0,
        origin=(0.0, 0.0, 0.12),
        antenna_m=0.25,
        with_range=trial.carrier_range,
        rng=rng,
    )
    pch = _write_vehicle(
        child,
        out / names[1],
        trial,
        role="child",
        tau_start=trial.child_log_start_s,
        tau_end=trial.child_log_end_s if trial.child_log_end_s is not None else trial.duration_s + 5.0,
        boot_of_tau=child_boot,
        gps_topic=trial.child_gps_topic,
        gps_layout=trial.child_gps_layout,
        thrust_topic=trial.child_thrust_topic,
        mag_topic=trial.child_mag_topic,
        time_relative_us=trial.child_time_relative_us,
        omit=trial.child_omit,
        utc_valid=trial.child_utc,
        utc_shift_s=trial.child_utc_shift_s,
        origin=(0.31, -0.22, -3.7),
        antenna_m=0.15,
        with_range=trial.child_range,
        rng=rng,
    )
    return pc, pch


def expected(trial: SyntheticTrial, dt: float = 0.01) -> dict[str, float | bool | None]:
    """Ground truth of the metrics (times on the common axis, s; distances m)."""
    carrier, child = simulate(trial, dt)
    tau = carrier.tau
    out: dict[str, float | bool | None] = {
        "release_s": trial.release_s if trial.release else None,
        "docking_s": trial.docking_s if (trial.release and trial.docking) else None,
        "independent_flight_s": trial.independent_flight_s if (trial.release and trial.docking) else None,
    }
    if trial.release:
        end = trial.docking_s if trial.docking else trial.duration_s
        k = (tau >= trial.release_s) & (tau <= end)
        sep = np.hypot(child.n - carrier.n, child.e - carrier.e)
        out["max_horizontal_separation_m"] = float(np.max(sep[k]))
        out["carrier_agl_at_deployment_m"] = float(np.interp(trial.release_s, tau, carrier.agl))
        out["post_deployment_max_agl_m"] = float(np.max(carrier.agl[k]))
        if trial.docking:
            n0, e0 = np.interp(trial.release_s, tau, carrier.n), np.interp(trial.release_s, tau, carrier.e)
            n1, e1 = np.interp(trial.docking_s, tau, carrier.n), np.interp(trial.docking_s, tau, carrier.e)
            out["carrier_displacement_m"] = float(np.hypot(n1 - n0, e1 - e0))
    out["mission_success"] = bool(trial.release and trial.docking)
    return out
