"""Config section ``deploy.sitl``: the PX4-like SITL bridge of the MuJoCo mission world."""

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
