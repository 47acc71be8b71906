"""Building blocks of the config tree: parameters with unit, range and paper source.

Kept apart from :mod:`skydock.config` so that sub-packages (for example
:mod:`skydock.fieldlog`) can declare their own config sections without an import cycle.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterator, Mapping
from dataclasses import field
from typing import Any, TypeVar

from skydock.errors import ConfigError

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


# Metadata key of a derived leaf: the dotted config key it is copied from.
DERIVED_FROM = "derived_from"


def derived(source_cls: type, name: str, key: str, *, doc: str) -> Any:
    """Declare a leaf that is *not* a config key but a copy of the parameter ``key``.

    ``key`` is the dotted key of field ``name`` of ``source_cls``; the default, unit, range and
    paper section are that field's (one source). The root config copies the value in; loading a
    TOML file or an override that sets the derived leaf is an error naming ``key``. Use it where
    a section needs a value that another section owns (``rigid.carrier.mass_kg`` is
    ``vehicles.carrier_mass_kg``).
    """
    src = {f.name: f for f in dataclasses.fields(source_cls)}[name]
    meta = dict(src.metadata)
    meta.update(doc=doc, **{DERIVED_FROM: key})
    return field(default=src.default, metadata=meta)


def derived_from(f: dataclasses.Field[Any]) -> str | None:
    """The source key of a derived leaf (:func:`derived`), else None."""
    v = f.metadata.get(DERIVED_FROM)
    return None if v is None else str(v)


def section(cls: type[T]) -> Any:
    """Declare a nested config section (a frozen dataclass with its own defaults)."""
    return field(default_factory=cls)


_HINTS: dict[type, dict[str, Any]] = {}


def _type_hints(cls: type) -> dict[str, Any]:
    """The resolved annotations of a config class (cached: resolving them dominates validation time)."""
    hints = _HINTS.get(cls)
    if hints is None:
        hints = _HINTS[cls] = typing.get_type_hints(cls)
    return hints


def iter_params(obj: Any, prefix: str = "") -> Iterator[tuple[str, dataclasses.Field[Any], Any]]:
    """Yield ``(dotted_key, field, value)`` for every leaf parameter of a config tree."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            yield from iter_params(value, key + ".")
        else:
            yield key, f, value


def get_value(cfg: Any, key: str) -> Any:
    """Value at a dotted key."""
    obj = cfg
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return "any"
    return f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"


def check_leaf(key: str, value: Any, expected: Any, meta: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` naming ``key``, ``value`` and the allowed range if the value is bad."""
    unit = meta.get("unit", "")
    where = f"{key} = {value!r}"
    if expected is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false")
        return
    if expected is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string ({_range_text(meta)})")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(f"{where} is not allowed; allowed: {_range_text(meta)}")
        return
    if expected is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer in {_range_text(meta)} {unit}".rstrip())
    elif expected is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number in {_range_text(meta)} {unit}".rstrip())
        if not math.isfinite(float(value)):
            raise ConfigError(f"{where} must be finite; allowed range {_range_text(meta)} {unit}".rstrip())
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"{where} is out of range; allowed range {_range_text(meta)} {unit}".rstrip())


def validate_section(obj: Any, prefix: str = "") -> None:
    """Check the type and range of every leaf of a config (sub)tree; keys are named ``prefix + path``."""
    hints_cache: dict[type, dict[str, Any]] = {}
    for key, f, value in iter_params(obj):
        owner = get_value(obj, key.rsplit(".", 1)[0]) if "." in key else obj
        hints = hints_cache.setdefault(type(owner), _type_hints(type(owner)))
        check_leaf(prefix + key, value, hints[f.name], f.metadata)
