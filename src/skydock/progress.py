"""Progress bars and phase lines of the long-running commands (one policy for all of them).

skydock's choice, modelled on tqdm's own ``disable=None`` behaviour and on tools such as
pip and cargo:

* Progress goes to **stderr**, never stdout (stdout stays parseable: ``skydock bench``
  prints JSON, ``skydock config`` TOML).
* A **bar** (:func:`progress_bar`) is drawn only when stderr is a terminal. Redirected to a
  file, a pipe or a CI log, a bar's carriage-return redraws would fill the log with
  half-lines, so it is left out; the environment variable ``SKYDOCK_PROGRESS=1`` forces it
  on (e.g. a CI log that wants the bars anyway), ``SKYDOCK_PROGRESS=0`` forces it off.
* A **phase line** (:func:`phase`, e.g. ``reproduce [2/6] PD tuning: ...``) is one plain line,
  written whether or not stderr is a terminal: it reads well in a log.
* ``--quiet`` (every long-running command has it) turns both off; the command's final summary
  on stdout stays.

A command passes ``progress=not args.quiet`` down; the library functions call
:func:`progress_bar` with ``enabled=progress``, which applies the terminal rule.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from typing import Any, TextIO

__all__ = ["ENV_VAR", "bars_enabled", "phase", "plural", "progress_bar"]

# Environment variable that forces bars on (1/true/yes/on/always) or off (0/false/no/off/never).
ENV_VAR = "SKYDOCK_PROGRESS"
_ON = ("1", "true", "yes", "on", "always")
_OFF = ("0", "false", "no", "off", "never")


def bars_enabled(requested: bool, stream: TextIO | None = None) -> bool:
    """Whether a bar is drawn: ``requested`` (not ``--quiet``), then ``SKYDOCK_PROGRESS``, else a TTY stderr."""
    if not requested:
        return False
    env = os.environ.get(ENV_VAR, "").strip().lower()
    if env in _ON:
        return True
    if env in _OFF:
        return False
    s = sys.stderr if stream is None else stream
    try:
        return bool(s.isatty())
    except (AttributeError, ValueError):  # closed or replaced stream
        return False


def progress_bar(
    iterable: Iterable[Any] | None = None,
    *,
    total: float | None = None,
    desc: str = "",
    unit: str = "it",
    enabled: bool = True,
    leave: bool = False,
    **kwargs: Any,
) -> Any:
    """A :class:`tqdm.tqdm` on stderr, disabled unless :func:`bars_enabled` (a disabled bar is a no-op).

    ``leave=False`` by default: a finished bar is erased, the command's own summary line follows.
    """
    from tqdm import tqdm

    kwargs.setdefault("mininterval", 0.5)
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(
        iterable,
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=not bars_enabled(enabled),
        leave=leave,
        **kwargs,
    )


def phase(text: str, enabled: bool = True) -> None:
    """One plain progress line on stderr (shown in logs too; not with ``--quiet``)."""
    if enabled:
        print(text, file=sys.stderr, flush=True)


def plural(n: int, singular: str, plural_form: str | None = None) -> str:
    """``"1 trial"``, ``"2 trials"``: the count with the noun in the right number."""
    return f"{n} {singular if n == 1 else (plural_form or singular + 's')}"
