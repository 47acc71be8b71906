"""`skydock config` / `skydock docs`: resolved TOML on stdout; a config error is one stderr line and exit code 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from skydock.cli import main
from skydock.config import SkydockConfig, load_config, parameter_reference

BAD_INPUTS = [
    # (arguments after "config", substrings the single error line must contain)
    (["--set", "sensors.marker.dropout_prob=2"], ["sensors.marker.dropout_prob", "2", "[0.0, 1.0]"]),
    (["--set", "autonomy.gate.r_gate_m=-0.1"], ["autonomy.gate.r_gate_m", "-0.1", "[0.0, 5.0]"]),
    (["--set", "sensors.marker.latency_max_steps=65"], ["sensors.marker.latency_max_steps", "65", "[0, 64]"]),
    (["--set", "sensors.marker.dropout=0.2"], ["sensors.marker.dropout", "dropout_prob"]),
    (["--set", "sensors.marker.latency_min_steps=1.5"], ["sensors.marker.latency_min_steps", "1.5", "[0, 64]"]),
    (["--set", "terminal.use_blend=yes"], ["terminal.use_blend", "yes", "true or false"]),
    (["--set", "disturbances.wake.direction=left"], ["disturbances.wake.direction", "left", "down, up"]),
    (
        ["--set", "disturbances.wake.k_dw_min_n=3.0"],
        ["disturbances.wake.k_dw_min_n", "3.0", "disturbances.wake.k_dw_max_n", "2.0"],
    ),
    (["--set", "sensors.marker.dropout_prob"], ["sensors.marker.dropout_prob", "key=value"]),
    (["--config", "/nonexistent/dir/skydock.toml"], ["/nonexistent/dir/skydock.toml"]),
]


def assert_one_error_line(err: str, needles: list[str]) -> str:
    """stderr is exactly one line, prefixed 'skydock: error:', containing every needle and no traceback."""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert err.endswith("\n")
    line = lines[0]
    assert line.startswith("skydock: error: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    return line


def test_config_prints_resolved_toml_that_loads_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`skydock config` prints TOML that load_config reads back to the default config."""
    assert main(["config"]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    path = tmp_path / "resolved.toml"
    path.write_text(out, encoding="utf-8")
    assert load_config(path) == SkydockConfig()


def test_config_applies_set_and_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--config FILE then repeated --set KEY=VALUE are applied in that order."""
    cfg_file = tmp_path / "in.toml"
    cfg_file.write_text("[sensors.marker]\ndropout_prob = 0.3\nnoise_sigma_m = 0.02\n", encoding="utf-8")
    argv = ["config", "--config", str(cfg_file), "--set", "sensors.marker.dropout_prob=0.2"]
    argv += ["--set", "autonomy.gate.dwell_s=0.4"]
    assert main(argv) == 0
    out, _ = capsys.readouterr()
    path = tmp_path / "resolved.toml"
    path.write_text(out, encoding="utf-8")
    cfg = load_config(path)
    assert cfg.sensors.marker.dropout_prob == 0.2
    assert cfg.sensors.marker.noise_sigma_m == 0.02
    assert cfg.autonomy.gate.dwell_s == 0.4
    assert "[sensors.marker]" in out and "dropout_prob = 0.2" in out


@pytest.mark.parametrize(("args", "needles"), BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_config_error_is_one_line_and_exit_code_2(
    args: list[str], needles: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """Each bad config input returns exit code 2, prints nothing on stdout and exactly one line on stderr."""
    assert main(["config", *args]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert_one_error_line(err, needles)


def test_invalid_toml_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A syntactically invalid TOML file is one error line naming the file."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors.marker\ndropout_prob = 0.2\n", encoding="utf-8")
    assert main(["config", "--config", str(bad)]) == 2
    _, err = capsys.readouterr()
    assert_one_error_line(err, [str(bad)])


def test_non_utf8_config_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A --config file that is not UTF-8 gives exit code 2 and one error line naming the file."""
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("# R\u00e9glages\n[sensors.marker]\ndropout_prob = 0.2\n".encode("latin-1"))
    assert main(["config", "--config", str(bad)]) == 2
    _, err = capsys.readouterr()
    assert_one_error_line(err, [str(bad)])


@pytest.mark.parametrize("command", ["docs", "config"])
def test_other_commands_share_the_error_path(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    """`docs` validates overrides the same way as `config`."""
    argv = [command, "--set", "sensors.range.dropout_prob=1.5"]
    if command == "docs":
        argv += ["--out", "-"]
    assert main(argv) == 2
    _, err = capsys.readouterr()
    assert_one_error_line(err, ["sensors.range.dropout_prob", "1.5", "[0.0, 1.0]"])


def test_docs_to_stdout_is_the_parameter_reference(capsys: pytest.CaptureFixture[str]) -> None:
    """`skydock docs --out -` prints parameter_reference() of the resolved config."""
    assert main(["docs", "--out", "-"]) == 0
    out, _ = capsys.readouterr()
    assert out == parameter_reference()
    assert main(["docs", "--out", "-", "--set", "sensors.marker.dropout_prob=0.25"]) == 0
    out, _ = capsys.readouterr()
    assert out == parameter_reference(load_config(None, ["sensors.marker.dropout_prob=0.25"]))


def test_docs_without_out_prints_and_writes_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`skydock docs` alone prints the reference; nothing appears in the current directory."""
    monkeypatch.chdir(tmp_path)
    assert main(["docs"]) == 0
    assert capsys.readouterr().out == parameter_reference()
    assert list(tmp_path.iterdir()) == []


def test_docs_writes_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`skydock docs --out FILE` writes the reference to FILE."""
    target = tmp_path / "parameters.md"
    assert main(["docs", "--out", str(target)]) == 0
    assert target.read_text(encoding="utf-8") == parameter_reference()
    assert str(target) in capsys.readouterr().out


def test_no_command_prints_help_and_returns_2(capsys: pytest.CaptureFixture[str]) -> None:
    """Without a command the CLI prints help and returns 2."""
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out.lower()


@pytest.mark.parametrize(
    ("override", "needles"),
    [
        ("sensors.marker.dropout_prob=2", ["sensors.marker.dropout_prob", "[0.0, 1.0]"]),
        ("sensors.marker.nope=1", ["sensors.marker.nope"]),
    ],
)
def test_module_entry_point_exits_2_with_one_line(override: str, needles: list[str]) -> None:
    """`python -m skydock.cli config --set BAD` exits with code 2 and exactly one stderr line, no traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "skydock.cli", "config", "--set", override],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert_one_error_line(proc.stderr, needles)


def test_module_entry_point_ok() -> None:
    """`python -m skydock.cli config` exits 0 and prints the TOML."""
    proc = subprocess.run(
        [sys.executable, "-m", "skydock.cli", "config"], capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "[sensors.marker]" in proc.stdout
