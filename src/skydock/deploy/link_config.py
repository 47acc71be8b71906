"""Config section ``deploy.link``: the signed carrier-child link over MAVLink 2 (skydock's choices).

The paper shares the carrier's RTK state with the child over bidirectional telemetry and says
nothing of its security; every rule here is skydock's. The link itself is
:mod:`skydock.deploy.link`; what each rule rejects is in ``docs/deploy_link.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import param


@dataclass(frozen=True)
class LinkConfig:
    """Acceptance rules of the carrier-child link (``deploy.link.*``)."""

    max_age_s: float = param(
        0.5,
        unit="s",
        lo=0.01,
        hi=10.0,
        doc="A received state whose timestamp is older than this against the receiver's clock, or ahead of it by "
        "more, is rejected as stale (a delayed, held-back or clock-faulty state; replays are caught first by the "
        "MAVLink 2 signing timestamp). skydock's choice: ten 20 Hz periods, above the paper's ~0.1 s link latency.",
    )
    max_speed_m_s: float = param(
        15.0,
        unit="m/s",
        lo=0.1,
        hi=100.0,
        doc="A state whose speed exceeds this is rejected as implausible. skydock's choice: above either "
        "vehicle's top speed.",
    )
    max_jump_m: float = param(
        1.0,
        unit="m",
        lo=0.01,
        hi=100.0,
        doc="A state further than this (plus max_accel_m_s2 dt^2 / 2) from the previous accepted one extrapolated "
        "to its time is rejected as implausible (a spoofed or corrupted position). skydock's choice: well above RTK "
        "noise and one 20 Hz period of motion.",
    )
    confirm_states: int = param(
        3,
        unit="-",
        lo=2,
        hi=20,
        doc="Without an accepted state in the last max_age_s (start, outage, a backlog gone stale) this many states "
        "of one signing stream in a row, each within the jump rule of the one before, are needed before the link "
        "believes them. skydock's choice: two periods of delay at 20 Hz; a faulty sender's random jumps "
        "almost never line up three times.",
    )
    max_accel_m_s2: float = param(
        6.0,
        unit="m/s^2",
        lo=0.1,
        hi=100.0,
        doc="Acceleration bound that widens the jump allowance by a dt^2 / 2 for the time dt (at most max_age_s) "
        "between a state and its reference. skydock's choice: above a multirotor's sustained horizontal "
        "acceleration.",
    )
