"""Field-style PX4 logs of a simulated mission (``skydock.mission.ulog_export``) and the results from them.

The trace is the kinematic test mission of ``_mission_trace`` (latch opens at 20 s, docking
contact at 89.5 s). Tolerances: release/docking time 1.0 s from the supervisor's phase times
(the carrier's thrust follows the mass change through the child's 0.5 s spool-up/down and a
0.3 s controller lag); maximum separation 0.5 m (RTK noise 1 cm, 10 Hz GNSS); carrier AGL at
deployment, post-deployment maximum and displacement 0.2 m. GNSS positions: 1 mm in the v1.15
float64 layout, 2 cm in the legacy int32 1e-7 deg layout.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
from pyulog import ULog

from skydock.autonomy.mission import Phase
from skydock.errors import InputFileError
from skydock.fieldlog import px4_topics
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.reader import read_log
from skydock.mission.trace import MissionTrace
from skydock.mission.ulog_export import (
    BOOT_AT_START_S,
    EARTH_FIELD_NED_GA,
    GPS_RATE_HZ,
    analyze_mission_logs,
    supervisor_disagreements,
    write_mission_logs,
)
from skydock.rotations import quat_flu_enu_to_frd_ned, yaw_ned_rad
from skydock.rotations import quat_to_rotmat as quat_to_rot

from ._mission_trace import (
    CONTACT_S,
    META,
    RELEASE_S,
    RETRY_CONTACTS_S,
    RETRY_LIFTOFF_S,
    RETRY_VERIFIED_S,
    UTC_START_US,
    VERIFIED_S,
    make_trace,
    quat_from_yaw,
    truth,
)

CFG = FieldLogConfig()
T_EVENT_S, SEP_M, ALT_M = 1.0, 0.5, 0.2
TOPICS = {
    "vehicle_local_position",
    "vehicle_gps_position",
    "vehicle_attitude",
    "vehicle_thrust_setpoint",
    "actuator_motors",
    "vehicle_magnetometer",
    "distance_sensor",
    "vehicle_land_detected",
    "skydock_mission_phase",
}


@pytest.fixture(scope="module")
def trace() -> MissionTrace:
    return make_trace(redock=True)


@pytest.fixture(scope="module")
def logs(trace: MissionTrace, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    root = tmp_path_factory.mktemp("sim_logs")
    return {layout: write_mission_logs(trace, root / layout, gps_layout=layout) for layout in ("v115", "legacy")}


@pytest.fixture(scope="module")
def ulogs(logs: dict[str, tuple[Path, Path]]) -> dict[str, ULog]:
    c, ch = logs["v115"]
    return {"carrier": ULog(str(c)), "child": ULog(str(ch))}


@pytest.fixture(scope="module")
def result(logs: dict[str, tuple[Path, Path]]) -> dict[str, Any]:
    return analyze_mission_logs(*logs["v115"], CFG)


def _data(u: ULog, topic: str) -> dict[str, np.ndarray]:
    return u.get_dataset(topic).data


def _times(trace: MissionTrace, u: ULog, topic: str) -> np.ndarray:
    """Trace row of each sample of ``topic``, through the log's GNSS UTC (a linear boot -> UTC fit)."""
    g = _data(u, "vehicle_gps_position")
    boot0 = float(g["timestamp"][0])
    slope, icpt = np.polyfit(
        g["timestamp"].astype(np.float64) - boot0, (g["time_utc_usec"].astype(np.int64) - UTC_START_US).astype(float), 1
    )
    t_s = (slope * (_data(u, topic)["timestamp"].astype(np.float64) - boot0) + icpt) * 1e-6
    return np.rint(t_s / 0.05).astype(np.int64)


# ---------------------------------------------------------------------------- files and clocks


def test_files_open_in_pyulog_with_all_topics_and_messages(trace: MissionTrace, ulogs: dict[str, ULog]) -> None:
    for role, u in ulogs.items():
        assert not u.file_corruption
        assert {d.name for d in u.data_list} == TOPICS
        assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["ver_sw_branch"] == role
        assert u.initial_parameters["MAV_TYPE"] == (13 if role == "carrier" else 2)
        want = [f"[skydock] {role} {t.src} -> {t.dst}: {t.reason}" for t in trace.transitions if t.vehicle == role]
        assert [m.message for m in u.logged_messages] == want
    assert "[skydock] child terminal -> verify: scripted test" in [m.message for m in ulogs["child"].logged_messages]


def test_timestamps_strictly_monotonic_and_only_utc_aligns_the_logs(
    trace: MissionTrace, ulogs: dict[str, ULog]
) -> None:
    for u in ulogs.values():
        for d in u.data_list:
            assert np.all(np.diff(d.data["timestamp"].astype(np.int64)) > 0), d.name
    c0 = _data(ulogs["carrier"], "vehicle_attitude")["timestamp"][0]
    ch0 = _data(ulogs["child"], "vehicle_attitude")["timestamp"][0]
    assert c0 == round(BOOT_AT_START_S["carrier"] * 1e6) and ch0 == round(BOOT_AT_START_S["child"] * 1e6)
    assert c0 - ch0 > 20_000_000  # the child's computer booted >20 s later
    for u in ulogs.values():
        g = _data(u, "vehicle_gps_position")
        k = np.rint((g["time_utc_usec"].astype(np.int64) - UTC_START_US) * 1e-6 / 0.05).astype(np.int64)
        assert np.array_equal(g["time_utc_usec"].astype(np.int64), UTC_START_US + np.round(trace.t_s[k] * 1e6))
        assert np.all(g["fix_type"] == 6)
        assert np.median(np.diff(g["timestamp"].astype(np.float64))) * 1e-6 == pytest.approx(1 / GPS_RATE_HZ, rel=1e-3)


# ---------------------------------------------------------------------------- frames


def test_local_position_is_ned_about_each_vehicles_own_origin(trace: MissionTrace, ulogs: dict[str, ULog]) -> None:
    lat0, lon0, h0 = META["origin_lat_deg"], META["origin_lon_deg"], META["origin_alt_m"]
    for role, u in ulogs.items():
        v = trace.vehicle(role)
        d = _data(u, "vehicle_local_position")
        k = _times(trace, u, "vehicle_local_position")
        assert np.array_equal(k, np.arange(trace.t_s.size))
        p = v.p_W_m - v.p_W_m[0]
        np.testing.assert_allclose(d["x"], p[:, 1], atol=1e-4)  # north = ENU y
        np.testing.assert_allclose(d["y"], p[:, 0], atol=1e-4)  # east = ENU x
        np.testing.assert_allclose(d["z"], -p[:, 2], atol=1e-4)  # down = -ENU z
        np.testing.assert_allclose(d["vx"], v.v_W_m_s[:, 1], atol=1e-4)
        np.testing.assert_allclose(d["vz"], -v.v_W_m_s[:, 2], atol=1e-4)
        np.testing.assert_allclose(d["az"], -np.gradient(v.v_W_m_s[:, 2], trace.t_s), atol=1e-3)
        lat, lon, h = pymap3d.enu2geodetic(*v.p_W_m[0], lat0, lon0, h0)
        assert d["ref_lat"][0] == pytest.approx(lat, abs=1e-9) and d["ref_lon"][0] == pytest.approx(lon, abs=1e-9)
        assert d["ref_alt"][0] == pytest.approx(h - META["geoid_undulation_m"], abs=1e-3)  # MSL
        np.testing.assert_allclose(d["dist_bottom"], np.maximum(p[:, 2], 0.0), atol=1e-4)
    # the two estimators' origins differ: the seated child starts 0.5 m above the carrier's CoM
    assert trace.child.p_W_m[0, 2] - trace.carrier.p_W_m[0, 2] == pytest.approx(0.5)


@pytest.mark.parametrize(("layout", "tol_m"), [("v115", 1e-3), ("legacy", 0.02)])
def test_gps_positions_match_the_rtk_trace(
    trace: MissionTrace, logs: dict[str, tuple[Path, Path]], layout: str, tol_m: float
) -> None:
    for role, path in zip(("carrier", "child"), logs[layout]):
        u = ULog(str(path))
        g = _data(u, "vehicle_gps_position")
        if layout == "v115":
            lat, lon, h = g["latitude_deg"], g["longitude_deg"], g["altitude_ellipsoid_m"]
            msl = g["altitude_msl_m"]
        else:
            assert "latitude_deg" not in g
            lat, lon, h = g["lat"] * 1e-7, g["lon"] * 1e-7, g["alt_ellipsoid"] * 1e-3
            msl = g["alt"] * 1e-3
        e, n, up = pymap3d.geodetic2enu(
            lat, lon, h, META["origin_lat_deg"], META["origin_lon_deg"], META["origin_alt_m"]
        )
        k = _times(trace, u, "vehicle_gps_position")
        rtk = trace.vehicle(role).rtk_p_W_m
        assert rtk is not None
        np.testing.assert_allclose(np.column_stack([e, n, up]), rtk[k], atol=tol_m)
        np.testing.assert_allclose(h - msl, META["geoid_undulation_m"], atol=2e-3)
        np.testing.assert_allclose(g["vel_n_m_s"], trace.vehicle(role).v_W_m_s[k, 1], atol=1e-4)
        # the existing reader understands the layout
        log = read_log(path, role, CFG)
        assert log.gps is not None and log.gps.layout.startswith("v1.15" if layout == "v115" else "legacy")


def _euler_frd_ned_deg(q: np.ndarray) -> tuple[float, float, float]:
    """PX4 roll, pitch, yaw (deg, ZYX) of one FRD -> NED quaternion."""
    w, x, y, z = q
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return float(np.degrees(roll)), float(np.degrees(pitch)), float(np.degrees(yaw))


def test_quaternion_flu_enu_to_frd_ned() -> None:
    to_ned = quat_flu_enu_to_frd_ned
    assert _euler_frd_ned_deg(to_ned(quat_from_yaw(np.pi / 2, 1))[0]) == pytest.approx((0, 0, 0), abs=1e-9)  # north
    assert _euler_frd_ned_deg(to_ned(quat_from_yaw(0.0, 1))[0]) == pytest.approx((0, 0, 90), abs=1e-9)  # east
    assert _euler_frd_ned_deg(to_ned(quat_from_yaw(-np.pi / 2, 1))[0]) == pytest.approx((0, 0, 180), abs=1e-9)
    assert np.degrees(yaw_ned_rad(to_ned(quat_from_yaw(np.pi, 1))))[0] == pytest.approx(-90.0, abs=1e-9)  # west
    # nose north, then +10 deg about FLU x (right wing down: FRD roll +10) or FLU y (nose down: FRD pitch -10)
    c45, s45, c5, s5 = np.cos(np.pi / 4), np.sin(np.pi / 4), np.cos(np.pi / 36), np.sin(np.pi / 36)
    q_roll = np.array([c45 * c5, c45 * s5, s45 * s5, s45 * c5])  # q_yaw(90 deg) * q_x(10 deg)
    q_pitch = np.array([c45 * c5, -s45 * s5, c45 * s5, s45 * c5])  # q_yaw(90 deg) * q_y(10 deg)
    assert _euler_frd_ned_deg(to_ned(q_roll)) == pytest.approx((10, 0, 0), abs=1e-9)
    assert _euler_frd_ned_deg(to_ned(q_pitch)) == pytest.approx((0, -10, 0), abs=1e-9)
    np.testing.assert_allclose(
        quat_to_rot(to_ned(q_pitch))[:, 0], [np.cos(np.pi / 18), 0, np.sin(np.pi / 18)], atol=1e-12
    )
    # against rotation matrices built independently: R_NED_FRD = T R_ENU_FLU F, for random attitudes
    t_ned_enu = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    f_flu_frd = np.diag([1.0, -1.0, -1.0])
    q = np.random.default_rng(0).normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(quat_to_rot(to_ned(q)), t_ned_enu @ quat_to_rot(q) @ f_flu_frd, atol=1e-12)
    assert np.all(to_ned(q)[:, 0] >= 0.0)


def test_attitude_and_magnetometer_in_the_logs(trace: MissionTrace, ulogs: dict[str, ULog]) -> None:
    for role, yaw_deg in (("carrier", 0.0), ("child", 90.0)):
        u = ulogs[role]
        q = np.column_stack([_data(u, "vehicle_attitude")[f"q[{i}]"] for i in range(4)])
        yaw = np.degrees(yaw_ned_rad(q))
        assert np.max(np.abs(yaw - yaw_deg)) < 1.0  # tilt couples only slightly into the heading
        assert np.all(np.abs(yaw[:40] - yaw_deg) < 1e-4)  # at rest, level
        np.testing.assert_allclose(_data(u, "vehicle_local_position")["heading"], np.radians(yaw), atol=1e-5)
        mag = _data(u, "vehicle_magnetometer")
        b = np.column_stack([mag[f"magnetometer_ga[{i}]"] for i in range(3)])
        n_e_d = EARTH_FIELD_NED_GA
        want = n_e_d if role == "carrier" else np.array([n_e_d[1], -n_e_d[0], n_e_d[2]])  # nose east: x = E, y = S
        rest = slice(0, 40)  # disarmed on the ground
        np.testing.assert_allclose(b[rest].mean(axis=0), want, atol=2e-3)
        # motor interference along body z grows with thrust
        hover = slice(int(60 / 0.05), int(65 / 0.05))
        assert b[hover, 2].mean() - b[rest, 2].mean() > 0.005


def test_thrust_motors_range_and_phase_topics(trace: MissionTrace, ulogs: dict[str, ULog]) -> None:
    for role, n_rot in (("carrier", 6), ("child", 4)):
        u, v = ulogs[role], trace.vehicle(role)
        armed = v.armed.astype(bool)
        xyz2 = _data(u, "vehicle_thrust_setpoint")["xyz[2]"]
        np.testing.assert_allclose(xyz2, np.where(armed, -v.motor_thrust_frac.mean(axis=1), 0.0), atol=1e-6)
        mot = _data(u, "actuator_motors")
        ctrl = np.column_stack([mot[f"control[{i}]"] for i in range(12)])
        assert np.all(np.isnan(ctrl[~armed])) and np.all(np.isnan(ctrl[:, n_rot:]))
        np.testing.assert_allclose(ctrl[armed, :n_rot], v.motor_thrust_frac[armed], atol=1e-6)
        ds = _data(u, "distance_sensor")
        orient = px4_topics.ROTATION_UPWARD_FACING if role == "carrier" else px4_topics.ROTATION_DOWNWARD_FACING
        assert np.all(ds["orientation"] == orient)
        ok = v.range_valid.astype(bool)
        assert np.array_equal(ds["signal_quality"] != 0, ok)
        np.testing.assert_allclose(ds["current_distance"][ok], v.range_m[ok], atol=1e-5)
        ph = _data(u, "skydock_mission_phase")
        assert np.array_equal(ph["phase"], v.phase)
        assert np.array_equal(ph["attempt"], trace.flags["attempt"])
        assert np.array_equal(ph["q_child"].astype(bool), trace.flags["q_child"])
        ld = _data(u, "vehicle_land_detected")
        assert ld["landed"][0] == 1 and ld["landed"][-1] == 1
        k = _times(trace, u, "vehicle_land_detected")
        assert not np.any(ld["landed"][(trace.t_s[k] > 20.0) & (trace.t_s[k] < 80.0)])


# ---------------------------------------------------------------------------- analysis


def _check_mission(res: dict[str, Any], tr: MissionTrace) -> None:
    want = truth(tr)
    assert res["status"] == "ok", res["warnings"]
    for key in ("airborne_deployment", "redocking", "recovered_stack_descent", "mission_success"):
        assert res[key] is True, key
    assert res["release_t_s"] == pytest.approx(RELEASE_S, abs=T_EVENT_S)
    assert res["docking_t_s"] == pytest.approx(CONTACT_S, abs=T_EVENT_S)
    assert res["release_confirmed"] and res["docking_confirmed"]
    assert res["independent_flight_s"] == pytest.approx(CONTACT_S - RELEASE_S, abs=T_EVENT_S)
    assert res["max_horizontal_separation_m"] == pytest.approx(want["max_horizontal_separation_m"], abs=SEP_M)
    for key in ("carrier_agl_at_deployment_m", "post_deployment_max_agl_m", "carrier_displacement_m"):
        assert res[key] == pytest.approx(want[key], abs=ALT_M), key
    # UTC of the events; t = 0 is the carrier log's first sample = the trace's first row
    assert res["utc0_s"] == pytest.approx(UTC_START_US * 1e-6, abs=1e-4)
    assert res["release_utc_s"] == pytest.approx(UTC_START_US * 1e-6 + res["release_t_s"], abs=1e-3)
    assert res["docking_utc"].endswith("Z")
    # the supervisor's phase topic: release, docking contact and verification, and the cross-check
    assert res["release_phase_t_s"] == pytest.approx(RELEASE_S, abs=1e-3)
    assert res["docking_phase_t_s"] == pytest.approx(CONTACT_S, abs=1e-3)
    assert res["docking_verified_phase_t_s"] == pytest.approx(VERIFIED_S, abs=1e-3)
    assert res["release_phase_source"] == "child"
    for kind in ("release", "docking"):
        diff = res[f"{kind}_detected_minus_phase_s"]
        assert diff == pytest.approx(res[f"{kind}_t_s"] - res[f"{kind}_phase_t_s"])
        assert 0.0 <= diff < T_EVENT_S  # the thrust follows the weight transfer, after the phase change
    assert res["phase_terminal_attempts"] == 1 and res["phase_mission_complete"] is True
    assert res["missing"] == {}


def test_analysis_recovers_events_and_metrics(trace: MissionTrace, result: dict[str, Any]) -> None:
    _check_mission(result, trace)


def test_analysis_of_the_legacy_gps_layout(trace: MissionTrace, logs: dict[str, tuple[Path, Path]]) -> None:
    _check_mission(analyze_mission_logs(*logs["legacy"], CFG), trace)


def test_mission_without_redocking(tmp_path: Path) -> None:
    tr = make_trace(redock=False)
    res = analyze_mission_logs(*write_mission_logs(tr, tmp_path, stem="t7"), CFG)
    assert res["airborne_deployment"] is True
    assert res["redocking"] is False and res["recovered_stack_descent"] is False and res["mission_success"] is False
    assert res["release_t_s"] == pytest.approx(RELEASE_S, abs=T_EVENT_S)
    for key in ("docking_t_s", "independent_flight_s", "carrier_displacement_m", "docking_phase_t_s"):
        assert res[key] is None and res["missing"][key], key
    assert res["docking_detected_minus_phase_s"] is None
    assert res["max_horizontal_separation_m"] == pytest.approx(truth(tr)["max_horizontal_separation_m"], abs=SEP_M)
    assert res["phase_terminal_attempts"] == 2 and res["phase_mission_complete"] is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t7_carrier.ulg", "t7_child.ulg"]


@pytest.mark.parametrize("docked_idle_s", [1.0, 3.5])
def test_retried_mission_reports_docking_at_the_second_touchdown(tmp_path: Path, docked_idle_s: float) -> None:
    """Issue 11's retried mission: touchdown at 69 s, motors stop, lift-off at 73 s, docking at 81.5 s.

    The child's motors stop 1 s or 3.5 s (a disarm delay) after the final touchdown; either stop is
    matched to it.
    """
    tr = make_trace(retry=True, docked_idle_s=docked_idle_s)
    c1, c2 = RETRY_CONTACTS_S
    res = analyze_mission_logs(*write_mission_logs(tr, tmp_path), CFG)
    assert res["mission_success"] is True and res["redocking"] is True
    assert res["release_t_s"] == pytest.approx(RELEASE_S, abs=T_EVENT_S)
    assert res["docking_t_s"] == pytest.approx(c2, abs=T_EVENT_S)  # not the first touchdown
    assert res["docking_confirmed"] is True
    assert res["independent_flight_s"] == pytest.approx(c2 - RELEASE_S, abs=T_EVENT_S)
    assert res["max_horizontal_separation_m"] == pytest.approx(truth(tr)["max_horizontal_separation_m"], abs=SEP_M)
    assert res["carrier_displacement_m"] == pytest.approx(truth(tr)["carrier_displacement_m"], abs=ALT_M)
    att = res["attempts"]
    assert [a["outcome"] for a in att] == ["aborted", "docked"]
    assert [a["touchdown_t_s"] for a in att] == pytest.approx([c1, c2], abs=T_EVENT_S)
    assert att[0]["liftoff_t_s"] == pytest.approx(RETRY_LIFTOFF_S, abs=T_EVENT_S)
    assert "child motors restart" in att[0]["liftoff_detected_by"]
    assert att[0]["touchdown_confirmed"] and att[1]["touchdown_confirmed"]
    assert res["docking_attempts"] == 2 and res["aborted_docking_attempts"] == 1
    # per attempt against the supervisor's VERIFY entries: both touchdowns and outcomes agree
    agreement = res["attempt_agreement"]
    assert agreement["agree"] is True and agreement["reference_touchdowns"] == 2
    assert [p["reference"]["outcome"] for p in agreement["pairs"]] == ["aborted", "docked"]
    assert agreement["pairs"][0]["reference"]["liftoff_t_s"] == pytest.approx(RETRY_LIFTOFF_S, abs=1e-3)
    assert supervisor_disagreements(res, True) == []
    assert res["docking_verified_phase_t_s"] == pytest.approx(RETRY_VERIFIED_S, abs=1e-3)
    assert res["phase_terminal_attempts"] == 2


def test_attempt_disagreement_with_the_supervisor_is_reported(tmp_path: Path) -> None:
    """A supervisor record that missed the first touchdown (no VERIFY at 69 s) disagrees with the logs."""
    tr = make_trace(retry=True)
    c1 = RETRY_CONTACTS_S[0]
    hide = (tr.t_s >= c1) & (tr.t_s < RETRY_LIFTOFF_S)
    for v in (tr.child, tr.carrier):
        v.phase[hide] = int(Phase.TERMINAL)
    tr.transitions = [x for x in tr.transitions if not (c1 - 1e-6 <= x.t_s < RETRY_LIFTOFF_S + 1e-6)]
    res = analyze_mission_logs(*write_mission_logs(tr, tmp_path), CFG)
    assert res["mission_success"] is True  # the outcome alone agrees ...
    agreement = res["attempt_agreement"]
    assert agreement["agree"] is False and agreement["log_touchdowns"] == 2 and agreement["reference_touchdowns"] == 1
    lines = supervisor_disagreements(res, True)
    assert len(lines) == 1 and "(aborted) has no reference touchdown" in lines[0]  # ... the attempts do not
    assert supervisor_disagreements(res, False)[0].startswith("mission success True from the logs")


@pytest.mark.parametrize(
    ("keep", "reason"),
    [(0.6, "file is truncated (last message at byte"), (40, "holds no data of the topics fieldlog reads")],
)
def test_truncated_log_is_a_clean_input_error(
    logs: dict[str, tuple[Path, Path]], tmp_path: Path, keep: float, reason: str
) -> None:
    """Cut inside the data section (the reader reports the truncation) or inside the definitions (nothing to read)."""
    carrier, child = logs["v115"]
    data = child.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(len(data) * keep) if keep < 1 else int(keep)])
    with pytest.raises(InputFileError) as err:
        analyze_mission_logs(carrier, cut, CFG)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"child log {cut}: ")
    assert reason in msg.removeprefix(f"child log {cut}: ")


def test_bad_traces_and_arguments(trace: MissionTrace, tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="gps_layout"):
        write_mission_logs(trace, tmp_path, gps_layout="v114")
    no_origin = dataclasses.replace(trace, meta={k: v for k, v in trace.meta.items() if k != "origin_lat_deg"})
    with pytest.raises(InputFileError, match="origin_lat_deg"):
        write_mission_logs(no_origin, tmp_path)
    with pytest.raises(InputFileError, match="utc_start_us"):
        write_mission_logs(dataclasses.replace(trace, meta=dict(trace.meta, utc_start_us=0)), tmp_path)
    t_bad = trace.t_s.copy()
    t_bad[10] = t_bad[9]
    with pytest.raises(InputFileError, match="row 10"):
        write_mission_logs(dataclasses.replace(trace, t_s=t_bad), tmp_path)
    assert not list(tmp_path.iterdir())
