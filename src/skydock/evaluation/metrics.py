"""Held-out metrics with confidence intervals, and paired comparisons on common episodes.

Per controller (:func:`controller_metrics`): success rate with its 95 % Wilson score
interval, the final planar error of the *successful* episodes (median and 90th
percentile, as the paper reports it: the true r_xy at capture), the time to dock, the
gate pauses, and the count of every outcome (zeros included).

Between controllers (:func:`paired_comparison`): every controller ran the same episodes
(common random numbers), so the comparison is paired: McNemar's counts of episodes where
one succeeds and the other fails, with the exact two-sided McNemar (binomial) p-value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from skydock.sim.outcomes import Outcome

Z95 = 1.959963984540054  # standard normal quantile 0.975


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (no continuity correction).

    Returns ``(nan, nan)`` for ``n == 0``.
    """
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def mcnemar_exact_p(a_only: int, b_only: int) -> float:
    """Exact two-sided McNemar p-value from the discordant counts (binomial, p = 1/2)."""
    m = a_only + b_only
    if m == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(m, i) for i in range(k + 1))
    return min(1.0, (2 * tail) / 2**m)  # exact integers, one correctly rounded division


def _quantile(x: np.ndarray, q: float) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.quantile(x, q)) if x.size else None


def outcome_counts(outcome: np.ndarray) -> dict[str, int]:
    """Episodes per outcome, every :class:`Outcome` name (lower case), zeros included."""
    o = np.asarray(outcome).astype(np.int64)
    return {m.label: int(np.count_nonzero(o == int(m))) for m in Outcome}


def controller_metrics(table: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Metrics of one controller's episode table (arrays over episodes)."""
    outcome = np.asarray(table["outcome"]).astype(np.int64)
    n = int(outcome.shape[0])
    ok = outcome == int(Outcome.SUCCESS)
    k = int(ok.sum())
    lo, hi = wilson_interval(k, n)
    err = np.asarray(table["planar_error_m"], dtype=float)[ok]
    ttd = np.asarray(table["time_to_dock_s"], dtype=float)[ok]
    pauses = np.asarray(table["gate_pauses"], dtype=float)
    return {
        "episodes": n,
        "successes": k,
        "failures": n - k,
        "success_rate": k / n if n else None,
        "success_ci95": [lo, hi],
        "median_planar_error_m": _quantile(err, 0.5),
        "p90_planar_error_m": _quantile(err, 0.9),
        "mean_planar_error_m": float(err.mean()) if err.size else None,
        "median_time_to_dock_s": _quantile(ttd, 0.5),
        "p90_time_to_dock_s": _quantile(ttd, 0.9),
        "gate_pauses_mean": float(pauses.mean()) if n else None,
        "gate_pauses_total": int(pauses.sum()),
        "outcomes": outcome_counts(outcome),
        "unsafe_contacts": _unsafe_contacts(table, outcome),
        **_capture_speed(table, ok),
        **_contact_outcomes(table),
    }


UNSAFE_CONTACT_FIELDS = ("unsafe_contact", "contact_hard", "contact_tip_over")


def unsafe_contact_flags(table: Mapping[str, np.ndarray]) -> np.ndarray:
    """(N,) bool per episode: an unsafe contact with the deck (the one definition used everywhere).

    A touchdown outside the capture envelope (outcome ``crash``: too fast, off-centre or sliding),
    or, in a world that reports contacts (the rigid-body world), a first foot contact faster than
    the envelope's vertical speed or a tip-over after touching, even when the episode ended
    otherwise; also any episode already flagged in an ``unsafe_contact`` column.
    """
    unsafe = np.asarray(table["outcome"]).astype(np.int64) == int(Outcome.CRASH)
    for name in UNSAFE_CONTACT_FIELDS:
        if name in table:
            unsafe = unsafe | (np.nan_to_num(np.asarray(table[name], dtype=float)) > 0.5)
    return unsafe


def _unsafe_contacts(table: Mapping[str, np.ndarray], outcome: np.ndarray) -> int:
    """Episodes with an unsafe contact (:func:`unsafe_contact_flags`)."""
    return int(np.count_nonzero(unsafe_contact_flags(table)))


def _capture_speed(table: Mapping[str, np.ndarray], ok: np.ndarray) -> dict[str, Any]:
    """|v_z| at the end of the successful episodes (the touchdown / capture speed, m/s): median, p95, max."""
    if "final_vertical_speed_m_s" not in table:
        return {}
    v = np.abs(np.asarray(table["final_vertical_speed_m_s"], dtype=float)[ok])
    v = v[np.isfinite(v)]
    return {
        "capture_vertical_speed_m_s": {
            "median": _quantile(v, 0.5),
            "p95": _quantile(v, 0.95),
            "max": float(v.max()) if v.size else None,
        }
    }


CONTACT_FIELDS = {"hard_contact": "contact_hard", "tip_over": "contact_tip_over", "bounce_off": "contact_bounce"}


def _contact_outcomes(table: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Contact outcomes of a world that reports them (the rigid-body world), as episode counts, and the
    relative vertical speed at the first foot contact (``touchdown_speed_m_s``: episodes with a contact,
    median, 95th percentile and maximum, m/s; ``None`` without contacts)."""
    if not all(f in table for f in CONTACT_FIELDS.values()):
        return {}
    out: dict[str, Any] = {
        "contact_outcomes": {
            name: int(np.count_nonzero(np.nan_to_num(np.asarray(table[f], dtype=float)) > 0.5))
            for name, f in CONTACT_FIELDS.items()
        }
    }
    if "impact_speed_m_s" in table:
        v = np.abs(np.asarray(table["impact_speed_m_s"], dtype=float))
        v = v[np.isfinite(v)]
        out["touchdown_speed_m_s"] = {
            "contacts": int(v.size),
            "median": _quantile(v, 0.5),
            "p95": _quantile(v, 0.95),
            "max": float(v.max()) if v.size else None,
        }
    return out


def paired_comparison(
    name_a: str, table_a: Mapping[str, np.ndarray], name_b: str, table_b: Mapping[str, np.ndarray]
) -> dict[str, Any]:
    """McNemar counts of two controllers on the same episodes (same order)."""
    oa = np.asarray(table_a["outcome"]).astype(np.int64)
    ob = np.asarray(table_b["outcome"]).astype(np.int64)
    if oa.shape != ob.shape:
        raise ValueError(f"{name_a} and {name_b} ran different numbers of episodes ({oa.size} vs {ob.size})")
    sa, sb = oa == int(Outcome.SUCCESS), ob == int(Outcome.SUCCESS)
    a_only, b_only = int((sa & ~sb).sum()), int((~sa & sb).sum())
    n = int(oa.size)
    return {
        "a": name_a,
        "b": name_b,
        "episodes": n,
        "both_success": int((sa & sb).sum()),
        "a_only_success": a_only,
        "b_only_success": b_only,
        "both_fail": int((~sa & ~sb).sum()),
        "success_rate_difference": (int(sa.sum()) - int(sb.sum())) / n if n else None,
        "mcnemar_exact_p": mcnemar_exact_p(a_only, b_only),
        "both_success_paired": {
            key: paired_sign_test(np.asarray(table_a[key], float)[sa & sb], np.asarray(table_b[key], float)[sa & sb])
            for key in PAIRED_CONTINUOUS
            if key in table_a and key in table_b
        },
    }


# continuous outcomes compared on the episodes both controllers capture (lower is better for each)
PAIRED_CONTINUOUS = ("time_to_dock_s", "planar_error_m")


def paired_sign_test(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Exact two-sided sign test of paired values ``a`` vs ``b`` (same episodes): who is lower, by how much.

    ``a_lower`` / ``b_lower`` count the episodes where A's (B's) value is the smaller one (ties dropped);
    ``median_difference`` is the median of A - B; ``sign_test_p`` is the exact binomial p-value (the
    McNemar computation on the two counts). Non-finite pairs are dropped.
    """
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    a_lower, b_lower = int((d < 0).sum()), int((d > 0).sum())
    return {
        "episodes": int(d.size),
        "a_lower": a_lower,
        "b_lower": b_lower,
        "ties": int(d.size) - a_lower - b_lower,
        "median_a": float(np.median(a[ok])) if d.size else None,
        "median_b": float(np.median(b[ok])) if d.size else None,
        "median_difference": float(np.median(d)) if d.size else None,
        "sign_test_p": mcnemar_exact_p(a_lower, b_lower),
    }


def all_paired_comparisons(tables: Mapping[str, Mapping[str, np.ndarray]]) -> list[dict[str, Any]]:
    """:func:`paired_comparison` for every pair of controllers, in the given order."""
    names = list(tables)
    return [paired_comparison(a, tables[a], b, tables[b]) for i, a in enumerate(names) for b in names[i + 1 :]]
