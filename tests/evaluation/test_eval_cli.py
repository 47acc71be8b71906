"""``skydock evaluate``: the run folder, and one-line errors with exit code 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from eval_helpers import random_policy

from skydock.cli import main
from skydock.config import load_config
from skydock.sim.outcomes import Outcome

FILES = (
    "config.toml",
    "metrics.json",
    "episodes.csv",
    "report.md",
    "heldout_comparison.png",
    "failure_classes.png",
    "episode_traces.png",
)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_evaluate_writes_the_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    policy = random_policy().save(tmp_path / "policy.npz")
    out = tmp_path / "run"
    argv = ["evaluate", "--policy", str(policy), "--episodes", "12", "--batch", "8", "--seed", "3", "--out", str(out)]
    argv += ["--controllers", "ppo,pd,teacher", "--world", "terminal"]
    rc, stdout, _ = run(capsys, *argv, "--set", "episode.time_limit_s=8")
    assert rc == 0
    for f in FILES:
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert list(m["controllers"]) == ["ppo", "pd", "teacher"]
    assert (m["episodes"], m["seed"], m["seed_space"], m["seed_space_name"]) == (12, 3, 2, "eval")
    assert m["batch_sizes"] == [8, 4]
    assert m["difficulty"] == 1.0 and m["time_limit_s"] == 8.0
    assert m["policy"]["path"] == str(policy) and len(m["policy"]["sha256"]) == 64
    assert m["world"] == "terminal"
    assert m["pd_gains"]["source"].startswith(("shipped tuned gains", "config gains"))
    for c in m["controllers"].values():
        assert c["episodes"] == 12
        assert c["unsafe_contacts"] == c["outcomes"]["crash"]
        assert set(c["outcomes"]) == {o.label for o in Outcome}
        assert sum(c["outcomes"].values()) == 12
        assert sum(c["failure_classes"].values()) == c["failures"]
        lo, hi = c["success_ci95"]
        assert 0.0 <= lo <= c["success_rate"] <= hi <= 1.0
    assert len(m["paired"]) == 3
    assert {t["key"] for t in m["paper_targets"]} >= {"ppo_success", "pd_success", "ppo_median_error"}
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == 36
    for r in rows:
        assert (r["failure_class"] == "") == (r["outcome"] == "success")
    assert load_config(out / "config.toml").episode.time_limit_s == 8.0
    assert "Comparison with the paper" in (out / "report.md").read_text()
    assert "ppo" in stdout and "paper target" in stdout
    # a second run into the same folder needs --force
    rc, _, err = run(capsys, *argv)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--force" in err
    rc, _, _ = run(capsys, *argv, "--controllers", "pd", "--policy", str(policy), "--force")
    assert rc == 2  # --policy without ppo
    rc, _, _ = run(
        capsys,
        "evaluate",
        "--controllers",
        "pd",
        "--episodes",
        "4",
        "--world",
        "terminal",
        "--out",
        str(out),
        "--force",
    )
    assert rc == 0
    assert list(json.loads((out / "metrics.json").read_text())["controllers"]) == ["pd"]
    rc, _, err = run(
        capsys, "evaluate", "--controllers", "teacher", "--pd-gains", "x.toml", "--out", str(out), "--force"
    )
    assert rc == 2 and "--pd-gains" in err  # PD gains without the pd controller


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--controllers", "pd,lqr"], "unknown controller 'lqr'"),
        (["--controllers", ","], "--controllers: the list is empty"),
        (["--episodes", "0", "--controllers", "pd"], "--episodes"),
        (["--set", "episode.time_limit_s=-1", "--controllers", "pd"], "episode.time_limit_s"),
    ],
)
def test_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], needle: str) -> None:
    out = tmp_path / "run"
    rc, _, err = run(capsys, "evaluate", "--episodes", "4", "--out", str(out), *extra)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skydock: error:") and needle in lines[0]
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("content", [b"not a zip file", b""])
def test_malformed_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(content)
    rc, _, err = run(capsys, "evaluate", "--policy", str(bad), "--episodes", "4", "--out", str(tmp_path / "run"))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "bad.npz" in lines[0]
    assert not (tmp_path / "run").exists()


def test_missing_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.npz"
    rc, _, err = run(capsys, "evaluate", "--policy", str(missing), "--episodes", "4", "--out", str(tmp_path / "r"))
    assert rc == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1
