"""PX4's conventions on a MAVLink link, written once for the companion node and the SITL bridge.

Custom modes are PX4's ``px4_custom_mode.h`` encoding as pymavlink holds it
(``custom_mode = main << 16 | sub << 24``, :data:`pymavlink.mavutil.px4_map`); the ports are PX4
SITL's (instance ``i`` sends to the offboard-API port ``14540 + i``); the frames are MAVLink's
local NED against skydock's world ENU (converted here and only here on the deploy side).
"""

from __future__ import annotations

import os

from pymavlink import mavutil

from skydock.rotations import enu_to_ned

if mavutil.current_dialect != "common" or "MAVLINK20" not in os.environ or not mavutil.mavlink20():
    os.environ["MAVLINK20"] = "1"  # the package sets it too; again here for a pymavlink imported before skydock
    mavutil.set_dialect("common")
MAV = mavutil.mavlink
OFFBOARD_PORT_BASE = 14540  # PX4 SITL instance i sends to udp 14540 + i (the offboard API / MAVSDK port)
CARRIER_INSTANCE, CHILD_INSTANCE = 0, 1
SYSID_BASE = 1  # PX4 SITL instance i is MAVLink system i + 1, autopilot component 1
COMPANION_COMPONENT = MAV.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

MODES: tuple[str, ...] = ("MANUAL", "POSCTL", "OFFBOARD", "TAKEOFF", "LOITER", "LAND", "RTL")


def custom_mode(name: str) -> int:
    """PX4 ``custom_mode`` of a mode name (``"OFFBOARD"``, ``"LOITER"``, ...)."""
    _base, main, sub = mavutil.px4_map[name]
    return (main << 16) | (sub << 24)


def mode_name(custom: int) -> str:
    """Mode name of a PX4 ``custom_mode`` (``"UNKNOWN"`` when PX4 has none)."""
    return str(mavutil.interpret_px4_mode(0, int(custom)))


def main_sub(name: str) -> tuple[int, int]:
    """(main, sub) mode numbers of a mode, as MAV_CMD_DO_SET_MODE's param2 and param3 carry them."""
    _base, main, sub = mavutil.px4_map[name]
    return main, sub


ned_to_enu = enu_to_ned  # the axis swap is its own inverse


def sysid(instance: int) -> int:
    """MAVLink system id of PX4 SITL instance ``instance`` (0 = carrier, 1 = child)."""
    return SYSID_BASE + int(instance)


def offboard_port(instance: int) -> int:
    """UDP port the SITL instance sends to (the companion / MAVSDK listens there: ``udpin://0.0.0.0:port``)."""
    return OFFBOARD_PORT_BASE + int(instance)


__all__ = [
    "CARRIER_INSTANCE",
    "CHILD_INSTANCE",
    "COMPANION_COMPONENT",
    "MAV",
    "MODES",
    "OFFBOARD_PORT_BASE",
    "custom_mode",
    "enu_to_ned",
    "main_sub",
    "mode_name",
    "ned_to_enu",
    "offboard_port",
    "sysid",
]
