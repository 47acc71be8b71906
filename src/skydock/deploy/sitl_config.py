"""Config section ``deploy.sitl``: the PX4-like SITL bridge of the MuJoCo mission world.

Each parameter names the PX4 parameter it stands for (``COM_OF_LOSS_T``, ``MPC_TKO_SPEED``, ...)
with PX4's default where skydock keeps it; the bridge's own choices (lockstep timeout, real-time
factor, radio model) say so.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import param


@dataclass(frozen=True)
class SitlConfig:
    """PX4 behaviour the bridge reproduces (``deploy.sitl.*``)."""

    offboard_loss_timeout_s: float = param(
        1.0,
        unit="s",
        lo=0.05,
        hi=60.0,
        doc="PX4 COM_OF_LOSS_T: with no offboard setpoint for this long the vehicle leaves offboard for its "
        "failsafe (hold).",
    )
    offboard_min_setpoints: int = param(
        1,
        unit="setpoints",
        lo=1,
        hi=100,
        doc="Switching to (or arming in) OFFBOARD is denied unless this many SET_POSITION_TARGET_LOCAL_NED "
        "setpoints arrived within the last COM_OF_LOSS_T. 1 is PX4's own check (the offboard signal is "
        "present when its newest setpoint is younger than COM_OF_LOSS_T); skydock's choice to keep it.",
    )
    takeoff_altitude_m: float = param(
        2.5,
        unit="m",
        lo=0.5,
        hi=100.0,
        doc="PX4 MIS_TAKEOFF_ALT (PX4's default): MAV_CMD_NAV_TAKEOFF with param7 NaN climbs to this height "
        "above home (the body origin's height at arming).",
    )
    takeoff_speed_m_s: float = param(
        1.5, unit="m/s", lo=0.1, hi=10.0, doc="PX4 MPC_TKO_SPEED (PX4's default): climb rate of a takeoff."
    )
    land_speed_m_s: float = param(
        0.7,
        unit="m/s",
        lo=0.1,
        hi=5.0,
        doc="PX4 MPC_LAND_SPEED (PX4's default): descent rate of LAND, flown all the way down (skydock does "
        "not model PX4's faster descent above MPC_LAND_ALT1).",
    )
    land_detect_s: float = param(
        1.0,
        unit="s",
        lo=0.05,
        hi=10.0,
        doc="PX4 LNDMC_TRIG_TIME: the land detector's conditions (on a support, still) must hold this long "
        "before the vehicle reports landed.",
    )
    disarm_land_s: float = param(
        2.0,
        unit="s",
        lo=0.0,
        hi=60.0,
        doc="PX4 COM_DISARM_LAND (PX4's default): auto-disarm this long after landing (any mode, once the "
        "vehicle has taken off since arming); 0 disables it.",
    )
    disarm_preflight_s: float = param(
        10.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="PX4 COM_DISARM_PRFLT (PX4's default): auto-disarm a vehicle armed on its support that does not take "
        "off within this time; 0 disables it.",
    )
    pos_p_xy: float = param(
        0.95, unit="1/s", lo=0.0, hi=10.0, doc="PX4 MPC_XY_P (PX4's default): horizontal position gain of the hold."
    )
    pos_p_z: float = param(
        1.0, unit="1/s", lo=0.0, hi=10.0, doc="PX4 MPC_Z_P (PX4's default): vertical position gain of the hold."
    )
    cruise_speed_m_s: float = param(
        5.0,
        unit="m/s",
        lo=0.1,
        hi=20.0,
        doc="PX4 MPC_XY_CRUISE (PX4's default): horizontal speed limit of the hold and of the RTL leg home.",
    )
    lockstep_timeout_s: float = param(
        0.5,
        unit="s",
        lo=0.001,
        hi=60.0,
        doc="Lockstep (skydock's choice): wall time the bridge waits for every companion's setpoint answering a "
        "step before it steps anyway, so a killed companion cannot freeze the world.",
    )
    companion_timeout_s: float = param(
        5.0,
        unit="s",
        lo=0.1,
        hi=600.0,
        doc="Lockstep (skydock's choice): a vehicle's companion counts as present (its answers awaited) from its "
        "first HEARTBEAT until nothing has arrived from it for this long (wall time); with no companion present "
        "the real-time clock paces the steps again.",
    )
    realtime_factor: float = param(
        1.0,
        unit="1",
        lo=0.05,
        hi=100.0,
        doc="Without lockstep (skydock's choice): simulated seconds per wall second of the pacing clock "
        "(1 = real time, as PX4 SITL runs).",
    )
    camera_rate_hz: float = param(
        20.0,
        unit="Hz",
        lo=0.1,
        hi=1000.0,
        doc="Child camera stream (--camera-port): frame rate, as a whole number of control steps per frame (at most "
        "one frame per step; skydock's choice: every 20 Hz step, within the paper's OpenMV camera's 'up to 30 "
        "fps'). A frame is rendered only while a client is connected to the stream.",
    )
    radio_loss_prob: float = param(
        0.05,
        unit="1",
        lo=0.0,
        hi=0.95,
        doc="Carrier-child radio relay (--radio-port): independent packet-loss probability (skydock's choice: "
        "the mission link model's mission.link.loss_prob).",
    )
    radio_latency_s: float = param(
        0.1,
        unit="s",
        lo=0.0,
        hi=2.0,
        doc="Carrier-child radio relay: one-way latency (skydock's choice: the mission link model's "
        "mission.link.latency_s).",
    )
    radio_outages: str = param(
        "",
        unit="s",
        doc="Carrier-child radio relay: scripted outages as 'start:duration' pairs in simulated seconds, comma "
        "separated (e.g. '60:5,90:2'); empty: none (skydock's choice).",
    )
