"""Config section ``deploy.link``: the signed carrier-child link over MAVLink 2 (skydock's choices)."""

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
        doc="A received state older than this (its timestamp against the receiver's clock) is rejected as "
        "replayed or stale. skydock's choice: ten 20 Hz periods, above the paper's link latency.",
    )
    max_speed_m_s: float = param(
        15.0, unit="m/s", lo=0.1, hi=100.0, doc="A state whose speed exceeds this is rejected as implausible."
    )
    max_jump_m: float = param(
        1.0,
        unit="m",
        lo=0.01,
        hi=100.0,
        doc="A state further than this from the previous accepted one extrapolated to its time is rejected "
        "as implausible (a spoofed or corrupted position).",
    )
