"""Events and metrics recovered from synthetic pairs with known truth, within stated tolerances.

Tolerances: release/docking time 1.0 s (the carrier's thrust follows the mass change through
the altitude controller, 0.4 s lag in the synthetic trial); independent flight 0.5 s;
separation 0.15 m (RTK noise 1 cm, 5 Hz GNSS); AGL and displacement 0.1 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skydock.fieldlog.analysis import analyze
from skydock.fieldlog.config import EventsConfig, FieldLogConfig, HeightConfig
from skydock.fieldlog.synthetic import SyntheticTrial, expected, write_pair

from ._common import SMALL, TRANSLATING

CFG = FieldLogConfig()
T_EVENT_S, T_FLIGHT_S, SEP_M, ALT_M = 1.0, 0.5, 0.15, 0.1


def _check_against_truth(trial: SyntheticTrial, pair: tuple[Path, Path], cfg: FieldLogConfig = CFG) -> None:
    res = analyze(pair[0], pair[1], cfg)
    truth = expected(trial)
    assert res.status == "ok", [p.line() for p in res.problems]
    assert res.events is not None and res.metrics is not None
    rel, dock = res.events.get("release"), res.events.get("docking")
    assert rel is not None and dock is not None
    assert rel.t_s == pytest.approx(truth["release_s"], abs=T_EVENT_S)
    assert dock.t_s == pytest.approx(truth["docking_s"], abs=T_EVENT_S)
    assert rel.confirmed and dock.confirmed
    m = res.metrics.values
    assert m["independent_flight_s"] == pytest.approx(truth["independent_flight_s"], abs=T_FLIGHT_S)
    assert m["max_horizontal_separation_m"] == pytest.approx(truth["max_horizontal_separation_m"], abs=SEP_M)
    for key in ("carrier_agl_at_deployment_m", "post_deployment_max_agl_m", "carrier_displacement_m"):
        assert m[key] == pytest.approx(truth[key], abs=ALT_M), key
    assert m["mission_success"] is True and m["recovered_stack_descent"] is True
    # events in order, labelled, with the evidence recorded
    kinds = [e.kind for e in res.events.events]
    assert kinds == ["takeoff", "release", "docking", "landing"]
    assert [e.label for e in res.events.events] == list(cfg.events.labels)
    step = rel.evidence["carrier_thrust_step"]
    # the 1.9 kg child leaves a 15.9 kg stack: -11.9 %; it joins a 14 kg carrier: +13.6 %
    assert step["value"] == pytest.approx(-1.9 / 15.9, abs=0.03)
    assert step["implied_payload_fraction_of_stack"] == pytest.approx(1.9 / 15.9, abs=0.03)
    assert dock.evidence["carrier_thrust_step"]["value"] == pytest.approx(1.9 / 14.0, abs=0.03)
    for e in (rel, dock):
        assert e.evidence["corroboration"] == {"passed": 3, "available": 3, "required": 2}
        for name in ("child_thrust_change", "child_range", "relative_position"):
            assert e.evidence[name]["pass"] is True
    assert rel.utc is not None and rel.utc.endswith("Z")


def test_near_region_trial(small_pair: tuple[Path, Path]) -> None:
    """Experiment-1-like: legacy GNSS on the carrier, v1.15 on the child, child clock drift."""
    _check_against_truth(SMALL, small_pair)


def test_translating_trial(translating_pair: tuple[Path, Path]) -> None:
    """Experiment-2-like: carrier translates 21.5 m; formats and thrust topics swapped."""
    cfg = FieldLogConfig(events=EventsConfig(labels="MNOP"))
    _check_against_truth(TRANSLATING, translating_pair, cfg)


def test_agl_is_ground_referenced_per_vehicle(small_pair: tuple[Path, Path]) -> None:
    """The estimators' z origins differ by 3.8 m; AGL of the docked pair still agrees."""
    res = analyze(*small_pair, CFG)
    assert res.grid is not None
    docked = (res.grid.t > 15.0) & (res.grid.t < 33.0)  # airborne, child on the deck
    gap = res.grid.child_agl[docked] - res.grid.carrier_agl[docked]
    assert np.nanmedian(np.abs(gap)) < 0.05
    cfg = FieldLogConfig(height=HeightConfig(child_deck_height_m=0.45))
    res2 = analyze(*small_pair, cfg)
    assert res2.grid is not None
    gap2 = res2.grid.child_agl[docked] - res2.grid.carrier_agl[docked]
    assert np.nanmedian(gap2) == pytest.approx(0.45, abs=0.05)
    assert res2.metrics is not None and res2.metrics.values["child_max_agl_m"] == pytest.approx(12.2, abs=0.1)


def test_gnss_height_source_gives_the_same_altitudes(small_pair: tuple[Path, Path]) -> None:
    res = analyze(*small_pair, FieldLogConfig(height=HeightConfig(source="gnss")))
    assert res.metrics is not None
    assert res.metrics.values["carrier_agl_at_deployment_m"] == pytest.approx(7.6, abs=0.1)
    assert "GNSS" in res.sync["carrier_height"]["source"]


def test_single_carrier_log(small_pair: tuple[Path, Path]) -> None:
    """Carrier alone: thrust-only (unconfirmed) events and the single-vehicle metrics."""
    res = analyze(small_pair[0], None, CFG)
    assert res.mode == "single" and res.status == "ok"
    assert res.events is not None and res.metrics is not None
    rel, dock = res.events.get("release"), res.events.get("docking")
    assert rel is not None and dock is not None and not rel.confirmed and not dock.confirmed
    assert res.metrics.values["independent_flight_s"] == pytest.approx(80.0, abs=T_FLIGHT_S)
    assert res.metrics.values["max_horizontal_separation_m"] is None
    assert "max_horizontal_separation_m" in res.metrics.missing
    assert res.metrics.values["events_confirmed_by_child"] is False


def test_failed_docking_and_no_release(tmp_path: Path) -> None:
    """A trial whose child never docks (Experiment 2's 1/7) and one whose child never leaves."""
    fail = SMALL.replace(docking=False, seed=11)
    res = analyze(*write_pair(fail, tmp_path / "fail"), CFG)
    assert res.metrics is not None and res.events is not None
    m = res.metrics.values
    assert m["airborne_deployment"] is True and m["redocking"] is False and m["mission_success"] is False
    assert m["independent_flight_s"] is None and res.metrics.missing["independent_flight_s"] == "no docking detected"
    assert res.events.get("release") is not None and res.events.get("landing") is not None
    stay = SMALL.replace(release=False, seed=12)
    res = analyze(*write_pair(stay, tmp_path / "stay"), CFG)
    assert res.metrics is not None and res.metrics.values["airborne_deployment"] is False
    assert res.events is not None and res.events.get("release") is None


def test_thresholds_are_config_values(small_pair: tuple[Path, Path]) -> None:
    """A step threshold above the payload fraction finds no release; the reason is recorded."""
    res = analyze(*small_pair, FieldLogConfig(events=EventsConfig(thrust_step_min_rel=0.2)))
    assert res.events is not None and res.events.get("release") is None
    assert any("no release" in n for n in res.events.notes)
    assert res.metrics is not None and res.metrics.missing["independent_flight_s"] == "no child release detected"


def test_child_checks_capped_at_what_the_child_logs(tmp_path: Path) -> None:
    """A child without a range sensor: 2 checks available, min_corroborations=3 is capped at 2."""
    trial = SMALL.replace(child_range=False, seed=13)
    cfg = FieldLogConfig(events=EventsConfig(min_corroborations=3))
    res = analyze(*write_pair(trial, tmp_path / "norange"), cfg)
    assert res.events is not None
    rel = res.events.get("release")
    assert rel is not None and rel.confirmed
    assert rel.evidence["corroboration"] == {"passed": 2, "available": 2, "required": 2}
    assert rel.evidence["child_range"]["available"] is False
