"""Config section ``deploy.companion``: the onboard companion node (skydock's choices; the paper is silent).

The node steps once per autopilot control tick (a LOCAL_POSITION_NED sample at least half a control
period, ``timing.control_dt_s``, after the previous one), so its setpoint rate is the control rate.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import param


@dataclass(frozen=True)
class CompanionConfig:
    """The companion's loop (``deploy.companion.*``)."""

    autopilot_timeout_s: float = param(
        3.0,
        unit="s",
        lo=0.5,
        hi=60.0,
        doc="With no message from the autopilot for this long the node stops (exit code 3): PX4's own "
        "offboard-loss failsafe (COM_OF_LOSS_T) then holds the vehicle.",
    )
    request_retry_s: float = param(
        0.5,
        unit="s",
        lo=0.05,
        hi=10.0,
        doc="An arm / mode / disarm request not yet reflected in the autopilot's HEARTBEAT is sent again "
        "after this long.",
    )
    offboard_min_setpoints: int = param(
        10,
        unit="-",
        lo=1,
        hi=1000,
        doc="Setpoints streamed before the switch to offboard is asked for (PX4 refuses offboard without a "
        "setpoint stream; 10 is half a second at 20 Hz).",
    )
