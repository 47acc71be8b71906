"""Building blocks of the config tree: parameters with unit, range and paper source.

Kept apart from :mod:`skydock.config` so that sub-packages (for example
:mod:`skydock.fieldlog`) can declare their own config sections without an import cycle.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any, TypeVar

T = TypeVar("T")

# Paper section names, used in the parameter reference.
SEC_HW = "Mother-child hardware"
SEC_SIM = "Simulation environment and sensor models"
SEC_OBS = "Observation and action"
SEC_PPO = "PPO training and randomized terminal environment"
SEC_GATE = "Safety gate control"
SEC_MISSION = "Autonomous mission and docking verification"
SEC_FAIL = "Failure case analysis"
SEC_OUTDOOR = "Outdoor Protocol"
CHOICE = "(choice)"


def param(
    default: Any,
    *,
    unit: str,
    doc: str,
    lo: float | None = None,
    hi: float | None = None,
    paper: str = CHOICE,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a config parameter with its unit, allowed closed range and paper source."""
    meta = {"unit": unit, "doc": doc, "lo": lo, "hi": hi, "paper": paper, "choices": choices}
    return field(default=default, metadata=meta)


def section(cls: type[T]) -> Any:
    """Declare a nested config section (a frozen dataclass with its own defaults)."""
    return field(default_factory=cls)
