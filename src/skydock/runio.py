"""Run folders and atomic writes.

Every command writes into a run folder: the resolved config, ``metrics.json``, figures
and logs. Each file is written to a temporary name in the same folder and renamed, so a
crash never leaves a half-written result. An existing run folder with results is not
overwritten without ``force``.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

from skydock.errors import InputFileError, SkydockError

_SPECIAL_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def check_input_file(path: str | Path, what: str) -> Path:
    """Refuse, before it is opened, an input that is not a readable regular file.

    A FIFO, socket or device would block or never end when read, a folder is not a file;
    each gives one :class:`~skydock.errors.InputFileError` line naming ``what`` (e.g.
    ``"policy file"``), the path and the problem. Symbolic links are followed.
    """
    p = Path(path)
    try:
        st = p.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise InputFileError(f"{what} {p} does not exist (no such file)") from None
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise InputFileError(f"{what} {p}: cannot be read ({reason})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputFileError(f"{what} {p} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        kind = next((name for test, name in _SPECIAL_KINDS if test(st.st_mode)), "not a regular file")
        raise InputFileError(f"{what} {p} is {kind}, not a regular file; refused before reading")
    if not os.access(p, os.R_OK):
        raise InputFileError(f"{what} {p}: cannot be read (permission denied)")
    return p


def _default(o: Any) -> Any:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None  # type: ignore[assignment]
    if np is not None:
        if isinstance(o, np.integer):
            return int(o)
        if isinstance(o, np.floating):
            return float(o)
        if isinstance(o, np.bool_):
            return bool(o)
        if isinstance(o, np.ndarray):
            return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "value"):  # enums
        return o.value
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    """Replace non-finite floats by None so the JSON is standard."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file and rename."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise SkydockError(f"cannot write {path} ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; results are ordinary files
        os.replace(tmp, path)
    except OSError as exc:  # disk full, folder removed meanwhile, ...: one line, not a traceback
        Path(tmp).unlink(missing_ok=True)
        raise SkydockError(f"cannot write {path} ({exc.strerror or exc})") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    text = json.dumps(_clean(json.loads(json.dumps(obj, default=_default))), indent=2, sort_keys=False)
    return write_text_atomic(path, text + "\n")


def save_figure_atomic(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return write_bytes_atomic(path, buf.getvalue())


def make_run_dir(path: str | Path) -> Path:
    """Create the folder ``path`` (and its parents) and check that a file can be written in it.

    A file is created in it and removed, so an output under ``/proc``, on a read-only disk or
    below a file fails here, before any work, with one :class:`~skydock.errors.SkydockError`
    line naming the folder.
    """
    if not str(path).strip():  # Path("") would be the current folder
        raise SkydockError("output folder name is empty; give a folder")
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise SkydockError(f"output path {path} exists and is not a folder")
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".skydock-write-probe.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise SkydockError(f"output folder {path} cannot be created or written ({reason})") from None
    return path


def prepare_run_dir(path: str | Path, force: bool = False, marker: str = "metrics.json") -> Path:
    """Create the run folder (:func:`make_run_dir`); refuse to reuse one holding ``marker`` unless ``force``."""
    if str(path).strip():
        p = Path(path)
        try:
            holds = p.is_dir() and (p / marker).exists()
        except (OSError, ValueError):
            holds = False
        if holds and not force:
            raise SkydockError(f"output folder {p} already holds results ({marker}); use --force to overwrite")
    return make_run_dir(path)
