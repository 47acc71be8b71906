"""The ``skydock`` command line.

Each command group lives in its own module that exposes ``register(subparsers)``;
the parser sets ``func`` to a callable taking the parsed arguments and returning an
exit code. A :class:`~skydock.errors.SkydockError` becomes one line on stderr and exit
code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from skydock import __version__
from skydock.errors import SkydockError

# Modules that contribute sub-commands, in help order.
COMMAND_MODULES: tuple[str, ...] = (
    "skydock.commands.core",
    "skydock.commands.learning",
    "skydock.commands.evaluate",
    "skydock.commands.sweep",
    "skydock.commands.mission",
    "skydock.commands.render",
    "skydock.commands.vision",
    "skydock.commands.export",
    "skydock.commands.keys",
    "skydock.commands.sitl",
    "skydock.commands.companion",
    "skydock.fieldlog.cli",
)


class SkydockArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one ``skydock: error:`` line (exit code 2).

    argparse prints the usage block and ``prog: error: message``; skydock prints every
    user error the same way, one line naming the command and the argument. Sub-command
    parsers inherit this class.
    """

    def error(self, message: str) -> NoReturn:
        cmd = self.prog.removeprefix("skydock").strip()
        text = " ".join(message.split())
        where = f"{cmd}: " if cmd else ""
        self.exit(2, f"skydock: error: {where}{text} (see '{self.prog} --help')\n")


def _config_file(text: str) -> str:
    from skydock.commands.argtypes import input_file

    return input_file("config file")(text)


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """The common ``--config FILE`` and ``--set key=value`` options."""
    parser.add_argument("--config", metavar="FILE", type=_config_file, help="TOML file with config overrides")
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override one config value, e.g. --set sensors.marker.dropout_prob=0.2 (repeatable)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = SkydockArgumentParser(
        prog="skydock",
        description="Autonomous micro-UAV recovery onto a flying carrier: simulate, train, evaluate, analyse logs.",
    )
    parser.add_argument("--version", action="version", version=f"skydock {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):  # command group not installed
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (one line already printed), --help or --version
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SkydockError as exc:
        print(f"skydock: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("skydock: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
