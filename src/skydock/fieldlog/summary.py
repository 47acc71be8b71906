"""``skydock logs summarize``: the paper's per-condition outdoor table over a folder of trials.

Layout of ``DIR_OF_TRIALS`` (sorted by name)::

    DIR_OF_TRIALS/<condition>/<trial>/{carrier log, child log}.ulg    # one folder per condition
    DIR_OF_TRIALS/<trial>/...                                         # or: one condition, named after the folder

A trial folder holds two ``.ulg`` files told apart by ``summary.carrier_name_pattern`` and
``summary.child_name_pattern`` (case-insensitive regular expressions on the file name; if only
one name matches, the other file takes the other role), or a ``metrics.json`` written by
``skydock logs analyze`` (reused as it is). A single ``.ulg`` is analysed as a carrier-only
trial. Each trial is analysed into ``OUT/trials/<condition>/<trial>/``. Trials that cannot be read are
listed and not counted; trials whose logs are readable but whose outcome cannot be judged
(an analysis with errors that shows no successful mission:
:meth:`~skydock.fieldlog.result.Analysis.unanalysable_reason`) are counted as *not analysable*,
never as failed missions.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skydock.errors import SkydockError
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.report import ConditionSummary, condition_column, summary_table


@dataclass
class TrialSpec:
    condition: str
    name: str
    folder: Path
    carrier: Path | None = None
    child: Path | None = None
    metrics_json: Path | None = None
    error: str | None = None


@dataclass
class SummaryResult:
    conditions: list[ConditionSummary]
    n_trials: int
    problems: list[str] = field(default_factory=list)


def _is_trial(d: Path) -> bool:
    return any(d.glob("*.ulg")) or (d / "metrics.json").is_file()


def _pair(spec: TrialSpec, cfg: FieldLogConfig) -> TrialSpec:
    logs = sorted(spec.folder.glob("*.ulg"))
    if not logs:
        spec.metrics_json = spec.folder / "metrics.json"
        return spec
    c_re = re.compile(cfg.summary.carrier_name_pattern, re.IGNORECASE)
    ch_re = re.compile(cfg.summary.child_name_pattern, re.IGNORECASE)
    if len(logs) == 1:
        spec.carrier = logs[0]
        return spec
    carriers = [p for p in logs if c_re.search(p.name) and not ch_re.search(p.name)]
    children = [p for p in logs if ch_re.search(p.name) and not c_re.search(p.name)]
    if len(logs) == 2 and len(carriers) == 1 and not children:
        children = [p for p in logs if p != carriers[0]]
    if len(logs) == 2 and len(children) == 1 and not carriers:
        carriers = [p for p in logs if p != children[0]]
    if len(carriers) != 1 or len(children) != 1:
        spec.error = (
            f"cannot tell carrier and child apart among {', '.join(p.name for p in logs)} "
            f"(patterns {cfg.summary.carrier_name_pattern!r} / {cfg.summary.child_name_pattern!r})"
        )
        return spec
    spec.carrier, spec.child = carriers[0], children[0]
    return spec


def discover(root: Path, cfg: FieldLogConfig) -> list[TrialSpec]:
    """All trials under ``root``, grouped by condition (see the module docstring)."""
    specs: list[TrialSpec] = []
    subdirs = sorted(
        p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".") and not (p / "summary.json").exists()
    )
    if _is_trial(root) and not subdirs:
        return [_pair(TrialSpec(root.name, root.name, root), cfg)]
    for d in subdirs:
        if _is_trial(d):
            specs.append(_pair(TrialSpec(root.name, d.name, d), cfg))
            continue
        for t in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
            if _is_trial(t):
                specs.append(_pair(TrialSpec(d.name, t.name, t), cfg))
    return specs


def _analyse_trial(spec: TrialSpec, out: Path, cfg: FieldLogConfig, figures: bool) -> dict[str, Any]:
    from skydock.fieldlog.analysis import analyze, write_outputs

    entry: dict[str, Any] = {"trial": spec.name, "folder": str(spec.folder), "metrics": None, "errors": []}
    if spec.error:
        entry["error"] = spec.error
        return entry
    if spec.metrics_json is not None:
        try:
            data = json.loads(spec.metrics_json.read_text(encoding="utf-8"))
            entry["metrics"] = dict(data["metrics"])
            entry["errors"] = [
                f"{p['where']}: {p['message']}" for p in data.get("problems", []) if p["severity"] == "error"
            ]
            entry["source"] = str(spec.metrics_json)
            if not entry["metrics"].get("mission_success") and (entry["errors"] or data.get("outcome_judged") is False):
                entry["unanalysable"] = (
                    data.get("unanalysable_reason") or (entry["errors"] or ["outcome not judged"])[0]
                )
        except (OSError, ValueError, KeyError, TypeError) as exc:
            entry["error"] = f"{spec.metrics_json}: not a readable metrics.json ({type(exc).__name__})"
        return entry
    assert spec.carrier is not None
    try:
        res = analyze(spec.carrier, spec.child, cfg)
    except SkydockError as exc:
        entry["error"] = str(exc)
        return entry
    trial_out = out / "trials" / spec.condition / spec.name
    write_outputs(res, trial_out, figures=figures)
    entry["errors"] = [p.line() for p in res.errors()]
    if res.carrier is None:  # outcomes are judged from the carrier's log: not counted
        entry["partial_metrics"] = res.metrics.values if res.metrics else None
        entry["error"] = entry["errors"][0] if entry["errors"] else "carrier log unreadable"
    else:
        entry["metrics"] = res.metrics.values if res.metrics else None
        why = res.unanalysable_reason()
        if why is not None:  # readable, but the outcome cannot be judged: not a failed mission
            entry["unanalysable"] = why
    entry["events"] = [e.as_dict() | {"evidence": None} for e in (res.events.events if res.events else [])]
    entry["output"] = str(trial_out)
    if entry["metrics"] is None and not entry.get("error"):
        entry["error"] = entry["errors"][0] if entry["errors"] else "no metrics"
    return entry


def summarize(
    root: Path, out: Path, cfg: FieldLogConfig, *, figures: bool = True, config_toml: str | None = None
) -> SummaryResult:
    """Analyse every trial under ``root`` and write ``summary.json`` and ``summary.md`` into ``out``."""
    from skydock.runio import write_json_atomic, write_text_atomic

    specs = discover(root, cfg)
    if not specs:
        raise SkydockError(f"trials folder {root} holds no trial folders with .ulg files or metrics.json")
    conditions: dict[str, ConditionSummary] = {}
    problems: list[str] = []
    for spec in specs:
        entry = _analyse_trial(spec, out, cfg, figures)
        conditions.setdefault(spec.condition, ConditionSummary(spec.condition)).trials.append(entry)
        if entry.get("error"):
            problems.append(f"trial {spec.condition}/{spec.name}: {entry['error']}")
        elif entry["errors"]:
            problems.append(f"trial {spec.condition}/{spec.name}: {entry['errors'][0]}")
    conds = list(conditions.values())
    thr = cfg.summary.translating_displacement_m
    table = summary_table(conds, thr)
    payload = {
        "schema": "skydock.fieldlog.summary/1",
        "root": str(root),
        "conditions": [{"name": c.name, "table": condition_column(c, thr), "trials": c.trials} for c in conds],
        "combined": {
            "trials_analysed": sum(len(c.analysed()) for c in conds),
            "trials_not_analysable": sum(len(c.unanalysable()) for c in conds),
            "successful": sum(sum(bool(t["metrics"].get("mission_success")) for t in c.analysed()) for c in conds),
        },
        "problems": problems,
    }
    if config_toml is not None:
        write_text_atomic(out / "config.toml", config_toml)
    write_text_atomic(out / "summary.md", table)
    write_json_atomic(out / "summary.json", payload)
    return SummaryResult(conds, len(specs), problems)
