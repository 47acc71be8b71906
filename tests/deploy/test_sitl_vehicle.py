"""The PX4-like mode logic of one SITL vehicle alone (no world, no sockets): simulated time in, references out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skydock.deploy import px4
from skydock.deploy.px4 import MAV
from skydock.deploy.sitl_config import SitlConfig
from skydock.deploy.sitl_vehicle import CARRIER, CHILD, NavState, SitlVehicle, mode_from_set_mode

NAN = math.nan
DT = 0.05


def _vehicle(spec=CHILD, **kw) -> SitlVehicle:  # type: ignore[no-untyped-def]
    return SitlVehicle(spec, SitlConfig(**kw), np.array([1.0, 2.0, 0.5]), DT, 5.0, 2.0, alt_offset_m=400.0)


def _fly(v: SitlVehicle, p: np.ndarray, t: float, on_support: bool = False) -> None:
    v.update(NavState(t, np.asarray(p, dtype=float), np.zeros(3), on_support))


def test_mode_numbers() -> None:
    custom = float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    for name in ("OFFBOARD", "LOITER", "LAND", "TAKEOFF", "RTL", "POSCTL", "MANUAL"):
        assert mode_from_set_mode(custom, *px4.main_sub(name)) == name
    assert mode_from_set_mode(0.0, *px4.main_sub("OFFBOARD")) is None  # no custom-mode flag
    assert mode_from_set_mode(custom, 4, 0) is None  # AUTO without a sub mode
    assert mode_from_set_mode(custom, NAN, 0) is None


def test_takeoff_to_an_amsl_altitude_then_hold() -> None:
    v = _vehicle()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0), 0.0) == MAV.MAV_RESULT_ACCEPTED
    assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN, NAN, NAN, 405.0), 0.0) == MAV.MAV_RESULT_ACCEPTED
    assert v.takeoff_z_m == pytest.approx(5.0)  # 405 m AMSL with world z = 0 at 400 m
    z, t = 0.5, 0.0
    for _ in range(200):
        ref = v.reference()
        assert ref.armed and ref.v_W_m_s[2] in (pytest.approx(1.5), 0.0)  # MPC_TKO_SPEED
        z = min(ref.p_W_m[2], 5.0)
        t += DT
        _fly(v, [1.0, 2.0, z], t)
        if v.mode == "LOITER":
            break
    assert v.mode == "LOITER" and v.mode_history[-1]["reason"] == "takeoff complete"
    ref = v.reference()
    assert np.allclose(ref.p_W_m, [1.0, 2.0, 5.0]) and np.allclose(ref.v_W_m_s, 0.0)
    # the hold's P loop (MPC_XY_P, MPC_Z_P) on the estimated position, for the velocity-flown child
    _fly(v, [1.5, 2.0, 4.0], t + DT)
    vel = v.velocity_command(v.reference())
    assert np.allclose(vel, [-0.95 * 0.5, 0.0, 1.0 * 1.0])


def test_rtl_flies_home_then_lands() -> None:
    v = _vehicle(CARRIER)
    v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0), 0.0)
    _fly(v, [11.0, 2.0, 5.0], 0.05)  # 10 m east of home, in the air
    assert v.command(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), 0.05) == MAV.MAV_RESULT_ACCEPTED
    t = 0.05
    for _ in range(100):
        ref = v.reference()
        t += DT
        _fly(v, ref.p_W_m, t)
        if not v.rtl_leg:
            break
    assert not v.rtl_leg and np.allclose(v.hold_W_m[:2], [1.0, 2.0])  # home (the body origin at arming)
    ref = v.reference()
    assert ref.v_W_m_s[2] == pytest.approx(-0.7) and math.isnan(ref.p_W_m[2])  # LAND at MPC_LAND_SPEED
    assert v.landed_state == MAV.MAV_LANDED_STATE_LANDING


def test_setpoint_type_masks_and_offboard_signal() -> None:
    v = _vehicle(offboard_min_setpoints=3)
    vel_only, pos_vel = 0b110111000111, 0b110111000000
    assert not v.setpoint(MAV.MAV_FRAME_LOCAL_NED, 0b110111111111, (0, 0, 0), (0, 0, 0), 0, 0.0)  # nothing used
    assert not v.setpoint(MAV.MAV_FRAME_BODY_NED, vel_only, (0, 0, 0), (1, 0, 0), 0, 0.0)
    assert not v.setpoint(MAV.MAV_FRAME_LOCAL_NED, vel_only, (0, 0, 0), (NAN, 0, 0), 0, 0.0)
    assert v.setpoint(MAV.MAV_FRAME_LOCAL_NED, vel_only, (NAN, NAN, NAN), (1, 2, -3), 0, 0.0)
    assert v.sp is not None and v.sp.p_W_m is None and np.allclose(v.sp.v_W_m_s, [2, 1, 3])  # NED -> ENU
    assert not v.offboard_signal(0.0)  # 1 of the 3 setpoints this rule asks for
    v.setpoint(MAV.MAV_FRAME_LOCAL_NED, pos_vel, (1, 2, -3), (0, 0, 0), 50, 0.05)
    v.setpoint(MAV.MAV_FRAME_LOCAL_NED, pos_vel, (1, 2, -3), (0, 0, 0), 100, 0.10)
    assert v.offboard_signal(0.10)
    assert np.allclose(v.sp.p_W_m, [1.0 + 2.0, 2.0 + 1.0, 0.5 + 3.0])  # local NED about the start position
    assert not v.offboard_signal(0.10 + 1.0)  # COM_OF_LOSS_T later only two are recent
    assert v.request_mode("OFFBOARD", "test") == MAV.MAV_RESULT_ACCEPTED
    _fly(v, [1.0, 2.0, 0.5], 2.0, on_support=True)
    assert v.mode == "LOITER" and v.failsafe and v.failsafes[0]["setpoint_age_s"] == pytest.approx(1.9)
    assert any("Failsafe" in text for _, text in v.statustexts)


def test_land_detector_hysteresis_and_auto_disarm() -> None:
    v = _vehicle(land_detect_s=0.5, disarm_land_s=1.0)
    v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0), 0.0)
    _fly(v, [1.0, 2.0, 2.0], 0.05)
    assert not v.landed and v.taken_off
    t = 0.05
    while t < 0.05 + 0.45:
        t += DT
        _fly(v, [1.0, 2.0, 0.5], t, on_support=True)
        assert not v.landed  # LNDMC_TRIG_TIME not yet
    t += DT
    _fly(v, [1.0, 2.0, 0.5], t, on_support=True)
    assert v.landed and v.armed
    while v.armed and t < 5.0:
        t += DT
        _fly(v, [1.0, 2.0, 0.5], t, on_support=True)
    assert not v.armed and v.arming[-1]["reason"].startswith("auto-disarm after landing")
