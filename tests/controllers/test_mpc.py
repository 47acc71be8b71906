"""The MPC baseline: its constraints, docking on easy episodes, the hold action on solver failure,
batch invariance, the registry and its shipped parameters, ``skydock tune-mpc`` and ``evaluate``."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skydock.autonomy.observation import E_HAT, OBS_DIM, TAU_V, V_C
from skydock.config import SkydockConfig, with_overrides
from skydock.controllers.mpc import HOLD_ACTION, MPCController
from skydock.controllers.mpc_config import MPCConfig
from skydock.controllers.registry import (
    CONTROLLER_NAMES,
    make_controller,
    mpc_config_from_file,
    resolve_mpc_params,
    shipped_mpc_params_path,
)
from skydock.errors import InputFileError
from skydock.learning.rollouts import run_episodes
from skydock.rng import SEED_SPACE_TUNE
from skydock.sim.outcomes import Outcome

TOL = 2e-3  # m/s: OSQP's tolerance on the bounds (eps 1e-3) and float32 actions


def random_observations(n: int, seed: int = 0) -> np.ndarray:
    """Observations over the terminal region and beyond: offsets, speeds, stale and fresh markers."""
    g = np.random.default_rng(seed)
    o = np.zeros((n, OBS_DIM))
    o[:, 0:2] = g.uniform(-2.0, 2.0, (n, 2)) * g.choice([0.05, 0.3, 1.0], (n, 1))
    o[:, 2] = -g.uniform(0.0, 3.5, n) * g.choice([0.05, 0.3, 1.0], n)
    o[:, 8:10] = g.normal(0.0, 0.5, (n, 2))  # the carrier's velocity
    v_rel = g.normal(0.0, 0.4, (n, 3)) * g.choice([0.1, 1.0], (n, 1))
    o[:, 3:5] = o[:, 8:10] + v_rel[:, :2]
    o[:, 5] = v_rel[:, 2]
    o[:, 6] = g.choice([0.05, 0.3, 0.9, 2.0], n)
    o[:, 7] = (o[:, 6] < 0.1).astype(float)
    o[:, 10] = g.uniform(0.0, 1.0, n)
    o[:, 11] = g.uniform(-1.0, 1.0, n)
    return o.astype(np.float32)


def gate_predicted_open(obs: np.ndarray, cfg: SkydockConfig) -> np.ndarray:
    """The gate's conditions as the observation shows them (carrier tilt and dwell not observed)."""
    g = cfg.autonomy.gate
    o = obs.astype(np.float64)
    e = o[:, E_HAT]
    r, gap = np.hypot(e[:, 0], e[:, 1]), -e[:, 2]
    v_xy = np.hypot(o[:, 3] - o[:, 8], o[:, 4] - o[:, 9])
    low = gap < g.contact_height_m
    return (
        (r < np.where(low, min(g.r_gate_m, g.contact_radius_m), g.r_gate_m))
        & (o[:, TAU_V] < g.tau_max_s)
        & (v_xy < np.where(low, min(g.vxy_max_m_s, g.contact_vxy_max_m_s), g.vxy_max_m_s))
        & (np.abs(o[:, V_C][:, 2]) < g.vz_max_m_s)
    )


@pytest.fixture(scope="module")
def cfg() -> SkydockConfig:
    return SkydockConfig()


@pytest.fixture(scope="module")
def mpc(cfg: SkydockConfig) -> MPCController:
    return MPCController(cfg.autonomy, dt_s=cfg.timing.control_dt_s)


def test_constraints_hold_on_random_observations(cfg: SkydockConfig, mpc: MPCController) -> None:
    obs = random_observations(400)
    a = mpc.act(obs)
    assert a.shape == (400, 3) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    assert mpc.failures == 0
    act, gate, c = cfg.autonomy.action, cfg.autonomy.gate, cfg.autonomy.mpc
    u = a.astype(np.float64) * [act.scale_xy_m_s, act.scale_xy_m_s, act.scale_z_m_s]
    # velocity limits: per axis laterally, the climb limit upwards
    assert np.all(np.abs(u[:, :2]) <= min(c.vxy_max_m_s, act.scale_xy_m_s) + TOL)
    assert np.all(u[:, 2] <= min(c.climb_max_m_s, act.scale_z_m_s) + TOL)
    # the gate's vertical limits: open, at most its descent speed; closed, at least its hold law (capped at the climb)
    o = obs.astype(np.float64)
    gap = -o[:, 2]
    is_open = gate_predicted_open(obs, cfg)
    assert is_open.sum() > 10 and (~is_open).sum() > 100
    assert np.all(u[is_open, 2] >= -gate.descent_speed_max_m_s - TOL)
    hold_top = gate.gate_height_m + gate.hold_margin_m
    hold = np.where(gap >= gate.gate_height_m, hold_top, np.maximum(gap, gate.contact_height_m))
    above = gap - hold
    law = np.where(above >= 0.0, -gate.approach_gain_1_s * above, -gate.hold_gain_1_s * above)
    floor = np.minimum(law, min(c.climb_max_m_s, act.scale_z_m_s))
    assert np.all(u[~is_open, 2] >= floor[~is_open] - TOL)
    assert np.all(u[:, 2] >= -min(c.descent_max_m_s, act.scale_z_m_s) - TOL)
    # no descent commanded outside the corridor
    r = np.hypot(o[:, 0], o[:, 1])
    outside = r > c.corridor_radius_m + c.corridor_slope * gap
    assert outside.sum() > 100
    assert np.all(u[outside, 2] >= -TOL)
    # and it does descend where it may: above the hold height and centred, or authorised
    inside_high = ~outside & (gap > hold_top + 0.5)
    assert inside_high.any() and np.median(u[inside_high, 2]) < -0.1


def test_lateral_command_points_to_the_deck(mpc: MPCController) -> None:
    obs = np.zeros((4, OBS_DIM), np.float32)
    obs[:, 2] = -1.5
    obs[:, 6] = 0.1
    obs[:, 0:2] = [[0.8, 0.0], [-0.8, 0.0], [0.0, 0.5], [0.0, -0.5]]
    a = mpc.act(obs)
    e = obs[:, 0:2] / np.linalg.norm(obs[:, 0:2], axis=1, keepdims=True)
    along = (a[:, :2] * e).sum(axis=1)
    across = np.abs(a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0])
    assert np.all(along > 0.1) and np.all(across < 1e-2 * along)  # e = deck - gear: move along e


@pytest.mark.parametrize("world", ["terminal"])
def test_docks_on_easy_episodes(cfg: SkydockConfig, world: str) -> None:
    mpc = make_controller("mpc", cfg)
    table, _ = run_episodes(mpc.act, cfg, 24, 3, SEED_SPACE_TUNE, difficulty=0.0, world=world)
    ok = table["outcome"] == Outcome.SUCCESS
    assert ok.mean() >= 0.9, {o.label: int((table["outcome"] == o).sum()) for o in Outcome}
    assert np.nanmax(table["planar_error_m"][ok]) < cfg.success.planar_radius_max_m
    assert isinstance(mpc, MPCController) and mpc.failures == 0


@pytest.mark.slow
def test_docks_on_easy_rigid_episodes(cfg: SkydockConfig) -> None:
    mpc = make_controller("mpc", cfg)
    table, _ = run_episodes(mpc.act, cfg, 8, 3, SEED_SPACE_TUNE, difficulty=0.0, world="rigid")
    assert (table["outcome"] == Outcome.SUCCESS).mean() >= 0.75


def test_solver_failure_gives_the_hold_action(cfg: SkydockConfig) -> None:
    c = dataclasses.replace(cfg.autonomy, mpc=dataclasses.replace(cfg.autonomy.mpc, max_iter=1, eps_abs=1e-9))
    starved = MPCController(c, dt_s=cfg.timing.control_dt_s)
    obs = random_observations(20, seed=1)
    a = starved.act(obs)
    np.testing.assert_array_equal(a, np.tile(np.float32(HOLD_ACTION), (20, 1)))
    assert starved.failures == 20 and starved.solves == 20


def test_non_finite_rows_get_the_hold_action_alone(mpc: MPCController) -> None:
    obs = random_observations(6, seed=2)
    clean = mpc.act(obs)
    bad = obs.copy()
    bad[1, 0] = np.nan
    bad[4, 7] = np.inf
    before = mpc.failures
    a = mpc.act(bad)
    assert mpc.failures - before == 2
    np.testing.assert_array_equal(a[[1, 4]], np.tile(np.float32(HOLD_ACTION), (2, 1)))
    np.testing.assert_array_equal(a[[0, 2, 3, 5]], clean[[0, 2, 3, 5]])


def test_batched_equals_row_by_row(mpc: MPCController) -> None:
    obs = random_observations(48, seed=3)
    batched = mpc.act(obs)
    rows = np.vstack([mpc.act(obs[i : i + 1]) for i in range(len(obs))])
    np.testing.assert_array_equal(batched, rows)
    perm = np.random.default_rng(0).permutation(len(obs))
    np.testing.assert_array_equal(mpc.act(obs[perm]), batched[perm])  # nothing carries over between rows
    assert mpc.act(obs[:0]).shape == (0, 3)


def test_a_wrong_shape_is_refused(mpc: MPCController) -> None:
    with pytest.raises(ValueError, match="shape"):
        mpc.act(np.zeros((3, 11), np.float32))


def test_importing_the_controllers_does_not_import_osqp() -> None:
    code = (
        "import sys, skydock.config, skydock.controllers, skydock.controllers.registry, skydock.controllers.mpc; "
        "assert 'osqp' not in sys.modules and 'scipy' not in sys.modules, 'imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------------- registry and parameters


def test_registry_names_mpc_and_resolves_its_parameters(cfg: SkydockConfig, tmp_path: Path) -> None:
    assert "mpc" in CONTROLLER_NAMES
    ctrl = make_controller("mpc", cfg)
    assert isinstance(ctrl, MPCController) and ctrl.name == "mpc"
    shipped = shipped_mpc_params_path()
    if shipped.is_file():
        assert ctrl.params_source == f"shipped tuned parameters ({shipped.name})"
        assert ctrl.cfg.mpc == mpc_config_from_file(shipped, cfg).autonomy.mpc
    user = with_overrides(cfg, {"autonomy.mpc.q_xy_1_m2": 7.5})
    resolved, source = resolve_mpc_params(user)
    assert resolved is user and "set by the user" in source
    assert make_controller("mpc", user).cfg.mpc.q_xy_1_m2 == 7.5


def test_parameters_file_round_trip_and_errors(cfg: SkydockConfig, tmp_path: Path) -> None:
    good = tmp_path / "mpc_params.toml"
    good.write_text("[autonomy.mpc]\nq_xy_1_m2 = 12.0\ncorridor_slope = 0.8\n")
    c = mpc_config_from_file(good, cfg).autonomy.mpc
    assert (c.q_xy_1_m2, c.corridor_slope) == (12.0, 0.8)
    with pytest.raises(InputFileError, match="does not exist"):
        mpc_config_from_file(tmp_path / "none.toml", cfg)
    (tmp_path / "no_table.toml").write_text("[autonomy.pd]\nkd_xy = 1.0\n")
    with pytest.raises(InputFileError, match=r"no \[autonomy.mpc\] table"):
        mpc_config_from_file(tmp_path / "no_table.toml", cfg)
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputFileError, match="not UTF-8"):
        mpc_config_from_file(tmp_path / "binary.toml", cfg)


def test_shipped_parameters_lie_in_the_search_space(cfg: SkydockConfig) -> None:
    from skydock.learning.tune_mpc import SEARCH_SPACE

    shipped = shipped_mpc_params_path()
    if not shipped.is_file():
        pytest.skip("no shipped MPC parameters")
    c = mpc_config_from_file(shipped, cfg).autonomy.mpc
    assert c != MPCConfig()
    for k, (lo, hi, _log) in SEARCH_SPACE.items():
        assert lo <= getattr(c, k) <= hi, k


def test_the_digest_of_the_training_problem_ignores_the_mpc(cfg: SkydockConfig) -> None:
    from skydock.learning.train import training_config_digest

    other = with_overrides(cfg, {"autonomy.mpc.q_xy_1_m2": 99.0})
    assert training_config_digest(other) == training_config_digest(cfg)


# ---------------------------------------------------------------------------- commands


def test_tune_mpc_writes_parameters_and_history(tmp_path: Path) -> None:
    from skydock.cli import main

    out = tmp_path / "tune"
    rc = main(
        ["tune-mpc", "--world", "terminal", "--set", "tuning.trials=2", "--set", "tuning.episodes_per_trial=3",
         "--out", str(out), "--quiet"]
    )  # fmt: skip
    assert rc == 0
    r = json.loads((out / "mpc_tuning.json").read_text())
    assert r["trials"] == 2 and len(r["history"]) == 2 and r["world"] == "terminal"
    assert r["history"][0]["params"]["q_xy_1_m2"] == MPCConfig().q_xy_1_m2  # the configured parameters first
    tuned = mpc_config_from_file(out / "mpc_params.toml", SkydockConfig()).autonomy.mpc
    assert dataclasses.asdict(tuned) == r["params"]
    assert main(["tune-mpc", "--world", "terminal", "--out", str(out), "--quiet"]) == 2  # no overwrite


def test_evaluate_runs_the_mpc(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from skydock.cli import main

    out = tmp_path / "ev"
    argv = ["evaluate", "--world", "terminal", "--controllers", "mpc,pd", "--episodes", "6", "--traces", "1"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["controllers"]) == {"mpc", "pd"}
    assert "mpc" in capsys.readouterr().out


def test_controllers_list_accepts_mpc() -> None:
    from skydock.commands.argtypes import controller_list
    from skydock.commands.evaluate import parse_controller_names

    assert controller_list("MPC, pd") == "mpc,pd"
    assert parse_controller_names("mpc") == ["mpc"]


@pytest.mark.slow
def test_evaluate_runs_the_mpc_in_the_rigid_world(tmp_path: Path) -> None:
    from skydock.cli import main

    out = tmp_path / "ev"
    argv = ["evaluate", "--world", "rigid", "--controllers", "mpc", "--episodes", "2", "--traces", "1"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["world"] == "rigid" and m["controllers"]["mpc"]["unsafe_contacts"] == 0


@pytest.mark.slow
def test_mission_runs_the_mpc(tmp_path: Path) -> None:
    from skydock.cli import main

    out = tmp_path / "mission"
    argv = ["mission", "--scenario", "near", "--trials", "1", "--controller", "mpc"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["meta"]["controller"] == "mpc" and m["invariants_ok"]
