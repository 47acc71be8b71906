"""Markdown tables in the layout of the paper's outdoor results table.

Rows: recovery mode, successful missions, airborne deployment, return/redocking,
recovered-stack descent, independent flight, maximum horizontal separation, carrier altitude
at deployment, post-deployment maximum altitude (plus the carrier's displacement from
deployment to recovery, which the paper gives in the text). A value that could not be
computed is ``--`` and its reason is listed under the table.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from skydock.fieldlog.result import Analysis

DASH = "--"

ROWS: tuple[tuple[str, str, str, str], ...] = (
    # (row title, metric key, unit suffix, number format)
    ("Independent flight", "independent_flight_s", " s", "{:.1f}"),
    ("Max. horizontal separation", "max_horizontal_separation_m", " m", "{:.2f}"),
    ("Carrier alt. at deployment", "carrier_agl_at_deployment_m", " m AGL", "{:.2f}"),
    ("Post-deploy. max. alt.", "post_deployment_max_agl_m", " m AGL", "{:.2f}"),
    ("Carrier displacement, deploy. to recovery", "carrier_displacement_m", " m", "{:.2f}"),
)
COUNT_ROWS: tuple[tuple[str, str], ...] = (
    ("Airborne deployment", "airborne_deployment"),
    ("Return/redocking", "redocking"),
    ("Recovered-stack descent", "recovered_stack_descent"),
)


def _pct(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.1f}%)".replace(".0%)", "%)") if n else "0/0"


def recovery_mode(displacements_m: Sequence[float], threshold_m: float) -> str:
    vals = sorted(d for d in displacements_m if d is not None)
    if not vals:
        return DASH
    med = vals[len(vals) // 2] if len(vals) % 2 else 0.5 * (vals[len(vals) // 2 - 1] + vals[len(vals) // 2])
    return "Translating" if med >= threshold_m else "Near-region"


def _fmt(value: Any, unit: str, fmt: str) -> str:
    if value is None:
        return DASH
    return fmt.format(value) + unit


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def trial_report(res: Analysis) -> str:
    """Markdown report of one trial: the paper-layout table, the events, problems and gaps."""
    m = res.metrics.values if res.metrics else {}
    missing = res.metrics.missing if res.metrics else {}
    cfg = res.cfg
    title = "pair" if res.mode == "pair" else "single log"
    lines = [f"# Flight-log analysis ({title})", ""]
    for role, d in res.inputs.items():
        lines.append(f"- {role}: `{d.get('path')}`" + ("" if d.get("readable", True) else " (unreadable)"))
    lines.append(f"- status: **{res.status}**")
    if res.sync.get("time_origin"):
        lines.append(f"- time axis: {res.sync['time_origin']}")
    lines.append("")
    disp = m.get("carrier_displacement_m")
    mode = recovery_mode([disp] if disp is not None else [], cfg.summary.translating_displacement_m)
    rows: list[list[str]] = [["Recovery mode", mode]]
    ok = m.get("mission_success")
    rows.append(["Successful missions", _pct(int(ok), 1) if ok is not None else DASH])
    for title_, key in COUNT_ROWS:
        rows.append([title_, f"{int(bool(m[key]))}/1" if m.get(key) is not None else DASH])
    for title_, key, unit, fmt in ROWS:
        rows.append([title_, _fmt(m.get(key), unit, fmt)])
    lines += _table(["Metric", "This trial"], rows)
    if res.metrics and not m.get("events_confirmed_by_child", False) and (m.get("airborne_deployment")):
        lines += ["", "Events are from the carrier's thrust only (not confirmed by the child's log)."]
    lines += ["", "## Events", ""]
    ev_rows = []
    if res.events:
        for e in res.events.events:
            ev_rows.append(
                [
                    e.label,
                    e.kind,
                    f"{e.t_s:.2f}",
                    e.utc or DASH,
                    "yes" if e.confirmed else "no",
                    e.detected_by,
                ]
            )
    lines += _table(["Label", "Event", "t (s)", "UTC", "Confirmed", "Detected by"], ev_rows) if ev_rows else ["(none)"]
    if res.events and res.events.notes:
        lines += [""] + [f"- {n}" for n in res.events.notes]
    lines += _attempt_lines(res) + _takeoff_landing_lines(res)
    why = res.unanalysable_reason()
    if why is not None:
        lines += ["", f"**Outcome not judged** (not analysable, not a failed mission): {why}"]
    gaps = {k: v for k, v in missing.items()}
    if gaps:
        lines += ["", "## Missing values", ""] + [f"- `{k}`: {v}" for k, v in gaps.items()]
    if res.problems:
        lines += ["", "## Problems", ""] + [f"- **{p.severity}** {p.where}: {p.message}" for p in res.problems]
    if res.figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in res.figures]
    return "\n".join(lines) + "\n"


def _t(v: Any) -> str:
    return DASH if v is None else f"{v:.2f}"


def _attempt_lines(res: Analysis) -> list[str]:
    """The touchdowns of the child on the deck, each with its outcome."""
    if not res.events or not res.events.attempts:
        return []
    rows = [
        [
            str(a.index),
            _t(a.contact.t_s),
            "yes" if a.contact.confirmed else "no",
            a.outcome,
            _t(a.liftoff_t_s),
            a.liftoff_by or DASH,
        ]
        for a in res.events.attempts
    ]
    out = ["", "## Terminal attempts (touchdowns on the deck)", ""]
    out += _table(["#", "touchdown t (s)", "confirmed", "outcome", "lift-off t (s)", "lift-off seen in"], rows)
    motors = res.events.motor_transitions
    if motors:
        out += ["", "Child motors: " + ", ".join(f"{k} {t:.2f} s" for t, k in motors)]
    return out


def _takeoff_landing_lines(res: Analysis) -> list[str]:
    """Take-off and landing by both rules (PX4's land detector, the height rule) and which one is used."""
    if not res.events:
        return []
    rows = []
    for kind in ("takeoff", "landing"):
        ev = res.events.get(kind)
        if ev is None:
            continue
        e = ev.evidence
        rows.append(
            [
                kind.replace("takeoff", "take-off"),
                _t(e.get(f"land_detector_{kind}_t_s")),
                _t(e.get(f"height_rule_{kind}_t_s")),
                f"{ev.t_s:.2f} ({ev.detected_by.split(' (')[0]})",
            ]
        )
    if not rows:
        return []
    head = ["event", "PX4 land detector t (s)", "height rule t (s)", "used"]
    return ["", "## Take-off and landing", "", *_table(head, rows)]


@dataclass
class ConditionSummary:
    """Per-condition aggregate of the trials' metrics."""

    name: str
    trials: list[dict[str, Any]] = field(default_factory=list)  # each: {"trial", "metrics", "error"}

    def analysed(self) -> list[dict[str, Any]]:
        """Trials whose outcome was judged (counted in the table)."""
        return [t for t in self.trials if t.get("metrics") is not None and not t.get("unanalysable")]

    def unanalysable(self) -> list[dict[str, Any]]:
        """Trials read but not judged: the analysis had errors and shows no successful mission."""
        return [t for t in self.trials if t.get("metrics") is not None and t.get("unanalysable")]


def _aggregate(values: list[float], unit: str, fmt: str) -> str:
    vals = sorted(v for v in values if v is not None)
    if not vals:
        return DASH
    n = len(vals)
    med = vals[n // 2] if n % 2 else 0.5 * (vals[n // 2 - 1] + vals[n // 2])
    if n == 1:
        return fmt.format(med) + unit
    return f"{fmt.format(med)}{unit} (median, n={n}; {fmt.format(vals[0])}-{fmt.format(vals[-1])})"


def condition_column(c: ConditionSummary, translating_threshold_m: float) -> dict[str, str]:
    """The table cells of one condition."""
    done = c.analysed()
    n = len(done)
    mets = [t["metrics"] for t in done]
    col: dict[str, str] = {}
    col["Recovery mode"] = recovery_mode(
        [x.get("carrier_displacement_m") for x in mets if x.get("carrier_displacement_m") is not None],
        translating_threshold_m,
    )
    col["Successful missions"] = _pct(sum(bool(x.get("mission_success")) for x in mets), n)
    col["Not analysable (not counted)"] = str(len(c.unanalysable()))
    for title, key in COUNT_ROWS:
        col[title] = f"{sum(bool(x.get(key)) for x in mets)}/{n}"
    for title, key, unit, fmt in ROWS:
        col[title] = _aggregate([x.get(key) for x in mets], unit, fmt)
    return col


def summary_table(conditions: Sequence[ConditionSummary], translating_threshold_m: float) -> str:
    """The paper's outdoor table over conditions, with the combined success count."""
    cols = [condition_column(c, translating_threshold_m) for c in conditions]
    titles = ["Recovery mode", "Successful missions", "Not analysable (not counted)"]
    titles += [t for t, _ in COUNT_ROWS] + [t for t, *_ in ROWS]
    rows = [[t] + [col[t] for col in cols] for t in titles]
    total = sum(len(c.analysed()) for c in conditions)
    succ = sum(sum(bool(t["metrics"].get("mission_success")) for t in c.analysed()) for c in conditions)
    rows.append(["**Combined**", f"**{_pct(succ, total)}**"] + [""] * (len(conditions) - 1))
    lines = ["# Outdoor evaluation summary", ""]
    lines += _table(["Metric"] + [c.name for c in conditions], rows)
    failed = [(c.name, t) for c in conditions for t in c.trials if t.get("metrics") is None]
    notes = [
        "",
        "Continuous rows: median over the analysed trials where the value exists (range in brackets). "
        "Recovery mode: 'Translating' when the median carrier displacement from deployment to recovery is at "
        f"least {translating_threshold_m:g} m.",
    ]
    if failed:
        notes += ["", "Trials that could not be read (not counted):", ""]
        notes += [f"- {cname}/{t['trial']}: {t.get('error')}" for cname, t in failed]
    unjudged = [(c.name, t) for c in conditions for t in c.unanalysable()]
    if unjudged:
        notes += ["", "Trials read but not analysable: outcome unknown (not counted, not failures):", ""]
        notes += [f"- {cname}/{t['trial']}: {t['unanalysable']}" for cname, t in unjudged]
    partial = [(c.name, t) for c in conditions for t in c.analysed() if t.get("errors")]
    if partial:
        notes += ["", "Trials analysed with input problems:", ""]
        notes += [f"- {cname}/{t['trial']}: {t['errors'][0]}" for cname, t in partial]
    return "\n".join(lines + notes) + "\n"
