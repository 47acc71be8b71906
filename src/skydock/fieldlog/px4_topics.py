"""Field lists (ULog format strings) of the PX4 uORB topics that skydock writes and reads.

Each entry is a sequence of ``(type, name)`` pairs in the ULog type syntax (``uint64_t``,
``float``, ``double``, ``float[3]`` ...). They follow the PX4 message definitions
(``msg/*.msg``); only the layout matters to a reader, not PX4's alignment reordering.

Two GNSS layouts exist:

* ``GPS_LEGACY`` (PX4 up to v1.14, ``vehicle_gps_position`` / ``sensor_gps``): ``lat``, ``lon``
  as int32 in 1e-7 deg, ``alt`` (MSL) and ``alt_ellipsoid`` as int32 in mm.
* ``GPS_V115`` (PX4 v1.15+, ``SensorGps.msg``): ``latitude_deg``, ``longitude_deg``,
  ``altitude_msl_m``, ``altitude_ellipsoid_m`` as float64.

In both, ``time_utc_usec`` is the receiver's UTC time (0 while unknown), valid at boot time
``timestamp + timestamp_time_relative``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

Fields = Sequence[tuple[str, str]]

# distance_sensor.orientation of a downward- / upward-facing sensor (PX4 ROTATION_DOWNWARD_FACING / _UPWARD_FACING).
ROTATION_DOWNWARD_FACING = 25
ROTATION_UPWARD_FACING = 24

GPS_LEGACY: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "time_utc_usec"),
    ("int32_t", "lat"),
    ("int32_t", "lon"),
    ("int32_t", "alt"),
    ("int32_t", "alt_ellipsoid"),
    ("float", "s_variance_m_s"),
    ("float", "c_variance_rad"),
    ("float", "eph"),
    ("float", "epv"),
    ("float", "hdop"),
    ("float", "vdop"),
    ("int32_t", "noise_per_ms"),
    ("int32_t", "jamming_indicator"),
    ("float", "vel_m_s"),
    ("float", "vel_n_m_s"),
    ("float", "vel_e_m_s"),
    ("float", "vel_d_m_s"),
    ("float", "cog_rad"),
    ("int32_t", "timestamp_time_relative"),
    ("float", "heading"),
    ("float", "heading_offset"),
    ("uint8_t", "fix_type"),
    ("uint8_t", "jamming_state"),
    ("bool", "vel_ned_valid"),
    ("uint8_t", "satellites_used"),
)

GPS_V115: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint32_t", "device_id"),
    ("double", "latitude_deg"),
    ("double", "longitude_deg"),
    ("double", "altitude_msl_m"),
    ("double", "altitude_ellipsoid_m"),
    ("float", "s_variance_m_s"),
    ("float", "c_variance_rad"),
    ("uint8_t", "fix_type"),
    ("float", "eph"),
    ("float", "epv"),
    ("float", "hdop"),
    ("float", "vdop"),
    ("int32_t", "noise_per_ms"),
    ("uint16_t", "automatic_gain_control"),
    ("uint8_t", "jamming_state"),
    ("int32_t", "jamming_indicator"),
    ("uint8_t", "spoofing_state"),
    ("float", "vel_m_s"),
    ("float", "vel_n_m_s"),
    ("float", "vel_e_m_s"),
    ("float", "vel_d_m_s"),
    ("float", "cog_rad"),
    ("bool", "vel_ned_valid"),
    ("int32_t", "timestamp_time_relative"),
    ("uint64_t", "time_utc_usec"),
    ("uint8_t", "satellites_used"),
    ("float", "heading"),
    ("float", "heading_offset"),
    ("float", "heading_accuracy"),
    ("float", "rtcm_injection_rate"),
    ("uint8_t", "selected_rtcm_instance"),
)

VEHICLE_LOCAL_POSITION: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("bool", "xy_valid"),
    ("bool", "z_valid"),
    ("bool", "v_xy_valid"),
    ("bool", "v_z_valid"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "vx"),
    ("float", "vy"),
    ("float", "vz"),
    ("float", "ax"),
    ("float", "ay"),
    ("float", "az"),
    ("float", "heading"),
    ("bool", "xy_global"),
    ("bool", "z_global"),
    ("uint64_t", "ref_timestamp"),
    ("double", "ref_lat"),
    ("double", "ref_lon"),
    ("float", "ref_alt"),
    ("float", "dist_bottom"),
    ("bool", "dist_bottom_valid"),
    ("float", "eph"),
    ("float", "epv"),
)

VEHICLE_ATTITUDE: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[4]", "q"),
    ("float[4]", "delta_q_reset"),
    ("uint8_t", "quat_reset_counter"),
)

VEHICLE_THRUST_SETPOINT: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[3]", "xyz"),
)

ACTUATOR_MOTORS: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint16_t", "reversible_flags"),
    ("float[12]", "control"),
)

ACTUATOR_OUTPUTS: Fields = (
    ("uint64_t", "timestamp"),
    ("uint32_t", "noutputs"),
    ("float[16]", "output"),
)

ACTUATOR_CONTROLS_0: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("float[8]", "control"),
)

VEHICLE_MAGNETOMETER: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint32_t", "device_id"),
    ("float[3]", "magnetometer_ga"),
    ("uint8_t", "calibration_count"),
)

SENSOR_MAG: Fields = (
    ("uint64_t", "timestamp"),
    ("uint64_t", "timestamp_sample"),
    ("uint32_t", "device_id"),
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "temperature"),
    ("uint32_t", "error_count"),
    ("bool", "is_external"),
)

DISTANCE_SENSOR: Fields = (
    ("uint64_t", "timestamp"),
    ("uint32_t", "device_id"),
    ("float", "min_distance"),
    ("float", "max_distance"),
    ("float", "current_distance"),
    ("float", "variance"),
    ("int8_t", "signal_quality"),
    ("uint8_t", "type"),
    ("float", "h_fov"),
    ("float", "v_fov"),
    ("float[4]", "q"),
    ("uint8_t", "orientation"),
    ("uint8_t", "mode"),
)

VEHICLE_LAND_DETECTED: Fields = (
    ("uint64_t", "timestamp"),
    ("bool", "freefall"),
    ("bool", "ground_contact"),
    ("bool", "maybe_landed"),
    ("bool", "landed"),
)

# skydock's own mission-phase topic (not a PX4 message): the supervisor's phase index
# (1 carrier takeoff ... 7 recovered-stack descent), its retry count and the docking flags.
SKYDOCK_MISSION_PHASE: Fields = (
    ("uint64_t", "timestamp"),
    ("uint8_t", "phase"),
    ("uint8_t", "attempt"),
    ("bool", "gate_open"),
    ("bool", "q_child"),
    ("bool", "q_carrier"),
)

PRESETS: dict[str, Fields] = {
    "vehicle_gps_position": GPS_LEGACY,
    "sensor_gps": GPS_LEGACY,
    "vehicle_local_position": VEHICLE_LOCAL_POSITION,
    "vehicle_attitude": VEHICLE_ATTITUDE,
    "vehicle_thrust_setpoint": VEHICLE_THRUST_SETPOINT,
    "actuator_motors": ACTUATOR_MOTORS,
    "actuator_outputs": ACTUATOR_OUTPUTS,
    "actuator_controls_0": ACTUATOR_CONTROLS_0,
    "vehicle_magnetometer": VEHICLE_MAGNETOMETER,
    "sensor_mag": SENSOR_MAG,
    "distance_sensor": DISTANCE_SENSOR,
    "vehicle_land_detected": VEHICLE_LAND_DETECTED,
    "skydock_mission_phase": SKYDOCK_MISSION_PHASE,
}
"""Default field list per topic name (GNSS topics default to the legacy layout; pass
``GPS_V115`` explicitly for the v1.15+ layout)."""

GPS_LAYOUTS: dict[str, Fields] = {"legacy": GPS_LEGACY, "v115": GPS_V115}
"""GNSS field list per layout name (``"legacy"``: PX4 <= v1.14; ``"v115"``: PX4 v1.15+)."""


def gps_position_columns(
    layout: str, lat_deg: Any, lon_deg: Any, alt_ellipsoid_m: Any, alt_msl_m: Any
) -> tuple[Fields, dict[str, np.ndarray]]:
    """Field list and position columns of a GNSS topic in ``layout`` (see :data:`GPS_LAYOUTS`).

    Inputs in degrees and metres (WGS-84; ellipsoidal and MSL height); the legacy layout is
    rounded to int32 1e-7 deg and mm.
    """
    if layout not in GPS_LAYOUTS:
        raise ValueError(f"unknown GNSS layout {layout!r}; expected one of {', '.join(GPS_LAYOUTS)}")
    lat, lon = np.asarray(lat_deg, dtype=np.float64), np.asarray(lon_deg, dtype=np.float64)
    h_e, h_msl = np.asarray(alt_ellipsoid_m, dtype=np.float64), np.asarray(alt_msl_m, dtype=np.float64)
    if layout == "v115":
        cols = {"latitude_deg": lat, "longitude_deg": lon, "altitude_ellipsoid_m": h_e, "altitude_msl_m": h_msl}
    else:
        cols = {
            "lat": np.round(lat * 1e7).astype(np.int64),
            "lon": np.round(lon * 1e7).astype(np.int64),
            "alt": np.round(h_msl * 1e3).astype(np.int64),
            "alt_ellipsoid": np.round(h_e * 1e3).astype(np.int64),
        }
    return GPS_LAYOUTS[layout], cols
