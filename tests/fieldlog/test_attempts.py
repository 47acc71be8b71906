"""Terminal attempts: the child's motor stops/restarts, corroboration of thrust steps, per-attempt comparison.

Expectations are written from the constructed inputs: a thrust series with known stops, a
synthetic trial with a carrier thrust step at a time the child is ~40 m away on its sortie
(its own log shows steady hover thrust and a large separation), and hand-written touchdown lists.
Tolerance of event times: 1.0 s (as in ``test_events_metrics``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skydock.fieldlog.analysis import analyze
from skydock.fieldlog.attempts import Touchdown, compare_attempts, motor_transitions
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.synthetic import expected, write_pair

from ._common import SMALL

CFG = FieldLogConfig()
T_EVENT_S = 1.0


def test_motor_transitions_read_stops_and_restarts() -> None:
    t = np.arange(0.0, 60.0, 0.1)
    v = np.full(t.size, 0.45)
    v[t < 5.0] = np.nan  # disarmed at the start (PX4 logs NaN): no "stop", a "start" at 5 s
    v[(t >= 20.0) & (t < 24.0)] = 0.0  # a 4 s stop
    v[(t >= 30.0) & (t < 30.3)] = 0.0  # a 0.3 s dip: not a stop
    v[t >= 50.0] = 0.0  # stopped to the end: a "stop", no "start"
    got = motor_transitions(t, v, stopped_max=0.02, min_stop_s=1.0)
    assert [k for _, k in got] == ["start", "stop", "start", "stop"]
    np.testing.assert_allclose([x for x, _ in got], [5.0, 20.0, 24.0, 50.0], atol=1e-9)
    assert motor_transitions(t, np.full(t.size, 0.3), 0.02, 1.0) == []


def test_compare_attempts_pairs_in_time_and_names_each_disagreement() -> None:
    ref = [Touchdown(69.0, 73.0, "aborted"), Touchdown(81.5, None, "docked")]
    same = [Touchdown(69.4, 73.1, "aborted"), Touchdown(82.0, None, "docked")]
    ok = compare_attempts(same, ref, tol_s=2.0)
    assert ok["agree"] and ok["disagreements"] == [] and [p["agree"] for p in ok["pairs"]] == [True, True]
    # the misreading: one touchdown at the first contact, reported docked
    wrong = compare_attempts([Touchdown(69.08, None, "docked")], ref, tol_s=2.0)
    assert not wrong["agree"]
    assert len(wrong["disagreements"]) == 2
    assert "outcome docked in the logs, aborted in the reference" in wrong["disagreements"][0]
    assert "81.50 s (docked) has no touchdown in the logs" in wrong["disagreements"][1]
    late_lift = compare_attempts([Touchdown(69.0, 77.0, "aborted"), Touchdown(81.5, None, "docked")], ref, 2.0)
    assert late_lift["disagreements"] == [
        "touchdown 1 at 69.00 s: lift-off at 77.00 s in the logs, 73.00 s in the reference"
    ]
    extra = compare_attempts([*same, Touchdown(40.0, 42.0, "aborted")], ref, 2.0)
    assert extra["disagreements"] == ["touchdown at 40.00 s in the logs (aborted) has no reference touchdown"]


# a payload-like rise of the carrier's thrust (+20 %, larger than the docking's +13.6 %) for 12 s while
# the child flies its sortie ~40 m away: the child's thrust does not fall, its range stays high, the
# separation is large. Being the larger step, a reading that takes the strongest rise as the docking
# would report it.
BUMP = SMALL.replace(carrier_thrust_steps=((62.0, 74.0, 0.20),), seed=11)


@pytest.fixture(scope="module")
def bump_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return write_pair(BUMP, tmp_path_factory.mktemp("bump"))


def test_a_carrier_step_the_child_contradicts_is_not_a_touchdown(bump_pair: tuple[Path, Path]) -> None:
    truth = expected(BUMP)
    res = analyze(*bump_pair, CFG)
    assert res.events is not None and res.metrics is not None
    rises = [c for c in res.events.candidates if c["kind"] == "rise"]
    bump = [c for c in rises if abs(c["t_s"] - 62.0) <= T_EVENT_S]
    assert len(bump) == 1 and bump[0]["accepted"] is False  # seen in the carrier's thrust, refused
    assert len(res.events.attempts) == 1 and res.events.attempts[0].outcome == "docked"
    dock = res.events.get("docking")
    assert dock is not None and dock.t_s == pytest.approx(truth["docking_s"], abs=T_EVENT_S)
    assert res.metrics.values["independent_flight_s"] == pytest.approx(truth["independent_flight_s"], abs=T_EVENT_S)
    assert res.metrics.values["docking_attempts"] == 1 and res.metrics.values["aborted_docking_attempts"] == 0


def test_without_the_child_log_the_same_step_is_an_unconfirmed_touchdown(bump_pair: tuple[Path, Path]) -> None:
    """Corroboration is what refuses it: the carrier's log alone reads the bump as a touchdown and a lift-off.

    The docking is still the last touchdown (the one without a lift-off), not the larger bump.
    """
    truth = expected(BUMP)
    res = analyze(bump_pair[0], None, CFG)
    assert res.events is not None
    att = res.events.attempts
    assert [a.outcome for a in att] == ["aborted", "docked"]
    assert att[0].contact.t_s == pytest.approx(62.0, abs=T_EVENT_S) and not att[0].contact.confirmed
    assert att[0].liftoff_t_s == pytest.approx(74.0, abs=T_EVENT_S)
    assert att[1].contact.t_s == pytest.approx(truth["docking_s"], abs=T_EVENT_S)
    # release is the first drop, not the bump's end (a larger drop): independent flight as the truth
    rel = res.events.get("release")
    assert rel is not None and rel.t_s == pytest.approx(truth["release_s"], abs=T_EVENT_S)
    assert res.metrics is not None
    assert res.metrics.values["independent_flight_s"] == pytest.approx(truth["independent_flight_s"], abs=T_EVENT_S)
