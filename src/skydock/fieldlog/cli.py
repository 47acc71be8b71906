"""``skydock logs analyze`` and ``skydock logs summarize``.

Config: the ``fieldlog`` section of the root config (``--config FILE`` with a ``[fieldlog]``
table, ``--set fieldlog.events.thrust_step_min_rel=0.04``). Until the root config carries a
``fieldlog`` section, the section is built here from the same sources and the rest of the
file/overrides is still validated by :func:`skydock.config.load_config`.
"""

from __future__ import annotations

import argparse
import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from skydock.errors import ConfigError, SkydockError
from skydock.fieldlog.config import FieldLogConfig

SECTION = "fieldlog"


@dataclasses.dataclass(frozen=True)
class _FieldLogOnly:
    fieldlog: FieldLogConfig = dataclasses.field(default_factory=FieldLogConfig)


def _root_has_section() -> bool:
    from skydock import config as root

    return SECTION in {f.name for f in dataclasses.fields(root.SkydockConfig)}


def resolve_config(config_path: str | None, overrides: list[str]) -> tuple[FieldLogConfig, str]:
    """The ``FieldLogConfig`` and the resolved config as TOML (root config plus this section)."""
    from skydock import config as root

    if _root_has_section():
        cfg = root.load_config(config_path, overrides)
        return getattr(cfg, SECTION), root.to_toml(cfg)
    # standalone: split off the fieldlog keys, validate the rest with the root loader
    file_data: dict[str, Any] = {}
    if config_path is not None:
        p = Path(config_path)
        try:
            file_data = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read config file {p}: {exc.strerror or exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {p} is not valid TOML: {exc}") from None
    mine_file = file_data.pop(SECTION, {})
    mine_over = [o for o in overrides if o.strip().startswith(SECTION + ".")]
    rest_over = [o for o in overrides if o not in mine_over]
    nested = root.parse_overrides(mine_over).get(SECTION, {})
    if not isinstance(mine_file, dict):
        raise ConfigError(f"{SECTION} must be a table in the config file")
    section_cfg = _build_section(FieldLogConfig, _merge(mine_file, nested), SECTION + ".")
    # the other sections of the file and overrides: validated by the root config
    rest = _merge(file_data, root.parse_overrides(rest_over))
    root_cfg = root.with_overrides(root.SkydockConfig(), _flatten(rest)) if rest else root.SkydockConfig()
    text = root.to_toml(root_cfg).rstrip() + "\n\n" + root.to_toml(_FieldLogOnly(section_cfg))
    return section_cfg, text


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _build_section(cls: type, data: Any, prefix: str) -> Any:
    """Build a (nested) config dataclass from a mapping, naming unknown keys."""
    import typing

    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.')} must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for k, v in data.items():
        if k not in names:
            raise ConfigError(f"unknown config key {prefix}{k}; allowed keys here: {', '.join(sorted(names))}")
        sub = hints[k]
        if dataclasses.is_dataclass(sub):
            kwargs[k] = _build_section(sub, v, f"{prefix}{k}.")  # type: ignore[arg-type]
        else:
            kwargs[k] = float(v) if sub is float and isinstance(v, int) and not isinstance(v, bool) else v
    return cls(**kwargs)


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _cmd_analyze(args: argparse.Namespace) -> int:
    from skydock.fieldlog.analysis import analyze, write_outputs
    from skydock.runio import prepare_run_dir

    overrides = list(args.overrides)
    if args.labels:
        overrides.append(f"{SECTION}.events.labels={args.labels}")
    cfg, toml_text = resolve_config(args.config, overrides)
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
    print(f"wrote {out}/summary.json, summary.md ({result.n_trials} trials in {len(result.conditions)} conditions)")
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
