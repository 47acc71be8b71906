"""Held-out campaigns: reproducible, common episodes across controllers, nothing dropped."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import random_policy

from skydock.config import SkydockConfig
from skydock.controllers import PDController, TeacherController
from skydock.evaluation.campaign import (
    CRN_FIELDS,
    TRACE_FIELDS,
    batch_sizes,
    check_common_episodes,
    evaluate_controllers,
)
from skydock.rng import SEED_SPACE_EVAL, SEED_SPACE_TRAIN
from skydock.sim.outcomes import Outcome
from skydock.sim.terminal import EPISODE_FIELDS, TerminalRecoverySim

CFG = SkydockConfig()


def controllers() -> list:
    return [random_policy(), PDController(CFG.autonomy), TeacherController(CFG.autonomy)]


@pytest.fixture(scope="module")
def tables() -> dict:
    return evaluate_controllers(controllers(), CFG, episodes=45, seed=11, batch=20, trace_episodes=3)


def test_no_episode_dropped(tables: dict) -> None:
    for name, t in tables.items():
        assert t.n == 45, name
        assert set(EPISODE_FIELDS) <= set(t)
        assert np.array_equal(t["episode"], np.arange(45))
        assert list(np.bincount(t["batch"])) == [20, 20, 5]
        assert np.all(t.outcome != Outcome.RUNNING)
        assert np.isfinite(t["length_s"]).all()
        assert (t["length_s"] <= CFG.episode.time_limit_s + 1e-6).all()
        assert t.meta["seed_space"] == SEED_SPACE_EVAL
        assert t.meta["batch_sizes"] == [20, 20, 5]


def test_every_controller_sees_the_same_episodes(tables: dict) -> None:
    ref = tables["teacher"]
    for t in tables.values():
        for k in CRN_FIELDS:
            np.testing.assert_array_equal(t[k], ref[k])
    # the controllers do behave differently on them
    assert not np.array_equal(tables["ppo"]["outcome"], tables["teacher"]["outcome"])
    # batches are distinct episodes
    r0 = ref["initial_radius_m"]
    assert not np.array_equal(r0[:20], r0[20:40])


def test_reproducible(tables: dict) -> None:
    again = evaluate_controllers(controllers(), CFG, episodes=45, seed=11, batch=20, trace_episodes=3)
    for name, t in tables.items():
        assert set(again[name]) == set(t)
        for k in t:
            np.testing.assert_array_equal(again[name][k], t[k], err_msg=f"{name}.{k}")
        for k in t.traces:
            np.testing.assert_array_equal(again[name].traces[k], t.traces[k])


def test_episodes_are_those_of_the_simulator() -> None:
    """Episode e is exactly the episode a simulator starts with reset(seed=seed, episodes=[..., e, ...]).

    Here episodes 4..11 of the campaign, simulated alone in a batch of 8, in reverse row order.
    """
    teacher = TeacherController(CFG.autonomy)
    t = evaluate_controllers([teacher], CFG, episodes=12, seed=5, batch=12)["teacher"]
    sim = TerminalRecoverySim(8, CFG, seed_space=SEED_SPACE_EVAL, auto_reset=False)
    obs = sim.reset(seed=5, episodes=np.arange(11, 3, -1))
    out = np.zeros(8, dtype=np.int64)
    radius = np.zeros(8)
    length = np.zeros(8)
    for _ in range(sim.max_steps):
        res = sim.step(teacher.act(obs))
        obs = res.obs
        if res.done_rows.size:
            out[res.done_rows] = res.episodes["outcome"]
            radius[res.done_rows] = res.episodes["initial_radius_m"]
            length[res.done_rows] = res.episodes["length_s"]
    sim.close()
    np.testing.assert_array_equal(t["initial_radius_m"][4:], radius[::-1])
    np.testing.assert_array_equal(t["outcome"][4:], out[::-1])
    np.testing.assert_array_equal(t["length_s"][4:], length[::-1])


def test_seed_and_space_change_the_episodes() -> None:
    pd = PDController(CFG.autonomy)
    a = evaluate_controllers([pd], CFG, episodes=8, seed=1)["pd"]
    b = evaluate_controllers([pd], CFG, episodes=8, seed=2)["pd"]
    c = evaluate_controllers([pd], CFG, episodes=8, seed=1, seed_space=SEED_SPACE_TRAIN)["pd"]
    assert not np.array_equal(a["initial_radius_m"], b["initial_radius_m"])
    assert not np.array_equal(a["initial_radius_m"], c["initial_radius_m"])


def test_traces(tables: dict) -> None:
    t = tables["teacher"]
    T = t.meta["max_steps"] + 1
    assert set(t.traces) == set(TRACE_FIELDS)
    assert all(v.shape == (3, T) for v in t.traces.values())
    for j in range(3):
        steps = int(np.isfinite(t.traces["t_s"][j]).sum())
        assert steps == round(t["length_s"][j] / CFG.timing.control_dt_s) + 1  # t = 0 .. the ending step
        assert t.traces["planar_error_m"][j, 0] == pytest.approx(t["initial_radius_m"][j], rel=1e-5)
        # the trace's last planar error is the episode's final one
        assert t.traces["planar_error_m"][j, steps - 1] == pytest.approx(t["planar_error_m"][j], rel=1e-5)


def test_argument_checks() -> None:
    assert batch_sizes(5, 2) == [2, 2, 1]
    assert batch_sizes(4, 10) == [4]
    with pytest.raises(ValueError):
        batch_sizes(0, 10)
    pd = PDController(CFG.autonomy)
    with pytest.raises(ValueError, match="two controllers"):
        evaluate_controllers([pd, pd], CFG, episodes=2)
    with pytest.raises(ValueError, match="no controllers"):
        evaluate_controllers([], CFG, episodes=2)


def test_check_common_episodes_detects_mismatch() -> None:
    a = {"outcome": np.array([1, 4]), "length_s": np.array([3.0, 4.0]), "initial_radius_m": np.array([1.0, 2.0])}
    a["initial_height_m"] = np.array([2.0, 2.0])
    b = {**a, "initial_radius_m": np.array([1.0, 2.5])}
    check_common_episodes({"a": a, "a2": dict(a)})
    with pytest.raises(RuntimeError, match="same episodes"):
        check_common_episodes({"a": a, "b": b})
    with pytest.raises(RuntimeError, match="no outcome"):
        check_common_episodes({"a": {**a, "outcome": np.array([0, 1])}})


def test_rigid_world_episodes_do_not_depend_on_campaign_size_or_batch() -> None:
    """MuJoCo episodes run in whole shards with fresh worlds: the same episode in any campaign and batch."""
    from skydock.config import load_config

    cfg = load_config(None, ["rigid_world.shard_pairs=3", "episode.time_limit_s=3"])
    teacher = TeacherController(cfg.autonomy)
    small = evaluate_controllers([teacher], cfg, episodes=4, seed=3, batch=10, world="rigid")["teacher"]
    large = evaluate_controllers([teacher], cfg, episodes=8, seed=3, batch=3, world="rigid")["teacher"]
    assert len(small.columns["outcome"]) == 4 and len(large.columns["outcome"]) == 8
    for key, col in small.columns.items():
        if key in ("batch", "row"):
            continue
        np.testing.assert_array_equal(col, large.columns[key][:4], err_msg=key)
    # the padded episodes do not leak into the results
    assert list(small.columns["episode"]) == [0, 1, 2, 3]
