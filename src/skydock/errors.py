"""User-facing errors: each one prints as a single line and exits with code 2."""

from __future__ import annotations


class SkydockError(Exception):
    """An error caused by the user's input (config, file, argument); printed as one line."""

    exit_code = 2


class ConfigError(SkydockError):
    """A config key is unknown, of the wrong type, or out of its allowed range."""


class InputFileError(SkydockError):
    """An input file (policy, log, TOML) is missing, truncated, corrupt or of the wrong shape."""
