"""The carrier-child link's signing key: one 32-byte secret per vehicle pair, in a small text file.

File format (UTF-8 text, mode 0600)::

    skydock-mavlink-key 1
    # optional comment lines (ignored), e.g. what the key is for
    <64 hex digits: the 32-byte MAVLink 2 signing secret>

The first line names the format and its version; blank lines and lines starting with ``#`` are
ignored; exactly one line of 64 hex digits follows. :func:`write_key` creates the file
atomically (a temporary file in the same folder, created 0600, then renamed; without
``force`` an existing file is never replaced, even by a concurrent writer). :func:`load_key`
refuses a file that group or others may read or write: the key lets whoever holds it steer
the other vehicle. The same file goes to both companions (``docs/deploy_link.md``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import secrets
import stat
import tempfile
from pathlib import Path

from skydock.errors import InputFileError, SkydockError

HEADER = "skydock-mavlink-key"
VERSION = 1
KEY_BYTES = 32
MAX_FILE_BYTES = 4096
_HEX = re.compile(r"[0-9a-fA-F]{64}")


class KeyFileError(InputFileError):
    """A key file is missing, malformed, or open to group/others."""


def new_key() -> bytes:
    """A fresh 32-byte secret from the operating system's CSPRNG (``secrets.token_bytes``)."""
    return secrets.token_bytes(KEY_BYTES)


def fingerprint(key: bytes) -> str:
    """A short public name of a key (first 16 hex digits of its SHA-256), to compare two copies without showing it."""
    return hashlib.sha256(b"skydock-mavlink-key\0" + bytes(key)).hexdigest()[:16]


def format_key(key: bytes) -> str:
    """The key file's text for ``key``."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"a link key is {KEY_BYTES} bytes, got {len(key)}")
    return (
        f"{HEADER} {VERSION}\n"
        "# MAVLink 2 signing key of one carrier-child pair (skydock keys new); copy to both companions, mode 0600\n"
        f"{key.hex()}\n"
    )


def write_key(path: str | Path, key: bytes | None = None, *, force: bool = False) -> bytes:
    """Write ``key`` (default: a new one) to ``path`` atomically with mode 0600; return the key.

    Without ``force`` an existing ``path`` is an error (:class:`~skydock.errors.SkydockError`).
    """
    p = Path(path)
    key = new_key() if key is None else bytes(key)
    text = format_key(key)
    if p.is_dir():
        raise SkydockError(f"key file {p} is a folder")
    if p.exists() and not force:
        raise SkydockError(f"key file {p} exists (use --force to replace it; both vehicles then need the new key)")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)  # created 0600
    except OSError as exc:
        raise SkydockError(f"cannot write key file {p} ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o600)
        if force:
            os.replace(tmp, p)
        else:
            os.link(tmp, p)  # fails if p appeared meanwhile: never replaces a key without force
    except FileExistsError:
        raise SkydockError(f"key file {p} exists (use --force to replace it)") from None
    except OSError as exc:
        raise SkydockError(f"cannot write key file {p} ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return key


def load_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path``; any problem is one :class:`KeyFileError` line naming the file."""
    p = Path(path)
    try:
        st = p.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise KeyFileError(f"key file {p} does not exist (create one with: skydock keys new --out {p})") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"key file {p} is not a regular file")
    if st.st_mode & 0o077:
        raise KeyFileError(
            f"key file {p} is open to group/others (mode {stat.S_IMODE(st.st_mode):04o}); a signing key is a "
            f"secret: chmod 600 {p}"
        )
    if st.st_size > MAX_FILE_BYTES:
        raise KeyFileError(f"key file {p} is {st.st_size} bytes, not a skydock key file (at most {MAX_FILE_BYTES})")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise KeyFileError(f"key file {p} is not text (expected a first line '{HEADER} {VERSION}')") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: cannot be read ({exc.strerror or exc})") from None
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if not lines or lines[0].split(" ")[0] != HEADER:
        raise KeyFileError(f"key file {p} is not a skydock MAVLink key (its first line must be '{HEADER} {VERSION}')")
    if lines[0] != f"{HEADER} {VERSION}":
        raise KeyFileError(f"key file {p}: unsupported format {lines[0]!r} (this skydock reads '{HEADER} {VERSION}')")
    body = lines[1:]
    if len(body) != 1 or not _HEX.fullmatch(body[0]):
        found = "no key line" if not body else f"{len(body)} lines" if len(body) > 1 else f"{len(body[0])} characters"
        raise KeyFileError(f"key file {p}: expected one line of 64 hex digits (a 32-byte key), found {found}")
    key = bytes.fromhex(body[0])
    if key == bytes(KEY_BYTES):
        raise KeyFileError(f"key file {p} holds the all-zero key (make a real one with: skydock keys new)")
    return key


__all__ = ["HEADER", "VERSION", "KeyFileError", "fingerprint", "format_key", "load_key", "new_key", "write_key"]
