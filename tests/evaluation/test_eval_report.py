"""Figures and the Markdown report."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

import skydock.evaluation.report as report_mod
from skydock.evaluation.failure_classes import CONTEXT_FLAGS, SIGNATURES
from skydock.evaluation.report import (
    PAPER_TARGETS,
    check_paper_targets,
    glossary_entries,
    plot_checkpoint_success,
    plot_failure_classes,
    plot_heldout_comparison,
    plot_training_reward,
    write_report,
)
from skydock.sim.outcomes import Outcome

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
    # the extra sections, then the glossary closes the report
    assert text.index("## Training") < text.index("mean reward rose.") < text.index("## Glossary")
    m2 = metrics(0.95, 0.07, 0.784, (0.765, 0.802))
    text = write_report(tmp_path, m2, PAPER_TARGETS).read_text()
    assert text.count("**not met**") == 2
    assert np.isfinite(len(text))


def test_report_title_names_the_run(tmp_path: Path) -> None:
    m = {**metrics(0.99, 0.05, 0.8, (0.78, 0.82)), "world": "rigid", "seed": 7}
    first = write_report(tmp_path, m, PAPER_TARGETS).read_text().splitlines()[0]
    assert (
        first
        == "# skydock evaluate: held-out evaluation in the rigid world; ppo, pd; 2000 episodes per controller; seed 7"
    )
    again = write_report(tmp_path, m, PAPER_TARGETS, command="skydock reproduce").read_text()
    assert again.startswith("# skydock reproduce: held-out evaluation in the rigid world")


def test_glossary_explains_every_term_the_report_uses(tmp_path: Path) -> None:
    """Every outcome, contact outcome, failure-class signature and context flag (from their defining modules, not
    from the report) has a glossary row; the terms the issue found unexplained are there, with thresholds."""
    m = metrics(0.99, 0.05, 0.8, (0.78, 0.82))
    terms = glossary_entries({"failure_class_thresholds": {"sv0_run_s": 0.4}})
    needed = {o.label for o in Outcome if o != Outcome.RUNNING} | set(SIGNATURES) | set(CONTEXT_FLAGS)
    needed |= {"hard_contact", "tip_over", "bounce_off", "seed space", "tau_V", "s_V", "r_xy"}
    assert needed <= set(terms), needed - set(terms)
    assert "0.4 s" in terms["sv0_inside"]
    assert "held-out evaluation" in terms["seed space"] and "2 = " in terms["seed space"]
    text = write_report(tmp_path, m, PAPER_TARGETS).read_text()
    glossary = text.split("## Glossary", 1)[1]
    for term in ("sv0_inside", "tau_inside", "tilt_gate", "estimate_error", "gate_timeout"):
        assert f"| `{term}` |" in glossary, term
    body = text.split("## Glossary", 1)[0]
    assert "seed space: 2 (held-out evaluation" in body


def test_contact_outcomes_are_in_the_report(tmp_path: Path) -> None:
    m = {**metrics(0.99, 0.05, 0.8, (0.78, 0.82)), "world": "rigid"}
    for name, c in m["controllers"].items():
        c["unsafe_contacts"] = 3 if name == "pd" else 0
        c["capture_vertical_speed_m_s"] = {"median": 0.191, "p95": 0.262, "max": 0.301}
        c["contact_outcomes"] = {"hard_contact": 2 if name == "pd" else 0, "tip_over": 1 if name == "pd" else 0,
                                 "bounce_off": 11}  # fmt: skip
        c["touchdown_speed_m_s"] = {"contacts": 40, "median": 0.123, "p95": 0.234, "max": 0.456}
    text = write_report(tmp_path, m, PAPER_TARGETS).read_text()
    section = text.split("## Touchdowns and contact outcomes", 1)[1].split("\n## ", 1)[0]
    assert "| pd | 3 | 9 | 0.19 | 0.26 | 0.30 | 2 | 1 | 11 | 40 | 0.12 | 0.46 |" in section
    assert "| ppo | 0 | 9 | 0.19 | 0.26 | 0.30 | 0 | 0 | 11 | 40 |" in section
    terminal = {**metrics(0.99, 0.05, 0.8, (0.78, 0.82)), "world": "terminal"}
    text = write_report(tmp_path, terminal).read_text()
    section = text.split("## Touchdowns and contact outcomes", 1)[1].split("\n## ", 1)[0]
    assert "the terminal world has no contact model" in section and "tip-over" not in section
    assert "| ppo | n/a | 9 | n/a | n/a | n/a |" in section  # no capture speeds recorded in this table


class _Captured:
    """Stands in for save_figure_atomic: keeps the figure for inspection."""

    def __init__(self) -> None:
        self.figs: list[object] = []

    def __call__(self, fig: object, path: str | Path) -> Path:
        self.figs.append(fig)
        return Path(path)


def test_heldout_success_axis_zoomed_with_intervals_and_the_papers_values(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Success rates of 99.2 / 99.8 / 99.95 % are told apart: the axis starts well above 0, each point has its
    Wilson whiskers, and the paper's PPO value is drawn as a line at 99.55 %."""
    cap = _Captured()
    monkeypatch.setattr(report_mod, "save_figure_atomic", cap)
    rates = {"ppo": 0.992, "ppo_long": 0.998, "teacher": 0.9995}
    ctrl = {}
    for name, r in rates.items():
        lo, hi = r - 0.004, min(1.0, r + 0.002)
        ctrl[name] = {"success_rate": r, "success_ci95": [lo, hi], "median_planar_error_m": 0.05}
    plot_heldout_comparison({"controllers": ctrl, "episodes": 2000}, {}, tmp_path / "h.png")
    ax = cap.figs[0].axes[0]  # type: ignore[attr-defined]
    lo_y, hi_y = ax.get_ylim()
    assert 90.0 < lo_y < 98.8 and hi_y >= 100.0  # zoomed, the lowest whisker (98.8 %) inside
    ys = [y for line in ax.get_lines() for y in line.get_ydata()]
    assert any(abs(y - 99.55) < 1e-9 for y in ys)  # the paper's value
    whiskers = [c for c in ax.collections if c.__class__.__name__ == "LineCollection"]
    spans = sorted(round(float(seg[1][1] - seg[0][1]), 6) for c in whiskers for seg in c.get_segments())
    assert spans == sorted(round(100 * (min(1.0, r + 0.002) - (r - 0.004)), 6) for r in rates.values())


def test_checkpoint_figure_marks_the_kept_policy_and_the_warm_start_band(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cap = _Captured()
    monkeypatch.setattr(report_mod, "save_figure_atomic", cap)
    rows = [
        {"update": u, "transitions": u * 100, "checkpoint_success_rate": r, "checkpoint_success_ci95_low": r - 0.02,
         "checkpoint_success_ci95_high": min(1.0, r + 0.01), "checkpoint_median_planar_error_m": 0.05 + 0.001 * u}
        for u, r in ((0, 0.99), (4, 0.98), (8, 0.984))
    ]  # fmt: skip
    plot_checkpoint_success(rows, tmp_path / "c.png", episodes=256, selected_update=8)
    ax, bx = cap.figs[0].axes[:2]  # type: ignore[attr-defined]
    assert ax.get_ylim()[0] > 90.0  # zoomed
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["3", "5", "4"]  # failed episodes of 256: (1 - rate) * 256 rounded
    labels = cap.figs[0].legends[0].get_texts()  # type: ignore[attr-defined]
    assert any("policy kept (update 8)" in t.get_text() for t in labels)
    assert "256 episodes" in ax.get_title()
    assert list(bx.get_lines()[0].get_ydata()) == pytest.approx([5.0, 5.4, 5.8])  # median error in cm
