"""One PX4-like vehicle of the SITL bridge: arming, modes, commands, offboard setpoints, land detector, failsafe.

:class:`SitlVehicle` is the flight-mode logic alone, in simulated time: commands and setpoints
go in (:meth:`~SitlVehicle.command`, :meth:`~SitlVehicle.setpoint`), the world's navigation
state after each control step goes in (:meth:`~SitlVehicle.update`), and a
:class:`Reference` for the next control step comes out (:meth:`~SitlVehicle.reference`);
the bridge (:mod:`skydock.deploy.sitl`) turns that into the world's references and does all
MAVLink encoding. What it reproduces of PX4 (v1.14-era Commander / Navigator behaviour, as
documented in ``docs/sitl.md``):

* modes LOITER (Hold; the boot mode), TAKEOFF, LAND, RTL and OFFBOARD; MANUAL, ALTCTL,
  POSCTL, STABILIZED and ACRO need manual control, which a SITL bridge has none of: rejected,
  as PX4 rejects them without RC; MISSION needs an uploaded mission: rejected;
* arming (``param2 = 21196`` skips the checks), the auto-disarm after landing
  (COM_DISARM_LAND) and before takeoff (COM_DISARM_PRFLT), disarming refused in the air;
* the land detector: on its support (the ground; for the child also the deck) and still for
  LNDMC_TRIG_TIME;
* OFFBOARD only while setpoints arrive (COM_OF_LOSS_T), falling back to Hold with a failsafe.

Frames: world ENU (z up) positions of the vehicle's body origin, m; the vehicle's local NED
frame has its origin at the body origin's start position (PX4's EKF origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.deploy import px4
from skydock.deploy.sitl_config import SitlConfig

MAV = px4.MAV

# PX4 main modes (px4_custom_mode.h) and the AUTO sub-modes
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED, MAIN_RATTITUDE = range(
    1, 9
)
MANUAL_MODES = ("MANUAL", "ALTCTL", "POSCTL", "STABILIZED", "ACRO", "RATTITUDE")
FLIGHT_MODES = ("LOITER", "TAKEOFF", "LAND", "RTL", "OFFBOARD")
BOOT_MODE = "LOITER"
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: skip the checks
GROUND_PRESS_SPEED_M_S = 0.3  # armed or disarmed on the support: commanded down at this speed (thrust winds down)
DISARMED_AIR_DESCENT_M_S = 3.0  # the carrier after a forced disarm in the air (its rotors cannot be cut)
TAKEOFF_ACCEPT_M = 0.3  # the takeoff ends (-> LOITER) within this height of its target
RTL_ACCEPT_M = 0.5  # the RTL leg ends (-> LAND) within this horizontal distance of home

ACCEPTED = MAV.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = MAV.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = MAV.MAV_RESULT_DENIED
UNSUPPORTED = MAV.MAV_RESULT_UNSUPPORTED
FAILED = MAV.MAV_RESULT_FAILED
RESULT_NAMES = {ACCEPTED: "ACCEPTED", TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED", DENIED: "DENIED",
                UNSUPPORTED: "UNSUPPORTED", FAILED: "FAILED"}  # fmt: skip

__all__ = [
    "BOOT_MODE",
    "CARRIER",
    "CHILD",
    "NavState",
    "Reference",
    "SitlVehicle",
    "VehicleSpec",
    "mode_from_set_mode",
]


@dataclass(frozen=True)
class VehicleSpec:
    """What differs between the two airframes on the MAVLink side."""

    instance: int
    name: str  # "carrier" / "child"
    mav_type: int  # HEARTBEAT type
    range_orientation: int  # DISTANCE_SENSOR orientation
    gripper: bool  # carries the deck latch (MAV_CMD_DO_GRIPPER)

    @property
    def sysid(self) -> int:
        return px4.sysid(self.instance)


CARRIER = VehicleSpec(px4.CARRIER_INSTANCE, "carrier", MAV.MAV_TYPE_HEXAROTOR, MAV.MAV_SENSOR_ROTATION_PITCH_90, True)
CHILD = VehicleSpec(px4.CHILD_INSTANCE, "child", MAV.MAV_TYPE_QUADROTOR, MAV.MAV_SENSOR_ROTATION_PITCH_270, False)


@dataclass
class NavState:
    """The world's state of one vehicle after a control step (world ENU, body origin)."""

    t_s: float  # simulated time since start
    p_W_m: np.ndarray  # (3,) estimated (RTK) position
    v_W_m_s: np.ndarray  # (3,) estimated velocity
    on_support: bool  # the land detector's condition: resting on the ground (child: or the deck), still


@dataclass
class Reference:
    """What the vehicle asks of its controllers for the next control step (world ENU, body origin).

    ``p_W_m``: position reference per axis, NaN where that axis is velocity-controlled;
    ``v_W_m_s``: velocity (feed-forward where the position is given); ``armed``: rotors
    commanded; ``on_support``: spooled down on the support.
    """

    armed: bool
    p_W_m: np.ndarray
    v_W_m_s: np.ndarray
    on_support: bool = False


@dataclass
class OffboardSetpoint:
    t_s: float  # simulated time of receipt
    time_boot_ms: int
    p_W_m: np.ndarray | None  # position in world ENU (from local NED), None: not given
    v_W_m_s: np.ndarray | None


def mode_from_set_mode(base_mode: float, main: float, sub: float) -> str | None:
    """PX4 mode name of MAV_CMD_DO_SET_MODE's params 1-3 (None: not a PX4 custom mode)."""
    if not (math.isfinite(base_mode) and int(base_mode) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
        return None
    if not (math.isfinite(main) and math.isfinite(sub)):
        return None
    m, s = round(main), round(sub)
    for name, (_b, mm, ss) in _PX4_MAP.items():
        if mm == m and (ss == s or (mm != MAIN_AUTO and s == 0)):
            return name
    return None


def _px4_map() -> dict[str, tuple[int, int, int]]:
    from pymavlink import mavutil

    return dict(mavutil.px4_map)


_PX4_MAP = _px4_map()


def _finite(x: float) -> bool:
    return bool(math.isfinite(x))


@dataclass
class SitlVehicle:
    """PX4-like flight-mode logic of one vehicle (see the module docstring).

    ``origin_W_m``: the local frame's origin (the body origin at start); ``vel_max_*``: the
    airframe's velocity limits (the child's P loop is clipped to them).
    """

    spec: VehicleSpec
    cfg: SitlConfig
    origin_W_m: np.ndarray
    dt_s: float
    vel_max_xy_m_s: float = 12.0
    vel_max_z_m_s: float = 3.0
    alt_offset_m: float = 0.0  # AMSL altitude of world z = 0 (MAV_CMD_NAV_TAKEOFF's param7 is AMSL)
    mode: str = BOOT_MODE
    armed: bool = False
    landed: bool = True
    failsafe: bool = False
    # event logs for sitl.json: (t, ...) tuples as dicts
    mode_history: list[dict[str, Any]] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)
    failsafes: list[dict[str, Any]] = field(default_factory=list)
    arming: list[dict[str, Any]] = field(default_factory=list)
    statustexts: list[tuple[int, str]] = field(default_factory=list)  # pending (severity, text) for the bridge

    def __post_init__(self) -> None:
        self.origin_W_m = np.asarray(self.origin_W_m, dtype=np.float64).copy()
        self.home_W_m = self.origin_W_m.copy()
        self.nav = NavState(0.0, self.origin_W_m.copy(), np.zeros(3), True)
        self.t_s = 0.0
        self.hold_W_m = self.origin_W_m.copy()
        self.ramp_z_m = float(self.origin_W_m[2])
        self.takeoff_z_m = float(self.origin_W_m[2])
        self.rtl_leg = False
        self.sp: OffboardSetpoint | None = None
        self.sp_times: list[float] = []  # receipt times of recent setpoints (simulated s)
        self.setpoints_received = 0
        self.setpoints_ignored = 0
        self.t_armed = math.nan
        self.taken_off = False  # since arming
        self.ever_flown = False
        self.land_cond_since = 0.0  # simulated time the land detector's condition has held since
        self.landed_since = 0.0
        self.control_reset = False  # the bridge resets the vehicle's controller integrators (PX4 does at takeoff)
        # the carrier's deck latch: closed on the child at start; release opens it, grab arms it to close on touchdown
        self.latch_release_pending = False
        self.latch_armed = False
        self.mode_history.append({"t_s": 0.0, "mode": self.mode, "reason": "boot"})

    # ------------------------------------------------------------------ helpers

    def local_ned(self, p_W_m: np.ndarray) -> np.ndarray:
        """Local NED position of a world ENU position (origin: the body origin at start)."""
        return np.asarray(px4.enu_to_ned(np.asarray(p_W_m) - self.origin_W_m))

    def world_from_ned(self, p_ned_m: np.ndarray) -> np.ndarray:
        return np.asarray(self.origin_W_m + px4.ned_to_enu(np.asarray(p_ned_m, dtype=np.float64)))

    @property
    def custom_mode(self) -> int:
        return px4.custom_mode(self.mode)

    @property
    def base_mode(self) -> int:
        return int(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0))

    @property
    def system_status(self) -> int:
        if self.failsafe:
            return int(MAV.MAV_STATE_CRITICAL)
        return int(MAV.MAV_STATE_ACTIVE if self.armed else MAV.MAV_STATE_STANDBY)

    @property
    def landed_state(self) -> int:
        if self.landed:
            return int(MAV.MAV_LANDED_STATE_ON_GROUND)
        if self.mode == "TAKEOFF":
            return int(MAV.MAV_LANDED_STATE_TAKEOFF)
        if self.mode == "LAND" or (self.mode == "RTL" and not self.rtl_leg):
            return int(MAV.MAV_LANDED_STATE_LANDING)
        return int(MAV.MAV_LANDED_STATE_IN_AIR)

    def offboard_signal(self, t_s: float | None = None) -> bool:
        """The offboard signal is present: ``offboard_min_setpoints`` setpoints within COM_OF_LOSS_T."""
        t = self.t_s if t_s is None else t_s
        recent = [s for s in self.sp_times if t - s <= self.cfg.offboard_loss_timeout_s + 1e-9]
        return len(recent) >= self.cfg.offboard_min_setpoints

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append((int(severity), text))

    def _set_mode(self, name: str, reason: str) -> None:
        """Enter mode ``name`` now, initialising its targets from the newest navigation state."""
        p = self.nav.p_W_m
        if name == "LOITER":
            self.hold_W_m = p.copy()
        elif name == "TAKEOFF":
            self.hold_W_m = p.copy()
            self.ramp_z_m = float(p[2])
        elif name == "LAND":
            self.hold_W_m = p.copy()
        elif name == "RTL":
            self.hold_W_m = p.copy()
            self.rtl_leg = True
        if name != self.mode:
            self.mode_history.append({"t_s": round(self.t_s, 6), "mode": name, "reason": reason})
        self.mode = name

    # ------------------------------------------------------------------ commands

    def command(self, command: int, params: tuple[float, ...], t_s: float) -> int:
        """Handle one COMMAND_LONG / COMMAND_INT (``params``: its seven parameters); returns the MAV_RESULT.

        MAV_CMD_SET_MESSAGE_INTERVAL and MAV_CMD_REQUEST_MESSAGE are the bridge's (streams); any
        other command this vehicle does not know is UNSUPPORTED.
        """
        self.t_s = max(self.t_s, t_s)
        p = tuple(float(x) for x in params) + (math.nan,) * (7 - len(params))
        handler = {
            MAV.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            MAV.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            MAV.MAV_CMD_NAV_LAND: self._cmd_land,
            MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            MAV.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            MAV.MAV_CMD_DO_GRIPPER: self._cmd_gripper,
        }.get(int(command))
        result = UNSUPPORTED if handler is None else handler(p)
        self.commands.append(
            {
                "t_s": round(t_s, 6),
                "command": _command_name(int(command)),
                "params": [None if not math.isfinite(x) else x for x in p],
                "result": RESULT_NAMES.get(result, str(result)),
            }
        )
        return result

    def _cmd_arm(self, p: tuple[float, ...]) -> int:
        if not _finite(p[0]) or round(p[0]) not in (0, 1) or abs(p[0] - round(p[0])) > 1e-3:
            self._text(MAV.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
            return DENIED
        forced = _finite(p[1]) and round(p[1]) == FORCE_MAGIC
        if round(p[0]) == 1:
            return self.arm(forced, "command")
        return self.disarm(forced, "command")

    def arm(self, forced: bool, reason: str) -> int:
        if self.armed:
            return ACCEPTED
        if not forced:
            why = ""
            if self.mode == "OFFBOARD" and not self.offboard_signal():
                why = "offboard signal lost"
            elif self.mode in ("LAND", "RTL"):
                why = f"not in a mode that can arm ({self.mode})"
            elif not self.landed:
                why = "vehicle not landed"
            if why:
                self._text(MAV.MAV_SEVERITY_CRITICAL, f"Arming denied: {why}")
                return TEMPORARILY_REJECTED
        self.armed = True
        self.t_armed = self.t_s
        self.taken_off = not self.landed
        self.home_W_m = self.nav.p_W_m.copy()
        self.control_reset = True
        self.arming.append({"t_s": round(self.t_s, 6), "armed": True, "reason": reason, "forced": bool(forced)})
        self._text(MAV.MAV_SEVERITY_INFO, "Armed by external command" if reason == "command" else f"Armed: {reason}")
        if self.mode == "TAKEOFF":
            self.ramp_z_m = float(self.nav.p_W_m[2])
        return ACCEPTED

    def disarm(self, forced: bool, reason: str) -> int:
        if not self.armed:
            return ACCEPTED
        if not forced and not self.landed:
            self._text(MAV.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self.armed = False
        self.arming.append({"t_s": round(self.t_s, 6), "armed": False, "reason": reason, "forced": bool(forced)})
        self._text(
            MAV.MAV_SEVERITY_INFO, "Disarmed by external command" if reason == "command" else f"Disarmed: {reason}"
        )
        return ACCEPTED

    def _cmd_takeoff(self, p: tuple[float, ...]) -> int:
        home_z = float(self.home_W_m[2] if self.armed else self.nav.p_W_m[2])
        target = home_z + self.cfg.takeoff_altitude_m if not _finite(p[6]) else p[6] - self.alt_offset_m
        self.failsafe = False
        self._set_mode("TAKEOFF", "MAV_CMD_NAV_TAKEOFF")
        self.takeoff_z_m = float(max(target, self.nav.p_W_m[2]))
        return ACCEPTED

    def _cmd_land(self, p: tuple[float, ...]) -> int:
        self.failsafe = False
        self._set_mode("LAND", "MAV_CMD_NAV_LAND")
        return ACCEPTED

    def _cmd_rtl(self, p: tuple[float, ...]) -> int:
        self.failsafe = False
        self._set_mode("RTL", "MAV_CMD_NAV_RETURN_TO_LAUNCH")
        return ACCEPTED

    def _cmd_set_mode(self, p: tuple[float, ...]) -> int:
        name = mode_from_set_mode(p[0], p[1], p[2])
        if name is None:
            return DENIED
        return self.request_mode(name, "MAV_CMD_DO_SET_MODE")

    def request_mode(self, name: str, reason: str) -> int:
        """A mode change asked for by the companion (MAV_CMD_DO_SET_MODE): PX4's rules, see the module docstring."""
        if name in MANUAL_MODES:
            self._text(MAV.MAV_SEVERITY_CRITICAL, f"Switching to {name} is currently not possible: no manual control")
            return TEMPORARILY_REJECTED
        if name not in FLIGHT_MODES:
            self._text(MAV.MAV_SEVERITY_CRITICAL, f"Switching to {name} is currently not possible")
            return TEMPORARILY_REJECTED
        if name == "OFFBOARD" and not self.offboard_signal():
            self._text(MAV.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not possible: no offboard signal")
            return DENIED
        if name == "TAKEOFF":
            self._cmd_takeoff((math.nan,) * 7)
            return ACCEPTED
        self.failsafe = False
        if name != self.mode:
            self._set_mode(name, reason)
        return ACCEPTED

    def _cmd_gripper(self, p: tuple[float, ...]) -> int:
        if not self.spec.gripper:
            return UNSUPPORTED
        action = round(p[1]) if _finite(p[1]) else -1
        if action == MAV.GRIPPER_ACTION_RELEASE:
            self.latch_release_pending = True
            self.latch_armed = False
            return ACCEPTED
        if action == MAV.GRIPPER_ACTION_GRAB:
            self.latch_armed = True
            return ACCEPTED
        return DENIED

    # ------------------------------------------------------------------ offboard setpoints

    def setpoint(self, frame: int, type_mask: int, p_ned: tuple[float, float, float],
                 v_ned: tuple[float, float, float], time_boot_ms: int, t_s: float) -> bool:  # fmt: skip
        """A SET_POSITION_TARGET_LOCAL_NED addressed to this vehicle; returns whether it was used.

        Honoured: MAV_FRAME_LOCAL_NED with position (+ optional velocity feed-forward) or velocity
        alone (type_mask bits 0-2 / 3-5 all set = ignored); acceleration, force, yaw and yaw rate
        are ignored (the vehicles fly at a fixed heading). Anything else is not a setpoint.
        """
        use_p = not (type_mask & 0b111)
        use_v = not (type_mask & 0b111000)
        pn, pe, pd = (float(x) for x in p_ned)
        vn, ve, vd = (float(x) for x in v_ned)
        ok = frame == MAV.MAV_FRAME_LOCAL_NED and (use_p or use_v)
        ok = ok and (not use_p or all(map(math.isfinite, (pn, pe, pd))))
        ok = ok and (not use_v or all(map(math.isfinite, (vn, ve, vd))))
        if not ok:
            self.setpoints_ignored += 1
            return False
        self.sp = OffboardSetpoint(  # NED -> ENU: (east, north, up) = (y, x, -z), as px4.ned_to_enu
            t_s=t_s,
            time_boot_ms=int(time_boot_ms),
            p_W_m=self.origin_W_m + np.array([pe, pn, -pd]) if use_p else None,
            v_W_m_s=np.array([ve, vn, -vd]) if use_v else None,
        )
        self.sp_times.append(t_s)
        horizon = t_s - self.cfg.offboard_loss_timeout_s - 1e-9
        if len(self.sp_times) > 4 * self.cfg.offboard_min_setpoints + 64:
            self.sp_times = [s for s in self.sp_times if s >= horizon]
        self.setpoints_received += 1
        return True

    # ------------------------------------------------------------------ control step

    def reference(self) -> Reference:
        """The references for the next control step (advances the takeoff / land / RTL ramps by one step)."""
        dt, c = self.dt_s, self.cfg
        nan3 = np.full(3, np.nan)
        down = np.array([0.0, 0.0, -GROUND_PRESS_SPEED_M_S])
        if not self.armed:
            if self.landed or self.spec.name == "child":
                return Reference(False, nan3, down, on_support=True)
            return Reference(False, nan3, np.array([0.0, 0.0, -DISARMED_AIR_DESCENT_M_S]))
        if self.mode == "OFFBOARD" and self.sp is not None:
            sp = self.sp
            if sp.p_W_m is not None:
                v = sp.v_W_m_s if sp.v_W_m_s is not None else np.zeros(3)
                return Reference(True, sp.p_W_m.copy(), v.copy())
            assert sp.v_W_m_s is not None
            if self.landed and sp.v_W_m_s[2] <= 0.0:
                return Reference(True, nan3, down, on_support=True)
            return Reference(True, nan3, sp.v_W_m_s.copy())
        if self.mode == "TAKEOFF":
            if self.ramp_z_m < self.takeoff_z_m:
                self.ramp_z_m = min(self.ramp_z_m + c.takeoff_speed_m_s * dt, self.takeoff_z_m)
                vz = c.takeoff_speed_m_s
            else:
                vz = 0.0
            p = np.array([self.hold_W_m[0], self.hold_W_m[1], self.ramp_z_m])
            return Reference(True, p, np.array([0.0, 0.0, vz]))
        if self.mode == "LAND" or (self.mode == "RTL" and not self.rtl_leg):
            if self.landed:
                return Reference(True, nan3, down, on_support=True)
            p = np.array([self.hold_W_m[0], self.hold_W_m[1], np.nan])
            return Reference(True, p, np.array([0.0, 0.0, -c.land_speed_m_s]))
        if self.mode == "RTL":
            d = self.home_W_m[:2] - self.hold_W_m[:2]
            dist = float(np.hypot(d[0], d[1]))
            step = min(c.cruise_speed_m_s * dt, dist)
            u = d / dist if dist > 1e-9 else np.zeros(2)
            self.hold_W_m[:2] += u * step
            v = np.array([u[0] * step / dt, u[1] * step / dt, 0.0])
            return Reference(True, self.hold_W_m.copy(), v)
        # LOITER (and OFFBOARD before its first setpoint): hold the entry position; on the support, stay there
        if self.landed:
            return Reference(True, nan3, down, on_support=True)
        return Reference(True, self.hold_W_m.copy(), np.zeros(3))

    def velocity_command(self, ref: Reference) -> np.ndarray:
        """The velocity reference (3,) of a vehicle flown by velocity (the child): PX4's P position loop
        (MPC_XY_P, MPC_Z_P) on the estimated position where ``ref`` gives one, plus the feed-forward,
        limited to the cruise speed horizontally (position hold) and the airframe's limits."""
        c = self.cfg
        v = np.array(ref.v_W_m_s, dtype=np.float64)
        p = ref.p_W_m
        e = np.where(np.isfinite(p), p - self.nav.p_W_m, 0.0)
        corr = np.array([c.pos_p_xy * e[0], c.pos_p_xy * e[1], c.pos_p_z * e[2]])
        h = float(np.hypot(corr[0], corr[1]))
        if h > c.cruise_speed_m_s:
            corr[:2] *= c.cruise_speed_m_s / h
        v += corr
        h = float(np.hypot(v[0], v[1]))
        if h > self.vel_max_xy_m_s:
            v[:2] *= self.vel_max_xy_m_s / h
        v[2] = float(np.clip(v[2], -self.vel_max_z_m_s, self.vel_max_z_m_s))
        return v

    def update(self, nav: NavState) -> None:
        """After a control step: the land detector, auto-disarm, mode completions and the offboard failsafe."""
        c = self.cfg
        self.nav = nav
        t = self.t_s = nav.t_s
        # land detector: landed once its condition held LNDMC_TRIG_TIME; in the air as soon as it fails
        if not nav.on_support:
            self.land_cond_since = math.nan
            if self.landed:
                self.landed = False
                if self.armed:
                    self.taken_off = True
                    self.ever_flown = True
        else:
            if not math.isfinite(self.land_cond_since):
                self.land_cond_since = t
            if not self.landed and t - self.land_cond_since >= c.land_detect_s - 1e-9:
                self.landed = True
                self.landed_since = t
        if self.armed and self.landed:
            if self.taken_off:
                if c.disarm_land_s > 0.0 and t - self.landed_since >= c.disarm_land_s - 1e-9:
                    self.disarm(True, "auto-disarm after landing (COM_DISARM_LAND)")
            elif c.disarm_preflight_s > 0.0 and t - max(self.t_armed, self.landed_since) >= c.disarm_preflight_s - 1e-9:
                self.disarm(True, "auto-disarm: no takeoff (COM_DISARM_PRFLT)")
        reached = self.ramp_z_m >= self.takeoff_z_m and abs(nav.p_W_m[2] - self.takeoff_z_m) < TAKEOFF_ACCEPT_M
        if self.mode == "TAKEOFF" and self.armed and not self.landed and reached:
            xy = self.hold_W_m[:2].copy()
            self._set_mode("LOITER", "takeoff complete")
            self.hold_W_m = np.array([xy[0], xy[1], self.takeoff_z_m])
        if self.mode == "RTL" and self.rtl_leg:
            d = self.home_W_m[:2] - nav.p_W_m[:2]
            if float(np.hypot(d[0], d[1])) < RTL_ACCEPT_M and np.allclose(self.hold_W_m[:2], self.home_W_m[:2]):
                self.rtl_leg = False
                self.hold_W_m = nav.p_W_m.copy()
                self.hold_W_m[:2] = self.home_W_m[:2]
        if self.mode == "OFFBOARD" and not self.offboard_signal(t):
            self.failsafe = True
            self._set_mode("LOITER", "failsafe: offboard signal lost (COM_OF_LOSS_T)")
            age = t - self.sp_times[-1] if self.sp_times else math.inf
            self.failsafes.append(
                {"t_s": round(t, 6), "failsafe": "offboard_loss", "action": "LOITER",
                 "setpoint_age_s": None if not math.isfinite(age) else round(age, 6)}
            )  # fmt: skip
            self._text(MAV.MAV_SEVERITY_CRITICAL, "Failsafe activated: offboard signal lost, holding position")


def _command_name(cmd: int) -> str:
    entry = MAV.enums["MAV_CMD"].get(cmd)
    return entry.name if entry is not None else str(cmd)
