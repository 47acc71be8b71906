"""The top-level report of ``skydock mission --scenario all`` (one row and table per scenario)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from skydock.mission.campaign import TABLE_ROWS, TABLE_VALUES
from skydock.mission.report import overview_report, write_overview_report


def scenario_metrics(name: str, trials: int, successes: int, ok: bool = True) -> dict[str, Any]:
    stats = {"n": trials, "median": 80.0, "p05": 79.0, "p95": 81.0, "min": 78.0, "max": 82.0, "mean": 80.0}
    return {
        "scenario": name,
        "trials": trials,
        "successes": successes,
        "success_rate": successes / trials,
        "success_ci95": [0.25, 0.95],
        "table_counts": {k: successes for k, _ in TABLE_ROWS},
        "table_values": {k: stats for k, _, _ in TABLE_VALUES},
        "attempts_histogram": {"1": trials - 1, "3": 1},  # mean (trials - 1 + 3) / trials
        "aborts_by_reason": {"tau_inside": 2},
        "log_vs_supervisor_disagreements": [4] if not ok else [],
        "invariants_ok": ok,
        "paper": {},
        "meta": {"controller": "pd", "seed": 11},
    }


def test_overview_names_the_run_and_has_a_row_and_table_per_scenario(tmp_path: Path) -> None:
    m = {"near": scenario_metrics("near", 4, 3), "translating": scenario_metrics("translating", 4, 4, ok=False)}
    path = write_overview_report(tmp_path, m)
    assert path == tmp_path / "report.md"
    text = path.read_text()
    assert text.splitlines()[0] == (
        "# skydock mission: near, translating in the MuJoCo rigid-body world; 4 trials per scenario; "
        "controller pd; seed 11"
    )
    # 3 of 4, CI as given, invariants, mean attempts (3 + 3) / 4 = 1.50, 2 aborts, disagreements, the link
    assert (
        "| near | 4 | 3/4 (75.0 %) | [25.0, 95.0] % | held | 1.50 | 2 | 0 | [near/report.md](near/report.md) |" in text
    )
    assert "| translating | 4 | 4/4 (100.0 %) | [25.0, 95.0] % | **BROKEN** | 1.50 | 2 | 1 |" in text
    assert text.index("## near") < text.index("## translating") < text.index("## Terms")
    assert text.count("| Independent flight (median [5th, 95th pct]) | 80.00 s [79.00, 81.00]") == 2


def test_one_trial_is_singular() -> None:
    text = overview_report({"near": scenario_metrics("near", 1, 1)}, command="skydock reproduce")
    assert text.startswith("# skydock reproduce: near in the MuJoCo rigid-body world; 1 trial per scenario;")
