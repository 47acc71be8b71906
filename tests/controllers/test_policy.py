"""The numpy policy runtime: round trip, validation of files, registry, shipped policy."""

from __future__ import annotations

import itertools
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from skydock.config import SkydockConfig
from skydock.controllers.policy import MLPPolicy, load_policy, shipped_policy_path
from skydock.controllers.registry import make_controller
from skydock.errors import InputFileError, SkydockError


def random_policy(seed: int = 0, obs_dim: int = 12, act_dim: int = 3) -> MLPPolicy:
    g = np.random.default_rng(seed)
    sizes = [obs_dim, 64, 64, act_dim]
    weights = [(g.normal(0, 0.3, (a, b)), g.normal(0, 0.1, b)) for a, b in itertools.pairwise(sizes)]
    return MLPPolicy(weights, obs_mean=np.zeros(obs_dim), obs_std=np.ones(obs_dim), log_std=np.full(3, -2.0))


def test_save_load_round_trip_gives_identical_actions(tmp_path: Path) -> None:
    p = random_policy()
    p.save(tmp_path / "p.npz")
    q = load_policy(tmp_path / "p.npz")
    obs = np.random.default_rng(1).normal(size=(100, 12)).astype(np.float32)
    np.testing.assert_array_equal(p.act(obs), q.act(obs))
    assert np.all(np.abs(q.act(obs)) <= 1.0)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="does not exist"):
        load_policy(tmp_path / "nope.npz")


def test_not_a_policy_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(InputFileError, match="not a readable"):
        load_policy(bad)


def test_truncated_policy_file(tmp_path: Path) -> None:
    random_policy().save(tmp_path / "p.npz")
    data = (tmp_path / "p.npz").read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError):
        load_policy(tmp_path / "t.npz")


def _rewrite_meta(src: Path, dst: Path, **changes: object) -> None:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    meta.update(changes)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(dst, **arrays)


def test_wrong_observation_layout_is_rejected(tmp_path: Path) -> None:
    random_policy().save(tmp_path / "p.npz")
    _rewrite_meta(tmp_path / "p.npz", tmp_path / "q.npz", obs_names=["a"] * 12)
    with pytest.raises(InputFileError, match="observation layout"):
        load_policy(tmp_path / "q.npz")


def test_wrong_format_is_rejected(tmp_path: Path) -> None:
    random_policy().save(tmp_path / "p.npz")
    _rewrite_meta(tmp_path / "p.npz", tmp_path / "q.npz", format="something-else")
    with pytest.raises(InputFileError, match="format"):
        load_policy(tmp_path / "q.npz")


def test_wrong_shapes_are_rejected(tmp_path: Path) -> None:
    g = np.random.default_rng(0)
    arrays = {"W0": g.normal(size=(10, 64)), "b0": np.zeros(64), "W1": g.normal(size=(64, 3)), "b1": np.zeros(3)}
    meta = json.loads(json.dumps({"format": "skydock-mlp-policy", "version": 1, "layers": 2, "activation": "tanh"}))
    from skydock.autonomy.observation import OBS_NAMES
    from skydock.controllers.policy import ACTION_NAMES

    meta.update(obs_names=list(OBS_NAMES), action_names=list(ACTION_NAMES))
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "w.npz", **arrays)
    with pytest.raises(InputFileError, match="expects 10 inputs"):
        load_policy(tmp_path / "w.npz")


def test_a_plain_zip_without_meta(tmp_path: Path) -> None:
    with zipfile.ZipFile(tmp_path / "z.npz", "w") as z:
        z.writestr("x.npy", b"")
    with pytest.raises(InputFileError):
        load_policy(tmp_path / "z.npz")


def test_unknown_controller_name() -> None:
    with pytest.raises(SkydockError, match="unknown controller 'lqr'"):
        make_controller("lqr", SkydockConfig())


def test_shipped_policy_keeps_its_success_rate() -> None:
    """Regression: a real held-out evaluation of the shipped policy on a small fixed set."""
    from skydock.learning.rollouts import run_episodes
    from skydock.rng import SEED_SPACE_EVAL
    from skydock.sim.outcomes import Outcome

    path = shipped_policy_path()
    assert path.is_file(), "the repository ships a trained policy"
    cfg = SkydockConfig()
    policy = make_controller("ppo", cfg)
    table, _ = run_episodes(policy.act, cfg, 400, seed=12345, seed_space=SEED_SPACE_EVAL)
    assert (table["outcome"] == Outcome.SUCCESS).mean() >= 0.97
    prov = load_policy(path).meta["provenance"]
    assert "command" in prov and "seeds" in prov
