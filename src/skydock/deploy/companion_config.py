"""Config section ``deploy.companion``: the onboard companion node."""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import param


@dataclass(frozen=True)
class CompanionConfig:
    """The companion's loop (``deploy.companion.*``)."""

    setpoint_rate_hz: float = param(
        20.0,
        unit="Hz",
        lo=2.0,
        hi=200.0,
        doc="Offboard setpoint rate (PX4 needs > 2 Hz; the paper's control step is 50 ms).",
    )
