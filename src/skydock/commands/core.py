"""``skydock bench``, ``skydock docs`` and ``skydock config``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import float_in
from skydock.config import load_config, parameter_reference, to_toml
from skydock.runio import write_text_atomic

# Longest timed window of ``skydock bench`` (s): a throughput estimate settles within seconds.
BENCH_SECONDS_MAX = 600.0


def _bench(args: argparse.Namespace) -> int:
    from skydock.bench import rigid_throughput, run_terminal_bench

    cfg = load_config(args.config, args.overrides)
    report = run_terminal_bench(cfg, seconds=args.seconds)
    if not args.skip_rigid:
        report["rigid"] = rigid_throughput(128, cfg, seconds=2 * args.seconds)
    print(json.dumps(report, indent=2))
    return 0


def _docs(args: argparse.Namespace) -> int:
    text = parameter_reference(load_config(args.config, args.overrides))
    if args.out is None or args.out == "-":  # no --out: stdout, never a file in the current directory
        sys.stdout.write(text)
    else:
        write_text_atomic(Path(args.out), text)
        print(f"wrote {args.out}")
    return 0


def _config(args: argparse.Namespace) -> int:
    sys.stdout.write(to_toml(load_config(args.config, args.overrides)))
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="measure simulator throughput; prints JSON")
    add_config_arguments(p)
    p.add_argument(
        "--seconds",
        type=float_in(0.0, BENCH_SECONDS_MAX, lo_open=True),
        default=1.0,
        help=f"length of each timed window, at most {BENCH_SECONDS_MAX:g} s (default 1 s)",
    )
    p.add_argument("--skip-rigid", action="store_true", help="measure the terminal simulator only")
    p.set_defaults(func=_bench)

    p = sub.add_parser(
        "docs",
        help="print the parameter reference generated from the config tree (--out FILE writes it, e.g. "
        "docs/parameters.md)",
    )
    add_config_arguments(p)
    p.add_argument(
        "--out", default=None, metavar="FILE", help="output Markdown file (default: print to stdout; - is stdout too)"
    )
    p.set_defaults(func=_docs)

    p = sub.add_parser("config", help="print the resolved config as TOML")
    add_config_arguments(p)
    p.set_defaults(func=_config)
