"""Every bad input is one ``skydock: error:`` line naming the input, exit code 2, no traceback, no work done.

One test per reproducer of issue 11 (tracebacks, a hang, inputs accepted silently) and the
others of the same kind found while trying the commands as a new user would. Each command
runs in-process under a time limit (SIGALRM raising a ``BaseException``, so a blocking read
of a FIFO fails the test instead of hanging it).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import FrameType

import numpy as np
import pytest

from skydock.cli import main
from skydock.controllers.policy import shipped_policy_path

SEED_MAX = 2**31 - 1  # the config's seed range is [0, 2**31 - 1] (issue 11)
EPISODES_MAX = 10**7  # evaluation.episodes is capped at 1e7 (issue 11)
MISSION_TRIALS_MAX = 100_000  # mission.trials (skydock's choice, docs/parameters.md)
LIMIT_S = 60.0


class Hang(BaseException):
    """The command ran past its time limit."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    def on_alarm(signum: int, frame: FrameType | None) -> None:
        raise Hang(f"no result after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run ``skydock argv``; assert exit 2 and one ``skydock: error:`` line; return that line."""
    capsys.readouterr()
    with time_limit(LIMIT_S):
        rc = main(list(argv))
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and lines[0].startswith("skydock: error: "), err
    assert "Traceback" not in err and "unexpected" not in err
    return lines[0]


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    """A short folder name (a UNIX socket path must stay under ~100 bytes)."""
    d = Path(tempfile.mkdtemp(prefix="sd", dir="/tmp"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


# ---------------------------------------------------------------------------- seeds

SEED_COMMANDS = {
    "evaluate": ["evaluate", "--controllers", "pd", "--episodes", "20"],
    "mission": ["mission", "--scenario", "near", "--trials", "1"],
    "sweep": ["sweep", "--controllers", "pd", "--episodes", "2"],
    "train": ["train"],
    "tune-pd": ["tune-pd"],
    "render": ["render", "--scenario", "near"],
}


@pytest.mark.parametrize("seed", ["-1", "-5", str(2**40), str(SEED_MAX + 1)])
@pytest.mark.parametrize("command", sorted(SEED_COMMANDS))
def test_seed_outside_the_config_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, seed: str
) -> None:
    out = tmp_path / "run"
    line = fails(capsys, *SEED_COMMANDS[command], "--seed", seed, "--out", str(out))
    assert f"--seed: {seed} is out of range" in line and f"[0, {SEED_MAX}]" in line, line
    assert not out.exists()


def test_the_largest_seed_is_accepted_by_the_parser(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """2**31 - 1 passes the seed check: the run stops later, at the missing policy file."""
    line = fails(capsys, "evaluate", "--controllers", "ppo", "--policy", str(tmp_path / "none.npz"),
                 "--seed", str(SEED_MAX), "--out", str(tmp_path / "run"))  # fmt: skip
    assert "--seed" not in line and "none.npz" in line


def test_set_seed_outside_the_range_is_the_same_kind_of_error(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(capsys, "config", "--set", "evaluation.seed=-1")
    assert "evaluation.seed" in line and "out of range" in line


# ---------------------------------------------------------------------------- counts


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["evaluate", "--episodes", "1e9"], f"--episodes: '1e9' is not an integer (write it as 1000000000); allowed range [1, {EPISODES_MAX}]"),
        (["evaluate", "--episodes", str(10**9)], f"--episodes: {10**9} is out of range; allowed range [1, {EPISODES_MAX}]"),
        (["evaluate", "--episodes", "0"], f"--episodes: 0 is out of range; allowed range [1, {EPISODES_MAX}]"),
        (["sweep", "--episodes", str(EPISODES_MAX + 1)], f"--episodes: {EPISODES_MAX + 1} is out of range"),
        (["reproduce", "--episodes", "1e9"], "--episodes: '1e9' is not an integer"),
        (["mission", "--trials", "1e9"], f"--trials: '1e9' is not an integer (write it as 1000000000); allowed range [1, {MISSION_TRIALS_MAX}]"),
        (["mission", "--trials", str(10**9)], f"--trials: {10**9} is out of range; allowed range [1, {MISSION_TRIALS_MAX}]"),
        (["mission", "--trials", "0"], "--trials: 0 is out of range"),
        (["reproduce", "--mission-trials", str(10**9)], f"--mission-trials: {10**9} is out of range; allowed range [0, {MISSION_TRIALS_MAX}]"),
        (["reproduce", "--compensated-episodes", "-1"], "--compensated-episodes: -1 is out of range"),
        (["evaluate", "--traces", "-1"], f"--traces: -1 is out of range; allowed range [0, {EPISODES_MAX}]"),
        (["evaluate", "--batch", "0"], "--batch: 0 is out of range"),
        (["evaluate", "--batch", "2.5"], "--batch: '2.5' is not an integer"),
        (["evaluate", "--difficulty", "nan"], "--difficulty: nan is out of range; allowed range [0, 1]"),
        (["evaluate", "--difficulty", "1.5"], "--difficulty: 1.5 is out of range"),
        (["evaluate", "--difficulty", "hard"], "--difficulty: 'hard' is not a number"),
        (["bench", "--seconds", "1e9"], "--seconds: 1e9 is out of range; allowed range (0, 600]"),
        (["bench", "--seconds", "-1"], "--seconds: -1 is out of range"),
        (["bench", "--seconds", "inf"], "--seconds: inf is out of range"),
        (["render", "--scenario", "near", "--max-seconds", "inf"], "--max-seconds: inf is out of range; allowed range [0, inf)"),
        (["render", "--scenario", "near", "--max-seconds", "-1"], "--max-seconds: -1 is out of range"),
    ],
)  # fmt: skip
def test_counts_outside_the_config_range_are_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    out = tmp_path / "run"
    extra = [] if argv[0] == "bench" else ["--out", str(out)]
    line = fails(capsys, *argv, *extra)
    assert needle in line, line
    assert not out.exists()


@pytest.mark.parametrize("command", ["evaluate", "sweep"])
@pytest.mark.parametrize("controllers", ["pd,pd", "pd, PD", "teacher,pd,teacher"])
def test_a_controller_named_twice(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, controllers: str
) -> None:
    out = tmp_path / "run"
    line = fails(capsys, command, "--controllers", controllers, "--episodes", "1", "--out", str(out))
    assert "--controllers" in line and "is given twice" in line
    assert not out.exists()


# ---------------------------------------------------------------------------- output folders


def _out_cases(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    return {
        "proc": (Path("/proc/skydock_x"), "cannot be created or written"),
        "below_a_file": (blocker / "run", "cannot be created or written"),
        "is_a_file": (blocker, "exists and is not a folder"),
    }


OUT_COMMANDS = {
    "evaluate": ["evaluate", "--controllers", "pd", "--episodes", "1", "--world", "terminal"],
    "mission": ["mission", "--trials", "1", "--controller", "pd"],
    "train": ["train"],
    "tune-pd": ["tune-pd"],
    "sweep": ["sweep", "--controllers", "pd", "--episodes", "1", "--param", "dropout=0"],
}


@pytest.mark.parametrize("case", ["proc", "below_a_file", "is_a_file"])
@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
def test_unusable_output_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, case: str) -> None:
    out, needle = _out_cases(tmp_path)[case]
    line = fails(capsys, *OUT_COMMANDS[command], "--out", str(out))
    assert str(out) in line and needle in line, line


def test_unusable_output_of_logs_and_docs(capsys: pytest.CaptureFixture[str], log_pair: tuple[Path, Path]) -> None:
    line = fails(capsys, "logs", "analyze", str(log_pair[0]), "--out", "/proc/skydock_x")
    assert "/proc/skydock_x cannot be created or written" in line
    line = fails(capsys, "docs", "--out", "/proc/skydock_x/parameters.md")
    assert "cannot write /proc/skydock_x/parameters.md" in line
    line = fails(capsys, "evaluate", "--controllers", "pd", "--out", "")
    assert "output folder name is empty" in line


# ---------------------------------------------------------------------------- policy files


def _shipped_arrays() -> dict[str, np.ndarray]:
    with np.load(shipped_policy_path("ppo")) as z:
        return {k: z[k] for k in z.files}


def _meta(a: dict[str, np.ndarray], **changes: object) -> dict[str, np.ndarray]:
    meta = json.loads(bytes(a["meta"]).decode())
    meta.update(changes)
    return {**a, "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)}


def _at(a: np.ndarray, value: float) -> np.ndarray:
    b = np.array(a, dtype=np.float64)
    b.flat[0] = value
    return b


def _policy_cases() -> dict[str, tuple[dict[str, np.ndarray], str]]:
    a = _shipped_arrays()
    meta = json.loads(bytes(a["meta"]).decode())
    return {
        "meta_is_a_list": (
            {**a, "meta": np.frombuffer(json.dumps([meta]).encode(), np.uint8)},
            "'meta' is a JSON list",
        ),
        "layers_is_a_string": (_meta(a, layers="3"), "meta 'layers' is '3'"),
        "unknown_activation": (_meta(a, activation="gelu"), "unknown activation 'gelu'"),
        "string_weights": ({**a, "W0": a["W0"].astype(str)}, "W0 has dtype <U"),
        "complex_weights": ({**a, "W1": a["W1"] + 0.5j}, "W1 has dtype complex"),
        "nan_weights": ({**a, "W2": _at(a["W2"], np.nan)}, "W2 holds 1 non-finite value"),
        "inf_bias": ({**a, "b1": _at(a["b1"], np.inf)}, "b1 holds 1 non-finite value"),
        "nan_obs_mean": ({**a, "obs_mean": _at(a["obs_mean"], np.nan)}, "obs_mean holds 1 non-finite value"),
        "inf_obs_std": ({**a, "obs_std": _at(a["obs_std"], np.inf)}, "obs_std holds 1 non-finite value"),
        "zero_obs_std": ({**a, "obs_std": _at(a["obs_std"], 0.0)}, "obs_std must be positive"),
        "negative_obs_std": ({**a, "obs_std": _at(a["obs_std"], -0.5)}, "obs_std must be positive"),
        "nan_log_std": ({**a, "log_std": _at(a["log_std"], np.nan)}, "log_std holds 1 non-finite value"),
        "wrong_W_shape": ({**a, "W0": np.zeros((11, a["W0"].shape[1]))}, "layer 0 expects 11 inputs"),
        "wrong_obs_std_shape": ({**a, "obs_std": np.ones(13)}, "obs_std has shape (13,), expected (12,)"),
        "wrong_log_std_shape": ({**a, "log_std": np.zeros(2)}, "log_std has shape (2,), expected (3,)"),
    }


@pytest.mark.parametrize("case", sorted(_policy_cases()))
def test_damaged_policy_file(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    arrays, needle = _policy_cases()[case]
    policy = tmp_path / "policy.npz"
    np.savez(policy, **arrays)  # type: ignore[arg-type]
    out = tmp_path / "run"
    line = fails(capsys, "evaluate", "--controllers", "ppo", "--policy", str(policy), "--episodes", "20",
                 "--world", "terminal", "--out", str(out))  # fmt: skip
    assert f"policy file {policy}" in line and needle in line, line
    assert not out.exists()


def test_damaged_policy_file_for_mission(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays, needle = _policy_cases()["nan_obs_mean"]
    policy = tmp_path / "policy.npz"
    np.savez(policy, **arrays)  # type: ignore[arg-type]
    line = fails(capsys, "mission", "--trials", "1", "--policy", str(policy), "--out", str(tmp_path / "run"))
    assert needle in line


# ---------------------------------------------------------------------------- the same log twice


@pytest.fixture(scope="module")
def log_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from skydock.fieldlog.synthetic import SyntheticTrial, write_pair

    trial = SyntheticTrial(duration_s=90.0, gps_hz=2.0, attitude_hz=5.0, thrust_hz=10.0, mag_hz=5.0, local_hz=5.0)
    return write_pair(trial, tmp_path_factory.mktemp("logs"))


@pytest.mark.parametrize("how", ["same_path", "symlink", "hard_link", "copy"])
def test_the_same_log_as_carrier_and_child(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], log_pair: tuple[Path, Path], how: str
) -> None:
    carrier = log_pair[0]
    child = tmp_path / "child.ulg"
    if how == "same_path":
        child = carrier
    elif how == "symlink":
        child.symlink_to(carrier)
    elif how == "hard_link":
        os.link(carrier, child)
    else:
        shutil.copyfile(carrier, child)
    out = tmp_path / "run"
    line = fails(capsys, "logs", "analyze", str(carrier), str(child), "--out", str(out))
    needle = "(a copy)" if how == "copy" else "(the same file)"
    assert f"child log {child}" in line and needle in line, line
    assert not out.exists()


def test_two_different_logs_are_not_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], log_pair: tuple[Path, Path]
) -> None:
    """Same size would not be enough: a child log whose bytes differ passes the check."""
    from skydock.fieldlog.reader import check_distinct_logs

    data = bytearray(log_pair[0].read_bytes())
    data[-1] ^= 1
    twin = tmp_path / "twin.ulg"
    twin.write_bytes(bytes(data))
    check_distinct_logs(log_pair[0], twin)  # no error
    check_distinct_logs(log_pair[0], log_pair[1])


# ---------------------------------------------------------------------------- FIFOs, sockets, devices


def _special(kind: str, where: Path) -> Path:
    if kind == "fifo":
        path = where / "x.fifo"
        os.mkfifo(path)  # reading it without a writer blocks forever
    elif kind == "socket":
        path = where / "x.sock"
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(path))
        s.close()
    elif kind == "device":
        path = Path("/dev/zero")  # reading it never ends
    else:
        path = where / "a_folder"
        path.mkdir()
    return path


KIND_TEXT = {
    "fifo": "is a FIFO (named pipe), not a regular file",
    "socket": "is a socket, not a regular file",
    "device": "is a character device, not a regular file",
    "folder": "is a folder",
}


@pytest.mark.parametrize("kind", sorted(KIND_TEXT))
@pytest.mark.parametrize("role", ["carrier", "child"])
def test_special_file_as_a_log(
    short_tmp: Path, capsys: pytest.CaptureFixture[str], log_pair: tuple[Path, Path], kind: str, role: str
) -> None:
    special = _special(kind, short_tmp)
    logs = [str(special)] if role == "carrier" else [str(log_pair[0]), str(special)]
    line = fails(capsys, "logs", "analyze", *logs, "--out", str(short_tmp / "run"), "--no-figures")
    assert f"{role} log {special}" in line and KIND_TEXT[kind] in line, line


OPTION_INPUTS = {
    "policy": (["evaluate", "--controllers", "ppo", "--policy"], "policy file"),
    "bc_policy": (["evaluate", "--controllers", "bc", "--bc-policy"], "policy file"),
    "mission_policy": (["mission", "--trials", "1", "--policy"], "policy file"),
    "reproduce_policy": (["reproduce", "--policy"], "policy file"),
    "config": (["evaluate", "--config"], "config file"),
    "config_of_logs": (["logs", "analyze", "x.ulg", "--config"], "config file"),
    "pd_gains": (["evaluate", "--controllers", "pd", "--pd-gains"], "PD gains file"),
    "sweep_pd_gains": (["sweep", "--controllers", "pd", "--pd-gains"], "PD gains file"),
    "render_trace": (["render", "--trace"], "mission trace"),
}


@pytest.mark.parametrize("kind", sorted(KIND_TEXT))
@pytest.mark.parametrize("option", sorted(OPTION_INPUTS))
def test_special_file_as_an_input_option(
    short_tmp: Path, capsys: pytest.CaptureFixture[str], option: str, kind: str
) -> None:
    argv, what = OPTION_INPUTS[option]
    special = _special(kind, short_tmp)
    out = short_tmp / "run"
    line = fails(capsys, *argv, str(special), "--out", str(out))
    assert f"{what} {special} {KIND_TEXT[kind]}" in line, line
    assert not out.exists()


def test_missing_input_files_name_the_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv, what in OPTION_INPUTS.values():
        line = fails(capsys, *argv, str(tmp_path / "nope"), "--out", str(tmp_path / "run"))
        assert f"{what} {tmp_path / 'nope'} does not exist" in line, line


def test_summarize_with_a_fifo_in_a_trial_does_not_hang(
    short_tmp: Path, capsys: pytest.CaptureFixture[str], log_pair: tuple[Path, Path]
) -> None:
    trial = short_tmp / "trials" / "cond" / "t1"
    trial.mkdir(parents=True)
    shutil.copyfile(log_pair[0], trial / "carrier.ulg")
    os.mkfifo(trial / "child.ulg")
    line = fails(capsys, "logs", "summarize", str(short_tmp / "trials"), "--out", str(short_tmp / "sum"))
    assert "child.ulg" in line and "FIFO" in line


# ---------------------------------------------------------------------------- usage errors


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["tune-pd", "--seeds", "1", "--out", "x"], "unrecognized arguments: --seeds 1"),
        (["evaluate", "--world", "mars", "--out", "x"], "evaluate: argument --world: invalid choice: 'mars'"),
        (["logs", "analyze"], "logs analyze: the following arguments are required: CARRIER.ulg, --out"),
        (["evaluate", "--controllers", ","], "--controllers: the list is empty"),
        (["evaluate", "--controllers", "lqr", "--out", "x"], "unknown controller 'lqr'"),
        (["nonsense"], "invalid choice: 'nonsense'"),
    ],
)
def test_usage_errors_are_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    line = fails(capsys, *argv)
    assert needle in line, line


def test_help_still_prints_and_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--help"]) == 0
    assert "--episodes" in capsys.readouterr().out
