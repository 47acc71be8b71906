"""Automatic failure classes of held-out episodes, from their log signatures.

The paper ("Failure case analysis") names three failure classes of the held-out
terminal episodes; skydock adds named classes for the failures those three do not
describe. Every failed episode is labelled from the per-episode log statistics of the
recovery loop (:data:`skydock.sim.recovery_loop.EPISODE_FIELDS`):

``hard_touchdown``
    a touchdown on the deck (outcome ``crash``) faster than ``touchdown_vz_m_s`` (the capture
    envelope's 0.35 m/s; in MuJoCo the relative speed at the first foot contact where the table
    has it): an unsafe contact.
``offset_touchdown``
    a touchdown on the deck outside the envelope laterally (r_xy above ``touchdown_r_m`` or
    v_xy above ``touchdown_vxy_m_s``): an unsafe contact.
Class 1, late marker acquisition (``class1_late_marker``)
    only when the marker really came late: ``marker_late``: the marker was first delivered
    later than ``first_marker_late_s`` after the start, or never; ``sv0_inside``: after the
    child entered r_xy < 0.5 m it waited longer than ``sv0_run_s`` with s_V = 0 for its *first*
    marker observation (the paper's "s_V = 0 for > 0.4 s after entering the r_xy < 0.50 m
    region"); ``fast_over_deck_late``: the child crossed the deck faster than
    ``vxy_over_deck_m_s`` with a late-acquisition context (initial radius above
    ``initial_radius_m``, or a late first marker).
``vision_lost_over_deck``
    the marker, once acquired, went stale again (tau_V past tau_max) inside r_xy < 0.5 m:
    signature ``tau_inside`` (dropouts, the child leaving the camera cone over the deck).
Class 2, deck-tilt exceedance (``class2_deck_tilt``)
    signature ``tilt_gate``: the carrier tilt exceeded ``tilt_deg`` during the episode *and*
    the gate's tilt condition failed for more than ``tilt_fail_s``.
Class 3, RTK relative-state bias (``class3_rtk_bias``)
    signatures ``boundary_hold``: the child held near the gate radius with a fresh marker and
    v_xy ~ 0 for longer than ``boundary_hold_s``; ``estimate_error``: the sustained planar
    estimate error exceeded ``estimate_error_m`` at some time.
``left_region``
    the child left the recovery region (outcome ``left_deck``) with none of the above.
``time_out``
    the time limit ended a gated approach with none of the above signatures: the gate kept
    pausing (or the controller was too slow) until the episode ran out.
``other``
    a failed episode none of these describes (numerical faults).

Precedence when several classes match: the two touchdown classes first (an unsafe contact
is what happened, whatever led to it); then classes 1, 2, 3 in the order ``precedence``
(default ``"2,1,3"``: class 2 first, because the deck tilt is exogenous and blocks the gate
whatever the estimate; class 1 before class 3, because a stale marker itself produces a
large estimate error), with ``vision_lost_over_deck`` right after class 1; then
``left_region``, ``time_out``, ``other``. Every class that matched is kept
(``FailureLabels.matched``), and the signatures of the winning class are recorded per
episode (``FailureLabels.signature``), so a reader can re-slice.

Successful episodes get the empty label ``""``.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from skydock.config_base import SEC_FAIL, param, validate_section
from skydock.sim.outcomes import Outcome

HARD = "hard_touchdown"
OFFSET = "offset_touchdown"
CLASS1 = "class1_late_marker"
VISION_LOST = "vision_lost_over_deck"
CLASS2 = "class2_deck_tilt"
CLASS3 = "class3_rtk_bias"
LEFT = "left_region"
TIME_OUT = "time_out"
OTHER = "other"
FAILURE_CLASSES: tuple[str, ...] = (CLASS1, CLASS2, CLASS3, VISION_LOST, HARD, OFFSET, LEFT, TIME_OUT, OTHER)
CLASS_TITLES: dict[str, str] = {
    CLASS1: "Class 1: late marker acquisition",
    CLASS2: "Class 2: deck-tilt exceedance",
    CLASS3: "Class 3: RTK relative-state bias",
    VISION_LOST: "vision lost over the deck",
    HARD: "hard touchdown (unsafe)",
    OFFSET: "touchdown outside the envelope (unsafe)",
    LEFT: "left the recovery region",
    TIME_OUT: "gate time-out",
    OTHER: "other",
}

# Signatures per class, in reporting order.
CLASS_SIGNATURES: dict[str, tuple[str, ...]] = {
    HARD: ("hard_touchdown",),
    OFFSET: ("offset_touchdown",),
    CLASS1: ("marker_late", "sv0_inside", "fast_over_deck_late"),
    VISION_LOST: ("tau_inside",),
    CLASS2: ("tilt_gate",),
    CLASS3: ("boundary_hold", "estimate_error"),
    LEFT: ("left_region",),
    TIME_OUT: ("time_out",),
}
# Context flags (recorded, not classes by themselves).
CONTEXT_FLAGS: tuple[str, ...] = ("far_start", "fast_over_deck")
SIGNATURES: tuple[str, ...] = tuple(s for sigs in CLASS_SIGNATURES.values() for s in sigs)

_PRECEDENCES: tuple[str, ...] = tuple(",".join(p) for p in itertools.permutations("123"))
_CLASS_BY_DIGIT = {"1": CLASS1, "2": CLASS2, "3": CLASS3}

# Episode fields read by the labelling.
REQUIRED_FIELDS: tuple[str, ...] = (
    "outcome",
    "initial_radius_m",
    "first_marker_s",
    "sv0_run_inside_max_s",
    "tau_exceeded_inside",
    "max_vxy_over_deck_m_s",
    "tilt_max_deg",
    "tilt_fail_s",
    "boundary_hold_max_s",
    "estimate_error_max_m",
)


@dataclass(frozen=True)
class FailureClassConfig:
    """Thresholds of the failure-class signatures (paper, "Failure case analysis")."""

    initial_radius_m: float = param(
        1.5, unit="m", lo=0.0, hi=100.0, paper=SEC_FAIL, doc="Class 1 context: initial planar radius above this."
    )
    first_marker_late_s: float = param(
        2.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="Class 1 context: marker first seen later than this (or never). With the default cone the marker is "
        "normally seen within 0.5 s of the episode start.",
    )
    sv0_run_s: float = param(
        0.4,
        unit="s",
        lo=0.0,
        hi=600.0,
        paper=SEC_FAIL,
        doc="Class 1: the wait for the first marker observation after entering r_xy < 0.5 m above this.",
    )
    vxy_over_deck_m_s: float = param(
        0.45,
        unit="m/s",
        lo=0.0,
        hi=20.0,
        paper=SEC_FAIL,
        doc="Class 1 (with the late context): relative lateral speed over the deck above this.",
    )
    tilt_deg: float = param(
        7.0,
        unit="deg",
        lo=0.0,
        hi=90.0,
        paper=SEC_FAIL,
        doc="Class 2: carrier tilt (max of |roll|, |pitch|) above this.",
    )
    tilt_fail_s: float = param(
        0.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        doc="Class 2: time with the gate's tilt condition failing above this.",
    )
    boundary_hold_s: float = param(
        2.0,
        unit="s",
        lo=0.0,
        hi=600.0,
        paper=SEC_FAIL,
        doc="Class 3: hold near r_gate with v_xy ~ 0 and a fresh marker longer than this.",
    )
    estimate_error_m: float = param(
        0.05,
        unit="m",
        lo=0.0,
        hi=10.0,
        paper=SEC_FAIL,
        doc="Class 3: largest planar estimate error above this (the paper's sustained > 5 cm offset).",
    )
    touchdown_vz_m_s: float = param(
        0.35,
        unit="m/s",
        lo=0.0,
        hi=20.0,
        doc="hard_touchdown: a crash with |v_z| at contact at or above this (the capture envelope's "
        "success.vertical_speed_max_m_s).",
    )
    touchdown_r_m: float = param(
        0.16,
        unit="m",
        lo=0.0,
        hi=10.0,
        doc="offset_touchdown: a crash with r_xy at contact at or above this (success.planar_radius_max_m).",
    )
    touchdown_vxy_m_s: float = param(
        0.28,
        unit="m/s",
        lo=0.0,
        hi=20.0,
        doc="offset_touchdown: a crash with v_xy at contact at or above this (success.planar_speed_max_m_s).",
    )
    precedence: str = param(
        "2,1,3",
        unit="-",
        choices=_PRECEDENCES,
        doc="Order in which classes win when several match (2: tilt is exogenous; 1 before 3: a stale marker "
        "causes estimate error).",
    )

    def __post_init__(self) -> None:
        validate_section(self, "evaluation.failure_classes.")

    def class_order(self) -> tuple[str, ...]:
        """Every class in the order in which it wins (see the module docstring)."""
        paper: list[str] = []
        for d in self.precedence.split(","):
            paper.append(_CLASS_BY_DIGIT[d])
            if d == "1":
                paper.append(VISION_LOST)
        return (HARD, OFFSET, *paper, LEFT, TIME_OUT)

    def as_dict(self) -> dict[str, float | str]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class FailureLabels:
    """Labels of one episode table (arrays over episodes)."""

    failure_class: np.ndarray  # str: "" for successes, else one of FAILURE_CLASSES
    signature: np.ndarray  # str: "+"-joined signatures of the winning class ("" / "none")
    matched: dict[str, np.ndarray]  # bool per class (but OTHER): that class's signature matched
    flags: dict[str, np.ndarray]  # bool per signature and context flag, over all episodes

    def counts(self) -> dict[str, int]:
        """Failed episodes per class (every class, zeros included)."""
        return {c: int(np.count_nonzero(self.failure_class == c)) for c in FAILURE_CLASSES}

    def signature_counts(self) -> dict[str, int]:
        """Failed episodes per winning signature string."""
        failed = self.failure_class != ""
        sigs, n = np.unique(self.signature[failed], return_counts=True)
        return {str(s): int(k) for s, k in zip(sigs, n)}


def signature_details(labels: FailureLabels, outcome: np.ndarray) -> list[dict[str, Any]]:
    """Per (class, winning signature): the failed episodes, their outcomes and context flags.

    Tells, for example, that the failures a signature labels are all crashes with a hard
    touchdown, which the signature itself does not say.
    """
    o = np.asarray(outcome).astype(np.int64)
    failed = labels.failure_class != ""
    out: list[dict[str, Any]] = []
    keys = sorted({(str(c), str(g)) for c, g in zip(labels.failure_class[failed], labels.signature[failed])})
    order = {c: i for i, c in enumerate(FAILURE_CLASSES)}
    for c, g in sorted(keys, key=lambda k: (order[k[0]], k[1])):
        rows = failed & (labels.failure_class == c) & (labels.signature == g)
        outcomes = {m.label: int(np.count_nonzero(rows & (o == int(m)))) for m in Outcome}
        context = {f: int(np.count_nonzero(rows & labels.flags[f])) for f in CONTEXT_FLAGS}
        out.append(
            {
                "failure_class": c,
                "signature": g,
                "episodes": int(rows.sum()),
                "outcomes": {k: v for k, v in outcomes.items() if v},
                "context": {k: v for k, v in context.items() if v},
            }
        )
    return out


def signature_flags(table: Mapping[str, np.ndarray], cfg: FailureClassConfig) -> dict[str, np.ndarray]:
    """Every signature and context flag (bool per episode), successes included."""
    missing = [k for k in REQUIRED_FIELDS if k not in table]
    if missing:
        raise KeyError(f"episode table lacks field(s) {', '.join(missing)}")

    def col(name: str) -> np.ndarray:
        return np.asarray(table[name], dtype=float)

    n = np.asarray(table["outcome"]).shape[0]
    outcome = np.asarray(table["outcome"]).astype(np.int64)
    crash = outcome == int(Outcome.CRASH)
    vz = col("final_vertical_speed_m_s") if "final_vertical_speed_m_s" in table else np.zeros(n)
    if "impact_speed_m_s" in table:  # MuJoCo: the speed at the first foot contact, not at the next control instant
        impact = col("impact_speed_m_s")
        vz = np.where(np.isfinite(impact), np.maximum(np.abs(vz), impact), vz)
    vxy_end = col("final_planar_speed_m_s") if "final_planar_speed_m_s" in table else np.zeros(n)
    r_end = col("planar_error_m") if "planar_error_m" in table else np.zeros(n)
    first = col("first_marker_s")
    wait = col("marker_wait_inside_s") if "marker_wait_inside_s" in table else col("sv0_run_inside_max_s")
    far_start = col("initial_radius_m") > cfg.initial_radius_m
    marker_late = np.isnan(first) | (first > cfg.first_marker_late_s)
    sv0_inside = wait > cfg.sv0_run_s
    fast = col("max_vxy_over_deck_m_s") > cfg.vxy_over_deck_m_s
    hard = crash & (np.abs(vz) >= cfg.touchdown_vz_m_s)
    return {
        "hard_touchdown": hard,
        "offset_touchdown": crash & ~hard & ((r_end >= cfg.touchdown_r_m) | (vxy_end >= cfg.touchdown_vxy_m_s)),
        "marker_late": marker_late,
        "sv0_inside": sv0_inside,
        "fast_over_deck_late": fast & (far_start | marker_late | sv0_inside),
        "tau_inside": col("tau_exceeded_inside") > 0.5,
        "tilt_gate": (col("tilt_max_deg") > cfg.tilt_deg) & (col("tilt_fail_s") > cfg.tilt_fail_s),
        "boundary_hold": col("boundary_hold_max_s") > cfg.boundary_hold_s,
        "estimate_error": col("estimate_error_max_m") > cfg.estimate_error_m,
        "left_region": outcome == int(Outcome.LEFT_DECK),
        "time_out": outcome == int(Outcome.GATE_TIMEOUT),
        "far_start": far_start,
        "fast_over_deck": fast,
    }


def label_failures(table: Mapping[str, np.ndarray], cfg: FailureClassConfig | None = None) -> FailureLabels:
    """Label every failed episode (outcome other than SUCCESS) with one class and its signatures."""
    cfg = cfg if cfg is not None else FailureClassConfig()
    flags = signature_flags(table, cfg)
    outcome = np.asarray(table["outcome"]).astype(np.int64)
    n = outcome.shape[0]
    failed = outcome != int(Outcome.SUCCESS)
    matched = {c: np.logical_or.reduce([flags[s] for s in sigs]) & failed for c, sigs in CLASS_SIGNATURES.items()}
    label = np.full(n, "", dtype=object)
    signature = np.full(n, "", dtype=object)
    todo = failed.copy()
    for c in cfg.class_order():
        rows = np.flatnonzero(todo & matched[c])
        for i in rows:
            label[i] = c
            signature[i] = "+".join(s for s in CLASS_SIGNATURES[c] if flags[s][i])
        todo[rows] = False
    label[todo] = OTHER
    for i in np.flatnonzero(todo):
        fault = outcome[i] == int(Outcome.NUMERICAL_FAULT)
        signature[i] = "numerical_fault" if fault else "none"
    return FailureLabels(failure_class=label, signature=signature, matched=matched, flags=flags)


def signature_rates(labels: FailureLabels, outcome: np.ndarray) -> dict[str, dict[str, float | None]]:
    """Share of failed and of successful episodes showing each signature.

    A signature that fires as often in successes as in failures does not discriminate;
    this table says how much each label can be trusted.
    """
    ok = np.asarray(outcome).astype(np.int64) == int(Outcome.SUCCESS)
    out: dict[str, dict[str, float | None]] = {}
    for name in (*SIGNATURES, *CONTEXT_FLAGS):
        f = labels.flags[name]
        out[name] = {
            "failed": float(f[~ok].mean()) if (~ok).any() else None,
            "succeeded": float(f[ok].mean()) if ok.any() else None,
        }
    return out
