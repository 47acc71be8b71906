"""Link key files: ``skydock keys new`` / ``check`` and :func:`load_key`'s one-line refusals."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from skydock import cli
from skydock.deploy.keys import HEADER, KeyFileError, fingerprint, format_key, load_key, write_key
from skydock.errors import SkydockError

KEY = bytes(range(32))


@pytest.fixture(autouse=True)
def keys_command(monkeypatch: pytest.MonkeyPatch) -> None:
    """``skydock keys`` registered whether or not cli.py lists it yet."""
    if "skydock.commands.keys" not in cli.COMMAND_MODULES:
        monkeypatch.setattr(cli, "COMMAND_MODULES", (*cli.COMMAND_MODULES, "skydock.commands.keys"))


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run ``skydock argv``; assert exit 2 and one ``skydock: error:`` line (no traceback); return it."""
    rc, _, err = run(capsys, *argv)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skydock: error:"), err
    return lines[0]


def secret_file(path: Path, text: str | bytes, mode: int = 0o600) -> Path:
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    path.chmod(mode)
    return path


def test_write_and_load_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "pair.key"
    key = write_key(p)
    assert len(key) == 32 and load_key(p) == key
    assert stat.S_IMODE(p.stat().st_mode) == 0o600
    lines = p.read_text().splitlines()
    assert lines[0] == f"{HEADER} 1" and lines[-1] == key.hex()
    assert [f.name for f in tmp_path.iterdir()] == ["pair.key"]  # no temporary left behind
    assert write_key(tmp_path / "b.key") != key  # a fresh secret each time


def test_refuses_to_overwrite_without_force(tmp_path: Path) -> None:
    p = tmp_path / "pair.key"
    first = write_key(p)
    with pytest.raises(SkydockError, match="exists"):
        write_key(p)
    assert load_key(p) == first
    second = write_key(p, force=True)
    assert load_key(p) == second != first
    assert stat.S_IMODE(p.stat().st_mode) == 0o600


def test_new_under_a_permissive_umask_is_still_0600(tmp_path: Path) -> None:
    old = os.umask(0)
    try:
        write_key(tmp_path / "k")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "k").stat().st_mode) == 0o600


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "first line must be"),
        ("hello\n" + KEY.hex() + "\n", "is not a skydock MAVLink key"),
        (f"{HEADER} 2\n{KEY.hex()}\n", "unsupported format"),
        (f"{HEADER} 1\n", "found no key line"),
        (f"{HEADER} 1\n{KEY.hex()[:-2]}\n", "found 62 characters"),
        (f"{HEADER} 1\n{'zz' * 32}\n", "64 hex digits"),
        (f"{HEADER} 1\n{KEY.hex()}\n{KEY.hex()}\n", "found 2 lines"),
        (f"{HEADER} 1\n{'00' * 32}\n", "all-zero key"),
        (b"\xff\xfe\x00binary", "is not text"),
    ],
)
def test_bad_format_is_one_line(tmp_path: Path, text: str | bytes, words: str) -> None:
    p = secret_file(tmp_path / "k", text)
    with pytest.raises(KeyFileError) as exc:
        load_key(p)
    assert words in str(exc.value) and str(p) in str(exc.value) and "\n" not in str(exc.value)


def test_comments_and_blank_lines_are_ignored(tmp_path: Path) -> None:
    p = secret_file(tmp_path / "k", f"{HEADER} 1\n\n# carrier 1 <-> child 2\n  {KEY.hex().upper()}  \n")
    assert load_key(p) == KEY
    assert load_key(secret_file(tmp_path / "k2", format_key(KEY))) == KEY


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o602, 0o660])
def test_open_permissions_refused(tmp_path: Path, mode: int) -> None:
    p = secret_file(tmp_path / "k", format_key(KEY), mode)
    with pytest.raises(KeyFileError, match=f"open to group/others \\(mode {mode:04o}\\).*chmod 600"):
        load_key(p)


def test_missing_and_folder(tmp_path: Path) -> None:
    with pytest.raises(KeyFileError, match=r"does not exist .*skydock keys new"):
        load_key(tmp_path / "nope.key")
    with pytest.raises(KeyFileError, match="not a regular file"):
        load_key(tmp_path)


# ---------------------------------------------------------------------------------------------- command line


def test_cli_new_and_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "sub" / "pair.key"
    rc, out, _ = run(capsys, "keys", "new", "--out", str(p))
    key = load_key(p)
    assert rc == 0 and fingerprint(key) in out and key.hex() not in out
    assert "exists" in fails(capsys, "keys", "new", "--out", str(p))
    rc, _, _ = run(capsys, "keys", "new", "--out", str(p), "--force")
    assert rc == 0 and load_key(p) != key
    rc, out, _ = run(capsys, "keys", "check", str(p))
    assert rc == 0 and fingerprint(load_key(p)) in out


def test_cli_bad_key_files_are_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "does not exist" in fails(capsys, "keys", "check", str(tmp_path / "missing.key"))
    wrong = secret_file(tmp_path / "wrong.key", "skydock-mavlink-key 1\n1234\n")
    assert "64 hex digits" in fails(capsys, "keys", "check", str(wrong))
    open_ = secret_file(tmp_path / "open.key", format_key(KEY), 0o644)
    assert "open to group/others" in fails(capsys, "keys", "check", str(open_))
    assert "--out" in fails(capsys, "keys", "new")
    assert "is a folder" in fails(capsys, "keys", "new", "--out", str(tmp_path))
