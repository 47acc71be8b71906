"""Terminal attempts in the logs: the child's motor stops and restarts, and the comparison with a reference.

A *touchdown* is the child's weight arriving on the carrier's deck (a rise of the carrier's
mass-proportional thrust, :mod:`skydock.fieldlog.events`); its *lift-off* is the weight
leaving again (a drop, or the child's motors restarting). An attempt whose touchdown is
followed by a lift-off while the carrier is airborne was *aborted*; the last touchdown
without a lift-off is the *docking*.

* :func:`motor_transitions` -- stops and restarts of the child's motors from its normalised
  thrust (a stop: thrust at or below ``child_motor_stopped_max`` for at least
  ``child_motor_min_stop_s``).
* :func:`compare_attempts` -- log-derived touchdowns against a reference list (the mission
  supervisor's own record, a video annotation, a ground truth): matched in time order within
  ``attempt_compare_tol_s``, outcome and lift-off time compared per attempt. Nothing here
  knows where the reference came from.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

OUTCOMES = ("docked", "aborted", "unresolved")


@dataclass(frozen=True)
class Touchdown:
    """One touchdown on the deck: time (s), the lift-off after it (s, None: none) and the outcome."""

    t_s: float
    liftoff_t_s: float | None
    outcome: str  # "docked" | "aborted" | "unresolved" (the record ends before it is decided)

    def as_dict(self) -> dict[str, Any]:
        return {"t_s": self.t_s, "liftoff_t_s": self.liftoff_t_s, "outcome": self.outcome}


def motor_transitions(
    t_s: np.ndarray, thrust: np.ndarray, stopped_max: float, min_stop_s: float
) -> list[tuple[float, str]]:
    """``(t, "stop" | "start")`` of one vehicle's motors from its normalised thrust (time-sorted).

    A stop is a run of samples with ``thrust <= stopped_max`` (non-finite counts as stopped)
    lasting at least ``min_stop_s`` (from its first sample to the first running sample after
    it, or the last sample); shorter runs are treated as running. A run at the start of the
    series gives no "stop" (the motors were never seen running), one at the end no "start".
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(thrust, dtype=np.float64)
    if t.size == 0:
        return []
    stopped = ~(v > stopped_max)
    edges = np.flatnonzero(np.diff(stopped.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [t.size]])
    out: list[tuple[float, str]] = []
    running_before = False
    for a, b in itertools.pairwise(bounds):
        if not stopped[a]:
            running_before = True
            continue
        end_t = t[b] if b < t.size else t[-1]
        if end_t - t[a] < min_stop_s and b < t.size and a > 0:
            continue  # a short dip between running samples
        if running_before:
            out.append((float(t[a]), "stop"))
        if b < t.size:
            out.append((float(t[b]), "start"))
        running_before = b < t.size
    # alternate strictly (a defensive pass; the loop above already does)
    clean: list[tuple[float, str]] = []
    for ev in out:
        if clean and clean[-1][1] == ev[1]:
            continue
        clean.append(ev)
    return clean


def compare_attempts(log: Sequence[Touchdown], reference: Sequence[Touchdown], tol_s: float) -> dict[str, Any]:
    """Compare touchdowns attempt by attempt: ``{"agree", "pairs", "disagreements", ...}``.

    Touchdowns are paired in time order, each reference touchdown with the earliest unpaired
    log touchdown within ``tol_s`` of it. A pair agrees when the outcomes are equal and, for
    aborted attempts with both lift-off times known, the lift-offs are within ``tol_s``. Every
    unpaired touchdown on either side and every pair that does not agree is one line in
    ``disagreements``; ``agree`` is True only when there is none.
    """
    logs = sorted(log, key=lambda x: x.t_s)
    refs = sorted(reference, key=lambda x: x.t_s)
    used = [False] * len(logs)
    pairs: list[dict[str, Any]] = []
    lines: list[str] = []
    for k, r in enumerate(refs, start=1):
        j = next((i for i, x in enumerate(logs) if not used[i] and abs(x.t_s - r.t_s) <= tol_s), None)
        if j is None:
            lines.append(f"reference touchdown {k} at {r.t_s:.2f} s ({r.outcome}) has no touchdown in the logs")
            pairs.append({"reference": r.as_dict(), "log": None, "agree": False})
            continue
        used[j] = True
        x = logs[j]
        ok = x.outcome == r.outcome
        why = "" if ok else f"outcome {x.outcome} in the logs, {r.outcome} in the reference"
        a, b = x.liftoff_t_s, r.liftoff_t_s
        if ok and r.outcome == "aborted" and a is not None and b is not None and abs(a - b) > tol_s:
            ok = False
            why = f"lift-off at {a:.2f} s in the logs, {b:.2f} s in the reference"
        pairs.append({"reference": r.as_dict(), "log": x.as_dict(), "dt_s": x.t_s - r.t_s, "agree": ok})
        if not ok:
            lines.append(f"touchdown {k} at {r.t_s:.2f} s: {why}")
    for i, x in enumerate(logs):
        if not used[i]:
            lines.append(f"touchdown at {x.t_s:.2f} s in the logs ({x.outcome}) has no reference touchdown")
            pairs.append({"reference": None, "log": x.as_dict(), "agree": False})
    return {
        "agree": not lines,
        "log_touchdowns": len(logs),
        "reference_touchdowns": len(refs),
        "tolerance_s": tol_s,
        "pairs": pairs,
        "disagreements": lines,
    }
