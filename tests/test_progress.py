"""The progress policy: bars on stderr only on a terminal (or forced), phase lines unless quiet, plurals."""

from __future__ import annotations

import io

import pytest

from skydock.progress import ENV_VAR, bars_enabled, phase, plural, progress_bar


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


@pytest.mark.parametrize(
    ("requested", "tty", "env", "expected"),
    [
        (True, True, None, True),  # a terminal: bars
        (True, False, None, False),  # a log or a pipe: no bars
        (False, True, None, False),  # --quiet wins over a terminal
        (True, False, "1", True),  # forced on in a log
        (True, False, "always", True),
        (True, True, "0", False),  # forced off on a terminal
        (False, True, "1", False),  # --quiet wins over the environment too
        (True, True, "maybe", True),  # an unknown value: the terminal rule
    ],
)
def test_bars_follow_quiet_env_and_terminal(
    monkeypatch: pytest.MonkeyPatch, requested: bool, tty: bool, env: str | None, expected: bool
) -> None:
    if env is None:
        monkeypatch.delenv(ENV_VAR, raising=False)
    else:
        monkeypatch.setenv(ENV_VAR, env)
    assert bars_enabled(requested, _Stream(tty)) is expected


def test_a_disabled_bar_writes_nothing(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    with progress_bar(total=3, desc="x", enabled=True) as bar:  # pytest's stderr is not a terminal
        bar.update(3)
    monkeypatch.setenv(ENV_VAR, "1")
    with progress_bar(total=3, desc="forced", enabled=False) as bar:  # quiet
        bar.update(3)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_a_forced_bar_goes_to_stderr(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv(ENV_VAR, "1")
    with progress_bar(total=2, desc="forced", unit="trial", enabled=True, mininterval=0) as bar:
        bar.update(2)
    out = capsys.readouterr()
    assert out.out == "" and "forced" in out.err and "2/2" in out.err


def test_phase_lines_unless_quiet(capsys: pytest.CaptureFixture[str]) -> None:
    phase("reproduce [1/2] training: x")
    phase("hidden", enabled=False)
    out = capsys.readouterr()
    assert out.out == "" and out.err == "reproduce [1/2] training: x\n"


@pytest.mark.parametrize(("n", "text"), [(0, "0 trials"), (1, "1 trial"), (2, "2 trials"), (21, "21 trials")])
def test_plural(n: int, text: str) -> None:
    assert plural(n, "trial") == text
    assert plural(1, "episode", "episodes") == "1 episode" and plural(3, "analysis", "analyses") == "3 analyses"
