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
    OTHER,
    FailureClassConfig,
    label_failures,
    signature_details,
    signature_rates,
)
from skydock.sim.outcomes import Outcome

# A quiet failed episode: no signature fires.
QUIET = {
    "outcome": float(Outcome.GATE_TIMEOUT),
    "initial_radius_m": 1.0,
    "first_marker_s": 0.3,
    "sv0_run_inside_max_s": 0.1,
    "tau_exceeded_inside": 0.0,
    "max_vxy_over_deck_m_s": 0.3,
    "tilt_max_deg": 3.0,
    "tilt_fail_s": 0.0,
    "boundary_hold_max_s": 0.5,
    "estimate_error_max_m": 0.02,
}


def table(*episodes: dict[str, float]) -> dict[str, np.ndarray]:
    rows = [{**QUIET, **e} for e in episodes]
    return {k: np.array([r[k] for r in rows], dtype=float) for k in QUIET}


def test_each_signature() -> None:
    t = table(
        {},  # other
        {"sv0_run_inside_max_s": 0.6},  # class 1: s_V = 0 run inside r < 0.5 m
        {"tau_exceeded_inside": 1.0},  # class 1: tau_V past tau_max inside
        {"max_vxy_over_deck_m_s": 0.6, "initial_radius_m": 1.7},  # class 1: fast after a far start
        {"max_vxy_over_deck_m_s": 0.6, "first_marker_s": np.nan},  # class 1: fast, marker never seen
        {"max_vxy_over_deck_m_s": 0.6, "first_marker_s": 3.0},  # class 1: fast, marker late
        {"tilt_max_deg": 8.5, "tilt_fail_s": 0.4},  # class 2
        {"boundary_hold_max_s": 2.5},  # class 3: hold at the gate boundary
        {"estimate_error_max_m": 0.07},  # class 3: estimate error
        {"outcome": float(Outcome.NUMERICAL_FAULT)},  # other, recorded as a numerical fault
    )
    lab = label_failures(t)
    assert list(lab.failure_class) == [OTHER, CLASS1, CLASS1, CLASS1, CLASS1, CLASS1, CLASS2, CLASS3, CLASS3, OTHER]
    assert list(lab.signature) == [
        "none",
        "sv0_inside",
        "tau_inside",
        "fast_over_deck_late",
        "fast_over_deck_late",
        "fast_over_deck_late",
        "tilt_gate",
        "boundary_hold",
        "estimate_error",
        "numerical_fault",
    ]
    assert lab.counts() == {CLASS1: 5, CLASS2: 1, CLASS3: 2, OTHER: 2}


def test_near_misses_are_not_signatures() -> None:
    t = table(
        {"max_vxy_over_deck_m_s": 0.9},  # fast over the deck without a late-acquisition context
        {"tilt_max_deg": 8.5, "tilt_fail_s": 0.0},  # tilted, but the tilt gate never failed
        {"tilt_max_deg": 6.5, "tilt_fail_s": 0.3},  # gate failed but tilt below 7 deg
        {"sv0_run_inside_max_s": 0.4, "boundary_hold_max_s": 2.0, "estimate_error_max_m": 0.05},  # at thresholds
        {"initial_radius_m": 1.8},  # far start alone
    )
    assert list(label_failures(t).failure_class) == [OTHER] * 5


def test_successes_are_not_labelled() -> None:
    t = table({"outcome": float(Outcome.SUCCESS), "sv0_run_inside_max_s": 2.0, "tilt_max_deg": 9.0, "tilt_fail_s": 1.0})
    lab = label_failures(t)
    assert lab.failure_class[0] == "" and lab.signature[0] == ""
    assert not any(m[0] for m in lab.matched.values())
    assert lab.flags["sv0_inside"][0]  # the flag itself is still recorded
    assert sum(lab.counts().values()) == 0


def test_precedence_default_and_configurable() -> None:
    everything = {
        "sv0_run_inside_max_s": 1.0,
        "tau_exceeded_inside": 1.0,
        "tilt_max_deg": 8.0,
        "tilt_fail_s": 0.5,
        "estimate_error_max_m": 0.1,
    }
    t = table(everything, {"sv0_run_inside_max_s": 1.0, "estimate_error_max_m": 0.1})
    lab = label_failures(t)
    assert list(lab.failure_class) == [CLASS2, CLASS1]  # 2 > 1 > 3
    assert lab.signature[1] == "sv0_inside"
    assert all(lab.matched[c][0] for c in (CLASS1, CLASS2, CLASS3))
    lab = label_failures(t, FailureClassConfig(precedence="3,1,2"))
    assert list(lab.failure_class) == [CLASS3, CLASS3]
    assert lab.signature[0] == "estimate_error"
    lab = label_failures(t, FailureClassConfig(precedence="1,2,3"))
    assert list(lab.failure_class) == [CLASS1, CLASS1]
    assert lab.signature[0] == "sv0_inside+tau_inside"


def test_thresholds_are_parameters() -> None:
    t = table({"sv0_run_inside_max_s": 0.6})
    assert label_failures(t).failure_class[0] == CLASS1
    assert label_failures(t, FailureClassConfig(sv0_run_s=1.0)).failure_class[0] == OTHER
    t = table({"estimate_error_max_m": 0.07})
    assert label_failures(t, FailureClassConfig(estimate_error_m=0.1)).failure_class[0] == OTHER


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
    assert set(FAILURE_CLASSES) == {CLASS1, CLASS2, CLASS3, OTHER}


def test_touchdown_context_and_details() -> None:
    crash = float(Outcome.CRASH)
    t = table(
        {"outcome": crash, "estimate_error_max_m": 0.07},
        {"outcome": crash, "estimate_error_max_m": 0.07},
        {"outcome": crash, "sv0_run_inside_max_s": 0.9},
        {"outcome": float(Outcome.SUCCESS)},
    )
    t["final_vertical_speed_m_s"] = np.array([-0.37, -0.2, -0.1, -0.36])
    t["planar_error_m"] = np.array([0.05, 0.2, 0.3, 0.05])
    lab = label_failures(t)
    assert list(lab.flags["hard_touchdown"]) == [True, False, False, False]  # successes never flagged
    assert list(lab.flags["offset_touchdown"]) == [False, True, True, False]
    details = signature_details(lab, t["outcome"])
    assert details == [
        {
            "failure_class": CLASS1,
            "signature": "sv0_inside",
            "episodes": 1,
            "outcomes": {"crash": 1},
            "context": {"offset_touchdown": 1},
        },
        {
            "failure_class": CLASS3,
            "signature": "estimate_error",
            "episodes": 2,
            "outcomes": {"crash": 2},
            "context": {"hard_touchdown": 1, "offset_touchdown": 1},
        },
    ]
    # without the touchdown fields the flags are simply off
    del t["final_vertical_speed_m_s"], t["planar_error_m"]
    assert not label_failures(t).flags["hard_touchdown"].any()
