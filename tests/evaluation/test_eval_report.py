"""Figures and the Markdown report."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from skydock.evaluation.report import (
    PAPER_TARGETS,
    check_paper_targets,
    plot_checkpoint_success,
    plot_failure_classes,
    plot_training_reward,
    write_report,
)

PNG = b"\x89PNG\r\n\x1a\n"


def training_rows() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for u in range(24):
        ckpt = u % 4 == 3
        rows.append(
            {
                "update": u + 1,
                "transitions": (u + 1) * 128 * 128,
                "mean_step_reward": -1.0 + 0.05 * u,
                "difficulty": min(1.0, u / 10.8),
                "checkpoint_success_rate": 0.5 + 0.02 * u if ckpt else None,
                "checkpoint_success_ci95_low": 0.45 + 0.02 * u if ckpt else None,
                "checkpoint_success_ci95_high": 0.55 + 0.02 * u if ckpt else None,
            }
        )
    return rows


def as_csv_rows(rows: list[dict[str, object]]) -> list[dict[str, str]]:
    """The same rows as read back from a CSV file (strings, empty cells)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if v is None else v for k, v in r.items()})
    return list(csv.DictReader(io.StringIO(buf.getvalue())))


@pytest.mark.parametrize("as_csv", [False, True])
def test_training_figures(tmp_path: Path, as_csv: bool) -> None:
    rows = training_rows()
    data = as_csv_rows(rows) if as_csv else rows
    a = plot_training_reward(data, 11 * 128 * 128, tmp_path / "reward.png")
    b = plot_checkpoint_success(data, tmp_path / "ckpt.png")
    for p in (a, b):
        assert p.read_bytes().startswith(PNG)
    # no checkpoint rows and no curriculum line still draw
    c = plot_checkpoint_success([{"update": 1, "transitions": 10, "mean_step_reward": 0.1}], tmp_path / "none.png")
    d = plot_training_reward([{"transitions": 10, "mean_step_reward": 0.1}], None, tmp_path / "r2.png")
    assert c.is_file() and d.is_file()


def metrics(ppo_rate: float, ppo_median: float, pd_rate: float, pd_ci: tuple[float, float]) -> dict:
    def ctrl(rate: float, ci: tuple[float, float], med: float) -> dict:
        n = 2000
        return {
            "episodes": n,
            "successes": round(rate * n),
            "failures": n - round(rate * n),
            "success_rate": rate,
            "success_ci95": list(ci),
            "median_planar_error_m": med,
            "p90_planar_error_m": med * 2,
            "median_time_to_dock_s": 6.0,
            "gate_pauses_mean": 0.5,
            "gate_pauses_total": 1000,
            "outcomes": {"running": 0, "success": round(rate * n), "gate_timeout": 0, "left_deck": 0, "crash": 9},
            "failure_classes": {"class1_late_marker": 5, "class2_deck_tilt": 1, "class3_rtk_bias": 2, "other": 1},
            "failure_signatures": {"sv0_inside": 5, "tilt_gate": 1, "estimate_error": 2, "none": 1},
            "signature_rates": {"sv0_inside": {"failed": 0.5, "succeeded": 0.01}},
        }

    return {
        "episodes": 2000,
        "seed": 0,
        "seed_space": 2,
        "controllers": {
            "ppo": ctrl(ppo_rate, (ppo_rate - 0.003, min(1.0, ppo_rate + 0.002)), ppo_median),
            "pd": ctrl(pd_rate, pd_ci, 0.08),
        },
        "paired": [
            {
                "a": "pd",
                "b": "ppo",
                "episodes": 2000,
                "both_success": 1500,
                "a_only_success": 2,
                "b_only_success": 400,
                "both_fail": 98,
                "success_rate_difference": -0.199,
                "mcnemar_exact_p": 1e-100,
            }
        ],
        "failure_class_thresholds": {"sv0_run_s": 0.4, "precedence": "2,1,3"},
    }


def test_paper_targets_met_and_not_met() -> None:
    good = {c["key"]: c for c in check_paper_targets(metrics(0.997, 0.05, 0.79, (0.77, 0.80)))}
    assert good["ppo_success"]["met"] and good["ppo_median_error"]["met"] and good["pd_success"]["met"]
    assert good["ppo_beats_pd"]["met"]  # the paired entry is stored as (pd, ppo): roles are swapped
    assert good["ppo_beats_pd"]["ours"] == pytest.approx(0.199)
    bad = {c["key"]: c for c in check_paper_targets(metrics(0.97, 0.08, 0.88, (0.86, 0.90)))}
    assert not bad["ppo_success"]["met"] and not bad["ppo_median_error"]["met"] and not bad["pd_success"]["met"]
    assert bad["ppo_success"]["verdict"].startswith("not met")
    assert "above our 95 % CI" not in bad["pd_success"]["verdict"] and "below" in bad["pd_success"]["verdict"]
    only_pd = metrics(0.99, 0.05, 0.8, (0.78, 0.82))
    del only_pd["controllers"]["ppo"]
    rows = {c["key"]: c for c in check_paper_targets(only_pd)}
    assert rows["ppo_success"]["met"] is None and "not evaluated" in rows["ppo_success"]["verdict"]


def test_write_report(tmp_path: Path) -> None:
    m = metrics(0.9955, 0.0662, 0.784, (0.765, 0.802))
    plot_failure_classes(m, tmp_path / "failure_classes.png")
    p = write_report(tmp_path, m, PAPER_TARGETS, {"Training": "mean reward rose."})
    text = p.read_text()
    assert p == tmp_path / "report.md"
    assert "| PPO held-out success rate | 99.55 % | 99.55 % | **met**" in text
    assert "| PPO median planar terminal error | 6.62 cm | 6.62 cm | **met**" in text
    assert "**not met**" not in text
    assert "![Failure classes per controller](failure_classes.png)" in text
    assert "heldout_comparison.png" not in text  # not drawn, not linked
    assert text.rstrip().endswith("mean reward rose.")
    assert "## Training" in text
    m2 = metrics(0.95, 0.07, 0.784, (0.765, 0.802))
    text = write_report(tmp_path, m2, PAPER_TARGETS).read_text()
    assert text.count("**not met**") == 2
    assert np.isfinite(len(text))
