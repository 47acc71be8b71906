"""``skydock export --onnx``: the verified JSON line, the written model, and one-line errors (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import skydock.cli as cli
from skydock.controllers.onnx_policy import OnnxPolicy
from skydock.controllers.policy import load_policy, shipped_policy_path
from skydock.learning.onnx_export import verification_observations

MODULE = "skydock.commands.export"


@pytest.fixture(autouse=True)
def export_command(monkeypatch: pytest.MonkeyPatch) -> None:
    """The command's module in the CLI's list (whether or not cli.py names it yet)."""
    if MODULE not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", (*cli.COMMAND_MODULES, MODULE))


def run_ok(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    capsys.readouterr()
    assert cli.main(["export", *argv]) == 0
    out, _err = capsys.readouterr()
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    return json.loads(lines[0])


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run ``skydock export argv``; assert exit 2 and one ``skydock: error:`` line; return it."""
    capsys.readouterr()
    rc = cli.main(["export", *argv])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and lines[0].startswith("skydock: error: "), err
    assert "Traceback" not in err and not out
    return lines[0]


@pytest.mark.parametrize("name", ["ppo", "bc"])
def test_shipped_policy_exports_and_verifies(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / f"{name}.onnx"
    rec = run_ok(capsys, "--policy", name, "--onnx", str(out))
    assert rec["path"] == str(out) and rec["policy"] == str(shipped_policy_path(name))
    assert rec["observations"] == 10_000 and 0 <= rec["max_abs_diff"] <= 1e-5
    assert 0 < rec["inference_us"] < 10_000 and rec["bytes"] == out.stat().st_size
    policy = load_policy(shipped_policy_path(name))
    runtime = OnnxPolicy(out)
    assert runtime.name == name
    obs = verification_observations(policy, 10_000, seed=7)
    np.testing.assert_allclose(runtime.act(obs), policy.act(obs), rtol=0, atol=1e-5)


def test_policy_file_and_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.onnx"
    run_ok(capsys, "--policy", str(shipped_policy_path("bc")), "--onnx", str(out))
    before = out.read_bytes()
    line = fails(capsys, "--policy", "ppo", "--onnx", str(out))
    assert str(out) in line and "already exists; use --force" in line
    assert out.read_bytes() == before
    rec = run_ok(capsys, "--policy", "ppo", "--onnx", str(out), "--force")
    assert rec["path"] == str(out) and out.read_bytes() != before


def test_missing_policy_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(capsys, "--policy", str(tmp_path / "none.npz"), "--onnx", str(tmp_path / "o.onnx"))
    assert "none.npz does not exist" in line and "ppo, bc, ppo_long" in line
    assert not (tmp_path / "o.onnx").exists()


def test_text_file_as_policy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.onnx"
    bad.write_text("not a policy\n")
    line = fails(capsys, "--policy", str(bad), "--onnx", str(tmp_path / "o.onnx"))
    assert str(bad) in line and "not a readable skydock policy" in line
    assert not (tmp_path / "o.onnx").exists()


def test_output_must_end_in_onnx(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(capsys, "--policy", "ppo", "--onnx", str(tmp_path / "o.npz"))
    assert "o.npz" in line and "does not end in .onnx" in line


def test_onnx_is_required(capsys: pytest.CaptureFixture[str]) -> None:
    assert "--onnx" in fails(capsys, "--policy", "ppo")


def test_output_below_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f").write_text("x")
    line = fails(capsys, "--policy", "ppo", "--onnx", str(tmp_path / "f" / "o.onnx"))
    assert "cannot write" in line
