"""Config of the MuJoCo recovery world around the vehicles: legs, contact, layout, capture."""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import SEC_GATE, SEC_SIM, param, validate_section


@dataclass(frozen=True)
class RigidWorldConfig:
    """The rigid-body terminal-recovery world (``rigid_world.*``)."""

    foot_radius_m: float = param(0.015, unit="m", lo=0.001, hi=0.2, doc="Landing-leg foot sphere radius.")
    foot_offset_m: float = param(
        0.17, unit="m", lo=0.02, hi=1.0, doc="Foot position (+-x, +-y) in the child frame: a 0.48 m square stance."
    )
    leg_length_m: float = param(
        0.14, unit="m", lo=0.01, hi=1.0, doc="Foot centre below the child's centre of mass (landing-gear height)."
    )
    carrier_gear_height_m: float = param(
        0.35,
        unit="m",
        lo=0.05,
        hi=2.0,
        doc="Carrier landing-gear feet below its centre of mass (mission world only: the stack rests on the ground).",
    )
    carrier_gear_offset_m: float = param(
        0.3, unit="m", lo=0.05, hi=2.0, doc="Carrier landing-gear feet at +-this (x, y) in its frame."
    )
    deck_plate_half_m: float = param(0.01, unit="m", lo=0.001, hi=0.1, doc="Half-thickness of the visible deck plate.")
    deck_collision_half_m: float = param(
        0.05,
        unit="m",
        lo=0.005,
        hi=0.5,
        doc="Half-thickness of the deck's collision cylinder (same top as the plate): thick, so a fast foot cannot tunnel.",
    )
    contact_timeconst_s: float = param(
        0.008,
        unit="s",
        lo=0.002,
        hi=0.2,
        doc="MuJoCo solref time constant of foot-deck contact: stiff (a seated child sinks ~10 um) and >= 2 physics steps.",
    )
    foot_friction: float = param(
        0.8, unit="1", lo=0.0, hi=5.0, doc="Sliding friction of foot on deck (rubber on composite)."
    )
    spacing_m: float = param(
        30.0, unit="m", lo=5.0, hi=1000.0, doc="Grid spacing between the environments of one model."
    )
    altitude_m: float = param(
        7.6, unit="m", lo=1.0, hi=500.0, paper="Experiment 1", doc="Carrier altitude above the ground."
    )
    use_blend: bool = param(
        True,
        unit="-",
        paper=SEC_GATE,
        doc="Lateral command 85 % policy / 15 % visual servo, as the paper's transfer model.",
    )
    gate_enabled: bool = param(True, unit="-", paper=SEC_GATE, doc="Supervise descent with the safety gate.")
    weld_on_capture: bool = param(
        True, unit="-", paper=SEC_SIM, doc="Switch the post-capture weld (holonomic constraint) on at capture."
    )
    visual_geoms: bool = param(
        False,
        unit="-",
        doc="Build the non-colliding visual geoms (hub, arms, rotor discs, legs, deck plate, marker): needed only "
        "for rendering; off they save ~40 % of mj_step with many pairs.",
    )
    shard_pairs: int = param(
        64,
        unit="pairs",
        lo=1,
        hi=100_000,
        doc="Pairs per MuJoCo model (shard): the world's pairs are split into consecutive shards of this size "
        "(the last may be smaller), each stepped on its own, in parallel threads. A choice (the paper is silent): "
        "64 gives 128 pairs two shards for two cores, and keeps a 50-mission batch in one model. The layout, and so "
        "every result, depends on this and the number of pairs, never on the thread count.",
    )
    threads: int = param(
        0,
        unit="threads",
        lo=0,
        hi=1024,
        doc="Worker threads stepping the shards (the fused kernel and mj_step release the GIL): 0 = os.cpu_count(), "
        "1 = serial; capped at the number of shards. Results are bit-identical for any value.",
    )
    integrator: str = param(
        "Euler",
        unit="-",
        choices=("Euler", "implicitfast", "implicit"),
        doc="MuJoCo integrator. The model has no joint damping, so semi-implicit Euler at 4 ms is stable; it is the "
        "scheme of the numpy reference integrator (matched to round-off) and ~35 % cheaper per mj_step than implicitfast.",
    )

    def __post_init__(self) -> None:
        validate_section(self, "rigid_world.")

    @property
    def seated_com_height_m(self) -> float:
        """Child centre of mass above the deck surface when the feet rest on it."""
        return self.leg_length_m + self.foot_radius_m
