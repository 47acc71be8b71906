"""``skydock reproduce`` end to end on a tiny budget in the surrogate world (the main job's code paths)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from skydock.cli import main

TINY = [
    "training.world=terminal",
    "tuning.world=terminal",
    "evaluation.world=terminal",
    "training.ppo.updates=2",
    "training.ppo.n_envs=16",
    "training.ppo.n_steps=32",
    "training.ppo.minibatch_size=128",
    "training.bc.updates=20",
    "training.bc.envs_per_round=32",
    "training.bc.value_updates=10",
    "training.checkpoint_episodes=16",
    "tuning.trials=2",
    "tuning.episodes_per_trial=8",
]


def test_reproduce_trains_tunes_evaluates_and_compares(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    sets = [a for s in TINY for a in ("--set", s)]
    args = ["reproduce", "--out", str(out), "--quiet", "--episodes", "20", "--mission-trials", "0"]
    # not quiet: each phase is named on stderr as it starts; stderr is not a terminal here, so no bars
    assert main([a for a in args if a != "--quiet"] + ["--compensated-episodes", "10", *sets]) == 0
    err = capsys.readouterr().err
    phases = [line.split("] ", 1)[1].split(":")[0] for line in err.splitlines() if line.startswith("reproduce [")]
    assert phases == ["training", "PD tuning", "compensated estimator", "evaluation"], err
    assert "reproduce [4/4] evaluation: 20 held-out episodes per controller in terminal" in err
    # inside training, the warm start and PPO are named too, in this order, after the training phase
    i_train, i_ws, i_ppo = (err.index(t) for t in ("reproduce [1/4] training", "train: warm start", "train: PPO"))
    assert i_train < i_ws < i_ppo < err.index("reproduce [2/4] PD tuning")
    assert "\r" not in err and "%|" not in err  # no progress bar in a log
    for f in ("metrics.json", "report.md", "episodes.csv", "reproduce.json", "training_reward.png"):
        assert (out / f).is_file(), f
    for f in ("policy.npz", "policy_bc.npz", "training.csv"):
        assert (out / "train" / f).is_file(), f
    assert (out / "tune_pd" / "pd_gains.toml").is_file()
    m = json.loads((out / "metrics.json").read_text())
    # the warm start alone and the tuned PD beside PPO, on the same episodes, with paired tests
    assert {"teacher", "bc", "ppo", "pd"} <= set(m["controllers"])
    assert m["pd_gains"]["source"].startswith("tuned in this run")
    assert {t["key"] for t in m["paper_targets"]} >= {"ppo_beats_bc", "ppo_beats_pd", "no_unsafe_contact"}
    # the compensated estimator on exactly the main campaign's first batch, paired
    comp = m["compensated"]
    assert set(comp) == set(m["controllers"]) and all(r["episodes"] == 10 for r in comp.values())
    assert m["batch_sizes"] == [10, 10]
    report = (out / "report.md").read_text()
    assert report.startswith("# skydock reproduce: held-out evaluation in the terminal world; teacher, bc, ppo")
    assert "20 episodes per controller" in report.splitlines()[0] and "## Glossary" in report
    assert "compensated estimator" in report and "PPO at a longer budget" in report
    summary = json.loads((out / "reproduce.json").read_text())
    assert summary["world"] == {"training": "terminal", "tuning": "terminal", "evaluation": "terminal"}
    capsys.readouterr()
    # existing results need --force; bad numbers are one-line errors
    assert main([*args, *sets]) == 2
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--compensated-episodes", "-1"]) == 2
    assert main(["reproduce", "--out", str(tmp_path / "y"), "--pd-gains", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith("skydock: error:") for line in err)
