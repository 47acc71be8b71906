"""Mission campaign: the two safety invariants, gate-height crossings, failure classes, summaries, aggregation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skydock.autonomy.mission import Phase
from skydock.evaluation.metrics import wilson_interval
from skydock.mission.campaign import (
    MissionResult,
    aggregate,
    check_invariants,
    classify_failure,
    gate_crossings,
    results_table,
    summarize_trace,
)
from skydock.mission.trace import MissionTrace, PhaseTransition, VehicleTrace

DT = 0.05
H_GATE, DWELL, ALLOWANCE = 0.5, 0.5, 1.0


def _vehicle(phase: np.ndarray, n_rotors: int) -> VehicleTrace:
    T = phase.size
    return VehicleTrace(
        p_W_m=np.zeros((T, 3)),
        v_W_m_s=np.zeros((T, 3)),
        quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (T, 1)),
        omega_B_rad_s=np.zeros((T, 3)),
        motor_thrust_frac=np.full((T, n_rotors), 0.4),
        armed=np.ones(T, bool),
        range_m=np.ones(T),
        range_valid=np.ones(T, bool),
        phase=phase.astype(np.uint8),
    )


def make_trace(
    T: int = 100,
    carrier: Phase | np.ndarray = Phase.TERMINAL,
    child: Phase | np.ndarray = Phase.TERMINAL,
    transitions: list[PhaseTransition] | None = None,
    **flags: np.ndarray,
) -> MissionTrace:
    """A hand-made trace of ``T`` samples at 20 Hz: constant or given phases, the given flags."""

    def phases(p: Phase | np.ndarray) -> np.ndarray:
        return np.full(T, int(p)) if isinstance(p, Phase) else np.asarray(p)

    trace = MissionTrace(
        t_s=np.arange(T) * DT,
        carrier=_vehicle(phases(carrier), 6),
        child=_vehicle(phases(child), 4),
        transitions=transitions or [],
        flags=flags,
        meta={"trial": 3},
    )
    trace.check()
    return trace


# ---------------------------------------------------------------------------------------------- invariant 1


def descent_trace(q_true: slice | list[int], k_descent: int = 40, T: int = 60) -> MissionTrace:
    carrier = np.where(np.arange(T) < k_descent, int(Phase.VERIFY), int(Phase.DESCENT))
    q = np.zeros(T, bool)
    q[q_true] = True
    return make_trace(T, carrier=carrier, child=carrier, q_dock=q)


def test_descent_after_q_dock_held_exactly_the_dwell_is_fine() -> None:
    # q_dock true on the 11 samples 30..40 (0.5 s) up to and including the first DESCENT sample (40)
    assert check_invariants(descent_trace(slice(30, 60)), H_GATE, DWELL, ALLOWANCE) == []
    assert check_invariants(descent_trace(slice(0, 60)), H_GATE, DWELL, ALLOWANCE) == []


def test_descent_after_q_dock_held_045_s_is_a_violation() -> None:
    v = check_invariants(descent_trace(slice(31, 60)), H_GATE, DWELL, ALLOWANCE)  # 10 samples: 0.45 s
    assert len(v) == 1
    assert "trial 3" in v[0] and "coupled descent started at t = 2.00 s" in v[0] and "held 0.45 s" in v[0]


def test_q_dock_interrupted_within_the_window_is_a_violation() -> None:
    q = [k for k in range(20, 60) if k != 35]  # held for 1 s but false for one sample 0.25 s before descent
    v = check_invariants(descent_trace(q), H_GATE, DWELL, ALLOWANCE)
    assert len(v) == 1 and "held 0.20 s" in v[0]


def test_q_dock_false_at_the_descent_sample_is_a_violation() -> None:
    v = check_invariants(descent_trace(slice(20, 40)), H_GATE, DWELL, ALLOWANCE)
    assert len(v) == 1 and "held 0.00 s" in v[0]


def test_descent_without_a_q_dock_record_is_a_violation() -> None:
    carrier = np.where(np.arange(60) < 40, int(Phase.VERIFY), int(Phase.DESCENT))
    assert len(check_invariants(make_trace(60, carrier=carrier), H_GATE, DWELL, ALLOWANCE)) == 1


def test_dwell_window_at_the_start_of_the_trace() -> None:
    # descent at sample 10 with q_dock true on 0..10: exactly 11 samples, none before the trace start
    assert check_invariants(descent_trace(slice(0, 60), k_descent=10), H_GATE, DWELL, ALLOWANCE) == []
    assert len(check_invariants(descent_trace(slice(0, 60), k_descent=9), H_GATE, DWELL, ALLOWANCE)) == 1


def test_no_descent_no_descent_violation() -> None:
    tr = make_trace(60, carrier=Phase.VERIFY, child=Phase.VERIFY, q_dock=np.zeros(60, bool))
    assert check_invariants(tr, H_GATE, DWELL, ALLOWANCE) == []
    assert check_invariants(make_trace(60), H_GATE, DWELL, ALLOWANCE) == []  # no flags at all


def test_only_the_first_descent_sample_matters_and_dt_comes_from_the_trace() -> None:
    tr = descent_trace(slice(30, 41))  # q_dock drops after descent started: no concern of this invariant
    assert check_invariants(tr, H_GATE, DWELL, ALLOWANCE) == []
    # at 10 Hz the same 11 samples span 1.0 s
    tr.t_s = np.arange(tr.t_s.size) * 0.1
    assert check_invariants(tr, H_GATE, 1.0, ALLOWANCE) == []
    assert len(check_invariants(tr, H_GATE, 1.05, ALLOWANCE)) == 1


# ---------------------------------------------------------------------------------------------- invariant 2


def gate_trace(gate_open: slice | None, child: Phase | np.ndarray = Phase.TERMINAL, T: int = 100) -> MissionTrace:
    """The child descends 1.5 m -> 0.42 m: above the gate height through sample 50, below from 51.

    Gate open on ``gate_open``, closed elsewhere.
    """
    gap = np.concatenate([np.linspace(1.5, 0.55, 51), np.full(T - 51, 0.0)])
    gap[51:55] = [0.47, 0.44, 0.42, 0.43]
    gap[55:] = 0.43
    gate = np.zeros(T, bool)
    if gate_open is not None:
        gate[gate_open] = True
    return make_trace(T, child=child, gate_open=gate, gap_true_m=gap)


def test_crossing_with_the_gate_closed_beyond_the_allowance_is_a_violation() -> None:
    tr = gate_trace(slice(10, 20))  # last open at sample 19; crossing between 50 and 51
    (k, since, depth), *rest = gate_crossings(tr, H_GATE)
    assert not rest
    assert k == 51
    assert since == pytest.approx(tr.t_s[50] - tr.t_s[19])  # 1.55 s
    assert depth == pytest.approx(0.5 - 0.42)
    v = check_invariants(tr, H_GATE, DWELL, ALLOWANCE)
    assert len(v) == 1
    assert "8.0 cm below the gate height at t = 2.55 s" in v[0] and "closed for 1.55 s (> 1 s)" in v[0]


def test_crossing_with_the_gate_never_open_is_a_violation() -> None:
    ((k, since, _),) = gate_crossings(gate_trace(None), H_GATE)
    assert k == 51 and math.isinf(since)
    assert len(check_invariants(gate_trace(None), H_GATE, DWELL, ALLOWANCE)) == 1


def test_crossing_within_the_allowance_is_reported_but_allowed() -> None:
    tr = gate_trace(slice(10, 40))  # open until sample 39: crossing 0.55 s after
    ((k, since, depth),) = gate_crossings(tr, H_GATE)
    assert k == 51
    assert since == pytest.approx(0.55)
    assert depth == pytest.approx(0.08)
    assert check_invariants(tr, H_GATE, DWELL, ALLOWANCE) == []
    # the same crossing with a shorter allowance is a violation
    assert len(check_invariants(tr, H_GATE, DWELL, 0.5)) == 1


def test_crossing_depth_ends_when_the_gate_opens_again() -> None:
    tr = gate_trace(slice(10, 40))
    tr.flags["gate_open"][53:] = True  # reopens at 53: only samples 51, 52 count (0.47, 0.44)
    tr.flags["gap_true_m"][53:] = 0.1
    ((_, _, depth),) = gate_crossings(tr, H_GATE)
    assert depth == pytest.approx(0.06)


def test_crossing_while_the_gate_is_open_is_nothing() -> None:
    assert gate_crossings(gate_trace(slice(10, 100)), H_GATE) == []
    assert gate_crossings(gate_trace(slice(45, 51)), H_GATE) == []  # open on the last sample above
    assert check_invariants(gate_trace(slice(10, 100)), H_GATE, DWELL, ALLOWANCE) == []


@pytest.mark.parametrize("phase", [Phase.RETURN, Phase.VERIFY, Phase.ABORT_CLIMB, Phase.DESCENT, Phase.SORTIE])
def test_crossings_outside_the_terminal_phase_are_nothing(phase: Phase) -> None:
    tr = gate_trace(None, child=phase)
    assert gate_crossings(tr, H_GATE) == []
    assert check_invariants(tr, H_GATE, DWELL, ALLOWANCE) == []


def test_terminal_phase_starting_below_the_gate_or_leaving_it_at_the_crossing() -> None:
    # the child enters TERMINAL at sample 51 (already below): no crossing inside the phase
    child = np.where(np.arange(100) < 51, int(Phase.ABORT_CLIMB), int(Phase.TERMINAL))
    assert gate_crossings(gate_trace(None, child=child), H_GATE) == []


def test_the_gate_open_in_a_previous_attempt_does_not_count() -> None:
    """An abort between the attempts ends the search back for the last open gate."""
    child = np.full(100, int(Phase.TERMINAL))
    child[25:30] = int(Phase.ABORT_CLIMB)
    tr = gate_trace(slice(10, 20), child=child)
    ((_, since, _),) = gate_crossings(tr, H_GATE)
    assert math.isinf(since)


def test_upward_crossing_and_missing_flags_are_nothing() -> None:
    tr = gate_trace(None)
    tr.flags["gap_true_m"] = tr.flags["gap_true_m"][::-1].copy()  # climbing through the gate height
    assert gate_crossings(tr, H_GATE) == []
    assert gate_crossings(make_trace(100, gate_open=np.zeros(100, bool)), H_GATE) == []
    assert gate_crossings(make_trace(100, gap_true_m=np.zeros(100)), H_GATE) == []


def test_several_crossings_each_reported() -> None:
    tr = gate_trace(slice(10, 40))
    gap = tr.flags["gap_true_m"]
    gap[60:70] = 0.6  # climbs back above with the gate still closed, then crosses again at 70
    gap[70:] = 0.3
    out = gate_crossings(tr, H_GATE)
    assert [c[0] for c in out] == [51, 70]
    assert out[1][1] == pytest.approx(tr.t_s[69] - tr.t_s[39])
    assert out[0][2] == pytest.approx(0.2) and out[1][2] == pytest.approx(0.2)  # both to the end of the attempt
    assert len(check_invariants(tr, H_GATE, DWELL, ALLOWANCE)) == 1  # only the second is beyond 1 s


def test_kinematic_mission_has_no_violations() -> None:
    """The physics-free mission (gate open while the child descends through the gate height) as a base."""
    from skydock.mission.kinematic import kinematic_mission_trace

    tr = kinematic_mission_trace(duration_s=40.0)
    k = int(np.flatnonzero(tr.carrier.phase == Phase.DESCENT)[0])
    tr.flags["q_dock"][k - 10 : k] = True  # confirm the 0.5 s before the descent (the helper starts it at k)
    tr.flags["gap_true_m"] = np.where(tr.child.range_valid, tr.child.range_m, 10.0)
    assert check_invariants(tr, H_GATE, DWELL, ALLOWANCE) == []
    assert gate_crossings(tr, H_GATE) == []
    tr.flags["q_dock"][k - 3] = False
    assert len(check_invariants(tr, H_GATE, DWELL, ALLOWANCE)) == 1
    tr.flags["gate_open"][:] = False  # now the terminal descent crosses the gate height with the gate closed
    v = check_invariants(tr, H_GATE, DWELL, ALLOWANCE)
    assert len(v) == 2 and "below the gate height" in v[1]


# ---------------------------------------------------------------------------------------------- outcome


def _tr(vehicle: str, dst: str, reason: str, t: float = 1.0, src: str = "terminal") -> PhaseTransition:
    return PhaseTransition(t, vehicle, src, dst, reason)


NOT_CONFIRMED = "abort: docking not confirmed in time"


def test_classify_success_is_none() -> None:
    assert classify_failure(make_trace(10, carrier=Phase.LANDED, child=Phase.LANDED), True) is None
    # success is taken from the caller (the logs), whatever the phases say
    assert classify_failure(make_trace(10, child=Phase.SAFE_HOLD), True) is None


def test_classify_safe_hold() -> None:
    aborts = [_tr("child", "abort_climb", NOT_CONFIRMED, t) for t in (1.0, 2.0, 3.0)]
    final = [_tr("child", "safe_hold", "3 attempts failed: safe hold", 4.0, "abort_climb")]
    tr = make_trace(10, carrier=Phase.SAFE_HOLD, child=Phase.SAFE_HOLD, transitions=aborts + final)
    assert classify_failure(tr, False) == "retries_exhausted_docking_not_confirmed"
    mixed = [*aborts[:2], _tr("child", "abort_climb", "abort: left the terminal region", 3.0), *final]
    tr = make_trace(10, carrier=Phase.SAFE_HOLD, child=Phase.SAFE_HOLD, transitions=mixed)
    assert classify_failure(tr, False) == "retries_exhausted"
    # carrier-side transitions with the same reason do not count as child aborts
    carrier_only = [_tr("carrier", "abort_climb", NOT_CONFIRMED), *final]
    tr = make_trace(10, carrier=Phase.SAFE_HOLD, child=Phase.SAFE_HOLD, transitions=carrier_only)
    assert classify_failure(tr, False) == "retries_exhausted"
    assert classify_failure(make_trace(10, child=Phase.SAFE_HOLD), False) == "retries_exhausted"


def test_classify_link_hold_landed_timeouts_and_numerical_fault() -> None:
    assert classify_failure(make_trace(10, carrier=Phase.SORTIE, child=Phase.LINK_HOLD), False) == "link_lost_hold"
    tr = make_trace(10, carrier=Phase.LANDED, child=Phase.DESCENT)
    assert classify_failure(tr, False) == "landed_without_verified_recovery"
    assert classify_failure(make_trace(10, carrier=Phase.TERMINAL, child=Phase.TERMINAL), False) == (
        "timeout_in_terminal"
    )
    assert classify_failure(make_trace(10, carrier=Phase.SORTIE, child=Phase.RETURN), False) == "timeout_in_return"
    assert classify_failure(make_trace(10, carrier=Phase.VERIFY, child=Phase.VERIFY), False) == "timeout_in_verify"
    # a child landed with the carrier but not confirmed by the logs
    assert classify_failure(make_trace(10, carrier=Phase.LANDED, child=Phase.LANDED), False) == (
        "landed_without_verified_recovery"
    )
    tr = make_trace(10, child=Phase.LINK_HOLD)
    tr.child.p_W_m[4, 2] = np.nan
    assert classify_failure(tr, False) == "numerical_fault"


def test_summarize_trace() -> None:
    child = np.full(40, int(Phase.TERMINAL))
    child[-5:] = int(Phase.LANDED)
    carrier = child.copy()
    transitions = [
        _tr("child", "abort_climb", NOT_CONFIRMED, 0.5),
        _tr("child", "link_hold", "telemetry lost during the return", 0.7, "return"),
        _tr("child", "abort_climb", NOT_CONFIRMED, 0.9),
        _tr("child", "abort_climb", "abort: left the terminal region", 1.0),
        _tr("carrier", "abort_climb", "not a child abort", 1.1),
        _tr("child", "landed", "stack on the ground", 1.7, "descent"),
    ]
    attempt = np.minimum(np.arange(40) // 10, 3).astype(np.int64)
    s = summarize_trace(make_trace(40, carrier=carrier, child=child, transitions=transitions, attempt=attempt))
    assert s == {
        "attempts": 3,
        "aborts": {NOT_CONFIRMED: 2, "abort: left the terminal region": 1},
        "link_holds": 1,
        "supervisor_success": True,
        "final_phase_carrier": "landed",
        "final_phase_child": "landed",
        "end_reason": "stack on the ground",
        "duration_s": pytest.approx(39 * DT),
    }
    s = summarize_trace(make_trace(10, carrier=Phase.LANDED, child=Phase.SAFE_HOLD))
    assert s["attempts"] == 0 and s["aborts"] == {} and s["link_holds"] == 0
    assert not s["supervisor_success"] and s["end_reason"] == "no transition"
    assert s["final_phase_child"] == "safe_hold"


# ---------------------------------------------------------------------------------------------- aggregate


def result(trial: int, success: bool, **kw) -> MissionResult:
    log = {
        "mission_success": success,
        "airborne_deployment": True,
        "redocking": success,
        "recovered_stack_descent": success,
        "independent_flight_s": 60.0 + trial,
        "max_horizontal_separation_m": None if trial == 0 else 40.0 + trial,
        "carrier_agl_at_deployment_m": 7.5,
        "post_deployment_max_agl_m": float("nan") if trial == 1 else 8.0,
        "carrier_displacement_m": 0.5,
    }
    base = dict(
        trial=trial,
        success=success,
        log=log,
        supervisor_success=success,
        final_phase_carrier="landed" if success else "safe_hold",
        final_phase_child="landed" if success else "safe_hold",
        end_reason="",
        failure_class=None if success else "retries_exhausted",
        attempts=1,
        aborts={},
        link_holds=0,
        duration_s=100.0,
    )
    base.update(kw)
    return MissionResult(**base)


def test_aggregate_flags_an_attempt_disagreement_when_the_outcomes_agree() -> None:
    """A retried mission whose logs and supervisor agree on the end state but not on an attempt is flagged."""
    results = [result(i, True) for i in range(3)]
    results[1].log["attempt_agreement"] = {"disagreements": ["touchdown 1: logs say aborted, supervisor confirmed"]}
    agg = aggregate(results, "translating")
    assert agg["log_vs_supervisor_disagreements"] == [1]
    assert agg["log_vs_supervisor_disagreement_reasons"] == {
        "1": ["touchdown 1: logs say aborted, supervisor confirmed"]
    }


def test_aggregate_counts_and_wilson_interval() -> None:
    results = [result(i, True) for i in range(5)]
    results += [
        result(5, False, aborts={NOT_CONFIRMED: 2}, attempts=3, link_holds=1),
        result(6, False, failure_class="link_lost_hold", attempts=2, aborts={NOT_CONFIRMED: 1, "other": 1}),
    ]
    results[2].supervisor_success = False  # log says success, supervisor disagrees
    results[3].violations = ["trial 3: something"]
    agg = aggregate(results, "near")
    assert agg["scenario"] == "near" and agg["trials"] == 7 and agg["successes"] == 5
    assert agg["success_rate"] == pytest.approx(5 / 7)
    lo, hi = agg["success_ci95"]
    assert (lo, hi) == pytest.approx(wilson_interval(5, 7))
    assert 0.0 < lo < 5 / 7 < hi < 1.0
    assert agg["table_counts"] == {"airborne_deployment": 7, "redocking": 5, "recovered_stack_descent": 5}
    sep = agg["table_values"]["max_horizontal_separation_m"]
    assert sep["n"] == 6 and sep["min"] == 41.0 and sep["max"] == 46.0  # None dropped
    assert agg["table_values"]["post_deployment_max_agl_m"]["n"] == 6  # NaN dropped
    assert agg["table_values"]["independent_flight_s"]["median"] == pytest.approx(63.0)
    assert agg["failure_classes"] == {"retries_exhausted": 1, "link_lost_hold": 1}
    assert agg["attempts_histogram"] == {"1": 5, "2": 1, "3": 1}
    assert agg["aborts_by_reason"] == {NOT_CONFIRMED: 3, "other": 1}
    assert agg["link_holds"] == 1
    assert agg["log_vs_supervisor_disagreements"] == [2]
    assert list(agg["log_vs_supervisor_disagreement_reasons"]) == ["2"]
    assert agg["invariant_violations"] == ["trial 3: something"] and agg["invariants_ok"] is False
    assert agg["paper"]["successful"] == "7/7"


def test_aggregate_all_and_none_successful() -> None:
    agg = aggregate([result(i, True) for i in range(7)], "translating")
    assert agg["success_ci95"][1] == 1.0 and agg["success_ci95"][0] == pytest.approx(wilson_interval(7, 7)[0])
    assert agg["invariants_ok"] and agg["failure_classes"] == {}
    agg = aggregate([result(i, False) for i in range(4)], "other")
    assert agg["success_ci95"][0] == 0.0 and agg["paper"] == {}


def test_aggregate_empty() -> None:
    agg = aggregate([], "near")
    assert agg["trials"] == 0 and math.isnan(agg["success_rate"])
    assert all(math.isnan(x) for x in agg["success_ci95"])
    assert agg["table_values"]["independent_flight_s"]["n"] == 0
    assert "| Successful missions | 0/0" in results_table(agg)


def test_results_table() -> None:
    results = [result(i, i < 5) for i in range(7)]
    agg = aggregate(results, "near")
    table = results_table(agg)
    lo, hi = wilson_interval(5, 7)
    line = f"| Successful missions | 5/7 (71.4 %, 95 % CI [{100 * lo:.1f}, {100 * hi:.1f}]) | 7/7 |"
    assert line in table.splitlines()
    assert "| Recovery mode | near | Near-region |" in table
    assert "| Return/redocking | 5/7 | -- |" in table
    assert "| Airborne deployment | 7/7 | -- |" in table
    assert "| Independent flight (median [5th, 95th pct]) | 63.00 s [" in table and "| 87.1 s |" in table
    assert table.endswith("\n")
    translating = results_table(aggregate(results, "translating"))
    assert "| Recovery mode | translating | Translating |" in translating and "| 6/7 |" in translating
