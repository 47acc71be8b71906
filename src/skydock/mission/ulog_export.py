"""Field-style PX4 logs of a simulated mission, and the results computed from those logs only.

:func:`write_mission_logs` turns a :class:`~skydock.mission.trace.MissionTrace` (world ENU,
bodies FLU, 20 Hz) into one ULog file per vehicle with :mod:`skydock.fieldlog`'s writer, as
the two autopilots would have logged the flight; :func:`analyze_mission_logs` runs the same
analysis as for field logs (:func:`skydock.fieldlog.analysis.analyze`) on the two files and
checks it, terminal attempt by terminal attempt, against skydock's own
``skydock_mission_phase`` topic (:func:`skydock.fieldlog.attempts.compare_attempts`).

This module lives beside the mission code because it knows the simulator's trace and the
supervisor's phases; :mod:`skydock.fieldlog` knows neither (it must work on field logs alone).

Frames and conversions (the ENU -> NED boundary of ``docs/fieldlog.md``):

* ``vehicle_local_position`` is NED about each vehicle's own estimator origin, its position at
  the trace's first row: ``x = y_ENU - y0``, ``y = x_ENU - x0``, ``z = -(z_ENU - z0)``; velocity
  from the trace, acceleration by differencing it; ``ref_lat/ref_lon`` the geodetic position of
  that origin and ``ref_alt`` its MSL height; ``dist_bottom`` the height above that origin
  (flat terrain at the take-off level).
* GNSS: ``rtk_p_W_m`` (else ``p_W_m``) -> WGS-84 with pymap3d ``enu2geodetic`` about the mission
  origin (``meta``: ``origin_lat_deg``, ``origin_lon_deg``, ``origin_alt_m`` ellipsoidal);
  MSL height = ellipsoidal - ``meta["geoid_undulation_m"]`` (0 when absent); fix type 6 (RTK
  fixed); ``time_utc_usec = utc_start_us + t``; 10 Hz.
* Attitude: ``q_NED_FRD = q_NED_ENU * q_ENU_FLU * q_FLU_FRD``
  (:func:`skydock.rotations.quat_flu_enu_to_frd_ned`):
  nose north level is yaw 0, nose east +90 deg; FLU roll = FRD roll, FLU pitch = -FRD pitch.
* Magnetometer (gauss, body FRD): the Earth field :data:`EARTH_FIELD_NED_GA` rotated into the
  body, plus motor interference along body z proportional to the mean motor thrust, plus white
  noise seeded from ``meta["seed"]``/``meta["trial"]``.
* Thrust: ``vehicle_thrust_setpoint.xyz[2] = -mean(motor_thrust_frac)`` while armed (0 disarmed);
  ``actuator_motors.control[i] = motor_thrust_frac[:, i]``, NaN when disarmed and for unused
  channels, as PX4 logs them.

Clocks: each autopilot's boot clock (microseconds) runs from its own boot, the child's computer
booted later than the carrier's (:data:`BOOT_AT_START_S`), and each crystal drifts by a few ppm
(:data:`CLOCK_DRIFT_PPM`); only GNSS UTC aligns the two logs, as in the field.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

import numpy as np

from skydock.autonomy.mission import Phase
from skydock.errors import InputFileError
from skydock.fieldlog import px4_topics
from skydock.fieldlog.analysis import analyze
from skydock.fieldlog.attempts import Touchdown, compare_attempts
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.ulog_writer import ULogWriter
from skydock.mission.trace import MissionTrace, VehicleTrace
from skydock.rotations import enu_to_ned, quat_flu_enu_to_frd_ned, quat_to_rotmat, yaw_ned_rad

GPS_RATE_HZ = 10.0  # GNSS rows per second (every other trace row at 20 Hz)
LAND_DETECTED_RATE_HZ = 1.0  # vehicle_land_detected: 1 Hz heartbeat plus every change
BOOT_AT_START_S = {"carrier": 41.372, "child": 17.904}  # boot clock at the trace's first row (s)
CLOCK_DRIFT_PPM = {"carrier": -6.0, "child": 21.0}  # autopilot crystal error
EARTH_FIELD_NED_GA = np.array([0.21, -0.03, 0.44])  # Earth field, NED, gauss (mid-latitude, same as synthetic)
MOTOR_MAG_GA = {"carrier": 0.02, "child": 0.03}  # body-z interference per unit mean motor thrust (gauss)
MAG_NOISE_GA = 0.002
MAV_TYPE = {"carrier": 13, "child": 2}  # MAV_TYPE_HEXAROTOR, MAV_TYPE_QUADROTOR
RANGE_MIN_M, RANGE_MAX_M = 0.01, 40.0  # distance_sensor limits (widened to the readings when they exceed them)
REQUIRED_META = ("origin_lat_deg", "origin_lon_deg", "origin_alt_m", "utc_start_us")
_MIN_UTC_US = 1_000_000_000 * 1_000_000  # 2001-09-09: below it the analysis treats UTC as unknown
_ACTUATOR_CHANNELS = 12

# ---------------------------------------------------------------------------- writing


def _check_trace(trace: MissionTrace) -> None:
    trace.check()
    t = np.asarray(trace.t_s, dtype=np.float64)
    if t.size < 2:
        raise InputFileError(f"mission trace: {t.size} samples; at least 2 are needed to write logs")
    bad = np.flatnonzero(~(np.diff(t) > 0.0))
    if not np.all(np.isfinite(t)) or bad.size:
        i = int(bad[0]) + 1 if bad.size else int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputFileError(f"mission trace: t_s is not finite and strictly increasing (row {i})")
    missing = [k for k in REQUIRED_META if k not in trace.meta]
    if missing:
        raise InputFileError(f"mission trace: meta lacks {', '.join(missing)} (needed for the GNSS fixes and UTC)")
    if int(trace.meta["utc_start_us"]) < _MIN_UTC_US:
        raise InputFileError(
            f"mission trace: meta utc_start_us = {trace.meta['utc_start_us']} is not UTC microseconds after 2001"
        )
    for name in ("carrier", "child"):
        v = trace.vehicle(name)
        if v.range_orientation not in ("down", "up"):
            raise InputFileError(f"mission trace: {name}.range_orientation = {v.range_orientation!r}; expected down/up")


def _seed_int(value: Any) -> int:
    """A non-negative integer from a meta seed/trial entry (ints as they are, anything else hashed)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return abs(int(value))
    import zlib

    return zlib.crc32(str(value).encode())


def _rng(trace: MissionTrace, k: int) -> np.random.Generator:
    """The magnetometer noise stream of vehicle ``k``, seeded from ``meta["seed"]`` and ``meta["trial"]``."""
    seed = [_seed_int(trace.meta.get("seed", 0)), _seed_int(trace.meta.get("trial", 0)), k]
    return np.random.default_rng(np.random.SeedSequence(seed))


def _flag(trace: MissionTrace, key: str, n: int, dtype: Any = np.uint8) -> np.ndarray:
    val = trace.flags.get(key)
    return np.zeros(n, dtype=dtype) if val is None else np.asarray(val).astype(dtype)


def _decimate(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the rows that start a new period of ``rate_hz`` (the first row included)."""
    k = np.floor((t_s - t_s[0]) * rate_hz + 1e-6)
    return np.flatnonzero(np.concatenate([[True], np.diff(k) > 0]))


def _write_vehicle(trace: MissionTrace, role: str, path: Path, gps_layout: str) -> Path:
    v: VehicleTrace = trace.vehicle(role)
    meta = trace.meta
    t = np.asarray(trace.t_s, dtype=np.float64)
    n = t.size
    rel_s = t - t[0]
    boot_s = BOOT_AT_START_S[role] + rel_s * (1.0 + CLOCK_DRIFT_PPM[role] * 1e-6)
    ts = np.round(boot_s * 1e6).astype(np.uint64)
    rng = _rng(trace, 0 if role == "carrier" else 1)

    info: dict[str, str | int | float] = {
        "sys_name": "PX4",
        "ver_sw": "skydock-sim",
        "ver_hw": "SKYDOCK_MUJOCO",
        "ver_sw_branch": role,
        "skydock_scenario": str(meta.get("scenario", "")),
        "skydock_seed": str(meta.get("seed", "")),
        "skydock_trial": str(meta.get("trial", "")),
    }
    w = ULogWriter(int(ts[0]), info=info, parameters={"MAV_TYPE": MAV_TYPE[role]})

    import pymap3d

    lat0, lon0, h0 = float(meta["origin_lat_deg"]), float(meta["origin_lon_deg"]), float(meta["origin_alt_m"])
    geoid_m = float(meta.get("geoid_undulation_m", 0.0) or 0.0)
    p = np.asarray(v.p_W_m, dtype=np.float64)
    vel = np.asarray(v.v_W_m_s, dtype=np.float64)
    armed = np.asarray(v.armed).astype(bool)
    thrust = np.nan_to_num(np.asarray(v.motor_thrust_frac, dtype=np.float64), nan=0.0)
    mean_thrust = np.where(armed, thrust.mean(axis=1), 0.0)

    # attitude (FRD -> NED)
    q = quat_flu_enu_to_frd_ned(v.quat_wxyz)
    heading = yaw_ned_rad(q)
    w.append("vehicle_attitude", {"timestamp": ts, "timestamp_sample": ts, "q": q})

    # local position: NED about the vehicle's own position at the first row
    p_ned = enu_to_ned(p - p[0])
    v_ned = enu_to_ned(vel)
    a_ned = np.gradient(v_ned, t, axis=0)
    lat_r, lon_r, h_r = pymap3d.enu2geodetic(p[0, 0], p[0, 1], p[0, 2], lat0, lon0, h0)
    w.append(
        "vehicle_local_position",
        {
            "timestamp": ts,
            "timestamp_sample": ts,
            "xy_valid": 1,
            "z_valid": 1,
            "v_xy_valid": 1,
            "v_z_valid": 1,
            "x": p_ned[:, 0],
            "y": p_ned[:, 1],
            "z": p_ned[:, 2],
            "vx": v_ned[:, 0],
            "vy": v_ned[:, 1],
            "vz": v_ned[:, 2],
            "ax": a_ned[:, 0],
            "ay": a_ned[:, 1],
            "az": a_ned[:, 2],
            "heading": heading,
            "xy_global": 1,
            "z_global": 1,
            "ref_timestamp": ts[0],
            "ref_lat": float(lat_r),
            "ref_lon": float(lon_r),
            "ref_alt": float(h_r) - geoid_m,
            "dist_bottom": np.maximum(-p_ned[:, 2], 0.0),
            "dist_bottom_valid": 1,
            "eph": 0.02,
            "epv": 0.03,
        },
    )

    # thrust and motors
    xyz = np.zeros((n, 3))
    xyz[:, 2] = -mean_thrust
    w.append("vehicle_thrust_setpoint", {"timestamp": ts, "timestamp_sample": ts, "xyz": xyz})
    n_rot = min(thrust.shape[1], _ACTUATOR_CHANNELS)
    control = np.full((n, _ACTUATOR_CHANNELS), np.nan)
    control[:, :n_rot] = np.where(armed[:, None], thrust[:, :n_rot], np.nan)
    w.append("actuator_motors", {"timestamp": ts, "timestamp_sample": ts, "control": control})

    # magnetometer: Earth field into body FRD, motor interference, noise
    r_ned_frd = quat_to_rotmat(q)
    b = np.einsum("nji,j->ni", r_ned_frd, EARTH_FIELD_NED_GA)
    b[:, 2] += MOTOR_MAG_GA[role] * mean_thrust
    b += rng.normal(0.0, MAG_NOISE_GA, b.shape)
    w.append("vehicle_magnetometer", {"timestamp": ts, "timestamp_sample": ts, "device_id": 1, "magnetometer_ga": b})

    # range sensor
    r = np.asarray(v.range_m, dtype=np.float64)
    valid = np.asarray(v.range_valid).astype(bool) & np.isfinite(r)
    lo = min(RANGE_MIN_M, float(r[valid].min())) if valid.any() else RANGE_MIN_M
    hi = max(RANGE_MAX_M, float(r[valid].max())) if valid.any() else RANGE_MAX_M
    up = v.range_orientation == "up"
    w.append(
        "distance_sensor",
        {
            "timestamp": ts,
            "device_id": 3,
            "min_distance": lo,
            "max_distance": hi,
            "current_distance": np.where(valid, r, np.where(np.isfinite(r), r, hi)),
            "variance": 1e-4,
            "signal_quality": np.where(valid, 100, 0),
            "type": 0,  # MAV_DISTANCE_SENSOR_LASER
            "h_fov": 0.05,
            "v_fov": 0.05,
            "q": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            "orientation": px4_topics.ROTATION_UPWARD_FACING if up else px4_topics.ROTATION_DOWNWARD_FACING,
        },
    )

    # GNSS
    k = _decimate(t, GPS_RATE_HZ)
    src = np.asarray(v.rtk_p_W_m if v.rtk_p_W_m is not None else p, dtype=np.float64)[k]
    lat, lon, h = pymap3d.enu2geodetic(src[:, 0], src[:, 1], src[:, 2], lat0, lon0, h0)
    gps_fields, pos = px4_topics.gps_position_columns(gps_layout, lat, lon, h, np.asarray(h) - geoid_m)
    utc = int(meta["utc_start_us"]) + np.round(t[k] * 1e6).astype(np.int64)
    speed = np.hypot(vel[k, 0], vel[k, 1])
    cols: dict[str, Any] = {
        "timestamp": ts[k],
        "time_utc_usec": utc.astype(np.uint64),
        "fix_type": 6,  # RTK fixed
        "eph": 0.02,
        "epv": 0.03,
        "hdop": 0.6,
        "vdop": 0.9,
        "satellites_used": 24,
        "s_variance_m_s": 0.02,
        "vel_m_s": speed,
        "vel_n_m_s": vel[k, 1],
        "vel_e_m_s": vel[k, 0],
        "vel_d_m_s": -vel[k, 2],
        "cog_rad": np.arctan2(vel[k, 0], vel[k, 1]),
        "vel_ned_valid": 1,
        "timestamp_time_relative": 0,
        "heading": np.nan,
        "heading_offset": 0.0,
        **pos,
    }
    if gps_layout == "v115":
        cols.update(timestamp_sample=ts[k], device_id=4, heading_accuracy=np.nan)
    w.add_topic("vehicle_gps_position", gps_fields)
    w.append("vehicle_gps_position", cols)

    # land detector: landed = disarmed, or at rest at the take-off level; 1 Hz and on every change
    height = p[:, 2] - p[0, 2]
    landed = ~armed | ((np.abs(height) < 0.1) & (np.linalg.norm(vel, axis=1) < 0.2))
    k_ld = np.union1d(_decimate(t, LAND_DETECTED_RATE_HZ), np.flatnonzero(np.diff(landed.astype(np.int8))) + 1)
    w.append(
        "vehicle_land_detected",
        {
            "timestamp": ts[k_ld],
            "landed": landed[k_ld],
            "maybe_landed": landed[k_ld],
            "ground_contact": landed[k_ld],
        },
    )

    # skydock mission phase and the state-machine transitions
    w.append(
        "skydock_mission_phase",
        {
            "timestamp": ts,
            "phase": np.asarray(v.phase).astype(np.uint8),
            "attempt": np.clip(_flag(trace, "attempt", n, np.int64), 0, 255),
            "gate_open": _flag(trace, "gate_open", n),
            "q_child": _flag(trace, "q_child", n),
            "q_carrier": _flag(trace, "q_carrier", n),
        },
    )
    for tr in trace.transitions:
        if tr.vehicle != role:
            continue
        t_us = BOOT_AT_START_S[role] + (tr.t_s - t[0]) * (1.0 + CLOCK_DRIFT_PPM[role] * 1e-6)
        w.add_logged_message(f"[skydock] {role} {tr.src} -> {tr.dst}: {tr.reason}", round(max(t_us, 0.0) * 1e6))
    return w.write(path)


def write_mission_logs(
    trace: MissionTrace, out_dir: Path, *, gps_layout: str = "v115", stem: str = ""
) -> tuple[Path, Path]:
    """Write ``carrier.ulg`` and ``child.ulg`` (``<stem>_carrier.ulg`` ... with a stem) into ``out_dir``.

    ``gps_layout``: ``"v115"`` (PX4 v1.15+ float64 fields) or ``"legacy"`` (int32 1e-7 deg / mm).
    Raises :class:`InputFileError` for a trace that cannot be logged (shapes, time, ``meta``).
    """
    if gps_layout not in px4_topics.GPS_LAYOUTS:
        raise InputFileError(f"gps_layout {gps_layout!r}: expected one of {', '.join(px4_topics.GPS_LAYOUTS)}")
    _check_trace(trace)
    out = Path(out_dir)
    prefix = f"{stem}_" if stem else ""
    carrier = _write_vehicle(trace, "carrier", out / f"{prefix}carrier.ulg", gps_layout)
    child = _write_vehicle(trace, "child", out / f"{prefix}child.ulg", gps_layout)
    return carrier, child


# ---------------------------------------------------------------------------- analysis


def read_phase_topic(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(t_boot_s, phase, attempt)`` of the ``skydock_mission_phase`` topic, time-sorted; None if absent."""
    from pyulog import ULog

    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            ulog = ULog(str(path), message_name_filter_list=["skydock_mission_phase"], disable_str_exceptions=True)
    except Exception:  # pyulog raises many kinds on damaged input; analyze() reports the file itself
        return None
    for d in ulog.data_list:
        if d.name == "skydock_mission_phase" and len(d.data.get("timestamp", ())) and "phase" in d.data:
            t = np.asarray(d.data["timestamp"], dtype=np.float64) * 1e-6
            order = np.argsort(t, kind="stable")
            attempt = np.asarray(d.data.get("attempt", np.zeros(t.size)), dtype=np.int64)
            return t[order], np.asarray(d.data["phase"], dtype=np.int64)[order], attempt[order]
    return None


def _entries(phase: np.ndarray, value: int) -> np.ndarray:
    """Row indices where ``phase`` becomes ``value``."""
    hit = phase == value
    return np.flatnonzero(hit & np.concatenate([[True], ~hit[:-1]]))


def phase_events(t_s: np.ndarray, phase: np.ndarray) -> dict[str, float | None]:
    """Release, docking contact and docking verified times (s, on ``t_s``) from one phase series.

    Release: the first entry into RELEASE. Docking (contact): the last entry into VERIFY before
    the first DESCENT that follows a VERIFY; verified: that DESCENT entry. Landed: the first
    entry into LANDED after it.
    """
    out: dict[str, float | None] = {"release": None, "docking": None, "docking_verified": None, "landed": None}
    rel = _entries(phase, int(Phase.RELEASE))
    if rel.size:
        out["release"] = float(t_s[rel[0]])
    ver = _entries(phase, int(Phase.VERIFY))
    if ver.size:
        desc = _entries(phase, int(Phase.DESCENT))
        desc = desc[desc > ver[0]]
        if desc.size:
            contact = ver[ver < desc[0]][-1]
            out["docking"] = float(t_s[contact])
            out["docking_verified"] = float(t_s[desc[0]])
            landed = _entries(phase, int(Phase.LANDED))
            landed = landed[landed > desc[0]]
            if landed.size:
                out["landed"] = float(t_s[landed[0]])
    return out


def phase_touchdowns(t_s: np.ndarray, phase: np.ndarray) -> list[Touchdown]:
    """The supervisor's touchdowns from one phase series: every entry into VERIFY, with its outcome.

    The phase after the VERIFY run decides: DESCENT -> ``"docked"``; any other phase (ABORT_CLIMB
    after "docking not confirmed", a link hold) -> ``"aborted"`` with the lift-off at that
    phase's entry; the series ending in VERIFY -> ``"unresolved"``. Touchdowns that abort at once
    (off the deck centre, straight from TERMINAL to ABORT_CLIMB) never enter VERIFY and are not
    listed.
    """
    out: list[Touchdown] = []
    for i in _entries(phase, int(Phase.VERIFY)):
        rest = np.flatnonzero(phase[i:] != int(Phase.VERIFY))
        if rest.size == 0:
            out.append(Touchdown(float(t_s[i]), None, "unresolved"))
            continue
        j = i + int(rest[0])
        if int(phase[j]) == int(Phase.DESCENT):
            out.append(Touchdown(float(t_s[i]), None, "docked"))
        else:
            out.append(Touchdown(float(t_s[i]), float(t_s[j]), "aborted"))
    return out


def supervisor_disagreements(row: dict[str, Any], supervisor_success: bool | None = None) -> list[str]:
    """Why a mission's log-derived results disagree with its supervisor (empty: they agree).

    ``row`` is :func:`analyze_mission_logs`'s result; the per-attempt comparison is its
    ``attempt_agreement`` (touchdowns and their outcomes against the supervisor's VERIFY
    entries); ``supervisor_success`` the supervisor's own end state, compared with the logs'
    ``mission_success`` when given.
    """
    lines: list[str] = []
    if supervisor_success is not None and bool(row.get("mission_success")) != bool(supervisor_success):
        lines.append(
            f"mission success {bool(row.get('mission_success'))} from the logs, {bool(supervisor_success)} "
            "from the supervisor"
        )
    agreement = row.get("attempt_agreement")
    if isinstance(agreement, dict):
        lines += [str(x) for x in agreement.get("disagreements", [])]
    return lines


def analyze_mission_logs(carrier_path: str | Path, child_path: str | Path, cfg: FieldLogConfig) -> dict[str, Any]:
    """The mission's results row, computed only from the two log files (see ``docs/fieldlog.md``).

    Physical results come from :func:`skydock.fieldlog.analysis.analyze`, exactly as for field
    logs; times are on its common axis (s since the UTC of the carrier log's first sample) and
    in UTC (s since 1970). The ``skydock_mission_phase`` topic gives the supervisor's release
    and docking times for comparison (``*_detected_minus_phase_s``) and its touchdowns, which are
    compared with the logs' attempt by attempt (``attempt_agreement``, see
    :func:`skydock.fieldlog.attempts.compare_attempts` and :func:`supervisor_disagreements`). A value that cannot be
    computed is None and ``missing`` says why. Raises :class:`InputFileError` when a log cannot
    be analysed cleanly (unreadable, truncated, corrupt, unsynchronisable, required topic missing).
    """
    res = analyze(carrier_path, child_path, cfg)
    errors = res.errors()
    if errors:
        raise InputFileError("; ".join(p.line() for p in errors[:3]))
    assert res.events is not None and res.metrics is not None and res.carrier is not None
    m = res.metrics.values
    out: dict[str, Any] = {"status": res.status, "warnings": [p.line() for p in res.problems]}
    missing: dict[str, str] = {}
    for key in ("airborne_deployment", "redocking", "recovered_stack_descent", "mission_success"):
        out[key] = bool(m.get(key, False))
    for key in (
        "independent_flight_s",
        "max_horizontal_separation_m",
        "carrier_agl_at_deployment_m",
        "post_deployment_max_agl_m",
        "carrier_displacement_m",
        "carrier_max_agl_m",
        "child_max_agl_m",
        "flight_time_s",
    ):
        out[key] = m.get(key)
        if out[key] is None:
            missing[key] = res.metrics.missing.get(key, "could not be computed")
    utc0 = res.carrier.utc0_s
    out["utc0_s"] = utc0
    out["time_origin"] = res.sync.get("time_origin")
    for kind in ("takeoff", "release", "docking", "landing"):
        ev = res.events.get(kind)
        out[f"{kind}_t_s"] = ev.t_s if ev else None
        out[f"{kind}_utc_s"] = (utc0 + ev.t_s) if (ev and utc0 is not None) else None
        out[f"{kind}_utc"] = ev.utc if ev else None
        if kind in ("release", "docking"):
            out[f"{kind}_confirmed"] = bool(ev.confirmed) if ev else False
        if ev is None:
            why = f"no {kind} detected in the logs"
            missing.update({f"{kind}_t_s": why, f"{kind}_utc_s": why})

    # cross-check with the supervisor's phase topic (child's state machine first, else the carrier's)
    tracks = {"carrier": res.carrier, "child": res.child}
    per_vehicle: dict[str, dict[str, float | None]] = {}
    touchdowns: dict[str, list[Touchdown]] = {}
    attempts = 0
    for role, path in (("carrier", carrier_path), ("child", child_path)):
        track = tracks[role]
        ph = read_phase_topic(path)
        if ph is None or track is None:
            continue
        t_common = track.common(ph[0])
        per_vehicle[role] = phase_events(t_common, ph[1])
        touchdowns[role] = phase_touchdowns(t_common, ph[1])
        attempts = max(attempts, int(ph[2].max()) if ph[2].size else 0)
    out["phase_events"] = per_vehicle
    out["phase_terminal_attempts"] = attempts if per_vehicle else None
    if not per_vehicle:
        missing["phase_terminal_attempts"] = "no skydock_mission_phase topic in either log"
    for kind, phase_key in (("release", "release"), ("docking", "docking"), ("docking_verified", "docking_verified")):
        val, source = None, None
        for role in ("child", "carrier"):
            cand = per_vehicle.get(role, {}).get(phase_key)
            if cand is not None:
                val, source = cand, role
                break
        out[f"{kind}_phase_t_s"] = val
        out[f"{kind}_phase_source"] = source
        if val is None:
            what = "enters RELEASE" if kind == "release" else "goes from VERIFY to DESCENT (docking verified)"
            missing[f"{kind}_phase_t_s"] = (
                f"the skydock_mission_phase topic never {what}"
                if per_vehicle
                else "no skydock_mission_phase topic in either log"
            )
    for kind in ("release", "docking"):
        det, ph_t = out[f"{kind}_t_s"], out[f"{kind}_phase_t_s"]
        key = f"{kind}_detected_minus_phase_s"
        out[key] = (det - ph_t) if (det is not None and ph_t is not None) else None
        if out[key] is None:
            missing[key] = missing.get(f"{kind}_t_s") or missing.get(f"{kind}_phase_t_s") or "not computable"
    out["phase_mission_complete"] = any(v.get("landed") is not None for v in per_vehicle.values())

    # the touchdowns, attempt by attempt: the logs' against the supervisor's (child's state machine first)
    out["attempts"] = [{k: v for k, v in a.as_dict().items() if k != "evidence"} for a in res.events.attempts]
    out["docking_attempts"] = m.get("docking_attempts")
    out["aborted_docking_attempts"] = m.get("aborted_docking_attempts")
    ref_role = next((r for r in ("child", "carrier") if r in touchdowns), None)
    if ref_role is None:
        out["attempt_agreement"] = None
        missing["attempt_agreement"] = "no skydock_mission_phase topic in either log"
    else:
        agreement = compare_attempts(
            [a.touchdown() for a in res.events.attempts], touchdowns[ref_role], cfg.events.attempt_compare_tol_s
        )
        out["attempt_agreement"] = dict(agreement, reference=f"{ref_role} skydock_mission_phase (VERIFY entries)")
    out["missing"] = missing
    return out
