"""Vehicle parameters: rotor coefficients from the propeller data, hover, geometry, inertia, sign conventions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from skydock.sim.rigid.config import ChildVehicleConfig
from skydock.sim.rigid.vehicles import (
    ROTOR_LAYOUTS,
    drag_force_B,
    motor_lag_step,
    rotor_coefficients,
    rotor_wrench_B,
    vehicle_params,
)

from ._rigid_helpers import RIGID, VEHICLES

DOC = Path(__file__).resolve().parents[3] / "docs" / "flight_control.md"

# The numbers documented in docs/flight_control.md (4 significant digits).
DOCUMENTED = {
    "carrier": {
        "k_f_N_per_rad2_s2": 2.874e-4,
        "k_m_Nm_per_rad2_s2": 9.687e-6,
        "omega_max_rad_s": 418.5,
        "omega_hover_rad_s": 282.2,
        "thrust_to_weight": 2.200,
        "Ixx_kg_m2": 1.049,
        "Iyy_kg_m2": 1.049,
        "Izz_kg_m2": 1.750,
    },
    "child": {
        "k_f_N_per_rad2_s2": 1.421e-5,
        "k_m_Nm_per_rad2_s2": 2.350e-7,
        "omega_max_rad_s": 884.0,
        "omega_hover_rad_s": 572.6,
        "thrust_to_weight": 2.384,
        "Ixx_kg_m2": 0.01717,
        "Iyy_kg_m2": 0.01925,
        "Izz_kg_m2": 0.03200,
    },
}


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_derived_numbers_match_documentation(name: str) -> None:
    summary = VEHICLES[name][0].summary()
    for key, value in DOCUMENTED[name].items():
        assert summary[key] == pytest.approx(value, rel=1e-3), key


def test_documented_numbers_appear_in_docs() -> None:
    text = DOC.read_text(encoding="utf-8")
    for values in DOCUMENTED.values():
        for v in values.values():
            s = f"{v:.3e}" if abs(v) < 1e-3 else f"{v:.4g}"
            mantissa = s.split("e")[0]
            assert mantissa in text, f"{s} not in {DOC.name}"


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_rotor_coefficients_from_propeller_definition(name: str) -> None:
    p = VEHICLES[name][0]
    # T = C_T rho n^2 D^4 and Q = C_P/(2 pi) rho n^2 D^5 at 50 rev/s, straight from the definitions.
    n_rev_s = 50.0
    omega = 2.0 * math.pi * n_rev_s
    thrust = p.thrust_coefficient * p.air_density_kg_m3 * n_rev_s**2 * p.prop_diameter_m**4
    torque = p.power_coefficient / (2.0 * math.pi) * p.air_density_kg_m3 * n_rev_s**2 * p.prop_diameter_m**5
    assert p.k_f_N_per_rad2_s2 * omega**2 == pytest.approx(thrust, rel=1e-12)
    assert p.k_m_Nm_per_rad2_s2 * omega**2 == pytest.approx(torque, rel=1e-12)
    # the same through the helper
    k_f, k_m = rotor_coefficients(p.thrust_coefficient, p.power_coefficient, p.prop_diameter_m, 1.225)
    assert (k_f, k_m) == (p.k_f_N_per_rad2_s2, p.k_m_Nm_per_rad2_s2)
    # torque-to-thrust ratio k_m/k_f = (C_P/C_T) D / (2 pi): 1.7 cm (10 in) and 3.4 cm (22 in)
    assert 0.01 < p.k_m_Nm_per_rad2_s2 / p.k_f_N_per_rad2_s2 < 0.05


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_hover_and_margin(name: str) -> None:
    p = VEHICLES[name][0]
    omega = np.full((1, p.n_rotors), p.omega_hover_rad_s)
    f_B, tau_B = rotor_wrench_B(p, omega)
    assert f_B[0, 2] == pytest.approx(p.weight_N, rel=0.01)
    assert f_B[0, 2] == pytest.approx(p.weight_N, rel=1e-12)
    np.testing.assert_allclose(tau_B, 0.0, atol=1e-12 * p.weight_N)
    assert 1.8 <= p.thrust_to_weight <= 3.0  # hover with margin, not a racer
    assert p.omega_min_rad_s < p.omega_hover_rad_s < 0.8 * p.omega_max_rad_s
    # omega_max = KV x cells x 3.7 V x loaded fraction
    cfg = ChildVehicleConfig() if name == "child" else None
    if cfg is not None:
        rpm = cfg.motor_kv_rpm_per_v * cfg.battery_cells * cfg.cell_voltage_v * cfg.loaded_speed_fraction
        assert p.omega_max_rad_s == pytest.approx(rpm * 2 * math.pi / 60)


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_geometry_px4_layout(name: str) -> None:
    p = VEHICLES[name][0]
    pos, spin = p.rotor_pos_B_m, p.rotor_spin
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2], axis=1), p.arm_length_m)
    np.testing.assert_allclose(pos.sum(axis=0)[:2], 0.0, atol=1e-12)
    assert spin.sum() == 0  # yaw balanced
    # neighbours around the circle spin in opposite directions
    order = np.argsort(np.arctan2(pos[:, 1], pos[:, 0]))
    assert np.all(spin[order] * np.roll(spin[order], 1) < 0)
    if name == "child":
        # PX4 Quad X: motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW (FLU: y left)
        assert np.all(np.sign(pos[:, :2]) == [[1, -1], [-1, 1], [1, 1], [-1, -1]])
        assert list(spin) == [1, 1, -1, -1]
    else:
        # PX4 Hexa X: motor 1 right CW, 2 left CCW
        np.testing.assert_allclose(pos[0, :2], [0.0, -p.arm_length_m], atol=1e-12)
        np.testing.assert_allclose(pos[1, :2], [0.0, p.arm_length_m], atol=1e-12)
        assert list(spin) == [-1, 1, -1, 1, 1, -1]
    assert len(ROTOR_LAYOUTS[p.airframe]) == p.n_rotors


@pytest.mark.parametrize("name", ["carrier", "child"])
def test_inertia_from_geometry(name: str) -> None:
    p = VEHICLES[name][0]
    J = p.inertia_B_kg_m2
    np.testing.assert_allclose(J, J.T)
    np.testing.assert_allclose(J - np.diag(np.diag(J)), 0.0, atol=1e-12)  # symmetric layouts: principal axes
    ev = np.linalg.eigvalsh(J)
    assert np.all(ev > 0)
    assert ev[2] <= ev[0] + ev[1]  # triangle inequality of a physical body
    assert J[2, 2] > max(J[0, 0], J[1, 1])  # flat vehicle: yaw inertia largest
    # radius of gyration between the box and the arm tip
    k_xx = math.sqrt(J[0, 0] / p.mass_kg)
    assert 0.05 < k_xx < p.arm_length_m
    # centre of mass at the body origin: the box centre balances rotors, arms and deck
    cfg = getattr(RIGID, name)
    moment = (
        p.body_mass_kg * p.body_center_B_m[2]
        + p.n_rotors * (cfg.motor_mass_kg + cfg.arm_mass_kg) * p.rotor_height_m
        + p.deck_mass_kg * p.deck_height_m
    )
    assert moment == pytest.approx(0.0, abs=1e-12)
    assert p.body_mass_kg + p.n_rotors * (cfg.motor_mass_kg + cfg.arm_mass_kg) + p.deck_mass_kg == pytest.approx(
        p.mass_kg
    )


def test_point_mass_limit_of_inertia() -> None:
    # All mass in the motors (tiny box, massless arms): J_zz -> m L^2, J_xx -> m L^2 / 2.
    cfg = ChildVehicleConfig(
        mass_kg=1.0, motor_mass_kg=0.2499, arm_mass_kg=0.0, body_size_x_m=0.01, body_size_y_m=0.01,
        body_size_z_m=0.01, rotor_height_m=0.0,
    )  # fmt: skip
    p = vehicle_params(cfg)
    L = cfg.arm_length_m
    assert p.inertia_B_kg_m2[2, 2] == pytest.approx(0.9996 * L**2, rel=1e-3)
    assert p.inertia_B_kg_m2[0, 0] == pytest.approx(0.9996 * L**2 / 2, rel=1e-3)


def test_rotor_wrench_signs() -> None:
    p = VEHICLES["child"][0]
    base = np.full((1, 4), p.omega_hover_rad_s)
    # motors 1 (front-right) and 3 (front-left) faster: nose up, which is -tau_y in FLU
    w = base.copy()
    w[0, [0, 2]] *= 1.05
    _, tau = rotor_wrench_B(p, w)
    assert tau[0, 1] < 0 and abs(tau[0, 0]) < 1e-12
    # right-side motors (1 and 4) faster: right side up, which is -tau_x (FLU +roll puts the right side down)
    w = base.copy()
    w[0, [0, 3]] *= 1.05
    _, tau = rotor_wrench_B(p, w)
    assert tau[0, 0] < 0
    # CCW rotors (1, 2) faster: the body is pushed clockwise seen from above, -tau_z
    w = base.copy()
    w[0, [0, 1]] *= 1.05
    _, tau = rotor_wrench_B(p, w)
    assert tau[0, 2] < 0 and abs(tau[0, 0]) < 1e-9 and abs(tau[0, 1]) < 1e-9


def test_motor_lag_and_drag() -> None:
    p = VEHICLES["carrier"][0]
    w0 = np.full((2, 6), p.omega_hover_rad_s)
    cmd = np.full((2, 6), p.omega_max_rad_s * 2)  # clipped to omega_max
    w = w0
    for _ in range(25):  # 0.1 s
        w = motor_lag_step(w, cmd, p, 0.004)
    frac = (w - w0) / (p.omega_max_rad_s - w0)
    np.testing.assert_allclose(frac, 1 - math.exp(-0.1 / p.motor_time_constant_s), rtol=1e-9)
    v_B = np.array([[1.0, -2.0, 0.5]])
    f = drag_force_B(p, v_B)
    assert np.all(np.sign(f) == -np.sign(v_B))
    assert f[0, 0] == pytest.approx(-(p.drag_lin_B_n_s_m[0] + p.drag_quad_B_n_s2_m2[0]))


def test_params_are_read_only() -> None:
    p = VEHICLES["child"][0]
    with pytest.raises(ValueError):
        p.inertia_B_kg_m2[0, 0] = 1.0
