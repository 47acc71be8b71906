"""``skydock logs analyze`` and ``skydock logs summarize``.

Config: the ``fieldlog`` section of the root config (``--config FILE`` with a ``[fieldlog]``
table, ``--set fieldlog.events.thrust_step_min_rel=0.04``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from skydock.errors import SkydockError
from skydock.fieldlog.config import FieldLogConfig

SECTION = "fieldlog"


def _n(k: int, noun: str) -> str:
    """``1 trial``, ``2 trials``."""
    return f"{k} {noun}{'' if k == 1 else 's'}"


def resolve_config(config_path: str | None, overrides: list[str]) -> tuple[FieldLogConfig, str]:
    """The ``fieldlog`` section of the resolved root config, and the whole config as TOML."""
    from skydock import config as root

    cfg = root.load_config(config_path, overrides)
    return cfg.fieldlog, root.to_toml(cfg)


def _cmd_analyze(args: argparse.Namespace) -> int:
    from skydock.fieldlog.analysis import analyze, write_outputs
    from skydock.fieldlog.reader import check_distinct_logs
    from skydock.runio import prepare_run_dir

    overrides = list(args.overrides)
    if args.labels:
        overrides.append(f"{SECTION}.events.labels={args.labels}")
    cfg, toml_text = resolve_config(args.config, overrides)
    check_distinct_logs(args.carrier, args.child)  # a log paired with itself (or a copy) is refused
    out = prepare_run_dir(args.out, args.force)
    try:
        res = analyze(args.carrier, args.child, cfg)
        write_outputs(res, out, figures=not args.no_figures, config_toml=toml_text)
    except SkydockError:
        raise
    except Exception as exc:  # last line of defence: damaged input must never end in a traceback
        raise SkydockError(
            f"could not analyse {args.carrier}{' and ' + args.child if args.child else ''}: "
            f"unexpected {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''} (please report)"
        ) from None
    m = res.metrics.values if res.metrics else {}
    labels = " ".join(f"{e.label}={e.kind}@{e.t_s:.2f}s" for e in (res.events.events if res.events else []))
    print(f"wrote {out}/metrics.json, report.md, config.toml" + (f", {', '.join(res.figures)}" if res.figures else ""))
    if labels:
        print(f"events: {labels}")
    shown = {k: m.get(k) for k in ("independent_flight_s", "max_horizontal_separation_m", "mission_success")}
    print("metrics: " + ", ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in shown.items()))
    errors = res.errors()
    if errors:
        more = f" (+{len(errors) - 1} more)" if len(errors) > 1 else ""
        raise SkydockError(f"{errors[0].line()}{more}; partial results in {out}")
    return 0


def _cmd_summarize(args: argparse.Namespace) -> int:
    from skydock.fieldlog.summary import summarize
    from skydock.runio import prepare_run_dir

    cfg, toml_text = resolve_config(args.config, list(args.overrides))
    root_dir = Path(args.trials_dir)
    if not root_dir.is_dir():
        raise SkydockError(f"trials folder {root_dir} does not exist or is not a folder")
    default_out = Path("runs") / f"logs-summary-{root_dir.resolve().name}"
    out = prepare_run_dir(args.out or default_out, args.force, "summary.json")
    result = summarize(root_dir, out, cfg, figures=not args.no_figures, config_toml=toml_text)
    print(
        f"wrote {out}/summary.json, summary.md ({_n(result.n_trials, 'trial')} in {_n(len(result.conditions), 'condition')})"
    )
    if result.problems:
        more = f" (+{len(result.problems) - 1} more)" if len(result.problems) > 1 else ""
        raise SkydockError(f"{result.problems[0]}{more}; see {out}/summary.md")
    return 0


def register(subparsers: Any) -> None:
    """Add ``logs analyze`` and ``logs summarize`` to the ``skydock`` parser."""
    from skydock.cli import add_config_arguments

    logs = subparsers.add_parser("logs", help="analyse PX4 flight logs of the carrier and the child")
    sub = logs.add_subparsers(dest="logs_command", metavar="SUBCOMMAND")

    def _help(_: argparse.Namespace) -> int:
        logs.print_help()
        return 2

    logs.set_defaults(func=_help)

    a = sub.add_parser(
        "analyze",
        help="analyse one trial: carrier and child .ulg (or one log alone)",
        description="Synchronise the carrier and child PX4 logs by GNSS UTC, detect release and docking, "
        "and write metrics.json, report.md and figures into --out.",
    )
    a.add_argument("carrier", metavar="CARRIER.ulg", help="the carrier's (mothership's) PX4 log")
    a.add_argument("child", metavar="CHILD.ulg", nargs="?", help="the child's PX4 log (optional)")
    a.add_argument("--out", required=True, metavar="DIR", help="run folder for the outputs")
    a.add_argument("--force", action="store_true", help="overwrite results already in --out")
    a.add_argument("--labels", choices=("ABCD", "MNOP"), help="event letters (default from config: ABCD)")
    a.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_config_arguments(a)
    a.set_defaults(func=_cmd_analyze)

    s = sub.add_parser(
        "summarize",
        help="per-condition table over a folder of trials",
        description="DIR_OF_TRIALS holds one folder per condition, each with one folder per trial holding "
        "the carrier and child .ulg (or a metrics.json from 'logs analyze'); trial folders directly in "
        "DIR_OF_TRIALS form one condition.",
    )
    s.add_argument("trials_dir", metavar="DIR_OF_TRIALS")
    s.add_argument("--out", metavar="DIR", help="run folder (default runs/logs-summary-<name>)")
    s.add_argument("--force", action="store_true", help="overwrite results already in --out")
    s.add_argument("--no-figures", action="store_true", help="skip the per-trial figures")
    add_config_arguments(s)
    s.set_defaults(func=_cmd_summarize)
