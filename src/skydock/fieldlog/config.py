"""``FieldLogConfig``: every threshold of the flight-log analysis, with unit and allowed range.

The paper ("Outdoor Protocol") fixes the method -- GNSS-UTC synchronisation, a WGS-84
local tangent NED frame, per-vehicle ground-referenced AGL -- but gives no thresholds;
every number here is an engineering choice (``paper="(choice)"``) explained in its ``doc``
and in ``docs/fieldlog.md``. The section validates itself on construction (type, range,
choices, min <= max pairs), so it is checked both standalone and inside the root config.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from dataclasses import dataclass
from typing import Any

from skydock.config_base import SEC_OUTDOOR, check_leaf, param, section
from skydock.errors import ConfigError

SIGNALS = ("gps", "utc", "thrust", "magnetometer", "local_position", "attitude", "distance_sensor")
THRUST_SOURCES = ("auto", "vehicle_thrust_setpoint", "actuator_motors", "actuator_controls_0", "actuator_outputs")


class _Validated:
    """Mixin: a section validates its leaves when constructed (``_KEY`` is its dotted key)."""

    _KEY: typing.ClassVar[str] = "fieldlog"

    def __post_init__(self) -> None:
        validate_section(self, self._KEY)


@dataclass(frozen=True)
class GnssConfig(_Validated):
    """GNSS row acceptance, the UTC clock fit and the common time grid."""

    _KEY: typing.ClassVar[str] = "fieldlog.gnss"

    min_fix_type: int = param(
        3,
        unit="-",
        lo=0,
        hi=8,
        doc="Smallest PX4 fix_type accepted for position and UTC (3 = 3D fix; 5 = RTK float, 6 = RTK fixed). "
        "3 keeps logs without RTK usable; set 6 to use RTK-fixed rows only.",
    )
    max_eph_m: float = param(
        20.0,
        unit="m",
        lo=0.0,
        hi=10000.0,
        doc="Rows whose reported horizontal accuracy eph exceeds this are ignored (cold-start rows report tens of metres).",
    )
    utc_min_valid_s: float = param(
        1.0e9,
        unit="s since 1970",
        lo=0.0,
        hi=4.0e9,
        doc="time_utc_usec below this (2001-09-09) is treated as 'no UTC' (receivers report 0 before time is known).",
    )
    utc_outlier_s: float = param(
        0.5,
        unit="s",
        lo=1e-4,
        hi=3600.0,
        doc="Rows whose UTC-minus-boot-time offset deviates from the robust fit by more than this are ignored "
        "(a wrong week or a leap-second glitch); autopilot clock drift is only tens of ppm.",
    )
    fit_clock_drift: bool = param(
        True,
        unit="-",
        doc="Fit a linear drift of the autopilot clock against GNSS UTC (not just an offset); "
        "over 20 min a 30 ppm drift is 36 ms.",
    )
    min_overlap_s: float = param(
        1.0,
        unit="s",
        lo=0.0,
        hi=86400.0,
        doc="Two logs whose UTC spans overlap by less than this do not belong to the same trial.",
    )
    sync_rate_hz: float = param(
        10.0,
        unit="Hz",
        lo=0.1,
        hi=200.0,
        doc="Rate of the common UTC grid on which the two vehicles' positions are compared (GNSS runs at 5-10 Hz).",
    )
    max_gap_s: float = param(
        1.0,
        unit="s",
        lo=0.01,
        hi=600.0,
        doc="No interpolation across gaps longer than this in a vehicle's samples (the grid point is marked missing).",
    )
    ned_reference: str = param(
        "carrier_takeoff",
        unit="-",
        choices=("carrier_takeoff", "carrier_first_fix"),
        doc="WGS-84 origin of the local tangent NED frame: the carrier's median fix before take-off, or its first fix.",
    )


@dataclass(frozen=True)
class HeightConfig(_Validated):
    """Per-vehicle ground-referenced height above ground (AGL)."""

    _KEY: typing.ClassVar[str] = "fieldlog.height"

    source: str = param(
        "local_z",
        unit="-",
        choices=("local_z", "gnss"),
        doc="Height signal: the estimator's local z (smooth; fuses baro/GNSS) or GNSS altitude. Either is "
        "referenced to the vehicle's own take-off level; local z of different vehicles is never subtracted.",
    )
    ground_window_s: float = param(
        3.0,
        unit="s",
        lo=0.1,
        hi=3600.0,
        doc="Initial ground level: median height over this first part of the log (refined once take-off is known).",
    )
    takeoff_agl_m: float = param(
        0.5,
        unit="m",
        lo=0.01,
        hi=50.0,
        doc="Take-off is the first time the height exceeds the ground level by this much (landing: the last time).",
    )
    ground_margin_s: float = param(
        1.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="The refined ground level is the median height up to this long before take-off.",
    )
    child_deck_height_m: float = param(
        0.0,
        unit="m",
        lo=0.0,
        hi=10.0,
        doc="Height of the child's reference above ground while it sits on the deck of the grounded carrier; "
        "added to the child's AGL. 0 reports height above its own take-off level, as the paper does.",
    )


@dataclass(frozen=True)
class ThrustConfig(_Validated):
    """Normalised collective thrust and the mass-proportional thrust signal."""

    _KEY: typing.ClassVar[str] = "fieldlog.thrust"

    source: str = param(
        "auto",
        unit="-",
        choices=THRUST_SOURCES,
        doc="Thrust topic; auto takes the first present of vehicle_thrust_setpoint, actuator_motors, "
        "actuator_controls_0 (PX4 <= 1.13, control[3]) and actuator_outputs (PWM).",
    )
    pwm_min_us: float = param(
        1000.0, unit="us", lo=0.0, hi=3000.0, doc="PWM mapped to thrust 0 (actuator_outputs only)."
    )
    pwm_max_us: float = param(
        2000.0, unit="us", lo=0.0, hi=3000.0, doc="PWM mapped to thrust 1 (actuator_outputs only)."
    )
    motor_count: int = param(
        0,
        unit="-",
        lo=0,
        hi=16,
        doc="Number of leading actuator channels that are motors (0 = every channel that carries a value).",
    )
    compensate_vertical_accel: bool = param(
        True,
        unit="-",
        doc="Divide thrust by (1 - a_D/g), a_D the NED vertical acceleration, so that climbs and "
        "descents do not look like mass changes.",
    )
    compensate_tilt: bool = param(
        True, unit="-", doc="Multiply thrust by cos(tilt): only the vertical component carries the weight."
    )


@dataclass(frozen=True)
class EventsConfig(_Validated):
    """Release and docking from the carrier's thrust step, corroborated by the child."""

    _KEY: typing.ClassVar[str] = "fieldlog.events"

    detector_rate_hz: float = param(
        20.0, unit="Hz", lo=1.0, hi=500.0, doc="Rate of the uniform grid (bin means) on which steps are sought."
    )
    smoothing_s: float = param(
        1.0, unit="s", lo=0.0, hi=60.0, doc="Rolling-median length applied to the mass-proportional thrust."
    )
    step_window_s: float = param(
        4.0,
        unit="s",
        lo=0.2,
        hi=300.0,
        doc="Length of the before/after windows whose medians form the step statistic.",
    )
    step_guard_s: float = param(
        1.0,
        unit="s",
        lo=0.0,
        hi=60.0,
        doc="Gap left out on each side of the candidate time (the release/contact transient itself).",
    )
    thrust_step_min_rel: float = param(
        0.05,
        unit="1",
        lo=0.001,
        hi=0.9,
        doc="Smallest relative step of the carrier's mass-proportional thrust; the paper's 1.9 kg child on a "
        "14 kg carrier gives -11.9 % at release and +13.6 % at docking.",
    )
    min_airborne_agl_m: float = param(
        1.5, unit="m", lo=0.0, hi=500.0, doc="Release and docking count only while the carrier is this high AGL."
    )
    min_independent_flight_s: float = param(
        5.0, unit="s", lo=0.0, hi=86400.0, doc="Docking is sought at least this long after release."
    )
    min_corroborations: int = param(
        2,
        unit="-",
        lo=0,
        hi=3,
        doc="Child-side checks (thrust change, range, relative position) that must pass for an event, "
        "when the child log is given; capped at the number of checks the data allow.",
    )
    child_thrust_change_min: float = param(
        0.10,
        unit="1",
        lo=0.0,
        hi=1.0,
        doc="Smallest change of the child's normalised thrust across release (rise) or docking (drop).",
    )
    docked_range_max_m: float = param(
        0.5,
        unit="m",
        lo=0.01,
        hi=20.0,
        doc="The child's downward range while seated on the deck is below this.",
    )
    docked_horizontal_max_m: float = param(
        1.5,
        unit="m",
        lo=0.01,
        hi=50.0,
        doc="Largest GNSS horizontal separation of a docked child (0.95 m deck, antenna offsets, RTK error).",
    )
    docked_rel_std_max_m: float = param(
        0.25,
        unit="m",
        lo=0.001,
        hi=50.0,
        doc="Largest std of the child-minus-carrier horizontal position over the window after docking.",
    )
    separation_confirm_m: float = param(
        3.0,
        unit="m",
        lo=0.1,
        hi=10000.0,
        doc="After release the child's position relative to the carrier must move this far from its docked value.",
    )
    confirm_window_s: float = param(
        20.0, unit="s", lo=0.5, hi=3600.0, doc="Window after release in which the separation must grow."
    )
    child_motor_stopped_max: float = param(
        0.02,
        unit="1",
        lo=0.0,
        hi=0.5,
        doc="The child's motors count as stopped while its normalised thrust is at or below this "
        "(PX4 logs stopped motors as NaN in actuator_motors, read as 0; an armed idle motor runs at 0.05-0.15).",
    )
    child_motor_min_stop_s: float = param(
        1.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="A stop of the child's motors counts only when it lasts this long (shorter dips are thrust noise).",
    )
    attempt_match_s: float = param(
        5.0,
        unit="s",
        lo=0.1,
        hi=120.0,
        doc="A stop (restart) of the child's motors this close to a carrier thrust rise (drop) belongs to the "
        "same touchdown (lift-off).",
    )
    attempt_compare_tol_s: float = param(
        2.0,
        unit="s",
        lo=0.05,
        hi=120.0,
        doc="A log-derived touchdown or lift-off and a reference one (the supervisor's VERIFY entry and "
        "abort) this close are the same event when the two are compared attempt by attempt.",
    )
    takeoff_landing_source: str = param(
        "land_detector",
        unit="-",
        choices=("land_detector", "height"),
        doc="Take-off and landing times: PX4's vehicle_land_detected (landed -> flying, flying -> landed) when "
        "the log has it, the height rule as fallback; or the height rule (AGL crosses takeoff_agl_m) always. "
        "Both times are reported.",
    )
    labels: str = param(
        "ABCD",
        unit="-",
        choices=("ABCD", "MNOP"),
        doc="Letters of coupled take-off, release, docking and landing (paper: A-D Experiment 1, M-P Experiment 2).",
    )


@dataclass(frozen=True)
class SummaryConfig(_Validated):
    """How ``skydock logs summarize`` finds trial pairs and names the recovery mode."""

    _KEY: typing.ClassVar[str] = "fieldlog.summary"

    carrier_name_pattern: str = param(
        "carrier|mother|hexa",
        unit="regex",
        doc="Case-insensitive regular expression that marks a trial's carrier log file name.",
    )
    child_name_pattern: str = param(
        "child|daughter|quad",
        unit="regex",
        doc="Case-insensitive regular expression that marks a trial's child log file name.",
    )
    translating_displacement_m: float = param(
        5.0,
        unit="m",
        lo=0.0,
        hi=100000.0,
        doc="A condition whose median carrier displacement (deployment to recovery) is at least this is "
        "'Translating', else 'Near-region'.",
    )


@dataclass(frozen=True)
class FieldLogConfig(_Validated):
    """Flight-log analysis (``skydock logs ...``)."""

    gnss: GnssConfig = section(GnssConfig)
    height: HeightConfig = section(HeightConfig)
    thrust: ThrustConfig = section(ThrustConfig)
    events: EventsConfig = section(EventsConfig)
    summary: SummaryConfig = section(SummaryConfig)
    required_signals: str = param(
        "gps,thrust,magnetometer,local_position",
        unit="comma list",
        paper=SEC_OUTDOOR,
        doc="Signals whose absence is an error (non-zero exit, partial results still written); any of "
        + ", ".join(SIGNALS)
        + ". UTC is always required for a pair.",
    )
    strict_integrity: bool = param(
        True,
        unit="-",
        doc="A truncated or corrupt log is an error (non-zero exit) even though what could be read is analysed.",
    )
    data_gap_s: float = param(
        2.0,
        unit="s",
        lo=0.01,
        hi=3600.0,
        doc="A stretch this long without a sample of any topic read is a gap in the log (logging stopped, "
        "a dropped or damaged part): it is reported and not counted in the log's duration.",
    )
    figure_dpi: int = param(120, unit="dpi", lo=30, hi=600, doc="Resolution of the PNG figures.")
    figure_max_points: int = param(
        4000, unit="-", lo=100, hi=1000000, doc="Plotted points per line (bin means; the analysis uses all)."
    )

    def required(self) -> frozenset[str]:
        """The set of required signal names."""
        return frozenset(s.strip() for s in self.required_signals.split(",") if s.strip())


_PAIRS = (("thrust.pwm_min_us", "thrust.pwm_max_us"),)


def validate_section(obj: Any, prefix: str) -> None:
    """Check the direct leaves of this section with the project's leaf validator (type, range,
    choices) and, for the root section, its cross-field rules."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            continue  # nested sections validated their own leaves on construction
        check_leaf(f"{prefix}.{f.name}", value, hints[f.name], f.metadata)
    if isinstance(obj, FieldLogConfig):
        for lo_key, hi_key in _PAIRS:
            a, b = obj, obj
            for part in lo_key.split("."):
                a = getattr(a, part)
            for part in hi_key.split("."):
                b = getattr(b, part)
            if a >= b:  # type: ignore[operator]
                raise ConfigError(f"{prefix}.{lo_key} = {a!r} must be below {prefix}.{hi_key} = {b!r}")
        unknown = obj.required() - set(SIGNALS)
        if unknown:
            raise ConfigError(
                f"{prefix}.required_signals has unknown signal(s) {', '.join(sorted(unknown))}; "
                f"allowed: {', '.join(SIGNALS)}"
            )
        for key in ("carrier_name_pattern", "child_name_pattern"):
            try:
                re.compile(getattr(obj.summary, key))
            except re.error as exc:
                raise ConfigError(f"{prefix}.summary.{key} is not a valid regular expression: {exc}") from None
