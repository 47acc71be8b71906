"""Config tree: paper defaults, TOML round trip, overrides, one-line validation errors, parameter reference."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skydock.config import (
    _CROSS_CHECKS,
    _FAILURE_LIMITS,
    _STRICTLY_INSIDE,
    SkydockConfig,
    get_value,
    iter_params,
    load_config,
    parameter_reference,
    to_dict,
    to_toml,
    with_overrides,
)
from skydock.config_base import derived_from
from skydock.errors import ConfigError, SkydockError
from skydock.fieldlog.config import _PAIRS as FIELDLOG_PAIRS

PAPER_DEFAULTS: dict[str, Any] = {
    # timing: 4 ms physics, 50 ms control
    "timing.physics_dt_s": 0.004,
    "timing.control_dt_s": 0.05,
    # hardware
    "vehicles.carrier_mass_kg": 14.0,
    "vehicles.child_mass_kg": 1.9,
    "vehicles.deck_diameter_m": 0.95,
    "vehicles.child_diameter_m": 0.75,
    # sensors
    "sensors.rtk.sigma_horizontal_m": 0.02,
    "sensors.rtk.sigma_vertical_m": 0.04,
    "sensors.marker.latency_min_steps": 1,
    "sensors.marker.latency_max_steps": 8,
    "sensors.marker.dropout_prob": 0.15,
    "sensors.marker.noise_sigma_m": 0.015,
    "sensors.marker.bias_walk_sigma_m_s": 0.005,
    "sensors.marker.frame_rate_max_hz": 30.0,
    "sensors.range.noise_sigma_m": 0.02,
    "sensors.range.dropout_prob": 0.04,
    # disturbances
    "disturbances.wake.sigma_r_m": 0.40,
    "disturbances.wake.h0_m": 0.60,
    "disturbances.wake.k_dw_min_n": 0.5,
    "disturbances.wake.k_dw_max_n": 2.0,
    "disturbances.gust.sigma_max_n": 1.5,
    # initial conditions at full difficulty
    "initial.planar_radius_min_m": 0.30,
    "initial.planar_radius_max_m": 1.80,
    "initial.height_min_m": 1.50,
    "initial.height_max_m": 3.50,
    "initial.velocity_sigma_m_s": 0.15,
    "initial.time_constant_min_s": 0.16,
    "initial.time_constant_max_s": 0.32,
    "carrier.deck_velocity_max_m_s": 0.50,
    "curriculum.ramp_fraction": 0.45,
    # reward
    "reward.planar_error": 1.50,
    "reward.planar_speed": 0.32,
    "reward.height_error": 0.30,
    "reward.action_effort": 0.018,
    "reward.closing_rate": 0.30,
    "reward.visibility": 0.08,
    "reward.success_bonus": 35.0,
    # success envelope
    "success.planar_radius_max_m": 0.16,
    "success.planar_speed_max_m_s": 0.28,
    "success.vertical_speed_max_m_s": 0.35,
    # safety gate
    "autonomy.gate.r_gate_m": 0.20,
    "autonomy.gate.tau_max_s": 0.60,
    "autonomy.gate.tilt_max_deg": 8.0,
    "autonomy.gate.vz_max_m_s": 0.35,
    "autonomy.gate.vxy_max_m_s": 0.30,
    "autonomy.gate.dwell_s": 0.30,
    "autonomy.blend.policy_weight": 0.85,
    # action scale diag(1.5, 1.5, 1.0)
    "autonomy.action.scale_xy_m_s": 1.5,
    "autonomy.action.scale_z_m_s": 1.0,
}

# The config keys (derived leaves, copies of another key, are not keys).
PARAMS = [(k, f, v) for k, f, v in iter_params(SkydockConfig()) if derived_from(f) is None]
DERIVED = {k: derived_from(f) for k, f, _ in iter_params(SkydockConfig()) if derived_from(f) is not None}
NUMERIC = [(k, f) for k, f, v in PARAMS if not isinstance(v, (bool, str))]


def one_line(exc: pytest.ExceptionInfo[ConfigError]) -> str:
    """The error message, asserted to be a single non-empty line."""
    msg = str(exc.value)
    assert msg and "\n" not in msg, msg
    return msg


# ----------------------------------------------------------------------------- defaults


@pytest.mark.parametrize(("key", "value"), sorted(PAPER_DEFAULTS.items()))
def test_default_equals_paper(key: str, value: Any) -> None:
    """Each spot-checked default equals the number in the paper (same type too: ints stay ints)."""
    got = get_value(SkydockConfig(), key)
    assert got == value
    assert type(got) is type(value)


def test_gate_and_sim_switches_default_on() -> None:
    """The gate supervises descent by default; the 85/15 blend is only for the rigid-body transfer."""
    cfg = SkydockConfig()
    assert cfg.terminal.gate_enabled is True
    assert cfg.terminal.use_blend is False
    assert cfg.disturbances.wake.direction in ("down", "up")


def test_every_parameter_has_unit_doc_and_a_valid_default() -> None:
    """Each leaf has a unit and a description; numeric defaults lie in their declared range."""
    for key, f, value in PARAMS:
        m = f.metadata
        assert m.get("unit"), key
        assert m.get("doc"), key
        if key in dict(NUMERIC):
            assert m["lo"] is not None and m["hi"] is not None, key
            assert m["lo"] <= value <= m["hi"], key


def test_config_is_frozen() -> None:
    """Config instances are immutable."""
    cfg = SkydockConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sensors.marker.dropout_prob = 0.2  # type: ignore[misc]


# ----------------------------------------------------------------------------- TOML and overrides


def test_toml_round_trip_defaults(tmp_path: Path) -> None:
    """to_toml then load_config gives back an equal config."""
    path = tmp_path / "cfg.toml"
    path.write_text(to_toml(SkydockConfig()), encoding="utf-8")
    assert load_config(path) == SkydockConfig()


def random_valid_overrides(seed: int) -> dict[str, Any]:
    """Random in-range values for every numeric parameter (min <= max pairs kept), and flipped booleans."""
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    coupled = {"vehicles.carrier_mass_kg", "vehicles.child_mass_kg"}  # must exceed the rigid mass breakdown
    for key, f, value in PARAMS:
        if key.startswith("rigid.") or key in coupled:
            continue  # physically coupled (masses, propeller spacing): covered by tests/sim/rigid
        m = f.metadata
        if isinstance(value, bool):
            out[key] = not value
        elif isinstance(value, str):
            out[key] = m["choices"][-1] if m.get("choices") else value
        elif isinstance(value, int):
            out[key] = int(rng.integers(m["lo"], min(m["hi"], 10**6) + 1))
        else:
            out[key] = float(rng.uniform(m["lo"], m["hi"]))
    for lo_key, hi_key in _CROSS_CHECKS:
        a, b = sorted((out[lo_key], out[hi_key]))
        out[lo_key], out[hi_key] = a, b
    for lo_key, hi_key in FIELDLOG_PAIRS:  # strict: lo < hi
        lo_k, hi_k = f"fieldlog.{lo_key}", f"fieldlog.{hi_key}"
        a, b = sorted((out[lo_k], out[hi_k]))
        out[lo_k], out[hi_k] = a, (b if b > a else a + 1.0)
    for in_key, env_key in _STRICTLY_INSIDE:  # the gate's contact limits inside the capture envelope
        out[in_key] = max(float(rng.uniform(0.1, 0.9)) * out[env_key], 0.011)
        out[env_key] = max(out[env_key], out[in_key] * 1.01)
    for a_key, b_key in _FAILURE_LIMITS:  # the failure classes' touchdown limits are the envelope's
        out[a_key] = out[b_key]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_toml_round_trip_random_values(tmp_path: Path, seed: int) -> None:
    """A config with random (awkward float) values survives to_toml -> load_config exactly."""
    cfg = with_overrides(SkydockConfig(), random_valid_overrides(seed))
    assert cfg != SkydockConfig()
    path = tmp_path / "cfg.toml"
    path.write_text(to_toml(cfg), encoding="utf-8")
    back = load_config(path)
    assert back == cfg
    assert to_dict(back) == to_dict(cfg)


def test_partial_toml_keeps_other_defaults(tmp_path: Path) -> None:
    """A TOML file with a few keys changes only those; an int in a float field is accepted as float."""
    path = tmp_path / "cfg.toml"
    path.write_text("[sensors.marker]\ndropout_prob = 0.2\n\n[vehicles]\nchild_mass_kg = 2\n", encoding="utf-8")
    cfg = load_config(path)
    assert cfg.sensors.marker.dropout_prob == 0.2
    assert cfg.vehicles.child_mass_kg == 2.0 and isinstance(cfg.vehicles.child_mass_kg, float)
    assert cfg.sensors.marker.noise_sigma_m == 0.015
    back = {"sensors.marker.dropout_prob": 0.15, "vehicles.child_mass_kg": 1.9}
    assert with_overrides(cfg, back) == SkydockConfig()


def test_overrides_apply_after_the_file(tmp_path: Path) -> None:
    """Command-line overrides win over the file; values parse as TOML scalars."""
    path = tmp_path / "cfg.toml"
    path.write_text("[sensors.marker]\ndropout_prob = 0.2\nlatency_max_steps = 4\n", encoding="utf-8")
    cfg = load_config(
        path,
        [
            "sensors.marker.dropout_prob=0.3",
            "terminal.use_blend=true",
            'disturbances.wake.direction="up"',
            "autonomy.gate.dwell_s = 0.5",
        ],
    )
    assert cfg.sensors.marker.dropout_prob == 0.3
    assert cfg.sensors.marker.latency_max_steps == 4
    assert cfg.terminal.use_blend is True
    assert cfg.disturbances.wake.direction == "up"
    assert cfg.autonomy.gate.dwell_s == 0.5


def test_bare_string_override() -> None:
    """An unquoted string override is taken as a string."""
    assert load_config(None, ["disturbances.wake.direction=up"]).disturbances.wake.direction == "up"


def test_with_overrides_returns_a_validated_copy() -> None:
    """with_overrides leaves the original untouched and validates the new value."""
    base = SkydockConfig()
    new = with_overrides(base, {"autonomy.gate.r_gate_m": 0.25})
    assert new.autonomy.gate.r_gate_m == 0.25
    assert base.autonomy.gate.r_gate_m == 0.20
    with pytest.raises(ConfigError):
        with_overrides(base, {"autonomy.gate.r_gate_m": -1.0})


def test_range_endpoints_are_allowed_and_min_equal_max_is_allowed() -> None:
    """Ranges are closed, and min == max is a valid degenerate range."""
    cfg = load_config(None, ["sensors.marker.dropout_prob=1.0", "sensors.marker.latency_min_steps=8"])
    assert cfg.sensors.marker.dropout_prob == 1.0
    assert cfg.sensors.marker.latency_min_steps == cfg.sensors.marker.latency_max_steps == 8
    assert load_config(None, ["sensors.marker.dropout_prob=0"]).sensors.marker.dropout_prob == 0.0


# ----------------------------------------------------------------------------- errors


def test_config_error_is_a_user_error_with_exit_code_2() -> None:
    """ConfigError is a SkydockError, whose exit code is 2."""
    assert issubclass(ConfigError, SkydockError)
    assert ConfigError.exit_code == 2


@pytest.mark.parametrize(
    ("item", "named"),
    [
        ("sensors.marker.dropout=0.2", "sensors.marker.dropout"),
        ("sensor.marker.dropout_prob=0.2", "sensor"),
        ("timing.dt=0.1", "timing.dt"),
        ("autonomy.gate.r_gate_m.x=1", "autonomy.gate.r_gate_m"),
    ],
)
def test_unknown_key_is_named(item: str, named: str) -> None:
    """An unknown (or too deep) key raises ConfigError on one line that names the first wrong dotted key."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, [item])
    assert named in one_line(exc)


def test_unknown_key_lists_allowed_keys() -> None:
    """The unknown-key message lists the keys allowed at that level."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, ["sensors.marker.dropout=0.2"])
    msg = one_line(exc)
    assert "dropout_prob" in msg and "latency_max_steps" in msg


def test_unknown_key_in_toml_file(tmp_path: Path) -> None:
    """Unknown keys in a TOML file are reported with their dotted path."""
    path = tmp_path / "cfg.toml"
    path.write_text("[sensors.rtk]\nsigma_h = 0.1\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    assert "sensors.rtk.sigma_h" in one_line(exc)


def range_text(lo: float, hi: float) -> str:
    """The allowed range as the message writes it."""
    return f"[{lo}, {hi}]"


@pytest.mark.parametrize(("key", "field"), NUMERIC, ids=[k for k, _ in NUMERIC])
def test_out_of_range_every_numeric_parameter(key: str, field: dataclasses.Field[Any]) -> None:
    """Above hi and below lo each raise ConfigError naming the key, the value and the allowed range."""
    lo, hi = field.metadata["lo"], field.metadata["hi"]
    is_int = isinstance(get_value(SkydockConfig(), key), int)
    assert lo is not None and hi is not None, f"{key} has no declared range"
    for bad in (hi * 2 + 1, lo - 1):
        text = str(int(bad)) if is_int else repr(float(bad))
        with pytest.raises(ConfigError) as exc:
            load_config(None, [f"{key}={text}"])
        msg = one_line(exc)
        assert key in msg
        assert text in msg
        assert range_text(lo, hi) in msg


@pytest.mark.parametrize(
    ("item", "key", "shown", "allowed"),
    [
        ("sensors.marker.dropout_prob=true", "sensors.marker.dropout_prob", "True", "[0.0, 1.0]"),
        ('sensors.marker.dropout_prob="0.2"', "sensors.marker.dropout_prob", "'0.2'", "[0.0, 1.0]"),
        ("sensors.marker.dropout_prob=abc", "sensors.marker.dropout_prob", "'abc'", "[0.0, 1.0]"),
        ("sensors.marker.latency_max_steps=2.5", "sensors.marker.latency_max_steps", "2.5", "[0, 64]"),
        ("sensors.marker.latency_max_steps=true", "sensors.marker.latency_max_steps", "True", "[0, 64]"),
        ("terminal.use_blend=1", "terminal.use_blend", "1", "true or false"),
        ("disturbances.wake.direction=3", "disturbances.wake.direction", "3", "down, up"),
        ("disturbances.wake.direction=sideways", "disturbances.wake.direction", "'sideways'", "down, up"),
        ("autonomy.gate.r_gate_m=nan", "autonomy.gate.r_gate_m", "nan", "[0.0, 5.0]"),
        ("autonomy.gate.r_gate_m=inf", "autonomy.gate.r_gate_m", "inf", "[0.0, 5.0]"),
        ("autonomy.gate.r_gate_m=[0.1]", "autonomy.gate.r_gate_m", "[0.1]", "[0.0, 5.0]"),
    ],
)
def test_wrong_type_names_key_value_and_allowed(item: str, key: str, shown: str, allowed: str) -> None:
    """A value of the wrong type (or non-finite) raises ConfigError naming the key, the value and what is allowed."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, [item])
    msg = one_line(exc)
    assert key in msg and shown in msg and allowed in msg, msg


def test_section_given_a_scalar() -> None:
    """Assigning a scalar to a whole section is a one-line ConfigError naming it."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, ["sensors.marker=3"])
    assert "sensors.marker" in one_line(exc)


@pytest.mark.parametrize(("lo_key", "hi_key"), _CROSS_CHECKS)
def test_min_greater_than_max_raises(lo_key: str, hi_key: str) -> None:
    """Each min/max pair: min > max (both in range) raises ConfigError naming both keys and both values."""
    cfg = SkydockConfig()
    lo_val, hi_val = get_value(cfg, lo_key), get_value(cfg, hi_key)
    step = 1 if isinstance(hi_val, int) else 0.125
    fields = {k: f for k, f, _ in PARAMS}
    if hi_val + step <= fields[lo_key].metadata["hi"]:
        item, lo_val = f"{lo_key}={hi_val + step!r}", hi_val + step
    else:
        assert lo_val - step >= fields[hi_key].metadata["lo"]
        item, hi_val = f"{hi_key}={lo_val - step!r}", lo_val - step
    with pytest.raises(ConfigError) as exc:
        load_config(None, [item])
    msg = one_line(exc)
    assert lo_key in msg and hi_key in msg
    assert repr(lo_val) in msg and repr(hi_val) in msg


@pytest.mark.parametrize("item", ["sensors.marker.dropout_prob", "=0.2", " =1"])
def test_malformed_override(item: str) -> None:
    """An override without '=' or with an empty key is a one-line ConfigError quoting it."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, [item])
    assert item.strip() in one_line(exc) or repr(item) in one_line(exc)


def test_conflicting_overrides() -> None:
    """Setting a key and a sub-key of it is a one-line ConfigError."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, ["sensors.marker=1", "sensors.marker.dropout_prob=0.2"])
    one_line(exc)


def test_missing_and_invalid_toml_files(tmp_path: Path) -> None:
    """A missing file or invalid TOML is a one-line ConfigError naming the file."""
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / "nope.toml")
    assert "nope.toml" in one_line(exc)
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors\ndropout = = 1\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_config(bad)
    assert "bad.toml" in one_line(exc)


def test_non_utf8_toml_file_is_a_config_error(tmp_path: Path) -> None:
    """A config file that is not valid UTF-8 is a one-line ConfigError naming the file."""
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("# R\u00e9glages terrain\n[sensors.marker]\ndropout_prob = 0.2\n".encode("latin-1"))
    with pytest.raises(ConfigError) as exc:
        load_config(bad)
    assert "latin1.toml" in one_line(exc)


def test_direct_construction_is_validated() -> None:
    """Building the root config with an out-of-range section value raises ConfigError too."""
    marker = dataclasses.replace(SkydockConfig().sensors.marker, dropout_prob=1.5)
    sensors = dataclasses.replace(SkydockConfig().sensors, marker=marker)
    with pytest.raises(ConfigError) as exc:
        SkydockConfig(sensors=sensors)
    assert "sensors.marker.dropout_prob" in one_line(exc)


# ----------------------------------------------------------------------------- parameter reference


def parse_reference(text: str) -> dict[str, list[str]]:
    """Rows of the Markdown parameter table, keyed by the dotted parameter name."""
    rows: dict[str, list[str]] = {}
    for line in text.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            rows[cells[0].strip("`")] = cells
    return rows


def expected_default_text(value: Any) -> str:
    """A default as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def test_parameter_reference_lists_every_parameter_with_unit_default_range() -> None:
    """Every leaf parameter has exactly one row with its unit, default and allowed range."""
    rows = parse_reference(parameter_reference())
    assert set(rows) == {k for k, _, _ in PARAMS}
    assert len(rows) == len(PARAMS)
    for key, f, value in PARAMS:
        cells = rows[key]
        assert len(cells) == 6, cells
        m = f.metadata
        assert cells[1] == m["unit"], key
        assert cells[2] == f"`{expected_default_text(value)}`", key
        if m.get("choices"):
            assert cells[3] == "one of " + ", ".join(m["choices"]), key
        elif m["lo"] is not None:
            assert cells[3] == range_text(m["lo"], m["hi"]), key
        assert cells[5], key


def test_parameter_reference_shows_paper_sections() -> None:
    """Paper-sourced defaults cite their section; the others are marked as a choice."""
    rows = parse_reference(parameter_reference())
    assert rows["sensors.marker.dropout_prob"][4] == "Simulation environment and sensor models"
    assert rows["autonomy.gate.dwell_s"][4] == "Safety gate control"
    assert rows["sensors.marker.fov_half_angle_deg"][4] == "(choice)"


def test_parameter_reference_of_a_custom_config_shows_its_values() -> None:
    """parameter_reference(cfg) reports cfg's values as the defaults column."""
    cfg = load_config(None, ["sensors.marker.dropout_prob=0.25"])
    assert parse_reference(parameter_reference(cfg))["sensors.marker.dropout_prob"][2] == "`0.25`"


def test_physics_step_divides_control_step_as_in_the_paper() -> None:
    """50 ms control over 4 ms physics is the paper's 12.5 ratio and is accepted."""
    cfg = SkydockConfig()
    assert math.isclose(cfg.timing.control_dt_s / cfg.timing.physics_dt_s, 12.5)


# ----------------------------------------------------------------------------- one source for masses and deck


def test_rigid_masses_and_deck_are_derived_from_vehicles() -> None:
    """The rigid world's masses and deck are the vehicles section's, the only keys for them."""
    assert DERIVED == {
        "rigid.carrier.mass_kg": "vehicles.carrier_mass_kg",
        "rigid.child.mass_kg": "vehicles.child_mass_kg",
        "rigid.carrier.deck_diameter_m": "vehicles.deck_diameter_m",
    }
    cfg = load_config(
        None, ["vehicles.carrier_mass_kg=15.5", "vehicles.child_mass_kg=2.25", "vehicles.deck_diameter_m=1.2"]
    )
    assert (cfg.rigid.carrier.mass_kg, cfg.rigid.child.mass_kg, cfg.rigid.carrier.deck_diameter_m) == (15.5, 2.25, 1.2)
    assert cfg.rigid.child.deck_diameter_m == 0.0  # the child's (no deck) is its own key, untouched
    again = with_overrides(cfg, {"vehicles.child_mass_kg": 2.5})
    assert again.rigid.child.mass_kg == 2.5 and again.rigid.carrier.mass_kg == 15.5
    # dataclasses.replace re-derives too
    assert dataclasses.replace(cfg, vehicles=SkydockConfig().vehicles).rigid == SkydockConfig().rigid


@pytest.mark.parametrize("old_key", ["rigid.carrier.mass_kg", "rigid.child.mass_kg", "rigid.carrier.deck_diameter_m"])
def test_old_rigid_keys_are_refused_naming_the_new_key(tmp_path: Path, old_key: str) -> None:
    """A TOML file (or an override) that still sets a removed rigid key fails, naming the key to set instead."""
    section, name = old_key.rsplit(".", 1)
    path = tmp_path / "old.toml"
    path.write_text(f"[{section}]\n{name} = 2.0\n", encoding="utf-8")
    for load in (lambda: load_config(path), lambda: load_config(None, [f"{old_key}=2.0"])):
        with pytest.raises(ConfigError) as exc:
            load()
        msg = one_line(exc)
        assert old_key in msg and f"set {DERIVED[old_key]} instead" in msg


def test_derived_leaves_are_not_written_as_keys() -> None:
    """The resolved config.toml and to_dict hold the keys only; the reference names the derived values apart."""
    text = to_toml(SkydockConfig())
    carrier = text.split("[rigid.carrier]\n", 1)[1].split("\n\n", 1)[0]
    assert not any(line.startswith(("mass_kg =", "deck_diameter_m =")) for line in carrier.splitlines())
    assert "mass_kg" not in to_dict(SkydockConfig())["rigid"]["child"]
    ref = parameter_reference()
    assert "| `rigid.carrier.mass_kg` |" not in ref
    assert "`rigid.carrier.mass_kg` (from `vehicles.carrier_mass_kg`)" in ref


def test_vehicle_mass_below_the_rigid_mass_breakdown_names_the_vehicles_key() -> None:
    """A child lighter than its motors and arms (4 x (0.09 + 0.03) kg) is refused under vehicles.child_mass_kg."""
    with pytest.raises(ConfigError) as exc:
        load_config(None, ["vehicles.child_mass_kg=0.45"])
    msg = one_line(exc)
    assert msg.startswith("vehicles.child_mass_kg = 0.45") and "0.480 kg" in msg
