"""Aborted terminal attempts get the paper's failure classes, like failed held-out episodes."""

from __future__ import annotations

from skydock.config import SkydockConfig
from skydock.mission.campaign import DOCKING_CLASS, label_aborted_attempts
from skydock.sim.recovery_loop import EPISODE_FIELDS


def _attempt(reason: str, **fields: float | None) -> dict:
    rec: dict = {k: 0.0 for k in EPISODE_FIELDS if k != "outcome"}
    rec.update(fields)
    rec["reason"] = reason
    rec["attempt"] = 1
    return rec


def test_attempts_are_labelled_and_verification_aborts_kept_apart() -> None:
    cfg = SkydockConfig()
    fc = cfg.evaluation.failure_classes
    metas = [
        {
            "trial": 0,
            "aborted_attempts": [
                # the marker stayed invisible inside the terminal region: class 1
                _attempt(
                    "abort: no touchdown within 20 s", sv0_run_inside_max_s=fc.sv0_run_s + 1.0, first_marker_s=None
                ),
                # touched down, then q_dock was not confirmed: not an approach failure
                _attempt("abort: docking not confirmed in time", sv0_run_inside_max_s=fc.sv0_run_s + 1.0),
            ],
        },
        {"trial": 1, "aborted_attempts": [_attempt("abort: left the terminal region")]},
        {"trial": 2},
    ]
    out = label_aborted_attempts(metas, cfg)
    assert out["attempts"] == 3
    assert out["classes"]["class1_late_marker"] == 1
    assert out["classes"][DOCKING_CLASS] == 1
    assert out["classes"]["left_region"] == 1
    assert out["classes"]["other"] == 0
    by = {(r["trial"], r["reason"]): r["class"] for r in out["by_attempt"]}
    assert by[(0, "abort: docking not confirmed in time")] == DOCKING_CLASS
    assert by[(1, "abort: left the terminal region")] == "left_region"


def test_no_aborted_attempts() -> None:
    out = label_aborted_attempts([{"trial": 0}], SkydockConfig())
    assert out["attempts"] == 0 and sum(out["classes"].values()) == 0 and out["by_attempt"] == []
