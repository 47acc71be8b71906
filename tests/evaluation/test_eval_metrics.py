"""Wilson intervals, McNemar counts and per-controller metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skydock.evaluation.metrics import (
    controller_metrics,
    mcnemar_exact_p,
    outcome_counts,
    paired_comparison,
    wilson_interval,
)
from skydock.sim.outcomes import Outcome


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score, no continuity correction)
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
        # closed forms: k = n/2 is symmetric about 1/2; k = n gives hi = 1, lo = n / (n + z^2)
        (5, 10, 0.2366, 0.7634),
        (10, 10, 10 / (10 + 1.959963984540054**2), 1.0),
    ],
)
def test_wilson_known_values(k: int, n: int, lo: float, hi: float) -> None:
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=5e-5)
    assert b == pytest.approx(hi, abs=5e-5)


def test_wilson_edge_cases() -> None:
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    lo, hi = wilson_interval(1991, 2000)
    assert lo < 1991 / 2000 < hi
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_mcnemar_exact() -> None:
    assert mcnemar_exact_p(0, 0) == 1.0
    assert mcnemar_exact_p(3, 3) == 1.0
    assert mcnemar_exact_p(0, 5) == pytest.approx(2 / 32)  # 2 * (1/2)^5
    assert mcnemar_exact_p(1, 9) == pytest.approx(2 * 11 / 1024)  # 2 * (C(10,0) + C(10,1)) / 2^10
    assert mcnemar_exact_p(0, 3000) < 1e-300  # no overflow, underflows to ~0


def _table(outcomes: list[Outcome], err: list[float]) -> dict[str, np.ndarray]:
    n = len(outcomes)
    return {
        "outcome": np.array([int(o) for o in outcomes]),
        "planar_error_m": np.array(err, dtype=float),
        "time_to_dock_s": np.where(np.array(outcomes) == Outcome.SUCCESS, 5.0, np.nan),
        "gate_pauses": np.arange(n, dtype=float),
    }


def test_controller_metrics_successful_episodes_only() -> None:
    S, C, T = Outcome.SUCCESS, Outcome.CRASH, Outcome.GATE_TIMEOUT
    m = controller_metrics(_table([S, S, S, C, T], [0.01, 0.02, 0.03, 0.9, 0.5]))
    assert m["episodes"] == 5 and m["successes"] == 3 and m["failures"] == 2
    assert m["success_rate"] == pytest.approx(0.6)
    assert m["success_ci95"] == pytest.approx(list(wilson_interval(3, 5)))
    assert m["median_planar_error_m"] == pytest.approx(0.02)  # the failures' 0.9 and 0.5 m are excluded
    assert m["p90_planar_error_m"] == pytest.approx(0.028)
    assert m["median_time_to_dock_s"] == pytest.approx(5.0)
    assert m["gate_pauses_total"] == 10 and m["gate_pauses_mean"] == pytest.approx(2.0)
    assert set(m["outcomes"]) == {o.label for o in Outcome}
    assert m["outcomes"]["left_deck"] == 0 and m["outcomes"]["numerical_fault"] == 0
    assert sum(m["outcomes"].values()) == 5


def test_no_success_gives_none_errors() -> None:
    m = controller_metrics(_table([Outcome.CRASH] * 3, [0.5, 0.5, 0.5]))
    assert m["success_rate"] == 0.0 and m["median_planar_error_m"] is None
    assert m["success_ci95"][0] == 0.0


def test_outcome_counts_zeros_included() -> None:
    c = outcome_counts(np.array([1, 1, 4]))
    assert c == {"running": 0, "success": 2, "gate_timeout": 0, "left_deck": 0, "crash": 1, "numerical_fault": 0}


def test_paired_comparison_counts() -> None:
    S, F = int(Outcome.SUCCESS), int(Outcome.CRASH)
    a = {"outcome": np.array([S, S, S, F, F])}
    b = {"outcome": np.array([S, F, F, S, F])}
    p = paired_comparison("a", a, "b", b)
    assert (p["both_success"], p["a_only_success"], p["b_only_success"], p["both_fail"]) == (1, 2, 1, 1)
    assert p["success_rate_difference"] == pytest.approx(0.2)
    assert p["mcnemar_exact_p"] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        paired_comparison("a", a, "c", {"outcome": np.array([S])})


def test_rigid_contact_outcomes_and_touchdown_speeds() -> None:
    """With the rigid world's contact columns: counts per contact outcome and the first-contact speed statistics
    over the episodes that touched (NaN: no contact; the sign of the relative speed does not matter)."""
    S = Outcome.SUCCESS
    t = _table([S] * 5, [0.01] * 5)
    t.update(
        contact_hard=np.array([0.0, 1.0, 0.0, 0.0, 0.0]),
        contact_tip_over=np.array([0.0, 0.0, 0.0, 1.0, 0.0]),
        contact_bounce=np.array([1.0, 0.0, 0.0, 0.0, 0.0]),
        impact_speed_m_s=np.array([-0.1, -0.4, np.nan, 0.2, -0.3]),
    )
    m = controller_metrics(t)
    assert m["contact_outcomes"] == {"hard_contact": 1, "tip_over": 1, "bounce_off": 1}
    td = m["touchdown_speed_m_s"]
    assert td["contacts"] == 4 and td["max"] == pytest.approx(0.4)
    assert td["median"] == pytest.approx(0.25)  # of 0.1, 0.2, 0.3, 0.4
    assert td["p95"] == pytest.approx(0.3 + 0.85 * 0.1)  # linear interpolation at rank 0.95 * 3 = 2.85
    assert m["unsafe_contacts"] == 2  # the hard contact and the tip-over, although both episodes succeeded
    assert "touchdown_speed_m_s" not in controller_metrics(_table([S], [0.01]))  # no contact model: no entry


def test_capture_vertical_speed_of_successful_episodes() -> None:
    """|v_z| at the end of the successful episodes only (the failures' speeds are left out)."""
    S, C = Outcome.SUCCESS, Outcome.CRASH
    t = _table([S, S, S, C], [0.01] * 4)
    t["final_vertical_speed_m_s"] = np.array([-0.1, -0.3, 0.2, -0.9])
    cap = controller_metrics(t)["capture_vertical_speed_m_s"]
    assert cap["median"] == pytest.approx(0.2) and cap["max"] == pytest.approx(0.3)
    assert cap["p95"] == pytest.approx(0.2 + 0.9 * 0.1)  # rank 0.95 * 2 = 1.9 between 0.2 and 0.3


def test_paired_sign_test_counts_signs_drops_ties_and_non_finite_pairs() -> None:
    from skydock.evaluation.metrics import paired_sign_test

    a = np.array([1.0, 2.0, 3.0, 4.0, np.nan])
    b = np.array([2.0, 2.0, 1.0, 5.0, 1.0])
    got = paired_sign_test(a, b)
    # differences -1, 0, +2, -1 (the NaN pair dropped): A lower twice, B lower once, one tie
    assert (got["episodes"], got["a_lower"], got["b_lower"], got["ties"]) == (4, 2, 1, 1)
    assert got["median_difference"] == -0.5
    # exact two-sided binomial on 2 vs 1: 2 * (C(3,0) + C(3,1)) / 2^3 = 1
    assert got["sign_test_p"] == 1.0


def test_paired_sign_test_p_value_of_a_one_sided_sweep() -> None:
    from skydock.evaluation.metrics import paired_sign_test

    got = paired_sign_test(np.arange(10.0), np.arange(10.0) + 0.5)
    assert (got["a_lower"], got["b_lower"]) == (10, 0)
    assert got["sign_test_p"] == 2 / 2**10  # both tails of the all-one-sign outcome


def test_a_p_value_that_underflows_is_shown_as_a_bound() -> None:
    from skydock.evaluation.metrics import mcnemar_exact_p
    from skydock.evaluation.report import fmt_p

    p = mcnemar_exact_p(1568, 61)  # 2 * sum C(1629, i<=61) / 2^1629: below the smallest double
    assert p == 0.0
    assert fmt_p(p) == "< 1e-300"
    assert fmt_p(3.9e-71) == "3.9e-71"
