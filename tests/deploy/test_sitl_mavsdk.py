"""A standard MAVLink client against the SITL bridge: MAVSDK 4 (the native C++ binding) flies the carrier.

MAVSDK connects on the carrier's PX4 SITL port (``udpin://127.0.0.1:<base>``) exactly as it would
to PX4 SITL, finds the autopilot, arms, starts offboard with velocity setpoints, climbs, and stops
offboard (PX4 then holds). The bridge runs on a thread at four times real time.
"""

from __future__ import annotations

import threading
import time

import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.deploy.sitl import SitlBridge

from .test_sitl import free_base_port

mavsdk = pytest.importorskip("mavsdk")


def test_mavsdk_arms_offboard_climbs_and_stops() -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    cfg = with_overrides(SkydockConfig(), {"deploy.sitl.realtime_factor": 4.0})
    base = free_base_port()
    bridge = SitlBridge(cfg, "near", base_port=base, duration_s=120.0)
    th = threading.Thread(target=bridge.run, daemon=True)
    th.start()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{base}")
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        assert system.get_system_id() == 1
        action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
        carrier = bridge.vehicles[0]
        bridge.world.release_latch()  # the deck latch open: the child is not part of this flight
        action.arm()
        assert carrier.armed
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -1.0, 0.0))  # 1 m/s up
        time.sleep(0.3)  # a few setpoints at MAVSDK's 20 Hz before the switch (PX4 needs them first)
        offboard.start()
        assert carrier.mode == "OFFBOARD"
        z0 = bridge.world.sensed.p_true_W[0, 2]
        deadline = time.monotonic() + 15.0
        while bridge.world.sensed.p_true_W[0, 2] - z0 < 1.5 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert bridge.world.sensed.p_true_W[0, 2] - z0 >= 1.5, "the carrier did not climb"
        assert telemetry.armed()
        pos = telemetry.position_velocity_ned()
        assert pos.position.down_m < -1.0 and pos.velocity.down_m_s < -0.5  # MAVSDK sees the climb
        assert telemetry.in_air()
        # each step's messages arrive in one datagram (HEARTBEAT first, LOCAL_POSITION_NED last): MAVSDK parses
        # every message of it, the ones between too (GPS_RAW_INT, ATTITUDE_QUATERNION, DISTANCE_SENSOR)
        from mavsdk.plugins.telemetry import FixType

        assert telemetry.gps_info().fix_type == FixType.RTK_FIXED
        q = telemetry.attitude_quaternion()
        assert abs(q.w**2 + q.x**2 + q.y**2 + q.z**2 - 1.0) < 1e-3
        assert telemetry.distance_sensor().current_distance_m > 0.0
        ep = bridge.endpoints[0]
        assert ep.send_errors == 0 and ep.sent >= 4 * ep.datagrams
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        offboard.stop()  # PX4: hold
        deadline = time.monotonic() + 5.0
        while carrier.mode != "LOITER" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert carrier.mode == "LOITER" and not carrier.failsafe
        assert any(c["command"] == "MAV_CMD_DO_SET_MODE" and c["result"] == "ACCEPTED" for c in carrier.commands)
    finally:
        sdk.destroy()
        bridge.stop_event.set()
        th.join(timeout=10.0)
        bridge.close()
