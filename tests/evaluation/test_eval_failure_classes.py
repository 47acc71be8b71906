"""Failure-class labelling on synthetic episode tables."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from skydock.errors import ConfigError
from skydock.evaluation.failure_classes import (
    CLASS1,
    CLASS2,
    CLASS3,
    FAILURE_CLASSES,
    HARD,
    LEFT,
    OFFSET,
    OTHER,
    TIME_OUT,
    VISION_LOST,
    FailureClassConfig,
    label_failures,
    signature_details,
    signature_rates,
)
from skydock.sim.outcomes import Outcome

# A quiet gate time-out: no cause signature fires.
QUIET = {
    "outcome": float(Outcome.GATE_TIMEOUT),
    "initial_radius_m": 1.0,
    "first_marker_s": 0.3,
    "marker_wait_inside_s": 0.0,
    "sv0_run_inside_max_s": 0.1,
    "tau_exceeded_inside": 0.0,
    "max_vxy_over_deck_m_s": 0.3,
    "tilt_max_deg": 3.0,
    "tilt_fail_s": 0.0,
    "boundary_hold_max_s": 0.5,
    "estimate_error_max_m": 0.02,
    "final_vertical_speed_m_s": -0.1,
    "final_planar_speed_m_s": 0.05,
    "planar_error_m": 0.05,
}


def table(*episodes: dict[str, float]) -> dict[str, np.ndarray]:
    rows = [{**QUIET, **e} for e in episodes]
    return {k: np.array([r[k] for r in rows], dtype=float) for k in QUIET}


CRASH = float(Outcome.CRASH)


def test_each_signature() -> None:
    t = table(
        {},  # a gate time-out with no cause: time_out
        {"marker_wait_inside_s": 0.6},  # class 1: waited > 0.4 s inside r < 0.5 m for the first marker
        {"first_marker_s": np.nan},  # class 1: the marker was never seen
        {"first_marker_s": 3.0},  # class 1: the marker came late
        {"max_vxy_over_deck_m_s": 0.6, "initial_radius_m": 1.7},  # class 1: fast after a far start
        {"tau_exceeded_inside": 1.0},  # acquired, then stale again over the deck
        {"tilt_max_deg": 8.5, "tilt_fail_s": 0.4},  # class 2
        {"boundary_hold_max_s": 2.5},  # class 3: hold at the gate boundary
        {"estimate_error_max_m": 0.07},  # class 3: estimate error
        {"outcome": CRASH, "final_vertical_speed_m_s": -0.35},  # unsafe: hard touchdown (at the limit)
        {"outcome": CRASH, "planar_error_m": 0.16},  # unsafe: off-centre touchdown (at the limit)
        {"outcome": CRASH, "final_planar_speed_m_s": 0.28},  # unsafe: sliding touchdown (at the limit)
        {"outcome": float(Outcome.LEFT_DECK)},  # left the recovery region
        {"outcome": float(Outcome.NUMERICAL_FAULT)},  # other, recorded as a numerical fault
    )
    lab = label_failures(t)
    assert list(lab.failure_class) == [
        TIME_OUT,
        CLASS1,
        CLASS1,
        CLASS1,
        CLASS1,
        VISION_LOST,
        CLASS2,
        CLASS3,
        CLASS3,
        HARD,
        OFFSET,
        OFFSET,
        LEFT,
        OTHER,
    ]
    assert list(lab.signature) == [
        "time_out",
        "sv0_inside",
        "marker_late",
        "marker_late",
        "fast_over_deck_late",
        "tau_inside",
        "tilt_gate",
        "boundary_hold",
        "estimate_error",
        "hard_touchdown",
        "offset_touchdown",
        "offset_touchdown",
        "left_region",
        "numerical_fault",
    ]
    counts = lab.counts()
    assert set(counts) == set(FAILURE_CLASSES)
    assert counts == {
        CLASS1: 4,
        CLASS2: 1,
        CLASS3: 2,
        VISION_LOST: 1,
        HARD: 1,
        OFFSET: 2,
        LEFT: 1,
        TIME_OUT: 1,
        OTHER: 1,
    }


def test_near_misses_are_not_signatures() -> None:
    t = table(
        {"max_vxy_over_deck_m_s": 0.9},  # fast over the deck without a late-acquisition context
        {"tilt_max_deg": 8.5, "tilt_fail_s": 0.0},  # tilted, but the tilt gate never failed
        {"tilt_max_deg": 6.5, "tilt_fail_s": 0.3},  # gate failed but tilt below 7 deg
        {"marker_wait_inside_s": 0.4, "boundary_hold_max_s": 2.0, "estimate_error_max_m": 0.05},  # at thresholds
        {"initial_radius_m": 1.8},  # far start alone
        {"first_marker_s": 2.0},  # first marker exactly at the late threshold
        {"sv0_run_inside_max_s": 1.5},  # a long s_V = 0 run *after* the first marker is not a late marker
    )
    assert list(label_failures(t).failure_class) == [TIME_OUT] * 7
    # a crash just inside every touchdown limit is not an unsafe-touchdown signature (it cannot occur: the
    # capture envelope would have accepted it), so it falls through to other
    inside = table({"outcome": CRASH, "final_vertical_speed_m_s": -0.349, "planar_error_m": 0.159})
    lab = label_failures(inside)
    assert lab.failure_class[0] == OTHER and not lab.flags["hard_touchdown"][0]


def test_successes_are_not_labelled() -> None:
    t = table({"outcome": float(Outcome.SUCCESS), "marker_wait_inside_s": 2.0, "tilt_max_deg": 9.0, "tilt_fail_s": 1.0})
    lab = label_failures(t)
    assert lab.failure_class[0] == "" and lab.signature[0] == ""
    assert not any(m[0] for m in lab.matched.values())
    assert lab.flags["sv0_inside"][0]  # the flag itself is still recorded
    assert sum(lab.counts().values()) == 0


def test_precedence_default_and_configurable() -> None:
    everything = {
        "marker_wait_inside_s": 1.0,
        "tau_exceeded_inside": 1.0,
        "tilt_max_deg": 8.0,
        "tilt_fail_s": 0.5,
        "estimate_error_max_m": 0.1,
    }
    t = table(everything, {"marker_wait_inside_s": 1.0, "estimate_error_max_m": 0.1}, {**everything, "outcome": CRASH})
    t["final_vertical_speed_m_s"][2] = -0.5
    lab = label_failures(t)
    assert list(lab.failure_class) == [CLASS2, CLASS1, HARD]  # touchdowns first, then 2 > 1 > 3
    assert lab.signature[1] == "sv0_inside"
    assert all(lab.matched[c][0] for c in (CLASS1, CLASS2, CLASS3, VISION_LOST, TIME_OUT))
    lab = label_failures(t, FailureClassConfig(precedence="3,1,2"))
    assert list(lab.failure_class) == [CLASS3, CLASS3, HARD]
    assert lab.signature[0] == "estimate_error"
    lab = label_failures(t, FailureClassConfig(precedence="1,2,3"))
    assert list(lab.failure_class) == [CLASS1, CLASS1, HARD]
    # vision lost over the deck comes right after class 1
    lab = label_failures(table({"tau_exceeded_inside": 1.0, "estimate_error_max_m": 0.1}))
    assert lab.failure_class[0] == VISION_LOST


def test_thresholds_are_parameters() -> None:
    t = table({"marker_wait_inside_s": 0.6})
    assert label_failures(t).failure_class[0] == CLASS1
    assert label_failures(t, FailureClassConfig(sv0_run_s=1.0)).failure_class[0] == TIME_OUT
    t = table({"estimate_error_max_m": 0.07})
    assert label_failures(t, FailureClassConfig(estimate_error_m=0.1)).failure_class[0] == TIME_OUT
    t = table({"outcome": CRASH, "final_vertical_speed_m_s": -0.3})
    assert label_failures(t, FailureClassConfig(touchdown_vz_m_s=0.25)).failure_class[0] == HARD


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="sv0_run_s"):
        FailureClassConfig(sv0_run_s=-1.0)
    with pytest.raises(ConfigError, match="precedence"):
        FailureClassConfig(precedence="1,1,3")
    with pytest.raises(ConfigError, match="tilt_deg"):
        FailureClassConfig(tilt_deg=float("nan"))
    c = FailureClassConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.tilt_deg = 3.0  # type: ignore[misc]
    assert set(c.as_dict()) == {f.name for f in dataclasses.fields(c)}


def test_missing_field_is_named() -> None:
    t = table({})
    del t["tilt_fail_s"]
    with pytest.raises(KeyError, match="tilt_fail_s"):
        label_failures(t)


def test_signature_rates() -> None:
    t = table(
        {"outcome": float(Outcome.SUCCESS), "estimate_error_max_m": 0.07},
        {"outcome": float(Outcome.SUCCESS)},
        {"estimate_error_max_m": 0.07},
    )
    r = signature_rates(label_failures(t), t["outcome"])
    assert r["estimate_error"] == {"failed": 1.0, "succeeded": 0.5}
    assert r["time_out"] == {"failed": 1.0, "succeeded": 0.0}


def test_details_group_by_class_and_signature() -> None:
    t = table(
        {"outcome": CRASH, "final_vertical_speed_m_s": -0.5, "estimate_error_max_m": 0.07},
        {"outcome": CRASH, "planar_error_m": 0.2, "initial_radius_m": 1.7},
        {"marker_wait_inside_s": 0.9, "initial_radius_m": 1.7},
        {"outcome": float(Outcome.SUCCESS)},
    )
    lab = label_failures(t)
    assert list(lab.flags["hard_touchdown"]) == [True, False, False, False]  # successes never flagged
    assert list(lab.flags["offset_touchdown"]) == [False, True, False, False]
    details = signature_details(lab, t["outcome"])
    assert details == [
        {
            "failure_class": CLASS1,
            "signature": "sv0_inside",
            "episodes": 1,
            "outcomes": {"gate_timeout": 1},
            "context": {"far_start": 1},
        },
        {
            "failure_class": HARD,
            "signature": "hard_touchdown",
            "episodes": 1,
            "outcomes": {"crash": 1},
            "context": {},
        },
        {
            "failure_class": OFFSET,
            "signature": "offset_touchdown",
            "episodes": 1,
            "outcomes": {"crash": 1},
            "context": {"far_start": 1},
        },
    ]
