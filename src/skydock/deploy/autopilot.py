"""The companion's side of its PX4 autopilot link (MAVLink 2, pymavlink): telemetry in, commands out.

Telemetry (PX4's onboard-link streams): HEARTBEAT (armed, PX4 custom mode), SYSTEM_TIME (UTC),
ATTITUDE_QUATERNION (FRD -> NED), LOCAL_POSITION_NED (the EKF's local frame), GLOBAL_POSITION_INT
(geodetic), GPS_RAW_INT (fix type), DISTANCE_SENSOR (by orientation: down, up), EXTENDED_SYS_STATE
(landed state), COMMAND_ACK, STATUSTEXT. Commands: arm / disarm, takeoff, land, mode changes
(MAV_CMD_DO_SET_MODE with PX4's main and sub modes), the gripper (the deck latch), offboard
setpoints (SET_POSITION_TARGET_LOCAL_NED, stamped with the autopilot time they answer), and
NAMED_VALUE_INT for the mission phase.

Frames: what this class returns is skydock's: world ENU and body FLU (converted here from PX4's NED
and FRD); the *shared* mission frame is ENU about ``mission.origin_lat/lon/alt`` (pymap3d), in which
both vehicles' states are exchanged. A vehicle's local frame is tied to the shared one by the offset
between its GLOBAL_POSITION_INT (in the shared frame) and its LOCAL_POSITION_NED, averaged over the
first :data:`OFFSET_SAMPLES` samples and then held (the EKF origin does not move in flight), so that
positions keep the local frame's float resolution instead of the 1e-7 deg (1.1 cm) of the integers.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d

from skydock.deploy import px4
from skydock.deploy.px4 import MAV
from skydock.errors import SkydockError
from skydock.rotations import quat_flu_enu_to_frd_ned, quat_flu_enu_to_frd_ned_one, quat_to_rotmat

OFFSET_SAMPLES = 20  # local-to-shared offset: mean of this many GLOBAL - LOCAL samples (1 s at 20 Hz)
VELOCITY_ONLY = 0b110111000111  # SET_POSITION_TARGET type_mask: ignore position, acceleration, yaw, yaw rate
POSITION_VELOCITY = 0b110111000000  # position with velocity feed-forward; yaw held


class _Buffer:
    """A write sink for pymavlink while a batch collects a step's messages."""

    def __init__(self) -> None:
        self.data: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.data.append(bytes(buf))


class AutopilotError(SkydockError):
    """The autopilot cannot be reached or refuses what the companion needs."""


def quat_ned_frd_to_R_enu_flu(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix body FLU -> world ENU (3, 3) from PX4's FRD -> NED quaternion (the conversion is an
    involution: the same frame swaps in both directions)."""
    return np.asarray(quat_to_rotmat(quat_flu_enu_to_frd_ned(np.asarray(q_wxyz, dtype=np.float64))))


@dataclass
class AutopilotState:
    """The newest telemetry, in skydock's frames (ENU, FLU; m, m/s; s)."""

    heartbeat_wall_s: float = math.nan  # host monotonic time of the last HEARTBEAT
    armed: bool = False
    mode: str = "UNKNOWN"
    time_boot_ms: int = -1  # of the newest LOCAL_POSITION_NED (the control tick)
    utc_offset_us: float = math.nan  # time_unix_usec - time_boot_ms * 1000 (SYSTEM_TIME)
    p_local_W: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # ENU about the EKF origin
    v_W: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    R_W_B: np.ndarray = field(default_factory=lambda: np.eye(3))
    q_W_B: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))  # wxyz, FLU -> ENU
    attitude_ok: bool = False
    p_shared_global_W: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # from GLOBAL_POSITION_INT
    global_time_boot_ms: int = -1
    fix_type: int = 0
    range_down_m: float = math.nan
    range_down_ok: bool = False
    range_up_m: float = math.nan
    range_up_ok: bool = False
    landed_state: int = 0  # MAV_LANDED_STATE
    powered_off: bool = False  # the last HEARTBEAT said MAV_STATE_POWEROFF


class Autopilot:
    """One PX4 autopilot over a pymavlink connection (``url``: ``udpin:0.0.0.0:14541``, ``/dev/ttyAMA0,921600``).

    ``instance``: the PX4 SITL instance (sysid = instance + 1) whose messages are taken; the companion
    speaks as the same system id with the onboard-computer component (191), as PX4 expects.
    ``origin``: (lat deg, lon deg, ellipsoidal alt m) of the shared mission frame.
    """

    def __init__(self, url: str, instance: int, origin: tuple[float, float, float]) -> None:
        from pymavlink import mavutil

        self.url = url
        self.target_system = px4.sysid(instance)
        self.target_component = MAV.MAV_COMP_ID_AUTOPILOT1
        self.origin = origin
        try:
            self.conn: Any = mavutil.mavlink_connection(
                url, source_system=self.target_system, source_component=px4.COMPANION_COMPONENT, autoreconnect=False
            )
        except (OSError, ValueError) as exc:
            raise AutopilotError(f"--autopilot {url}: cannot open ({exc})") from None
        except ImportError as exc:  # a serial device without pyserial
            raise AutopilotError(f"--autopilot {url}: cannot open ({exc}; install pyserial)") from None
        self.state = AutopilotState()
        self.acks: dict[int, int] = {}  # command id -> last MAV_RESULT
        self.statustext: list[str] = []
        self._offset_sum = np.zeros(3)
        self._offset_n = 0
        self.offset_W: np.ndarray | None = None  # shared minus local, once averaged
        self._last_heartbeat_sent = -math.inf
        self.last_message_wall_s = time.monotonic()  # host time of the last message from the autopilot
        self._batch: _Buffer | None = None

    # ------------------------------------------------------------------ telemetry

    def poll(self) -> int:
        """Read every pending message without blocking; returns how many were taken."""
        n = 0
        while True:
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ConnectionError):
                break
            if msg is None:
                break
            n += 1
            self._take(msg)
        return n

    def _take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or msg.get_srcSystem() != self.target_system:
            return
        self.last_message_wall_s = time.monotonic()
        st = self.state
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != self.target_component:
                return
            st.heartbeat_wall_s = time.monotonic()
            st.powered_off = int(msg.system_status) == MAV.MAV_STATE_POWEROFF  # the autopilot is shutting down
            st.armed = bool(msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
            st.mode = px4.mode_name(msg.custom_mode)
        elif kind == "SYSTEM_TIME":
            if msg.time_unix_usec > 0:
                st.utc_offset_us = float(msg.time_unix_usec) - 1000.0 * float(msg.time_boot_ms)
        elif kind == "ATTITUDE_QUATERNION":
            st.q_W_B = quat_flu_enu_to_frd_ned_one((msg.q1, msg.q2, msg.q3, msg.q4))  # the swap is an involution
            st.R_W_B = np.asarray(quat_to_rotmat(st.q_W_B))
            st.attitude_ok = True
        elif kind == "LOCAL_POSITION_NED":
            st.p_local_W = px4.ned_to_enu(np.array([msg.x, msg.y, msg.z]))
            st.v_W = px4.ned_to_enu(np.array([msg.vx, msg.vy, msg.vz]))
            st.time_boot_ms = int(msg.time_boot_ms)
            self._update_offset()
        elif kind == "GLOBAL_POSITION_INT":
            lat0, lon0, h0 = self.origin
            e, n_, u = pymap3d.geodetic2enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, lat0, lon0, h0)
            st.p_shared_global_W = np.array([e, n_, u], dtype=np.float64)
            st.global_time_boot_ms = int(msg.time_boot_ms)
            self._update_offset()
        elif kind == "GPS_RAW_INT":
            st.fix_type = int(msg.fix_type)
        elif kind == "DISTANCE_SENSOR":
            d = msg.current_distance * 0.01
            ok = msg.min_distance <= msg.current_distance <= msg.max_distance
            if msg.orientation == MAV.MAV_SENSOR_ROTATION_PITCH_270:
                st.range_down_m, st.range_down_ok = d, ok
            elif msg.orientation == MAV.MAV_SENSOR_ROTATION_PITCH_90:
                st.range_up_m, st.range_up_ok = d, ok
        elif kind == "EXTENDED_SYS_STATE":
            st.landed_state = int(msg.landed_state)
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)
        elif kind == "STATUSTEXT":
            self.statustext.append(str(msg.text))

    def _update_offset(self) -> None:
        """Accumulate GLOBAL - LOCAL when both are of the same sample, until the offset is fixed."""
        st = self.state
        if self.offset_W is not None or st.time_boot_ms < 0 or st.time_boot_ms != st.global_time_boot_ms:
            return
        d = st.p_shared_global_W - st.p_local_W
        if not np.all(np.isfinite(d)):
            return
        self._offset_sum += d
        self._offset_n += 1
        if self._offset_n >= OFFSET_SAMPLES:
            self.offset_W = self._offset_sum / self._offset_n

    @property
    def p_shared_W(self) -> np.ndarray:
        """The vehicle's body origin in the shared mission frame (NaN until the offset is known)."""
        if self.offset_W is None:
            return np.full(3, np.nan)
        return self.state.p_local_W + self.offset_W

    def to_local(self, p_shared_W: np.ndarray) -> np.ndarray:
        """A shared-frame point in the vehicle's local ENU frame."""
        if self.offset_W is None:
            raise AutopilotError("the local-to-shared offset is not known yet")
        return np.asarray(p_shared_W, dtype=np.float64) - self.offset_W

    def utc_us(self, time_boot_ms: int | None = None) -> int:
        """UTC (µs) of an autopilot time (default: the newest tick) from SYSTEM_TIME; -1 when unknown."""
        t = self.state.time_boot_ms if time_boot_ms is None else time_boot_ms
        if not math.isfinite(self.state.utc_offset_us) or t < 0:
            return -1
        return int(self.state.utc_offset_us + 1000.0 * t)

    def wait_heartbeat(self, timeout_s: float) -> bool:
        """Poll until the autopilot's HEARTBEAT arrives (sending our own so that a udpout peer learns us)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.heartbeat()
            self.poll()
            if math.isfinite(self.state.heartbeat_wall_s):
                return True
            time.sleep(0.02)
        return False

    def wait_utc(self, timeout_s: float) -> bool:
        """Poll until SYSTEM_TIME has given the autopilot's UTC (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.heartbeat()
            self.poll()
            if math.isfinite(self.state.utc_offset_us):
                return True
            time.sleep(0.01)
        return math.isfinite(self.state.utc_offset_us)

    # ------------------------------------------------------------------ commands

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Everything sent inside goes out as one datagram at the end (as PX4 and the SITL bridge pack a step's
        messages; a datagram per message costs a system call and a wake-up each)."""
        if self._batch is not None:  # nested: the outer batch sends
            yield
            return
        mav = self.conn.mav
        real = mav.file
        buffer = _Buffer()
        self._batch = buffer
        mav.file = buffer
        try:
            yield
        finally:
            mav.file = real
            self._batch = None
            if buffer.data:
                self.conn.write(b"".join(buffer.data))

    def heartbeat(self, min_interval_s: float = 1.0) -> None:
        """The companion's HEARTBEAT (an onboard controller), at most once per ``min_interval_s``."""
        now = time.monotonic()
        if now - self._last_heartbeat_sent < min_interval_s:
            return
        self._last_heartbeat_sent = now
        self.conn.mav.heartbeat_send(
            MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, MAV.MAV_STATE_ACTIVE
        )

    def command(self, command: int, *params: float) -> None:
        """COMMAND_LONG to the autopilot (up to 7 params; the ACK lands in :attr:`acks`)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.acks.pop(int(command), None)
        self.conn.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)

    def arm(self, arm: bool = True, force: bool = False) -> None:
        self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, 21196.0 if force else 0.0)

    def set_mode(self, name: str) -> None:
        main, sub = px4.main_sub(name)
        self.command(MAV.MAV_CMD_DO_SET_MODE, float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))

    def land(self) -> None:
        self.command(MAV.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)

    def gripper(self, grab: bool) -> None:
        """The deck latch on the carrier: grab = armed to close on a touchdown, release = open."""
        action = MAV.GRIPPER_ACTION_GRAB if grab else MAV.GRIPPER_ACTION_RELEASE
        self.command(MAV.MAV_CMD_DO_GRIPPER, 1.0, float(action))

    def velocity_setpoint(self, v_W: np.ndarray, time_boot_ms: int) -> None:
        """Offboard velocity setpoint (world ENU, m/s) in the local NED frame; yaw held."""
        self._setpoint(VELOCITY_ONLY, np.zeros(3), v_W, time_boot_ms)

    def position_setpoint(self, p_local_W: np.ndarray, v_ff_W: np.ndarray, time_boot_ms: int) -> None:
        """Offboard position setpoint with velocity feed-forward (the vehicle's local ENU frame)."""
        self._setpoint(POSITION_VELOCITY, p_local_W, v_ff_W, time_boot_ms)

    def _setpoint(self, type_mask: int, p_W: np.ndarray, v_W: np.ndarray, time_boot_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, stamped with the autopilot time it answers (accelerations, yaw unused)."""
        p, v = px4.enu_to_ned(p_W), px4.enu_to_ned(v_W)
        self.conn.mav.set_position_target_local_ned_send(
            max(0, int(time_boot_ms)),
            self.target_system,
            self.target_component,
            MAV.MAV_FRAME_LOCAL_NED,
            type_mask,
            *(float(x) for x in p),
            *(float(x) for x in v),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def named_int(self, name: str, value: int, time_boot_ms: int) -> None:
        """NAMED_VALUE_INT to the autopilot (it logs it; the SITL records ``SKD_PHASE`` as the phase)."""
        self.conn.mav.named_value_int_send(max(0, int(time_boot_ms)), name.encode()[:10], int(value))

    def fileno(self) -> int | None:
        """The connection's file descriptor, to wait on with ``select`` (None where pymavlink has none)."""
        port = getattr(self.conn, "port", None)
        if port is not None and hasattr(port, "fileno"):
            return int(port.fileno())
        fd = getattr(self.conn, "fd", None)
        return int(fd) if isinstance(fd, int) else None

    def close(self) -> None:
        with contextlib.suppress(OSError):  # closing a dead socket
            self.conn.close()


__all__ = [
    "OFFSET_SAMPLES",
    "Autopilot",
    "AutopilotError",
    "AutopilotState",
    "quat_ned_frd_to_R_enu_flu",
]
