"""The ``rigid`` config section: paper defaults, validation, consistency with the root config."""

from __future__ import annotations

import dataclasses

import pytest

from skydock.config_base import CHOICE, SEC_HW, iter_params
from skydock.errors import ConfigError
from skydock.sim.rigid.config import (
    INCH_M,
    CarrierControlConfig,
    CarrierVehicleConfig,
    ChildControlConfig,
    ChildVehicleConfig,
    RigidConfig,
)


def test_paper_hardware_defaults() -> None:
    cfg = RigidConfig()
    assert (cfg.carrier.mass_kg, cfg.child.mass_kg) == (14.0, 1.9)
    assert (cfg.carrier.airframe, cfg.carrier.n_rotors) == ("hexa_x", 6)
    assert (cfg.child.airframe, cfg.child.n_rotors) == ("quad_x", 4)
    assert (cfg.carrier.motor_kv_rpm_per_v, cfg.child.motor_kv_rpm_per_v) == (360.0, 920.0)
    assert (cfg.carrier.prop_diameter_in, cfg.carrier.prop_pitch_in) == (22.0, 6.0)
    assert (cfg.child.prop_diameter_in, cfg.child.prop_pitch_in) == (10.0, 4.5)
    assert cfg.carrier.deck_diameter_m == 0.95
    # the child's prop tips span the paper's ~0.75 m overall diameter
    overall = 2 * cfg.child.arm_length_m + cfg.child.prop_diameter_in * INCH_M
    assert overall == pytest.approx(0.75, abs=0.005)


def test_defaults_agree_with_root_vehicles_section() -> None:
    from skydock.config import VehiclesConfig

    root, cfg = VehiclesConfig(), RigidConfig()
    assert cfg.carrier.mass_kg == root.carrier_mass_kg
    assert cfg.child.mass_kg == root.child_mass_kg
    assert cfg.carrier.deck_diameter_m == root.deck_diameter_m


def test_every_leaf_documented_with_unit_and_source() -> None:
    for key, f, _ in iter_params(RigidConfig()):
        m = f.metadata
        assert m.get("unit"), key
        assert len(m.get("doc", "")) >= 10, key
        assert m.get("paper") in (CHOICE, SEC_HW, "Simulation environment and sensor models"), key
    paper_keys = {k for k, f, _ in iter_params(RigidConfig()) if f.metadata["paper"] == SEC_HW}
    assert {"carrier.mass_kg", "child.mass_kg", "carrier.motor_kv_rpm_per_v", "child.prop_diameter_in"} <= paper_keys


def test_each_vehicle_keeps_its_own_defaults() -> None:
    # A partial table must fall back to that vehicle's defaults, not the other's.
    assert CarrierVehicleConfig(battery_cells=12).mass_kg == 14.0
    assert ChildVehicleConfig(battery_cells=3).mass_kg == 1.9
    assert CarrierControlConfig(vel_p_xy=3.0).rate_max_yaw_deg_s == RigidConfig().control_carrier.rate_max_yaw_deg_s
    assert ChildControlConfig(vel_p_xy=3.0).att_p_rp == RigidConfig().control_child.att_p_rp


@pytest.mark.parametrize(
    ("cls", "kwargs", "key"),
    [
        (CarrierVehicleConfig, {"mass_kg": -1.0}, "rigid.carrier.mass_kg"),
        (ChildVehicleConfig, {"loaded_speed_fraction": 1.5}, "rigid.child.loaded_speed_fraction"),
        (ChildVehicleConfig, {"airframe": "octa"}, "rigid.child.airframe"),
        (ChildVehicleConfig, {"battery_cells": 4.0}, "rigid.child.battery_cells"),
        (CarrierControlConfig, {"tilt_max_deg": 95.0}, "rigid.control_carrier.tilt_max_deg"),
        (ChildControlConfig, {"acc_down_max_m_s2": 12.0}, "rigid.control_child.acc_down_max_m_s2"),
        (RigidConfig, {"gravity_m_s2": float("nan")}, "rigid.gravity_m_s2"),
    ],
)
def test_bad_values_name_the_key(cls: type, kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        cls(**kwargs)


def test_cross_checks() -> None:
    with pytest.raises(ConfigError, match=r"rigid\.carrier\.arm_length_m.*overlap"):
        CarrierVehicleConfig(arm_length_m=0.5)  # hexa neighbours 0.5 m apart, 0.559 m props
    with pytest.raises(ConfigError, match=r"rigid\.child\.mass_kg"):
        ChildVehicleConfig(mass_kg=0.4)  # less than motors + arms


def test_frozen() -> None:
    cfg = RigidConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.child.mass_kg = 2.0  # type: ignore[misc]
