"""The result of one field-log analysis (:class:`Analysis`), shared by the pipeline, figures and report.

Kept apart from :mod:`skydock.fieldlog.analysis` so that the figures and the report depend on
the result only, and the pipeline on them: no import circle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.events import EventResult
from skydock.fieldlog.metrics import UNITS, Metrics
from skydock.fieldlog.reader import Problem
from skydock.fieldlog.tracks import RelativeGrid, Track

SCHEMA = "skydock.fieldlog.metrics/1"


@dataclass
class Analysis:
    """Everything one ``analyze`` produced; ``problems`` lists what went wrong."""

    mode: str  # "pair" | "single"
    cfg: FieldLogConfig
    inputs: dict[str, Any]
    carrier: Track | None = None
    child: Track | None = None
    grid: RelativeGrid | None = None
    events: EventResult | None = None
    metrics: Metrics | None = None
    sync: dict[str, Any] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)

    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def status(self) -> str:
        return "partial" if self.errors() else "ok"

    def unanalysable_reason(self) -> str | None:
        """Why the mission's outcome cannot be judged from these logs (None: it can).

        A success needs its events; a failure verdict needs an analysis without errors (a
        missing topic, no synchronisation, a truncated log can hide the release or the
        docking). So a trial with errors whose logs show no successful mission is not
        analysable -- not a failed mission.
        """
        if self.carrier is None:
            return "carrier log unreadable"
        if self.metrics is not None and self.metrics.values.get("mission_success"):
            return None
        errs = self.errors()
        if errs:
            return errs[0].line() + (f" (+{len(errs) - 1} more)" if len(errs) > 1 else "")
        if self.events is not None and self.events.step is None:
            return "no carrier thrust: release and docking cannot be detected"
        return None

    def to_json(self) -> dict[str, Any]:
        m = self.metrics
        return {
            "schema": SCHEMA,
            "status": self.status,
            "outcome_judged": self.unanalysable_reason() is None,
            "unanalysable_reason": self.unanalysable_reason(),
            "mode": self.mode,
            "inputs": self.inputs,
            "sync": self.sync,
            "events": [e.as_dict() for e in self.events.events] if self.events else [],
            "attempts": [a.as_dict() for a in self.events.attempts] if self.events else [],
            "child_motor_transitions": (
                [{"t_s": t, "kind": k} for t, k in self.events.motor_transitions] if self.events else []
            ),
            "event_candidates": self.events.candidates if self.events else [],
            "notes": self.events.notes if self.events else [],
            "metrics": m.values if m else {},
            "units": UNITS,
            "missing": m.missing if m else {"all": "no log could be analysed"},
            "evidence": m.evidence if m else {},
            "problems": [{"severity": p.severity, "where": p.where, "message": p.message} for p in self.problems],
            "figures": self.figures,
        }
