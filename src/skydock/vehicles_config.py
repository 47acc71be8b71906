"""Config section ``vehicles``: the masses and the deck of the two vehicles, the one source of these values.

Every world reads them from here: the terminal surrogate (gust accelerations), the recovery
loop (the deck radius of the capture envelope) and the rigid-body world, whose detailed
vehicle sections ``rigid.carrier`` / ``rigid.child`` take ``mass_kg`` and the carrier's
``deck_diameter_m`` from this section (derived leaves, not config keys; see
:func:`skydock.config_base.derived`). Kept in its own module so that
:mod:`skydock.sim.rigid.config` can declare those derived leaves without importing the root
config.
"""

from __future__ import annotations

from dataclasses import dataclass

from skydock.config_base import SEC_HW, param

__all__ = ["VehiclesConfig"]


@dataclass(frozen=True)
class VehiclesConfig:
    """Mass and geometry of the carrier (mother) and the child."""

    carrier_mass_kg: float = param(
        14.0,
        unit="kg",
        lo=1.0,
        hi=100.0,
        paper=SEC_HW,
        doc="Carrier hexarotor take-off mass (also the rigid-body carrier's mass, rigid.carrier.mass_kg).",
    )
    child_mass_kg: float = param(
        1.9,
        unit="kg",
        lo=0.1,
        hi=20.0,
        paper=SEC_HW,
        doc="Child quadrotor take-off mass (also the rigid-body child's mass, rigid.child.mass_kg).",
    )
    deck_diameter_m: float = param(
        0.95,
        unit="m",
        lo=0.2,
        hi=5.0,
        paper=SEC_HW,
        doc="Recovery deck diameter (also the rigid-body carrier's deck, rigid.carrier.deck_diameter_m).",
    )
    child_diameter_m: float = param(0.75, unit="m", lo=0.1, hi=3.0, paper=SEC_HW, doc="Child overall diameter.")
