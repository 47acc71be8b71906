"""The PX4-like SITL bridge at the MAVLink level (pymavlink clients on loopback, free ports).

The bridge is stepped by the test itself (``start`` / ``poll`` / ``step``) except where the
lockstep loop is the subject; each test builds its own bridge on its own ports.
"""

from __future__ import annotations

import json
import math
import random
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest

from skydock.autonomy.mission import Phase
from skydock.config import SkydockConfig, with_overrides
from skydock.deploy import px4
from skydock.deploy.px4 import MAV
from skydock.deploy.sitl import SitlBridge, parse_outages, prepare_out_dir
from skydock.deploy.sitl_vehicle import FORCE_MAGIC
from skydock.errors import SkydockError


def free_base_port() -> int:
    """A base port whose four PX4 SITL ports (base, base + 1, base + 40, base + 41) are free now."""
    for _ in range(500):
        base = random.randint(20000, 60000)
        socks: list[socket.socket] = []
        try:
            for p in (base, base + 1, base + 40, base + 41):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")


class Client:
    """A pymavlink ground station on the companion's port of one instance (``udpin``, as for PX4 SITL)."""

    def __init__(self, base: int, instance: int) -> None:
        from pymavlink import mavutil

        self.sysid = px4.sysid(instance)
        self.conn: Any = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{base + instance}", source_system=self.sysid, source_component=191
        )
        self.last: dict[str, Any] = {}
        self.all: list[Any] = []

    def drain(self) -> list[Any]:
        out = []
        while True:
            m = self.conn.recv_match(blocking=False)
            if m is None:
                return out
            if m.get_type() == "BAD_DATA":
                continue
            out.append(m)
            self.last[m.get_type()] = m
            self.all.append(m)

    def of(self, kind: str) -> list[Any]:
        return [m for m in self.all if m.get_type() == kind]

    def command(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)

    def velocity(self, v_ned: tuple[float, float, float], time_boot_ms: int) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            time_boot_ms, self.sysid, 1, MAV.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, *v_ned, 0, 0, 0, 0, 0
        )

    def close(self) -> None:
        self.conn.close()


class Rig:
    """A bridge and one pymavlink client per vehicle, stepped by the test."""

    def __init__(self, cfg: SkydockConfig, **kw: Any) -> None:
        self.base = free_base_port()
        self.bridge = SitlBridge(cfg, kw.pop("scenario", "near"), base_port=self.base, **kw)
        self.clients = [Client(self.base, 0), Client(self.base, 1)]

    def start(self) -> None:
        self.bridge.start()
        time.sleep(0.02)
        for c in self.clients:
            c.drain()  # learn the bridge's address (udpin replies to the last sender)

    def steps(self, n: int, each: Any = None) -> None:
        for _ in range(n):
            self.bridge.poll(0.0)
            self.bridge.step()
            for c in self.clients:
                c.drain()
            if each is not None:
                each()

    def until(self, cond: Any, max_steps: int, each: Any = None) -> int:
        for k in range(max_steps):
            if cond():
                return k
            self.steps(1, each)
        raise AssertionError(f"condition not met in {max_steps} steps (t = {self.bridge.t_s:.2f} s)")

    def ack(self, i: int, command: int, *params: float) -> int:
        c = self.clients[i]
        c.command(command, *params)
        self.bridge.poll(1.0)
        m = c.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
        assert m is not None, "no COMMAND_ACK"
        c.drain()
        assert m.command == command
        assert (m.target_system, m.target_component) == (c.sysid, 191)
        return int(m.result)

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.bridge.close()


@pytest.fixture(scope="module")
def cfg() -> SkydockConfig:
    return SkydockConfig()


@pytest.fixture
def rig(cfg: SkydockConfig) -> Iterator[Rig]:
    r = Rig(cfg)
    r.start()
    yield r
    r.close()


def _mode(hb: Any) -> str:
    return px4.mode_name(hb.custom_mode)


def test_vehicles_ports_and_streams(rig: Rig, cfg: SkydockConfig) -> None:
    rig.steps(25)
    for i, (kind, orientation) in enumerate(
        ((MAV.MAV_TYPE_HEXAROTOR, MAV.MAV_SENSOR_ROTATION_PITCH_90), (MAV.MAV_TYPE_QUADROTOR, 25))
    ):
        c = rig.clients[i]
        hb = c.last["HEARTBEAT"]
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (i + 1, 1)
        assert hb.type == kind and hb.autopilot == MAV.MAV_AUTOPILOT_PX4
        assert hb.base_mode == MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # disarmed
        assert _mode(hb) == "LOITER" and hb.system_status == MAV.MAV_STATE_STANDBY
        assert len(c.of("HEARTBEAT")) == 2  # 1 Hz: t = 0 and t = 1 s
        assert hb.get_header().mlen > 0 and c.conn.mavlink20()  # MAVLink 2 frames
        lp = c.of("LOCAL_POSITION_NED")
        assert [m.time_boot_ms for m in lp] == [50 * k for k in range(26)]  # 20 Hz, the step's simulated time
        assert len(c.of("GPS_RAW_INT")) == 13 and c.last["GPS_RAW_INT"].fix_type == 6  # 10 Hz, RTK fixed
        assert len(c.of("EXTENDED_SYS_STATE")) == 7
        assert c.last["EXTENDED_SYS_STATE"].landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
        ds = c.last["DISTANCE_SENSOR"]
        assert ds.orientation == orientation and ds.min_distance <= ds.current_distance <= ds.max_distance
        assert abs(ds.current_distance * 0.01 - rig.bridge.world.seated_range_C) < 0.06  # child seated on the deck
        # each step's batch ends with LOCAL_POSITION_NED; GLOBAL_POSITION_INT is the same fix, geodetic
        last = [m for m in c.all if m.get_type() in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")][-2:]
        assert [m.get_type() for m in last] == ["GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"]
        g, loc = last
        e, n, u = pymap3d.geodetic2enu(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3, *rig.bridge.origin)
        start = rig.bridge.world.start_body_W[i]
        assert np.allclose([e - start[0], n - start[1], u - start[2]], [loc.y, loc.x, -loc.z], atol=0.02)
        assert np.linalg.norm([loc.x, loc.y, loc.z]) < 0.2  # RTK noise about the EKF origin at the start
        q = c.last["ATTITUDE_QUATERNION"]
        assert abs(math.hypot(q.q1, q.q2, q.q3, q.q4) - 1.0) < 1e-6
        assert abs(abs(q.q1) - math.sqrt(0.5)) < 0.02 and abs(abs(q.q4) - math.sqrt(0.5)) < 0.02  # nose east
        st = c.last["SYSTEM_TIME"]
        assert st.time_unix_usec == rig.bridge.world.utc_start_us + 1000 * st.time_boot_ms


def test_arm_takeoff_land_and_auto_disarm(rig: Rig) -> None:
    b, c = rig.bridge, rig.clients[0]
    carrier = b.vehicles[0]
    assert rig.ack(0, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 2.0) == MAV.MAV_RESULT_DENIED  # not 0 / 1
    assert rig.ack(0, 4242) == MAV.MAV_RESULT_UNSUPPORTED
    assert rig.ack(1, MAV.MAV_CMD_DO_GRIPPER, 1, 0) == MAV.MAV_RESULT_UNSUPPORTED  # the child has no latch
    assert rig.ack(0, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV.MAV_RESULT_ACCEPTED
    rig.steps(21)
    assert c.last["HEARTBEAT"].base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.last["HEARTBEAT"].system_status == MAV.MAV_STATE_ACTIVE
    z0 = b.world.sensed.p_true_W[0, 2]
    nan = math.nan
    assert rig.ack(0, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == MAV.MAV_RESULT_ACCEPTED
    rig.steps(2)
    assert _mode(c.last["HEARTBEAT"]) in ("LOITER", "TAKEOFF")  # the heartbeat is 1 Hz
    rig.until(lambda: not carrier.landed, 60)
    assert c.last["EXTENDED_SYS_STATE"].landed_state in (MAV.MAV_LANDED_STATE_TAKEOFF, MAV.MAV_LANDED_STATE_ON_GROUND)
    rig.until(lambda: carrier.mode == "LOITER", 200)  # takeoff complete -> hold
    z = b.world.sensed.p_true_W[0, 2]
    assert abs(z - z0 - b.scfg.takeoff_altitude_m) < 0.35  # MIS_TAKEOFF_ALT above home
    assert rig.ack(0, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == MAV.MAV_RESULT_TEMPORARILY_REJECTED  # in the air
    assert rig.ack(0, MAV.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan) == MAV.MAV_RESULT_ACCEPTED
    rig.steps(25)
    assert _mode(c.last["HEARTBEAT"]) == "LAND"
    assert c.last["EXTENDED_SYS_STATE"].landed_state == MAV.MAV_LANDED_STATE_LANDING
    v_down = -c.last["LOCAL_POSITION_NED"].vz
    assert abs(v_down + b.scfg.land_speed_m_s) < 0.15  # MPC_LAND_SPEED
    rig.until(lambda: carrier.landed, 200)
    t_landed = b.t_s
    rig.until(lambda: not carrier.armed, 80)  # COM_DISARM_LAND after the land detector
    assert abs(b.t_s - t_landed - b.scfg.disarm_land_s) < 0.11
    rig.steps(21)
    assert not c.last["HEARTBEAT"].base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    assert c.last["EXTENDED_SYS_STATE"].landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    texts = [m.text for m in c.of("STATUSTEXT")]
    assert any("Disarming denied" in t for t in texts) and any("auto-disarm" in t.lower() for t in texts)
    modes = [h["mode"] for h in carrier.mode_history]
    assert modes == ["LOITER", "TAKEOFF", "LOITER", "LAND"]


def test_preflight_auto_disarm_and_forced_disarm(rig: Rig) -> None:
    b = rig.bridge
    child = b.vehicles[1]
    assert rig.ack(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV.MAV_RESULT_ACCEPTED
    rig.until(lambda: not child.armed, round(b.scfg.disarm_preflight_s / b.dt) + 5)  # COM_DISARM_PRFLT
    assert child.arming[-1]["reason"].startswith("auto-disarm: no takeoff")
    assert rig.ack(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE_MAGIC) == MAV.MAV_RESULT_ACCEPTED
    assert rig.ack(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_MAGIC) == MAV.MAV_RESULT_ACCEPTED
    assert not child.armed


def test_modes_offboard_denied_before_setpoints_then_failsafe(rig: Rig) -> None:
    b, c = rig.bridge, rig.clients[1]
    child = b.vehicles[1]
    custom = float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    main, sub = px4.main_sub("OFFBOARD")
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, main, sub) == MAV.MAV_RESULT_DENIED  # no setpoints yet
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, *px4.main_sub("POSCTL")) == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, 99, 0) == MAV.MAV_RESULT_DENIED  # no such mode
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, *px4.main_sub("LAND")) == MAV.MAV_RESULT_ACCEPTED
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, *px4.main_sub("LOITER")) == MAV.MAV_RESULT_ACCEPTED
    # the carrier lets the child go, then the child streams setpoints: offboard is accepted, arm, climb
    assert rig.ack(0, MAV.MAV_CMD_DO_GRIPPER, 1, MAV.GRIPPER_ACTION_RELEASE) == MAV.MAV_RESULT_ACCEPTED
    climb = (0.0, 0.0, -1.0)

    def stream() -> None:
        c.velocity(climb, b.time_boot_ms)

    stream()
    b.poll(0.5)
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, main, sub) == MAV.MAV_RESULT_ACCEPTED
    assert rig.ack(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV.MAV_RESULT_ACCEPTED
    rig.steps(40, stream)
    assert child.mode == "OFFBOARD" and _mode(c.last["HEARTBEAT"]) == "OFFBOARD"
    assert c.last["LOCAL_POSITION_NED"].z < -0.8 and c.last["LOCAL_POSITION_NED"].vz < -0.7  # climbing at 1 m/s
    # the setpoints stop: COM_OF_LOSS_T later the child holds (LOITER) with a failsafe STATUSTEXT
    t_last = b.t_s
    rig.until(lambda: child.mode != "OFFBOARD", 40)
    assert child.mode == "LOITER" and child.failsafe
    assert abs(b.t_s - t_last - b.scfg.offboard_loss_timeout_s) <= b.dt + 1e-9
    rig.steps(21)
    assert c.last["HEARTBEAT"].system_status == MAV.MAV_STATE_CRITICAL and _mode(c.last["HEARTBEAT"]) == "LOITER"
    assert any("offboard" in m.text.lower() for m in c.of("STATUSTEXT"))
    z_hold = b.world.sensed.p_true_W[1, 2]
    rig.steps(20)
    assert abs(b.world.sensed.p_true_W[1, 2] - z_hold) < 0.3 and abs(c.last["LOCAL_POSITION_NED"].vz) < 0.3
    assert child.failsafes[0]["failsafe"] == "offboard_loss"


def test_position_setpoint_and_ignored_frames(rig: Rig) -> None:
    b, c = rig.bridge, rig.clients[1]
    child = b.vehicles[1]
    rig.ack(0, MAV.MAV_CMD_DO_GRIPPER, 1, MAV.GRIPPER_ACTION_RELEASE)
    target = (0.5, -0.3, -1.5)  # local NED: 0.5 m north, 0.3 m west, 1.5 m up

    def stream() -> None:
        c.conn.mav.set_position_target_local_ned_send(
            b.time_boot_ms, 2, 1, MAV.MAV_FRAME_LOCAL_NED, 0b110111111000, *target, 0, 0, 0, 0, 0, 0, 0, 0
        )
        c.conn.mav.set_position_target_local_ned_send(  # a body-frame setpoint is not honoured
            b.time_boot_ms, 2, 1, MAV.MAV_FRAME_BODY_NED, 0b110111000111, 0, 0, 0, 5, 5, 5, 0, 0, 0, 0, 0
        )

    stream()
    b.poll(0.5)
    custom = float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert rig.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, *px4.main_sub("OFFBOARD")) == MAV.MAV_RESULT_ACCEPTED
    assert rig.ack(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV.MAV_RESULT_ACCEPTED
    rig.steps(160, stream)
    lp = c.last["LOCAL_POSITION_NED"]
    assert np.allclose([lp.x, lp.y, lp.z], target, atol=0.15)
    assert child.setpoints_ignored > 0 and child.setpoints_received > 0


def test_gripper_opens_and_closes_the_latch(rig: Rig) -> None:
    b = rig.bridge
    w = b.world
    assert w.captured()[0]  # the child starts latched
    rig.steps(2)
    assert rig.ack(0, MAV.MAV_CMD_DO_GRIPPER, 1, MAV.GRIPPER_ACTION_RELEASE) == MAV.MAV_RESULT_ACCEPTED
    assert not w.captured()[0]
    rig.steps(5)
    assert not w.captured()[0]  # open stays open
    assert rig.ack(0, MAV.MAV_CMD_DO_GRIPPER, 1, 7) == MAV.MAV_RESULT_DENIED
    # armed, the latch closes on the seated child (feet on the deck, inside the capture envelope)
    assert rig.ack(0, MAV.MAV_CMD_DO_GRIPPER, 1, MAV.GRIPPER_ACTION_GRAB) == MAV.MAV_RESULT_ACCEPTED
    rig.until(lambda: bool(w.captured()[0]), 10)
    assert w.captures and w.releases == [pytest.approx(0.1)]
    assert not b.vehicles[0].latch_armed  # it closed


def test_stream_commands(rig: Rig) -> None:
    c = rig.clients[0]
    mid = MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert rig.ack(0, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 200_000) == MAV.MAV_RESULT_ACCEPTED  # 5 Hz
    n0 = len(c.of("LOCAL_POSITION_NED"))
    rig.steps(20)
    assert len(c.of("LOCAL_POSITION_NED")) - n0 == 5
    assert rig.ack(0, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, mid, -1) == MAV.MAV_RESULT_ACCEPTED  # off
    n0 = len(c.of("LOCAL_POSITION_NED"))
    rig.steps(10)
    assert len(c.of("LOCAL_POSITION_NED")) == n0
    assert rig.ack(0, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5) == MAV.MAV_RESULT_DENIED
    assert rig.ack(0, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == MAV.MAV_RESULT_ACCEPTED
    m = c.conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=1.0) or c.last.get("AUTOPILOT_VERSION")
    assert m is not None and m.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert rig.ack(0, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_ODOMETRY) == MAV.MAV_RESULT_DENIED


def test_commands_to_another_system_are_ignored(rig: Rig) -> None:
    c = rig.clients[0]
    c.conn.mav.command_long_send(7, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    rig.bridge.poll(0.3)
    assert c.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3) is None
    assert not rig.bridge.vehicles[0].armed


def test_phase_outputs_and_invariants(rig: Rig, tmp_path: Path) -> None:
    b = rig.bridge
    phases = [Phase.GROUND, Phase.TAKEOFF, Phase.TAKEOFF, Phase.SORTIE]
    for k, ph in enumerate(phases):
        rig.clients[0].conn.mav.named_value_int_send(b.time_boot_ms, b"SKD_PHASE", int(ph))
        rig.clients[1].conn.mav.named_value_int_send(b.time_boot_ms, b"SKD_PHASE", int(Phase.RELEASE) if k else 0)
        rig.clients[1].conn.mav.named_value_int_send(b.time_boot_ms, b"SKD_QDOCK", 0)
        b.poll(0.2)
        rig.steps(5)
    summary = b.write_outputs(tmp_path)
    assert (tmp_path / "trace.npz").is_file() and (tmp_path / "config.toml").is_file()
    from skydock.mission.trace import MissionTrace

    tr = MissionTrace.load(tmp_path / "trace.npz")
    assert tr.t_s.size == b.steps + 1 and tr.carrier.phase[-1] == Phase.SORTIE and tr.child.phase[-1] == Phase.RELEASE
    assert [(t.vehicle, t.src, t.dst) for t in tr.transitions] == [
        ("carrier", "ground", "takeoff"),
        ("child", "ground", "release"),
        ("carrier", "takeoff", "sortie"),
    ]
    assert tr.meta["sitl"] and tr.meta["trial"] == 0
    from pyulog import ULog

    for name in ("carrier", "child"):
        ulog = ULog(str(tmp_path / "logs" / f"{name}.ulg"))
        assert "vehicle_local_position" in {d.name for d in ulog.data_list}
    on_disk = json.loads((tmp_path / "sitl.json").read_text())
    assert on_disk["steps"] == b.steps and on_disk["invariants"]["ok"]
    assert on_disk["vehicles"]["carrier"]["phase_history"][0]["phase"] == "takeoff"
    assert summary["companion_flags"] == ["q_dock"]
    assert "gate invariant not checked" in " ".join(on_disk["invariants"]["notes"])


def test_lockstep_advances_only_on_setpoints(cfg: SkydockConfig) -> None:
    slow = with_overrides(cfg, {"deploy.sitl.lockstep_timeout_s": 30.0})
    r = Rig(slow, lockstep=True, duration_s=2.0)
    b = r.bridge
    carrier, child = r.clients
    th = threading.Thread(target=b.run, daemon=True)
    try:
        b.start()
        time.sleep(0.05)
        for c in r.clients:
            c.drain()
            c.conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        b.poll(0.3)  # both companions announce themselves before the loop starts (else the clock paces it)
        th.start()
        time.sleep(0.4)
        assert b.steps == 0  # nobody answered t = 0
        carrier.velocity((0, 0, 0), 0)
        time.sleep(0.3)
        assert b.steps == 0  # the child has not answered
        child.velocity((0, 0, 0), 0)
        deadline = time.monotonic() + 5.0
        while b.steps < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        assert b.steps == 1  # exactly one step per answer
        old = b.time_boot_ms
        carrier.velocity((0, 0, 0), old - 50)  # an answer to an older step does not count
        child.velocity((0, 0, 0), old)
        time.sleep(0.3)
        assert b.steps == 1
        # a scripted companion answering every LOCAL_POSITION_NED runs the world as fast as it can
        t0, n0 = time.monotonic(), b.steps
        while th.is_alive() and time.monotonic() - t0 < 20.0:
            for c in r.clients:
                for m in c.drain():
                    if m.get_type() == "LOCAL_POSITION_NED":
                        c.velocity((0, 0, 0), m.time_boot_ms)
            time.sleep(0.0005)
        th.join(timeout=5.0)
        assert not th.is_alive() and b.stats.end_reason == "duration reached"
        assert b.stats.lockstep_timeouts == 0 and b.t_s == pytest.approx(2.0)
        assert (b.steps - n0) / (time.monotonic() - t0) > 20.0  # faster than real time
    finally:
        b.stop_event.set()
        th.join(timeout=5.0)
        r.close()


def test_lockstep_timeout_keeps_the_world_going(cfg: SkydockConfig) -> None:
    fast = with_overrides(cfg, {"deploy.sitl.lockstep_timeout_s": 0.02})
    r = Rig(fast, lockstep=True, duration_s=0.5)
    try:
        r.start()
        r.clients[0].conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        r.bridge.poll(0.5)
        assert r.bridge.endpoints[0].companion and not r.bridge.endpoints[1].companion
        t0 = time.monotonic()
        r.bridge.run()  # a companion that never answers: each step waits out the timeout
        assert r.bridge.steps == 10 and r.bridge.stats.lockstep_timeouts == 10
        assert r.bridge.stats.lockstep_timeout_t_s == pytest.approx([0.05 * k for k in range(10)])
        assert not r.bridge.endpoints[0].streaming  # it never sent a setpoint
        assert time.monotonic() - t0 >= 10 * 0.02
    finally:
        r.close()


def test_lockstep_gives_up_on_a_silent_companion(cfg: SkydockConfig) -> None:
    c2 = with_overrides(
        cfg,
        {"deploy.sitl.lockstep_timeout_s": 0.05, "deploy.sitl.companion_timeout_s": 0.3,
         "deploy.sitl.realtime_factor": 10.0},
    )  # fmt: skip
    r = Rig(c2, lockstep=True, duration_s=2.0)
    try:
        r.start()
        r.clients[1].conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        r.bridge.poll(0.5)
        r.bridge.run()  # the companion goes silent: ~0.3 s of lockstep timeouts, then the clock (10x) again
        assert r.bridge.steps == 40
        assert 3 <= r.bridge.stats.lockstep_timeouts <= 7
        assert not r.bridge.endpoints[1].companion and r.bridge.endpoints[1].heartbeat_seen
    finally:
        r.close()


def test_realtime_pacing(cfg: SkydockConfig) -> None:
    r = Rig(with_overrides(cfg, {"deploy.sitl.realtime_factor": 2.0}), duration_s=1.0)
    try:
        t0 = time.monotonic()
        r.bridge.run()
        wall = time.monotonic() - t0
        assert r.bridge.steps == 20 and 0.45 < wall < 1.0  # 1 s simulated at twice real time
    finally:
        r.close()


def test_camera_hook(cfg: SkydockConfig) -> None:
    from skydock.deploy.camera_stream import CameraStreamClient

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = Rig(cfg, camera_port=port)
    b, c = r.bridge, r.clients[1]
    try:
        client = CameraStreamClient("127.0.0.1", port)
        r.start()
        time.sleep(0.1)
        r.steps(3)
        frame = client.read(2.0)
        assert frame is not None and frame.image.shape[:2] == (cfg.vision.camera.height_px, cfg.vision.camera.width_px)
        assert frame.capture_time_us in (100_000, 150_000) and frame.index in (2, 3)
        assert float(np.std(frame.image)) == 0.0  # seated, 8 cm above the deck: the marker cannot be in view
        # the child climbs off the deck: its camera sees the marker
        r.ack(0, MAV.MAV_CMD_DO_GRIPPER, 1, MAV.GRIPPER_ACTION_RELEASE)

        def stream() -> None:
            c.velocity((0.0, 0.0, -1.0), b.time_boot_ms)

        stream()
        b.poll(0.5)
        custom = float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        assert r.ack(1, MAV.MAV_CMD_DO_SET_MODE, custom, *px4.main_sub("OFFBOARD")) == MAV.MAV_RESULT_ACCEPTED
        assert r.ack(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV.MAV_RESULT_ACCEPTED
        r.until(lambda: b.camera_rendered > 0, 60, stream)
        time.sleep(0.1)
        frame = client.read(2.0)
        assert frame is not None and frame.capture_time_us == round(b.t_s * 1e6)
        assert float(np.std(frame.image)) > 5.0  # the deck's marker under the child's camera
        client.close()
    finally:
        r.close()


def test_radio_hook_runs_on_simulated_time(cfg: SkydockConfig) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    c2 = with_overrides(cfg, {"deploy.sitl.radio_loss_prob": 0.0, "deploy.sitl.radio_latency_s": 0.2})
    try:
        r = Rig(c2, radio_port=port)
    except SkydockError:
        pytest.skip("the probed radio ports were taken meanwhile")
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    z = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.bind(("127.0.0.1", 0))
        z.bind(("127.0.0.1", 0))
        z.settimeout(0.2)
        z.sendto(b"hello from the child", ("127.0.0.1", port + 1))  # the relay learns the child's address
        r.start()
        a.sendto(b"state", ("127.0.0.1", port))
        time.sleep(0.3)
        with pytest.raises(TimeoutError):
            z.recvfrom(100)  # 0.2 s of latency in simulated time: nothing while the world stands still
        r.steps(5)
        time.sleep(0.05)
        assert z.recvfrom(100)[0] == b"state"
    finally:
        a.close()
        z.close()
        r.close()


def test_outages_and_out_dir(tmp_path: Path) -> None:
    assert parse_outages("60:5, 90:2") == [(60.0, 65.0), (90.0, 92.0)]
    assert parse_outages("") == []
    for bad in ("60", "a:b", "10:-1"):
        with pytest.raises(SkydockError, match="radio_outages"):
            parse_outages(bad)
    (tmp_path / "sitl.json").write_text("{}")
    with pytest.raises(SkydockError, match="--force"):
        prepare_out_dir(tmp_path, force=False)
    prepare_out_dir(tmp_path, force=True)
    assert not (tmp_path / "sitl.json").exists()


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skydock: error:"), err
    return err[0]


def test_cli_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from skydock.cli import main

    assert main(["sitl", "--scenario", "moon", "--out", str(tmp_path / "a")]) == 2
    assert "moon" in _one_error_line(capsys)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "sitl.json").write_text("{}")
    assert main(["sitl", "--out", str(tmp_path / "full"), "--duration", "0.1"]) == 2
    assert "--force" in _one_error_line(capsys)
    base = free_base_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", base + 40))
        assert main(["sitl", "--base-port", str(base), "--out", str(tmp_path / "b"), "--duration", "0.1"]) == 2
        assert f"{base + 40}" in _one_error_line(capsys)
    assert main(["sitl", "--base-port", "70000", "--out", str(tmp_path / "c")]) == 2
    _one_error_line(capsys)


def test_cli_runs_and_writes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from skydock.cli import main

    base = free_base_port()
    out = tmp_path / "run"
    args = ["sitl", "--base-port", str(base), "--out", str(out), "--duration", "0.3", "--trial", "2"]
    assert main([*args, "--set", "deploy.sitl.realtime_factor=10"]) == 0
    d = json.loads((out / "sitl.json").read_text())
    assert d["steps"] == 6 and d["trial"] == 2 and d["end_reason"] == "duration reached"
    assert (out / "logs" / "carrier.ulg").is_file() and (out / "logs" / "child.ulg").is_file()
    assert main([*args, "--force", "--set", "deploy.sitl.realtime_factor=10"]) == 0
    assert "wrote" in capsys.readouterr().out
