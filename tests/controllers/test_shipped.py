"""The shipped artifacts: the PPO policy, its warm start alone, PPO at a longer budget, the tuned PD gains.

Each must load and act, and each policy's embedded provenance must agree with the training metrics
shipped beside it (one training run, regenerated together by ``make ship``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from skydock.config import SkydockConfig
from skydock.controllers.policy import SHIPPED_DIR, load_policy, shipped_pd_gains_path, shipped_policy_path
from skydock.controllers.registry import POLICY_CONTROLLERS, make_controller
from skydock.learning.train import training_config_digest
from skydock.learning.tune_pd import SEARCH_SPACE, pd_config_from_file

METRICS = {
    "ppo": "ppo_default.train_metrics.json",
    "bc": "ppo_default.train_metrics.json",
    "ppo_long": "ppo_long.train_metrics.json",
}
STAGE = {"ppo": "final", "bc": "bc", "ppo_long": "final"}


@pytest.mark.parametrize("name", POLICY_CONTROLLERS)
def test_shipped_policies_load_and_act(name: str) -> None:
    controller = make_controller(name, SkydockConfig())
    assert controller.name == name
    obs = np.random.default_rng(0).normal(size=(64, 12)).astype(np.float32)
    a = controller.act(obs)
    assert a.shape == (64, 3) and np.isfinite(a).all() and np.all(np.abs(a) <= 1.0)


@pytest.mark.parametrize("name", POLICY_CONTROLLERS)
def test_embedded_provenance_matches_the_shipped_training_metrics(name: str) -> None:
    prov = load_policy(shipped_policy_path(name)).meta["provenance"]
    metrics = json.loads((SHIPPED_DIR / METRICS[name]).read_text(encoding="utf-8"))
    assert prov["stage"] == STAGE[name]
    assert {k: v for k, v in prov.items() if k != "stage"} == {k: v for k, v in metrics.items() if k != "wall_time_s"}
    assert "wall_time_s" in metrics and "wall_time_s" not in prov  # the file's digest does not depend on wall time


def test_shipped_policies_are_trained_on_the_built_in_defaults() -> None:
    """The shipped files were trained in MuJoCo on today's defaults (of every section training depends on):
    retrain them (``make ship``) after changing such a default."""
    digest = training_config_digest(SkydockConfig())
    ppo = load_policy(shipped_policy_path("ppo")).meta["provenance"]
    bc = load_policy(shipped_policy_path("bc")).meta["provenance"]
    long = load_policy(shipped_policy_path("ppo_long")).meta["provenance"]
    assert ppo["world"] == bc["world"] == long["world"] == "rigid"
    assert ppo["training_config_digest"] == bc["training_config_digest"] == digest
    # the warm start of the paper-budget run is the BC-only policy; the long run has more updates, same seed
    assert ppo["ppo_updates"] == 24 and ppo["ppo_transitions"] == 393_216
    assert long["ppo_updates"] > ppo["ppo_updates"] and long["seeds"]["training"] == ppo["seeds"]["training"]
    assert bc["seeds"] == ppo["seeds"]


def test_shipped_pd_gains_are_tuned_and_inside_the_search_space() -> None:
    cfg = pd_config_from_file(shipped_pd_gains_path(), SkydockConfig())
    tuning = json.loads((SHIPPED_DIR / "pd_default.tuning.json").read_text(encoding="utf-8"))
    assert tuning["world"] == "rigid" and tuning["trials"] == SkydockConfig().tuning.trials
    for key, (lo, hi, _) in SEARCH_SPACE.items():
        value = getattr(cfg.autonomy.pd, key)
        assert lo <= value <= hi, key
        assert value == pytest.approx(tuning["gains"][key])


@pytest.mark.parametrize(
    "override",
    [
        {"sensors.marker.model": "fitted"},
        {"sensors.marker.fitted_file": "other.json"},
        {"autonomy.gate.final_approach_height_m": 0.4},
        {"rigid_world.foot_friction": 0.7},
    ],
)
def test_a_key_off_its_neutral_default_changes_the_training_digest(override: dict) -> None:
    """Neutral defaults leave the digest alone (the shipped files stay comparable); any other value does not."""
    from skydock.config import with_overrides

    assert training_config_digest(with_overrides(SkydockConfig(), override)) != training_config_digest(SkydockConfig())
