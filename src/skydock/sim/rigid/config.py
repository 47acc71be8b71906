"""Config section ``rigid``: vehicle hardware and PX4-like flight-control gains of the rigid-body world.

The paper ("Mother-child hardware", table of hardware) gives the masses, the motor KV,
the propellers, the child's overall diameter and the deck diameter; those defaults are
marked with their paper section. Everything else (battery, arm lengths, mass breakdown
for the inertia, motor time constant, propeller coefficients, drag, gains) is an
engineering choice (``paper="(choice)"``) explained in its ``doc`` and in
``docs/flight_control.md``.

Layout::

    rigid.gravity_m_s2, rigid.air_density_kg_m3
    rigid.carrier.*          CarrierVehicleConfig   (14 kg hexarotor, 6 x 360 KV, 22x6 in)
    rigid.child.*            ChildVehicleConfig     (1.9 kg quadrotor, 4 x 920 KV, 10x4.5 in)
    rigid.control_carrier.*  CarrierControlConfig   (cascaded PX4-like gains)
    rigid.control_child.*    ChildControlConfig

Each vehicle (and each controller) has its own class, not one class with two default
factories, because the TOML loader builds a section from the annotated type: a partial
``[rigid.carrier]`` table must fall back to the *carrier's* defaults, not the child's.
The common fields live in the base classes :class:`VehicleConfig` and
:class:`FlightControlConfig`, which is the type the rest of the code accepts.

The vehicle masses and the carrier's deck diameter have one source, the root section
``vehicles``: ``rigid.carrier.mass_kg``, ``rigid.child.mass_kg`` and
``rigid.carrier.deck_diameter_m`` are derived leaves (:func:`~skydock.config_base.derived`),
not config keys. Their defaults are the ``vehicles`` defaults; inside the root config they are
copies of ``vehicles.carrier_mass_kg``, ``vehicles.child_mass_kg`` and
``vehicles.deck_diameter_m`` (a TOML file or ``--set`` that names them is refused, naming the
key to set instead). A standalone :class:`RigidConfig` keeps the defaults.

Every section validates itself on construction (type and range of each leaf, plus the
cross checks in ``_check``), so it is checked standalone and inside the root config.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any

from skydock.config_base import SEC_HW, SEC_SIM, derived, derived_from, param, section, validate_section
from skydock.errors import ConfigError
from skydock.vehicles_config import VehiclesConfig

__all__ = [
    "AIRFRAMES",
    "CarrierControlConfig",
    "CarrierVehicleConfig",
    "ChildControlConfig",
    "ChildVehicleConfig",
    "FlightControlConfig",
    "RigidConfig",
    "VehicleConfig",
]

AIRFRAMES: tuple[str, ...] = ("quad_x", "hexa_x")
INCH_M = 0.0254


class _Validated:
    """Mixin: a section validates its leaves when constructed (``_KEY`` is its dotted key prefix)."""

    _KEY: typing.ClassVar[str] = "rigid."

    def __post_init__(self) -> None:
        validate_section(self, self._KEY)
        self._check()

    def _check(self) -> None:
        """Cross-field checks of the section (none by default)."""


# --------------------------------------------------------------------------- vehicles


@dataclass(frozen=True)
class VehicleConfig(_Validated):
    """Hardware of one multirotor: mass, propulsion, geometry, drag.

    Fields without a default here are vehicle specific; :class:`CarrierVehicleConfig`
    and :class:`ChildVehicleConfig` give them their defaults. The body frame is FLU
    (x forward, y left, z up) with its origin at the centre of mass.
    """

    airframe: str
    mass_kg: float
    arm_length_m: float
    rotor_height_m: float
    motor_kv_rpm_per_v: float
    battery_cells: int
    loaded_speed_fraction: float
    prop_diameter_in: float
    prop_pitch_in: float
    thrust_coefficient: float
    power_coefficient: float
    motor_time_constant_s: float
    motor_mass_kg: float
    arm_mass_kg: float
    body_size_x_m: float
    body_size_y_m: float
    body_size_z_m: float
    deck_mass_kg: float
    deck_diameter_m: float
    deck_height_m: float
    drag_lin_xy_n_s_m: float
    drag_lin_z_n_s_m: float
    drag_quad_xy_n_s2_m2: float
    drag_quad_z_n_s2_m2: float
    cell_voltage_v: float = param(
        3.7,
        unit="V",
        lo=3.0,
        hi=4.35,
        doc="Nominal LiPo cell voltage; the sag under load is part of loaded_speed_fraction.",
    )
    idle_speed_fraction: float = param(
        0.15,
        unit="-",
        lo=0.0,
        hi=0.6,
        doc="Lowest commanded rotor speed as a fraction of the maximum (armed idle, PX4 minimum output): "
        "motors never stop in flight, which keeps some roll/pitch authority at low collective.",
    )

    @property
    def n_rotors(self) -> int:
        return 4 if self.airframe == "quad_x" else 6

    def _check(self) -> None:
        # Neighbouring rotors must not touch: X-quad neighbours are L*sqrt(2) apart, hexa neighbours L.
        spacing = self.arm_length_m * (2.0**0.5 if self.airframe == "quad_x" else 1.0)
        prop_m = self.prop_diameter_in * INCH_M
        if spacing <= prop_m:
            raise ConfigError(
                f"{self._KEY}arm_length_m = {self.arm_length_m!r}: neighbouring {prop_m:.3f} m propellers of a "
                f"{self.airframe} overlap (rotor spacing {spacing:.3f} m)"
            )
        rotating = self.n_rotors * (self.motor_mass_kg + self.arm_mass_kg) + self.deck_mass_kg
        if rotating >= self.mass_kg:
            source = derived_from(next(f for f in dataclasses.fields(self) if f.name == "mass_kg"))
            raise ConfigError(
                f"{source or self._KEY + 'mass_kg'} = {self.mass_kg!r} ({self._KEY}mass_kg) must exceed the "
                f"{self._KEY.rstrip('.')} motors + arms + deck = {rotating:.3f} kg (the rest is the central body)"
            )


@dataclass(frozen=True)
class CarrierVehicleConfig(VehicleConfig):
    """The 14 kg carrier (mother) hexarotor: 6 x 360 KV motors, 22x6 in propellers, 0.95 m deck."""

    _KEY: typing.ClassVar[str] = "rigid.carrier."

    airframe: str = param("hexa_x", unit="-", choices=AIRFRAMES, paper=SEC_HW, doc="Hexarotor, PX4 'Hexa X' geometry.")
    mass_kg: float = derived(
        VehiclesConfig, "carrier_mass_kg", "vehicles.carrier_mass_kg", doc="Carrier take-off mass (from vehicles)."
    )
    arm_length_m: float = param(
        0.65,
        unit="m",
        lo=0.1,
        hi=3.0,
        doc="Centre to motor axis. In a hexa X neighbouring motors are one arm length apart, so 22-in (0.559 m) "
        "props need > 0.56 m; 0.65 m leaves 9 cm tip clearance (1.3 m motor-to-motor, the class of hexarotors "
        "that fly 22-in props).",
    )
    rotor_height_m: float = param(
        0.05,
        unit="m",
        lo=-1.0,
        hi=1.0,
        doc="Rotor plane above the centre of mass (batteries hang below the arms). Does not change the thrust "
        "moments (thrust is along z_B); enters the inertia.",
    )
    motor_kv_rpm_per_v: float = param(
        360.0, unit="rpm/V", lo=10.0, hi=5000.0, paper=SEC_HW, doc="Motor KV (no-load rpm per volt)."
    )
    battery_cells: int = param(
        6,
        unit="cells",
        lo=1,
        hi=14,
        doc="6S LiPo (22.2 V nominal): the usual pack for 300-400 KV heavy-lift motors; 12S would spin a "
        "22-in prop supersonic at the tips.",
    )
    loaded_speed_fraction: float = param(
        0.50,
        unit="-",
        lo=0.2,
        hi=1.0,
        doc="Full-throttle rotor speed as a fraction of KV x battery voltage (~4000 rpm of 7990 rpm no-load). "
        "A 22-in prop loads a 360 KV motor hard: the unloaded 6S speed would need ~3.5 kW shaft power per "
        "motor; at 0.50 it needs ~0.7 kW (~35-40 A at 6S), what a motor and ESC of this class sustain. "
        "Gives thrust-to-weight ~2.2.",
    )
    prop_diameter_in: float = param(22.0, unit="in", lo=2.0, hi=60.0, paper=SEC_HW, doc="Propeller diameter.")
    prop_pitch_in: float = param(6.0, unit="in", lo=1.0, hi=30.0, paper=SEC_HW, doc="Propeller pitch.")
    thrust_coefficient: float = param(
        0.095,
        unit="-",
        lo=0.01,
        hi=0.3,
        doc="Static C_T in T = C_T rho n^2 D^4 (n in rev/s). Low pitch-to-diameter props (P/D = 0.27) measure "
        "C_T ~ 0.09-0.11 in static tests (UIUC propeller database, APC/T-Motor multirotor family); large "
        "carbon blades sit at the low end.",
    )
    power_coefficient: float = param(
        0.036,
        unit="-",
        lo=0.005,
        hi=0.2,
        doc="Static C_P in P = C_P rho n^3 D^5 (shaft torque Q = C_P/(2 pi) rho n^2 D^5). With C_T = 0.095 "
        "the figure of merit C_T^1.5 / (C_P sqrt(pi/2)) is 0.65, typical of good multirotor props.",
    )
    motor_time_constant_s: float = param(
        0.05,
        unit="s",
        lo=0.001,
        hi=1.0,
        doc="First-order rotor-speed lag. Rotor inertia and aerodynamic damping both grow with prop size, so "
        "big props are not proportionally slower; ~1.7x the child's value for the heavier bell and blades "
        "(PX4 SITL uses 12.5-25 ms for 10-in props).",
    )
    motor_mass_kg: float = param(
        0.50,
        unit="kg",
        lo=0.0,
        hi=10.0,
        doc="Motor (~0.33 kg) + 22-in prop (~0.07 kg) + ESC (~0.1 kg) at each arm tip, a point mass.",
    )
    arm_mass_kg: float = param(0.15, unit="kg", lo=0.0, hi=5.0, doc="One carbon arm tube (30 mm), a thin rod.")
    body_size_x_m: float = param(
        0.40, unit="m", lo=0.01, hi=3.0, doc="Central body box (frame plates, 2 x 6S packs, Jetson, gear) length."
    )
    body_size_y_m: float = param(0.40, unit="m", lo=0.01, hi=3.0, doc="Central body box width.")
    body_size_z_m: float = param(0.25, unit="m", lo=0.01, hi=3.0, doc="Central body box height.")
    deck_mass_kg: float = param(
        1.0, unit="kg", lo=0.0, hi=20.0, doc="Recovery plate with marker and mounts, a thin disc (composite sheet)."
    )
    deck_diameter_m: float = derived(
        VehiclesConfig, "deck_diameter_m", "vehicles.deck_diameter_m", doc="Recovery deck diameter (from vehicles)."
    )
    deck_height_m: float = param(
        0.30,
        unit="m",
        lo=-1.0,
        hi=2.0,
        paper=SEC_HW,
        doc="Deck above the centre of mass; the paper mounts it above the rotor plane (here 25 cm above it, "
        "clear of the blades, which it overlaps in plan view).",
    )
    drag_lin_xy_n_s_m: float = param(
        2.0,
        unit="N s/m",
        lo=0.0,
        hi=100.0,
        doc="Linear body-x/y drag (rotor drag, blade flapping + induced drag, roughly proportional to thrust): "
        "0.14 1/s mass-normalised, the order identified for multirotors.",
    )
    drag_lin_z_n_s_m: float = param(1.2, unit="N s/m", lo=0.0, hi=100.0, doc="Linear body-z drag (rotor inflow).")
    drag_quad_xy_n_s2_m2: float = param(
        0.25,
        unit="N s^2/m^2",
        lo=0.0,
        hi=100.0,
        doc="Quadratic body-x/y drag 0.5 rho C_d A: side area ~0.35 m^2 (body, packs, deck rim, gear), C_d ~ 1.2.",
    )
    drag_quad_z_n_s2_m2: float = param(
        0.60,
        unit="N s^2/m^2",
        lo=0.0,
        hi=100.0,
        doc="Quadratic body-z drag: deck (0.71 m^2) and body seen from above, flat plate C_d ~ 1.1, partly shielded.",
    )


@dataclass(frozen=True)
class ChildVehicleConfig(VehicleConfig):
    """The 1.9 kg child quadrotor: 4 x T-Motor AIR 2216 920 KV, 10x4.5 in propellers, ~0.75 m across."""

    _KEY: typing.ClassVar[str] = "rigid.child."

    airframe: str = param("quad_x", unit="-", choices=AIRFRAMES, paper=SEC_HW, doc="Quadrotor, PX4 'Quad X' geometry.")
    mass_kg: float = derived(
        VehiclesConfig, "child_mass_kg", "vehicles.child_mass_kg", doc="Child take-off mass (from vehicles)."
    )
    arm_length_m: float = param(
        0.248,
        unit="m",
        lo=0.05,
        hi=2.0,
        paper=SEC_HW,
        doc="Centre to motor axis: (0.75 m overall diameter - 0.254 m prop) / 2, so the prop tips span the "
        "paper's ~0.75 m (a 500 mm motor-to-motor frame).",
    )
    rotor_height_m: float = param(
        0.04, unit="m", lo=-1.0, hi=1.0, doc="Rotor plane above the centre of mass (battery and gear below)."
    )
    motor_kv_rpm_per_v: float = param(
        920.0, unit="rpm/V", lo=10.0, hi=5000.0, paper=SEC_HW, doc="T-Motor AIR 2216 KV (no-load rpm per volt)."
    )
    battery_cells: int = param(
        4, unit="cells", lo=1, hi=14, doc="4S LiPo (14.8 V nominal), the rated pack of AIR 2216 / 10-in propulsion."
    )
    loaded_speed_fraction: float = param(
        0.62,
        unit="-",
        lo=0.2,
        hi=1.0,
        doc="Full-throttle speed as a fraction of KV x battery voltage (~8440 rpm of 13600 rpm no-load): "
        "~1.1 kgf per motor, ~160 W shaft power, the order of published full-throttle bench data for "
        "2216-class motors on 10-in props at 4S. Gives thrust-to-weight ~2.4.",
    )
    prop_diameter_in: float = param(10.0, unit="in", lo=2.0, hi=60.0, paper=SEC_HW, doc="Propeller diameter.")
    prop_pitch_in: float = param(4.5, unit="in", lo=1.0, hi=30.0, paper=SEC_HW, doc="Propeller pitch.")
    thrust_coefficient: float = param(
        0.11,
        unit="-",
        lo=0.01,
        hi=0.3,
        doc="Static C_T (n in rev/s): 10x4.5-10x4.7 multirotor / slow-flyer props measure C_T ~ 0.11-0.12 in "
        "static tests (UIUC propeller database, APC family).",
    )
    power_coefficient: float = param(
        0.045,
        unit="-",
        lo=0.005,
        hi=0.2,
        doc="Static C_P: ~0.043-0.048 for the same family; figure of merit 0.65 with C_T = 0.11.",
    )
    motor_time_constant_s: float = param(
        0.03,
        unit="s",
        lo=0.001,
        hi=1.0,
        doc="First-order rotor-speed lag of a 2216 motor with a 10-in prop (bench step tests of this class "
        "report 20-40 ms; PX4 SITL uses 12.5 ms up / 25 ms down).",
    )
    motor_mass_kg: float = param(
        0.09, unit="kg", lo=0.0, hi=10.0, doc="AIR 2216 (~0.07 kg) + 10-in prop (~0.015 kg) + wiring, a point mass."
    )
    arm_mass_kg: float = param(0.03, unit="kg", lo=0.0, hi=5.0, doc="One carbon arm tube, a thin rod.")
    body_size_x_m: float = param(
        0.20, unit="m", lo=0.01, hi=3.0, doc="Central body box (plates, 4S pack, Pi 5, camera, RTK, gear) length."
    )
    body_size_y_m: float = param(0.15, unit="m", lo=0.01, hi=3.0, doc="Central body box width.")
    body_size_z_m: float = param(0.10, unit="m", lo=0.01, hi=3.0, doc="Central body box height.")
    deck_mass_kg: float = param(0.0, unit="kg", lo=0.0, hi=20.0, doc="The child carries no deck.")
    deck_diameter_m: float = param(0.0, unit="m", lo=0.0, hi=5.0, doc="The child carries no deck.")
    deck_height_m: float = param(0.0, unit="m", lo=-1.0, hi=2.0, doc="The child carries no deck.")
    drag_lin_xy_n_s_m: float = param(
        0.35,
        unit="N s/m",
        lo=0.0,
        hi=100.0,
        doc="Linear body-x/y rotor drag: 0.18 1/s mass-normalised, the order identified for ~2 kg quadrotors.",
    )
    drag_lin_z_n_s_m: float = param(0.20, unit="N s/m", lo=0.0, hi=100.0, doc="Linear body-z drag (rotor inflow).")
    drag_quad_xy_n_s2_m2: float = param(
        0.04, unit="N s^2/m^2", lo=0.0, hi=100.0, doc="Quadratic body-x/y drag: side area ~0.06 m^2, C_d ~ 1.1."
    )
    drag_quad_z_n_s2_m2: float = param(
        0.10, unit="N s^2/m^2", lo=0.0, hi=100.0, doc="Quadratic body-z drag: body and arms from above ~0.15 m^2."
    )


# --------------------------------------------------------------------------- flight control

# unit, lo, hi, doc of the controller fields, shared by both vehicles.
_CTRL: dict[str, tuple[str, float, float, str]] = {
    "vel_p_xy": ("1/s", 0.0, 50.0, "Horizontal velocity P gain: (m/s^2) per (m/s) of error (world frame)."),
    "vel_i_xy": ("1/s^2", 0.0, 50.0, "Horizontal velocity integral gain (drag, wind and trim)."),
    "vel_d_xy": ("s", 0.0, 5.0, "Horizontal velocity D gain on the measured acceleration (not on the error)."),
    "vel_p_z": ("1/s", 0.0, 50.0, "Vertical velocity P gain."),
    "vel_i_z": ("1/s^2", 0.0, 50.0, "Vertical velocity integral gain (mass and thrust-model error)."),
    "vel_d_z": ("s", 0.0, 5.0, "Vertical velocity D gain on the measured acceleration."),
    "vel_int_lim_xy_m_s2": ("m/s^2", 0.0, 20.0, "Clamp of each horizontal velocity-integrator component."),
    "vel_int_lim_z_m_s2": ("m/s^2", 0.0, 20.0, "Clamp of the vertical velocity integrator."),
    "vel_d_cutoff_hz": ("Hz", 0.1, 120.0, "Low-pass cutoff of the differentiated velocity (velocity D term)."),
    "acc_xy_max_m_s2": ("m/s^2", 0.1, 30.0, "Horizontal acceleration setpoint limit (PX4 MPC_ACC_HOR_MAX)."),
    "acc_up_max_m_s2": ("m/s^2", 0.1, 30.0, "Upward acceleration setpoint limit (PX4 MPC_ACC_UP_MAX)."),
    "acc_down_max_m_s2": ("m/s^2", 0.1, 9.0, "Downward acceleration setpoint limit (PX4 MPC_ACC_DOWN_MAX); < g."),
    "tilt_max_deg": ("deg", 1.0, 80.0, "Maximum tilt of the thrust-vector setpoint (PX4 MPC_TILTMAX_AIR)."),
    "pos_p_xy": ("1/s", 0.0, 20.0, "Position-hold P gain, horizontal: (m/s) per m (PX4 MPC_XY_P)."),
    "pos_p_z": ("1/s", 0.0, 20.0, "Position-hold P gain, vertical (PX4 MPC_Z_P)."),
    "vel_max_xy_m_s": ("m/s", 0.0, 30.0, "Position-hold horizontal speed limit (PX4 MPC_XY_VEL_MAX)."),
    "vel_max_z_m_s": ("m/s", 0.0, 10.0, "Position-hold vertical speed limit."),
    "att_p_rp": ("1/s", 0.0, 50.0, "Roll/pitch attitude P gain: (rad/s) per rad (PX4 MC_ROLL_P / MC_PITCH_P)."),
    "att_p_yaw": ("1/s", 0.0, 50.0, "Yaw attitude P gain (PX4 MC_YAW_P) for small yaw errors."),
    "yaw_weight": (
        "-",
        0.0,
        1.0,
        "Weight of the yaw error against the tilt error in the attitude error (PX4 MC_YAW_WEIGHT): tilt is "
        "corrected first, the heading follows.",
    ),
    "rate_max_rp_deg_s": ("deg/s", 1.0, 2000.0, "Roll/pitch body-rate setpoint limit (PX4 MC_ROLLRATE_MAX)."),
    "rate_max_yaw_deg_s": ("deg/s", 1.0, 2000.0, "Yaw body-rate setpoint limit (PX4 MC_YAWRATE_MAX)."),
    "rate_p_rp": ("1/s", 0.0, 500.0, "Roll/pitch rate P gain in angular-acceleration units (torque = J x it)."),
    "rate_i_rp": ("1/s^2", 0.0, 5000.0, "Roll/pitch rate integral gain (angular-acceleration units)."),
    "rate_d_rp": ("-", 0.0, 5.0, "Roll/pitch rate D gain on the measured angular acceleration."),
    "rate_p_yaw": ("1/s", 0.0, 500.0, "Yaw rate P gain (angular-acceleration units)."),
    "rate_i_yaw": ("1/s^2", 0.0, 5000.0, "Yaw rate integral gain."),
    "rate_d_yaw": ("-", 0.0, 5.0, "Yaw rate D gain on the measured angular acceleration."),
    "rate_int_lim_rad_s2": ("rad/s^2", 0.0, 1000.0, "Clamp of each rate-integrator component."),
    "rate_d_cutoff_hz": ("Hz", 1.0, 120.0, "Low-pass cutoff of the differentiated gyro (PX4 IMU_DGYRO_CUTOFF)."),
}


def _ctrl(name: str, default: Any, why: str = "") -> Any:
    unit, lo, hi, doc = _CTRL[name]
    return param(default, unit=unit, lo=lo, hi=hi, doc=f"{doc} {why}".strip())


@dataclass(frozen=True)
class FlightControlConfig(_Validated):
    """Gains and limits of the cascaded PX4-like controller (velocity -> attitude -> rate -> mixer).

    Rate gains are in angular-acceleration units (the torque is the body inertia times
    the PID output), so they transfer between airframes of different size. Defaults are
    per vehicle, tuned so the closed-loop velocity step response has a 63 % rise time
    inside the paper's 0.16-0.32 s (see ``docs/flight_control.md``).
    """

    vel_p_xy: float
    vel_i_xy: float
    vel_d_xy: float
    vel_p_z: float
    vel_i_z: float
    vel_d_z: float
    acc_xy_max_m_s2: float
    acc_up_max_m_s2: float
    acc_down_max_m_s2: float
    tilt_max_deg: float
    pos_p_xy: float
    pos_p_z: float
    vel_max_xy_m_s: float
    vel_max_z_m_s: float
    att_p_rp: float
    att_p_yaw: float
    rate_max_rp_deg_s: float
    rate_max_yaw_deg_s: float
    rate_p_rp: float
    rate_i_rp: float
    rate_d_rp: float
    rate_p_yaw: float
    rate_i_yaw: float
    rate_d_yaw: float
    vel_int_lim_xy_m_s2: float = _ctrl("vel_int_lim_xy_m_s2", 3.0, "Covers drag at speed and a strong gust.")
    vel_int_lim_z_m_s2: float = _ctrl("vel_int_lim_z_m_s2", 3.0, "Covers a 30 % mass or thrust-model error.")
    vel_d_cutoff_hz: float = _ctrl("vel_d_cutoff_hz", 10.0, "Well above the 20 Hz reference hold's content.")
    rate_int_lim_rad_s2: float = _ctrl("rate_int_lim_rad_s2", 10.0, "Trims CoM offsets and motor mismatch.")
    yaw_weight: float = _ctrl("yaw_weight", 0.4, "PX4 default.")
    rate_d_cutoff_hz: float = _ctrl("rate_d_cutoff_hz", 30.0, "PX4's default D-term gyro cutoff.")


@dataclass(frozen=True)
class CarrierControlConfig(FlightControlConfig):
    """Gains of the carrier: slower motors (50 ms) and a heavy airframe, gentle limits near the child."""

    _KEY: typing.ClassVar[str] = "rigid.control_carrier."

    vel_p_xy: float = _ctrl(
        "vel_p_xy",
        4.5,
        "1/K_p = 0.22 s plus the inner-loop lag gives the measured 0.25 s 63 % rise time (paper 0.16-0.32 s).",
    )
    vel_i_xy: float = _ctrl(
        "vel_i_xy", 0.8, "I/P = 0.18: trims drag and steady wind within seconds while the step overshoot stays ~6 %."
    )
    vel_d_xy: float = _ctrl("vel_d_xy", 0.0, "Not needed: the P loop is well damped with these inner loops.")
    vel_p_z: float = _ctrl("vel_p_z", 4.5, "Measured 63 % rise time 0.23 s.")
    vel_i_z: float = _ctrl(
        "vel_i_z", 2.0, "PX4's default (MPC_Z_VEL_I_ACC); a 10 % mass error is absorbed in a few seconds."
    )
    vel_d_z: float = _ctrl("vel_d_z", 0.0, "Not needed.")
    acc_xy_max_m_s2: float = _ctrl("acc_xy_max_m_s2", 3.0, "Gentle: the carrier flies with a child near its deck.")
    acc_up_max_m_s2: float = _ctrl("acc_up_max_m_s2", 3.0, "Well inside the T/W 2.2 margin.")
    acc_down_max_m_s2: float = _ctrl("acc_down_max_m_s2", 2.0, "Gentle descent with the deck loaded.")
    tilt_max_deg: float = _ctrl("tilt_max_deg", 25.0, "Leaves thrust margin for attitude control at T/W 2.2.")
    pos_p_xy: float = _ctrl("pos_p_xy", 1.0, "Station keeping; the paper's carrier holds or translates slowly.")
    pos_p_z: float = _ctrl(
        "pos_p_z", 1.0, "Altitude station keeping; steady forces are taken up by the velocity integrator."
    )
    vel_max_xy_m_s: float = _ctrl("vel_max_xy_m_s", 3.0, "The paper's carrier translates slowly.")
    vel_max_z_m_s: float = _ctrl("vel_max_z_m_s", 1.0, "Gentle altitude corrections.")
    att_p_rp: float = _ctrl("att_p_rp", 10.0, "Attitude loop ~2x faster than the velocity loop (4.5 1/s).")
    att_p_yaw: float = _ctrl("att_p_yaw", 2.0, "Slow heading changes of a heavy airframe.")
    rate_max_rp_deg_s: float = _ctrl("rate_max_rp_deg_s", 120.0, "Heavy-lift class.")
    rate_max_yaw_deg_s: float = _ctrl(
        "rate_max_yaw_deg_s", 45.0, "Yaw authority is small (k_m/k_f = 3.4 cm); 45 deg/s avoids long yaw saturation."
    )
    rate_p_rp: float = _ctrl(
        "rate_p_rp",
        25.0,
        "Crossover ~25 rad/s with the 50 ms motors; stays damped with gains x3 or 1.5x slower motors.",
    )
    rate_i_rp: float = _ctrl("rate_i_rp", 10.0, "Trims CoM offset and rotor mismatch.")
    rate_d_rp: float = _ctrl("rate_d_rp", 0.5, "Damps the motor-lag mode.")
    rate_p_yaw: float = _ctrl("rate_p_yaw", 8.0, "Limited by the small yaw authority.")
    rate_i_yaw: float = _ctrl("rate_i_yaw", 2.0, "Trims rotor torque mismatch.")
    rate_d_yaw: float = _ctrl("rate_d_yaw", 0.0, "Not needed.")


@dataclass(frozen=True)
class ChildControlConfig(FlightControlConfig):
    """Gains of the child quadrotor."""

    _KEY: typing.ClassVar[str] = "rigid.control_child."

    vel_p_xy: float = _ctrl(
        "vel_p_xy",
        4.5,
        "1/K_p = 0.22 s plus the inner-loop lag gives the measured 0.24 s 63 % rise time (paper 0.16-0.32 s).",
    )
    vel_i_xy: float = _ctrl(
        "vel_i_xy",
        0.8,
        "I/P = 0.18: trims drag, gusts and wake offsets while the step response stays without overshoot.",
    )
    vel_d_xy: float = _ctrl("vel_d_xy", 0.0, "Not needed: the P loop is well damped with these inner loops.")
    vel_p_z: float = _ctrl("vel_p_z", 4.5, "Measured 63 % rise time 0.22 s.")
    vel_i_z: float = _ctrl(
        "vel_i_z", 2.0, "PX4's default (MPC_Z_VEL_I_ACC); a 10 % mass error is absorbed in a few seconds."
    )
    vel_d_z: float = _ctrl("vel_d_z", 0.0, "Not needed.")
    acc_xy_max_m_s2: float = _ctrl("acc_xy_max_m_s2", 5.0, "PX4 default.")
    acc_up_max_m_s2: float = _ctrl("acc_up_max_m_s2", 4.0, "PX4 default.")
    acc_down_max_m_s2: float = _ctrl("acc_down_max_m_s2", 3.0, "PX4 default.")
    tilt_max_deg: float = _ctrl(
        "tilt_max_deg",
        35.0,
        "Below PX4's 45 deg default: near the deck large tilts move the marker out of the camera cone.",
    )
    pos_p_xy: float = _ctrl(
        "pos_p_xy", 1.0, "PX4-like station keeping (not used in the terminal phase, which commands velocity)."
    )
    pos_p_z: float = _ctrl("pos_p_z", 1.0, "PX4-like.")
    vel_max_xy_m_s: float = _ctrl("vel_max_xy_m_s", 5.0, "Cruise-class limit for position mode.")
    vel_max_z_m_s: float = _ctrl("vel_max_z_m_s", 2.0, "PX4-like vertical limit.")
    att_p_rp: float = _ctrl(
        "att_p_rp",
        12.0,
        "Attitude loop ~2.5x faster than the velocity loop (PX4's MC_ROLL_P 6.5 suits its slower default velocity loop).",
    )
    att_p_yaw: float = _ctrl("att_p_yaw", 3.0, "PX4-like heading gain.")
    rate_max_rp_deg_s: float = _ctrl("rate_max_rp_deg_s", 220.0, "PX4 default.")
    rate_max_yaw_deg_s: float = _ctrl(
        "rate_max_yaw_deg_s", 120.0, "Leaves the yaw authority (k_m/k_f = 1.7 cm) mostly unsaturated."
    )
    rate_p_rp: float = _ctrl(
        "rate_p_rp",
        40.0,
        "Crossover ~40 rad/s with the 30 ms motors; stays damped with gains x3 or 1.5x slower motors.",
    )
    rate_i_rp: float = _ctrl("rate_i_rp", 20.0, "Trims CoM offset and rotor mismatch.")
    rate_d_rp: float = _ctrl("rate_d_rp", 0.5, "Damps the motor-lag mode.")
    rate_p_yaw: float = _ctrl("rate_p_yaw", 10.0, "Limited by the small yaw authority.")
    rate_i_yaw: float = _ctrl("rate_i_yaw", 3.0, "Trims rotor torque mismatch.")
    rate_d_yaw: float = _ctrl("rate_d_yaw", 0.0, "Not needed.")


# --------------------------------------------------------------------------- root section


@dataclass(frozen=True)
class RigidConfig(_Validated):
    """The rigid-body (MuJoCo) transfer world: environment, the two vehicles and their flight control."""

    _KEY: typing.ClassVar[str] = "rigid."

    gravity_m_s2: float = param(
        9.80665, unit="m/s^2", lo=9.7, hi=9.9, paper=SEC_SIM, doc="Standard gravity (world -z, ENU)."
    )
    air_density_kg_m3: float = param(
        1.225,
        unit="kg/m^3",
        lo=0.5,
        hi=1.5,
        doc="ISA sea-level air density; scales rotor thrust/torque and drag (hot or high fields: ~1.1).",
    )
    carrier: CarrierVehicleConfig = section(CarrierVehicleConfig)
    child: ChildVehicleConfig = section(ChildVehicleConfig)
    control_carrier: CarrierControlConfig = section(CarrierControlConfig)
    control_child: ChildControlConfig = section(ChildControlConfig)
