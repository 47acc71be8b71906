"""The top-level report of a multi-scenario mission run (``skydock mission --scenario all``).

Each scenario's folder keeps its own ``report.md`` (written by
:func:`skydock.mission.campaign.write_report`); :func:`write_overview_report` writes
``OUT/report.md`` above them: a title naming the run, one summary row per scenario (successes
with the Wilson interval, the safety invariants, terminal attempts and aborts, log-vs-supervisor
disagreements, a link to the scenario's report), each scenario's outdoor table beside the
paper's, and the terms explained.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from skydock.progress import plural
from skydock.runio import write_text_atomic

__all__ = ["overview_report", "write_overview_report"]

# Terms of the mission reports, explained once at the end of the overview.
MISSION_TERMS: tuple[tuple[str, str], ...] = (
    ("successful mission", "the two ULog files show the airborne release, the docking and the recovered "
     "stack's descent (`skydock.fieldlog.metrics`: the same rule as for field logs)"),
    ("safety invariants", "checked on every mission from the supervisor's trace: coupled descent only after "
     "docking was verified, and no unauthorised descent below the gate height"),
    ("terminal attempt", "one approach from the gate height to a touchdown; an aborted attempt climbs back and "
     "retries (`mission.max_retries`)"),
    ("log vs supervisor disagreement", "a mission whose outcome read from the ULog files differs from the "
     "supervisor's own record"),
    ("95 % CI", "Wilson score interval of the success proportion"),
    ("median [5th, 95th pct]", "over the missions of the scenario whose logs give the value"),
)  # fmt: skip


def _mean_attempts(m: Mapping[str, Any]) -> str:
    hist = m.get("attempts_histogram") or {}
    n = sum(int(v) for v in hist.values())
    if not n:
        return "n/a"
    return f"{sum(int(k) * int(v) for k, v in hist.items()) / n:.2f}"


def _title(metrics: Mapping[str, Mapping[str, Any]], command: str) -> str:
    first = next(iter(metrics.values()), {})
    meta = first.get("meta") or {}
    trials = sorted({int(m.get("trials", 0)) for m in metrics.values()})
    per = plural(trials[0], "trial") if len(trials) == 1 else "/".join(str(t) for t in trials) + " trials"
    return (
        f"{command}: {', '.join(metrics)} in the MuJoCo rigid-body world; {per} per scenario; "
        f"controller {meta.get('controller', '?')}; seed {meta.get('seed', '?')}"
    )


def overview_report(metrics: Mapping[str, Mapping[str, Any]], command: str = "skydock mission") -> str:
    """Markdown of the overview, from each scenario's ``metrics.json`` dict (keyed by scenario, in order)."""
    from skydock.mission.campaign import results_table

    rows = []
    for s, m in metrics.items():
        n = int(m["trials"])
        lo, hi = m["success_ci95"]
        aborts = sum(int(v) for v in (m.get("aborts_by_reason") or {}).values())
        rows.append(
            f"| {s} | {n} | {m['successes']}/{n} ({100 * m['success_rate']:.1f} %) | "
            f"[{100 * lo:.1f}, {100 * hi:.1f}] % | {'held' if m['invariants_ok'] else '**BROKEN**'} | "
            f"{_mean_attempts(m)} | {aborts} | {len(m.get('log_vs_supervisor_disagreements') or [])} | "
            f"[{s}/report.md]({s}/report.md) |"
        )
    parts = [
        f"# {_title(metrics, command)}",
        "",
        "Randomised deploy-sortie-return-recover-descend missions, one campaign per outdoor condition; every "
        "number except the invariants is computed from the PX4-format ULog files of each mission "
        "(`<scenario>/logs/`), with the same analysis as for field logs. Each scenario's own report has its "
        "failures, retries and invariant details.",
        "",
        "## Summary",
        "",
        "| scenario | missions | successful | 95 % CI | safety invariants | terminal attempts per mission (mean) "
        "| aborted attempts | log vs supervisor disagreements | report |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]
    for s, m in metrics.items():
        parts += [f"## {s}", "", results_table(dict(m)).rstrip(), ""]
    parts += ["## Terms", "", *[f"- **{k}**: {v}" for k, v in MISSION_TERMS], ""]
    return "\n".join(parts)


def write_overview_report(
    out_dir: str | Path, metrics: Mapping[str, Mapping[str, Any]], command: str = "skydock mission"
) -> Path:
    """Write ``out_dir/report.md`` (the overview of the scenarios' campaigns in ``out_dir/<scenario>/``)."""
    return write_text_atomic(Path(out_dir) / "report.md", overview_report(metrics, command))
