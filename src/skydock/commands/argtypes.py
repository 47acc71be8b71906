"""``argparse`` types for the command line: numbers checked against the config's ranges, input files.

Each factory returns a converter for ``add_argument(type=...)``. A bad value raises
:class:`argparse.ArgumentTypeError`, which the ``skydock`` parser prints as one
``skydock: error:`` line (exit code 2) before any work starts. Ranges are read from the
config tree's parameter metadata (e.g. ``evaluation.seed`` is [0, 2**31 - 1]), so the
command line and the config allow the same values and the numbers live in one place.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from skydock.config_base import _type_hints
from skydock.errors import InputFileError
from skydock.runio import check_input_file


def config_range(key: str) -> tuple[float | None, float | None]:
    """The allowed closed range ``(lo, hi)`` of the config parameter at dotted ``key``."""
    from skydock.config import SkydockConfig

    cls: type = SkydockConfig
    parts = key.split(".")
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            raise KeyError(f"no config parameter {key!r}")
        if i == len(parts) - 1:
            meta = fields[part].metadata
            return meta.get("lo"), meta.get("hi")
        cls = _type_hints(cls)[part]
    raise KeyError(key)  # pragma: no cover - an empty key


def _fmt(x: float | None) -> str:
    if x is None:
        return "inf"
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _range_text(lo: float | None, hi: float | None, source: str | None) -> str:
    text = f"{'(-inf' if lo is None else '[' + _fmt(lo)}, {'inf)' if hi is None else _fmt(hi) + ']'}"
    return f"{text} ({source})" if source else text


def int_in(lo: int | None, hi: int | None, source: str | None = None) -> Callable[[str], int]:
    """An integer in the closed range ``[lo, hi]`` (``None``: unbounded); ``source`` names where the range is from."""

    def parse(text: str) -> int:
        rng = _range_text(lo, hi, source)
        try:
            value = int(str(text).strip(), 10)
        except ValueError:
            hint = ""
            try:
                f = float(text)
                if math.isfinite(f) and f.is_integer():
                    hint = f" (write it as {int(f)})"
            except ValueError:
                pass
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer{hint}; allowed range {rng}") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"{value} is out of range; allowed range {rng}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(
    lo: float | None, hi: float | None, source: str | None = None, lo_open: bool = False
) -> Callable[[str], float]:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``); ``None``: unbounded."""

    def parse(text: str) -> float:
        rng = _range_text(lo, hi, source)
        if lo_open:
            rng = "(" + rng[1:]
        try:
            value = float(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed range {rng}") from None
        bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
        if not math.isfinite(value) or bad_lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed range {rng}")
        return value

    parse.__name__ = "number"
    return parse


def config_int(key: str) -> Callable[[str], int]:
    """An integer in the range of the config parameter ``key`` (for example ``"evaluation.seed"``)."""
    lo, hi = config_range(key)
    return int_in(None if lo is None else int(lo), None if hi is None else int(hi), key)


def config_int_from(key: str, lo: int) -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` where ``hi`` is the upper bound of config parameter ``key``."""
    _, hi = config_range(key)
    return int_in(lo, None if hi is None else int(hi), f"the upper bound of {key}" if hi is not None else None)


def config_float(key: str) -> Callable[[str], float]:
    """A finite number in the range of the config parameter ``key``."""
    lo, hi = config_range(key)
    return float_in(lo, hi, key)


def input_file(what: str) -> Callable[[str], str]:
    """A path that must name a readable regular file (a FIFO, socket or device is refused unopened)."""

    def parse(text: str) -> str:
        try:
            check_input_file(text, what)
        except InputFileError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    parse.__name__ = "file"
    return parse


def controller_list(text: str) -> str:
    """``"PPO, pd"`` -> ``"ppo,pd"``: known names, each once, at least one."""
    from skydock.controllers.registry import CONTROLLER_NAMES

    names: list[str] = []
    for part in str(text).split(","):
        name = part.strip().lower()
        if not name:
            continue
        if name not in CONTROLLER_NAMES:
            raise argparse.ArgumentTypeError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLER_NAMES)}")
        if name in names:
            raise argparse.ArgumentTypeError(f"controller {name!r} is given twice in {text!r}; name each once")
        names.append(name)
    if not names:
        raise argparse.ArgumentTypeError(f"the list is empty; choose from {', '.join(CONTROLLER_NAMES)}")
    return ",".join(names)


def output_dir(text: str) -> Path:
    """A run folder that can be created and written: checked at parse time, before any work, and left as it was.

    Missing folders are created to write a probe file and removed again, so an output under
    ``/proc``, on a read-only disk, below a regular file or with an empty name is one error line.
    """
    if not str(text).strip():  # Path("") would be the current folder
        raise argparse.ArgumentTypeError("output folder name is empty; give a folder")
    path = Path(text)
    created: list[Path] = []
    try:
        if path.exists() and not path.is_dir():
            raise argparse.ArgumentTypeError(f"output path {path} exists and is not a folder")
        missing, q = [], path
        while not q.exists() and q != q.parent:
            missing.append(q)
            q = q.parent
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
        fd, probe = tempfile.mkstemp(prefix=".skydock-write-probe.", dir=path)
        os.close(fd)
        os.unlink(probe)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise argparse.ArgumentTypeError(f"output folder {path} cannot be created or written ({reason})") from None
    finally:
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()
    return path
