"""The sweep library: aliases, one-at-a-time points, common episodes, metrics.json and sweep.csv."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from skydock.config import SkydockConfig, load_config, to_dict
from skydock.config_base import get_value
from skydock.controllers.base import Controller
from skydock.controllers.registry import make_controller
from skydock.errors import SkydockError
from skydock.evaluation.campaign import EpisodeTable
from skydock.evaluation.sweep import (
    ALIASES,
    SCHEMA,
    UNSAFE_FROM_COLUMN,
    UNSAFE_FROM_CRASH,
    SweepParam,
    SweepPoint,
    build_grid,
    config_keys,
    resolve_param,
    run_sweep,
    sweep_csv,
    sweep_points,
    unsafe_contacts,
    value_label,
)
from skydock.sim.outcomes import Outcome

# A value of every alias that differs from the default config.
OFF_DEFAULT: dict[str, Any] = {
    "latency_steps": 3,
    "dropout": 0.4,
    "gust_std_n": 2.0,
    "wake_gain_n": 3.0,
    "time_limit_s": 7.0,
    "compensation": False,
    "gate": False,
    "blend": True,
}


def flat(cfg: SkydockConfig) -> dict[str, Any]:
    out: dict[str, Any] = {}

    def walk(d: Mapping[str, Any], prefix: str) -> None:
        for k, v in d.items():
            if isinstance(v, Mapping):
                walk(v, f"{prefix}{k}.")
            else:
                out[f"{prefix}{k}"] = v

    walk(to_dict(cfg), "")
    return out


@pytest.fixture(scope="module")
def base() -> SkydockConfig:
    # a resolved config that differs from the built-in defaults: the sweep must keep these
    return load_config(None, ["disturbances.gust.sigma_max_n=0.5", "sensors.marker.noise_sigma_m=0.02"])


@pytest.fixture(scope="module")
def resolved(base: SkydockConfig) -> dict[str, tuple[SweepParam, SkydockConfig]]:
    """Each alias (and one full key) at one value off the config, with its point config (built once)."""
    out = {}
    for name, value in [*OFF_DEFAULT.items(), ("sensors.range.dropout_prob", 0.3)]:
        p = resolve_param(name, [value], base)
        out[name] = (p, p.config_at(base, 0))
    return out


def test_default_grid_is_the_specified_one() -> None:
    # default_grid(cfg) resolves exactly these (31 config builds: too slow for the fast suite)
    assert list(ALIASES) == list(OFF_DEFAULT)
    assert [a.defaults for a in ALIASES.values()] == [
        (1, 2, 4, 6, 8),
        (0.0, 0.15, 0.3, 0.45, 0.6),
        (0.0, 0.75, 1.5, 2.25, 3.0),
        (0.5, 1.0, 2.0, 3.0, 4.0),
        (6.0, 9.0, 12.0, 16.0, 20.0),
        (False, True),
        (True, False),
        (False, True),
    ]
    grid = [SweepParam(a.name, a.keys, a.defaults, tuple(map(value_label, a.defaults))) for a in ALIASES.values()]
    assert len(sweep_points(grid)) == 5 * 5 + 3 * 2
    assert [p.categorical for p in grid] == [False] * 5 + [True] * 3
    assert grid[0].labels == ("1", "2", "4", "6", "8") and grid[-1].labels == ("false", "true")


@pytest.mark.parametrize("name", list(OFF_DEFAULT))
def test_aliases_set_all_their_keys(
    base: SkydockConfig, resolved: dict[str, tuple[SweepParam, SkydockConfig]], name: str
) -> None:
    p, cfg = resolved[name]
    assert p.alias and p.keys == ALIASES[name].keys
    for key in p.keys:
        assert get_value(cfg, key) == OFF_DEFAULT[name], key
    for key in ALIASES[name].zero_if_present:
        if key in config_keys(base):
            assert key in p.fixed and get_value(cfg, key) == 0
        else:
            assert key not in p.fixed


@pytest.mark.parametrize("name", [*OFF_DEFAULT, "sensors.range.dropout_prob"])
def test_one_at_a_time_other_values_stay_at_the_config(
    base: SkydockConfig, resolved: dict[str, tuple[SweepParam, SkydockConfig]], name: str
) -> None:
    p, cfg = resolved[name]
    before, after = flat(base), flat(cfg)
    changed = {k for k in before if before[k] != after[k]}
    assert changed <= set(p.keys) | set(p.fixed)
    assert after["disturbances.gust.sigma_max_n"] == (0.5 if name != "gust_std_n" else 2.0)
    assert after["sensors.marker.noise_sigma_m"] == 0.02


def test_pair_keys_are_set_in_one_validated_override(base: SkydockConfig) -> None:
    # 12 > the config's latency_max_steps (8): set one by one, the min <= max check would fail
    cfg = resolve_param("latency_steps", [12], base).config_at(base, 0)
    assert (cfg.sensors.marker.latency_min_steps, cfg.sensors.marker.latency_max_steps) == (12, 12)


def test_full_keys_values_as_the_config_holds_them(base: SkydockConfig) -> None:
    p = resolve_param("disturbances.gust.sigma_max_n", [0, 1], base)
    assert p.values == (0.0, 1.0) and all(isinstance(v, float) for v in p.values)
    assert p.labels == ("0", "1") and not p.alias and p.keys == ("disturbances.gust.sigma_max_n",)
    assert p.config_at(base, 1).disturbances.gust.sigma_max_n == 1.0
    # a different base config is not served from the kept configs
    other = load_config(None, ["sensors.marker.noise_sigma_m=0.03"])
    assert p.config_at(other, 1).sensors.marker.noise_sigma_m == 0.03
    assert SweepParam("disturbances.wake.direction", ("disturbances.wake.direction",), ("down", "up"), ()).categorical


@pytest.mark.parametrize(
    ("params", "needle"),
    [
        (["nope=1"], "aliases: latency_steps, dropout"),
        (["sensors.marker=1"], "unknown sweep parameter 'sensors.marker'"),
        (["dropuot=0.1"], "did you mean dropout"),
        (["dropout=1.5"], "sensors.marker.dropout_prob"),
        (["latency_steps=1.5"], "integer"),
        (["compensation=maybe"], "true or false"),
        (["dropout="], "no values"),
        (["dropout= , "], "no values"),
        (["dropout=0,,0.3"], "empty value"),
        (["dropout=0.1,0.10"], "given twice"),
        (["dropout=0", "dropout=0.3"], "given twice"),
        (["time_limit_s=6", "episode.time_limit_s=9"], "the same config keys"),
        (["dropout"], "KEY=V1,V2"),
        (["=0.1"], "KEY=V1,V2"),
    ],
)
def test_bad_params(base: SkydockConfig, params: list[str], needle: str) -> None:
    with pytest.raises(SkydockError) as exc:
        build_grid(params, base)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


class Recorder:
    """A controller factory that records the config each controller was built from."""

    def __init__(self) -> None:
        self.built: list[tuple[str, SkydockConfig]] = []

    def __call__(self, name: str, cfg: SkydockConfig) -> Controller:
        self.built.append((name, cfg))
        return make_controller(name, cfg)


@pytest.fixture(scope="module")
def tiny() -> tuple[dict[str, Any], Recorder, list[tuple[SweepPoint, SkydockConfig, dict[str, EpisodeTable]]]]:
    cfg = load_config(None, ["episode.time_limit_s=2", "autonomy.pd.kp_xy_1_s=1.7"])
    grid = build_grid(["autonomy.pd.kp_xy_1_s=0.5,2.5", "gate=false"], cfg)
    rec = Recorder()
    seen: list[tuple[SweepPoint, SkydockConfig, dict[str, EpisodeTable]]] = []
    metrics = run_sweep(
        cfg,
        grid,
        {"pd": "pd", "teacher": "teacher", "teacher_again": "teacher"},
        episodes=7,
        seed=5,
        batch=4,
        factory=rec,
        on_point=lambda pt, c, t: seen.append((pt, c, dict(t))),
    )
    return metrics, rec, seen


def test_controllers_are_built_from_the_point_config(tiny: Any) -> None:
    _, rec, seen = tiny
    assert len(rec.built) == 3 * 3
    gains = [cfg.autonomy.pd.kp_xy_1_s for name, cfg in rec.built if name == "pd"]
    assert gains == [0.5, 2.5, 1.7]  # the swept values, then the config's value at the gate point
    gates = [cfg.terminal.gate_enabled for name, cfg in rec.built if name == "teacher"]
    assert gates == [True, True, True, True, False, False]  # teacher and teacher_again
    assert [c.terminal.gate_enabled for _, c, _ in seen] == [True, True, False]
    assert [c.autonomy.pd.kp_xy_1_s for _, c, _ in seen] == [0.5, 2.5, 1.7]


def test_common_episodes_across_controllers_at_a_point(tiny: Any) -> None:
    metrics, _, seen = tiny
    for (_, _, tables), r in zip(seen, metrics["points"]):
        ref = tables["pd"]
        for t in tables.values():
            assert np.array_equal(t["initial_radius_m"], ref["initial_radius_m"])
            assert np.array_equal(t["initial_height_m"], ref["initial_height_m"])
            assert t.meta["batch_sizes"] == ref.meta["batch_sizes"] == metrics["batch_sizes"]
        assert len({c["episode_digest"] for c in r["controllers"].values()}) == 1
        # the same controller under two names: the same episodes give the same outcomes
        assert np.array_equal(tables["teacher"]["outcome"], tables["teacher_again"]["outcome"])


def test_metrics_schema(tiny: Any) -> None:
    m, _, _ = tiny
    assert m["schema"] == SCHEMA == "skydock-sweep/1"
    assert (m["world"], m["episodes"], m["seed"], m["seed_space_name"], m["batch"]) == ("terminal", 7, 5, "eval", 4)
    assert m["batch_sizes"] == [4, 3]
    assert m["controllers"] == ["pd", "teacher", "teacher_again"]
    assert m["controller_kinds"]["teacher_again"] == "teacher"
    assert [g["param"] for g in m["grid"]] == ["autonomy.pd.kp_xy_1_s", "gate"]
    g0 = m["grid"][0]
    assert g0["values"] == [0.5, 2.5] and g0["labels"] == ["0.5", "2.5"] and not g0["alias"]
    assert g0["config_values"] == {"autonomy.pd.kp_xy_1_s": 1.7}
    assert m["grid"][1]["keys"] == ["terminal.gate_enabled", "rigid_world.gate_enabled"]
    assert m["n_points"] == len(m["points"]) == 3 and m["total_episodes"] == 3 * 3 * 7
    t = m["timing"]  # wall-clock times apart from the results (timing.json)
    assert t["sweep_wall_s"] > 0 and t["episodes_per_s"] > 0 and len(t["points_wall_s"]) == 3
    assert m["unsafe_contact_source"] in (UNSAFE_FROM_COLUMN, UNSAFE_FROM_CRASH)
    labels = {o.label for o in Outcome}
    for r in m["points"]:
        assert set(r) >= {"param", "value", "label", "overrides", "max_steps", "controllers"}
        assert r["max_steps"] == 40  # 2 s at 50 ms
        for c in r["controllers"].values():
            assert c["episodes"] == 7 and set(c["outcomes"]) == labels and sum(c["outcomes"].values()) == 7
            assert c["successes"] == c["outcomes"]["success"]
            lo, hi = c["success_ci95"]
            assert 0.0 <= lo <= c["success_rate"] <= hi <= 1.0
            assert 0 <= c["unsafe_contacts"] <= 7
            if c["unsafe_contact_source"] == UNSAFE_FROM_CRASH:
                assert c["unsafe_contacts"] == c["outcomes"]["crash"]
    assert m["points"][2]["overrides"] == {"terminal.gate_enabled": False, "rigid_world.gate_enabled": False}


def test_sweep_csv_has_one_row_per_param_value_controller(tiny: Any) -> None:
    m, _, _ = tiny
    rows = list(csv.DictReader(io.StringIO(sweep_csv(m))))
    assert len(rows) == 3 * 3
    assert [(r["param"], r["value"], r["controller"]) for r in rows[:4]] == [
        ("autonomy.pd.kp_xy_1_s", "0.5", "pd"),
        ("autonomy.pd.kp_xy_1_s", "0.5", "teacher"),
        ("autonomy.pd.kp_xy_1_s", "0.5", "teacher_again"),
        ("autonomy.pd.kp_xy_1_s", "2.5", "pd"),
    ]
    assert rows[-1]["value"] == "false"
    for r, c in zip(rows, [c for p in m["points"] for c in p["controllers"].values()]):
        assert int(r["successes"]) == c["successes"] and int(r["unsafe_contacts"]) == c["unsafe_contacts"]
        assert sum(int(r[f"outcome_{o.label}"]) for o in Outcome) == int(r["episodes"]) == 7
        assert float(r["success_ci95_lo"]) <= float(r["success_rate"]) <= float(r["success_ci95_hi"])


def test_unsafe_contacts_from_the_column_or_crashes() -> None:
    outcome = np.array([int(Outcome.SUCCESS), int(Outcome.CRASH), int(Outcome.CRASH), int(Outcome.GATE_TIMEOUT)])
    assert unsafe_contacts({"outcome": outcome}) == (2, UNSAFE_FROM_CRASH)
    # the column adds a docked episode whose first contact was hard (MuJoCo); crashes always count
    column = np.array([1.0, 1.0, 0.0, np.nan])
    assert unsafe_contacts({"outcome": outcome, "unsafe_contact": column}) == (3, UNSAFE_FROM_COLUMN)


def test_bad_episodes_and_controllers(base: SkydockConfig) -> None:
    grid = build_grid(["dropout=0"], base)
    with pytest.raises(SkydockError, match="--episodes"):
        run_sweep(base, grid, ["pd"], episodes=0)
    with pytest.raises(SkydockError, match="no controllers"):
        run_sweep(base, grid, [], episodes=1)
