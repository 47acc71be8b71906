"""Vehicle parameters of the rigid-body world, derived from the hardware config.

Frames: body FLU (x forward, y left, z up), origin at the centre of mass; world ENU
(z up, MuJoCo's convention). Rotor speeds ω are in rad/s.

Rotor model (the paper's f_i = k_f ω_i², "Simulation environment and sensor models")
------------------------------------------------------------------------------------
Static propeller coefficients with n = ω / 2π in rev/s and D the diameter:

    T = C_T ρ n² D⁴              ->  k_f = C_T ρ D⁴ / (2π)²      [N / (rad/s)²]
    P = C_P ρ n³ D⁵,  Q = P/ω    ->  k_m = C_P ρ D⁵ / (2π)³      [N m / (rad/s)²]

so each rotor gives thrust ``k_f ω²`` along +z_B at its hub and a reaction torque
``-spin * k_m ω²`` about z_B (``spin`` = +1 for a rotor turning counter-clockwise seen
from above: the motor drives it with +z torque, the air pushes the body back with -z).

Maximum speed: ``ω_max = KV x cells x V_cell x loaded_speed_fraction`` (rpm -> rad/s).
Idle: ``ω_min = idle_speed_fraction x ω_max``. Hover: ``ω_h = sqrt(m g / (n k_f))``.
Thrust-to-weight: ``n k_f ω_max² / (m g)``.

Geometry (PX4 conventions)
--------------------------
Rotor ``i`` sits at azimuth ψ_i (PX4: degrees clockwise from the nose, seen from above)
and radius ``arm_length_m``: ``x = L cos ψ``, ``y = -L sin ψ`` in FLU. Motor order and
spin directions are PX4's ("Quad X" and "Hexa X" of the airframe reference):

* quad_x: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
* hexa_x: 1 right CW, 2 left CCW, 3 front-left CW, 4 rear-right CCW, 5 front-right CCW,
  6 rear-left CW

Inertia from a simple geometry: a central box (the rest of the mass), one thin rod per
arm from the hub axis to the motor, a point mass per motor (motor, prop, ESC) and, for
the carrier, a thin disc for the deck. Arms and motors lie in the rotor plane
``rotor_height_m`` above the centre of mass, the deck at ``deck_height_m``; the box
centre is placed below so that the composite centre of mass is the body origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid import kernels as kn
from skydock.sim.rigid.config import INCH_M, RigidConfig, VehicleConfig

__all__ = [
    "GRAVITY_M_S2",
    "ISA_AIR_DENSITY_KG_M3",
    "ROTOR_LAYOUTS",
    "VehicleParams",
    "carrier_params",
    "child_params",
    "drag_force_B",
    "motor_lag_step",
    "rotor_coefficients",
    "rotor_wrench_B",
    "vehicle_params",
]

GRAVITY_M_S2 = 9.80665
ISA_AIR_DENSITY_KG_M3 = 1.225
RPM_TO_RAD_S = 2.0 * math.pi / 60.0

# (azimuth deg clockwise from the nose seen from above, spin: +1 CCW / -1 CW seen from above), PX4 motor order.
ROTOR_LAYOUTS: dict[str, tuple[tuple[float, int], ...]] = {
    "quad_x": ((45.0, +1), (-135.0, +1), (-45.0, -1), (135.0, -1)),
    "hexa_x": ((90.0, -1), (-90.0, +1), (-30.0, -1), (150.0, +1), (30.0, +1), (-150.0, -1)),
}


def rotor_coefficients(
    thrust_coefficient: float, power_coefficient: float, diameter_m: float, air_density_kg_m3: float
) -> tuple[float, float]:
    """``(k_f, k_m)`` in N/(rad/s)² and N m/(rad/s)² from the static C_T, C_P of a propeller."""
    k_f = thrust_coefficient * air_density_kg_m3 * diameter_m**4 / (2.0 * math.pi) ** 2
    k_m = power_coefficient * air_density_kg_m3 * diameter_m**5 / (2.0 * math.pi) ** 3
    return k_f, k_m


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class VehicleParams:
    """Derived physical parameters of one multirotor (numpy arrays are read-only)."""

    name: str
    airframe: str
    n_rotors: int
    mass_kg: float
    gravity_m_s2: float
    inertia_B_kg_m2: np.ndarray  # (3, 3) about the CoM, body FLU axes
    rotor_pos_B_m: np.ndarray  # (n, 3) hub positions
    rotor_spin: np.ndarray  # (n,) +1 CCW / -1 CW seen from above
    k_f_N_per_rad2_s2: float
    k_m_Nm_per_rad2_s2: float
    thrust_coefficient: float
    power_coefficient: float
    prop_diameter_m: float
    air_density_kg_m3: float
    omega_max_rad_s: float
    omega_min_rad_s: float
    omega_hover_rad_s: float
    thrust_max_per_rotor_N: float
    thrust_to_weight: float
    motor_time_constant_s: float
    drag_lin_B_n_s_m: np.ndarray  # (3,)
    drag_quad_B_n_s2_m2: np.ndarray  # (3,)
    # geometry for the MJCF builder
    arm_length_m: float
    rotor_height_m: float
    body_size_m: np.ndarray  # (3,) box edge lengths
    body_center_B_m: np.ndarray  # (3,) box centre (below the CoM)
    body_mass_kg: float
    deck_diameter_m: float
    deck_height_m: float
    deck_mass_kg: float

    @property
    def weight_N(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def inertia_diag_kg_m2(self) -> np.ndarray:
        return np.diag(self.inertia_B_kg_m2).copy()

    def shaft_power_W(self, omega_rad_s: float) -> float:
        """Shaft power of one rotor at ``omega_rad_s`` (k_m ω³)."""
        return self.k_m_Nm_per_rad2_s2 * omega_rad_s**3

    def summary(self) -> dict[str, float | str]:
        """The derived numbers worth reporting (documented in ``docs/flight_control.md``)."""
        return {
            "name": self.name,
            "airframe": self.airframe,
            "mass_kg": self.mass_kg,
            "k_f_N_per_rad2_s2": self.k_f_N_per_rad2_s2,
            "k_m_Nm_per_rad2_s2": self.k_m_Nm_per_rad2_s2,
            "k_m_over_k_f_m": self.k_m_Nm_per_rad2_s2 / self.k_f_N_per_rad2_s2,
            "omega_max_rad_s": self.omega_max_rad_s,
            "omega_max_rpm": self.omega_max_rad_s / RPM_TO_RAD_S,
            "omega_min_rad_s": self.omega_min_rad_s,
            "omega_hover_rad_s": self.omega_hover_rad_s,
            "omega_hover_rpm": self.omega_hover_rad_s / RPM_TO_RAD_S,
            "hover_speed_fraction": self.omega_hover_rad_s / self.omega_max_rad_s,
            "thrust_max_per_rotor_N": self.thrust_max_per_rotor_N,
            "thrust_to_weight": self.thrust_to_weight,
            "shaft_power_hover_W": self.shaft_power_W(self.omega_hover_rad_s),
            "shaft_power_max_W": self.shaft_power_W(self.omega_max_rad_s),
            "Ixx_kg_m2": float(self.inertia_B_kg_m2[0, 0]),
            "Iyy_kg_m2": float(self.inertia_B_kg_m2[1, 1]),
            "Izz_kg_m2": float(self.inertia_B_kg_m2[2, 2]),
            "motor_time_constant_s": self.motor_time_constant_s,
        }


def _point_inertia(m: float, r: np.ndarray) -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    return m * (float(r @ r) * np.eye(3) - np.outer(r, r))


def _rod_inertia(m: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Thin uniform rod from ``a`` to ``b``, about the origin: ∫ (|r|² I - r rᵀ) dm along the rod."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    # E[r rᵀ] for r = a + s (b - a), s ~ U(0, 1):  (a aᵀ + b bᵀ)/3 + (a bᵀ + b aᵀ)/6
    second = (np.outer(a, a) + np.outer(b, b)) / 3.0 + (np.outer(a, b) + np.outer(b, a)) / 6.0
    return m * (np.trace(second) * np.eye(3) - second)


def _box_inertia(m: float, size: np.ndarray, center: np.ndarray) -> np.ndarray:
    a, b, c = (float(s) for s in size)
    own = m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    return own + _point_inertia(m, center)


def _disc_inertia(m: float, radius: float, center: np.ndarray) -> np.ndarray:
    own = m * radius**2 * np.diag([0.25, 0.25, 0.5])
    return own + _point_inertia(m, center)


def vehicle_params(
    cfg: VehicleConfig,
    *,
    name: str = "",
    air_density_kg_m3: float = ISA_AIR_DENSITY_KG_M3,
    gravity_m_s2: float = GRAVITY_M_S2,
) -> VehicleParams:
    """Derive the physical parameters of one vehicle from its hardware config."""
    layout = ROTOR_LAYOUTS[cfg.airframe]
    n = len(layout)
    L = cfg.arm_length_m
    zr = cfg.rotor_height_m
    az = np.deg2rad([a for a, _ in layout])
    rotor_pos = np.stack([L * np.cos(az), -L * np.sin(az), np.full(n, zr)], axis=1)
    spin = np.array([s for _, s in layout], dtype=np.float64)

    d_m = cfg.prop_diameter_in * INCH_M
    k_f, k_m = rotor_coefficients(cfg.thrust_coefficient, cfg.power_coefficient, d_m, air_density_kg_m3)
    v_batt = cfg.battery_cells * cfg.cell_voltage_v
    omega_max = cfg.motor_kv_rpm_per_v * v_batt * cfg.loaded_speed_fraction * RPM_TO_RAD_S
    omega_min = cfg.idle_speed_fraction * omega_max
    weight = cfg.mass_kg * gravity_m_s2
    omega_hover = math.sqrt(weight / (n * k_f))
    t_max = k_f * omega_max**2
    tw = n * t_max / weight

    # Inertia: motors + arms in the rotor plane, deck disc, box placed so that the CoM is the origin.
    m_deck = cfg.deck_mass_kg if cfg.deck_diameter_m > 0.0 else 0.0
    m_box = cfg.mass_kg - n * (cfg.motor_mass_kg + cfg.arm_mass_kg) - m_deck
    z_box = -(n * (cfg.motor_mass_kg + cfg.arm_mass_kg) * zr + m_deck * cfg.deck_height_m) / m_box
    size = np.array([cfg.body_size_x_m, cfg.body_size_y_m, cfg.body_size_z_m])
    center = np.array([0.0, 0.0, z_box])
    inertia = _box_inertia(m_box, size, center)
    hub = np.array([0.0, 0.0, zr])
    for r in rotor_pos:
        inertia = inertia + _point_inertia(cfg.motor_mass_kg, r) + _rod_inertia(cfg.arm_mass_kg, hub, r)
    if m_deck > 0.0:
        inertia = inertia + _disc_inertia(m_deck, 0.5 * cfg.deck_diameter_m, np.array([0.0, 0.0, cfg.deck_height_m]))
    inertia = 0.5 * (inertia + inertia.T)
    inertia[np.abs(inertia) < 1e-12 * np.trace(inertia)] = 0.0  # round-off of the symmetric layouts

    return VehicleParams(
        name=name or cfg.airframe,
        airframe=cfg.airframe,
        n_rotors=n,
        mass_kg=float(cfg.mass_kg),
        gravity_m_s2=float(gravity_m_s2),
        inertia_B_kg_m2=_frozen(inertia),
        rotor_pos_B_m=_frozen(rotor_pos),
        rotor_spin=_frozen(spin),
        k_f_N_per_rad2_s2=k_f,
        k_m_Nm_per_rad2_s2=k_m,
        thrust_coefficient=float(cfg.thrust_coefficient),
        power_coefficient=float(cfg.power_coefficient),
        prop_diameter_m=d_m,
        air_density_kg_m3=float(air_density_kg_m3),
        omega_max_rad_s=omega_max,
        omega_min_rad_s=omega_min,
        omega_hover_rad_s=omega_hover,
        thrust_max_per_rotor_N=t_max,
        thrust_to_weight=tw,
        motor_time_constant_s=float(cfg.motor_time_constant_s),
        drag_lin_B_n_s_m=_frozen(np.array([cfg.drag_lin_xy_n_s_m, cfg.drag_lin_xy_n_s_m, cfg.drag_lin_z_n_s_m])),
        drag_quad_B_n_s2_m2=_frozen(
            np.array([cfg.drag_quad_xy_n_s2_m2, cfg.drag_quad_xy_n_s2_m2, cfg.drag_quad_z_n_s2_m2])
        ),
        arm_length_m=float(L),
        rotor_height_m=float(zr),
        body_size_m=_frozen(size),
        body_center_B_m=_frozen(center),
        body_mass_kg=float(m_box),
        deck_diameter_m=float(cfg.deck_diameter_m),
        deck_height_m=float(cfg.deck_height_m),
        deck_mass_kg=float(m_deck),
    )


def carrier_params(rigid: RigidConfig) -> VehicleParams:
    """Parameters of the carrier hexarotor from the ``rigid`` section."""
    return vehicle_params(
        rigid.carrier, name="carrier", air_density_kg_m3=rigid.air_density_kg_m3, gravity_m_s2=rigid.gravity_m_s2
    )


def child_params(rigid: RigidConfig) -> VehicleParams:
    """Parameters of the child quadrotor from the ``rigid`` section."""
    return vehicle_params(
        rigid.child, name="child", air_density_kg_m3=rigid.air_density_kg_m3, gravity_m_s2=rigid.gravity_m_s2
    )


# --------------------------------------------------------------------------- per-step physics (batched; numba kernels)


def motor_lag_step(
    omega_rad_s: np.ndarray, omega_cmd_rad_s: np.ndarray, params: VehicleParams, dt_s: float
) -> np.ndarray:
    """One step of the first-order rotor-speed lag, exact for a command held over ``dt_s``.

    The command is clipped to ``[omega_min, omega_max]`` first. Shapes ``(N, n_rotors)``.
    """
    omega = kn.rows(omega_rad_s, -1, params.n_rotors)
    cmd = kn.rows(omega_cmd_rad_s, omega.shape[0], params.n_rotors)
    out = np.empty_like(omega)
    alpha = 1.0 - math.exp(-dt_s / params.motor_time_constant_s)
    kn.motor_lag_kernel(omega, cmd, params.omega_min_rad_s, params.omega_max_rad_s, alpha, out)
    return out.reshape(np.shape(omega_rad_s))


def rotor_wrench_B(params: VehicleParams, omega_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total rotor force and torque about the CoM in the body frame, ``(N, 3)`` each.

    Per rotor: thrust ``k_f ω²`` along +z_B at its hub (moment ``r x f``) and reaction
    torque ``-spin k_m ω²`` about z_B. Rotor-inertia (gyroscopic, spin-up) torques are
    neglected.
    """
    omega = kn.rows(omega_rad_s, -1, params.n_rotors)
    force = np.empty((omega.shape[0], 3))
    torque = np.empty((omega.shape[0], 3))
    pos, spin = np.array(params.rotor_pos_B_m), np.array(params.rotor_spin)  # writable copies for the kernel
    kn.rotor_wrench_kernel(omega, params.k_f_N_per_rad2_s2, params.k_m_Nm_per_rad2_s2, pos, spin, force, torque)
    return force, torque


def drag_force_B(params: VehicleParams, v_air_B_m_s: np.ndarray) -> np.ndarray:
    """Body drag ``-(c_lin v + c_quad |v| v)`` per body axis, for the air-relative velocity in body axes."""
    v = kn.rows(v_air_B_m_s, -1, 3)
    out = np.empty_like(v)
    kn.drag_kernel(v, np.concatenate([params.drag_lin_B_n_s_m, params.drag_quad_B_n_s2_m2]), out)
    return out.reshape(np.shape(v_air_B_m_s))
