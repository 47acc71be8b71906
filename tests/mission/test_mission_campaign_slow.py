"""The issue's target: >= 95 % mission success over 100 randomised missions per condition (slow, ~90 s)."""

from __future__ import annotations

from pathlib import Path

import pytest

from skydock.config import SkydockConfig
from skydock.controllers.registry import make_controller
from skydock.mission.campaign import run_campaign


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["near", "translating"])
def test_hundred_missions_succeed_with_the_invariants(scenario: str, tmp_path: Path) -> None:
    cfg = SkydockConfig()
    m = run_campaign(cfg, scenario, 100, 0, make_controller("ppo", cfg), tmp_path, progress=False)
    assert m["invariants_ok"]  # run_campaign raises otherwise; kept explicit
    assert m["successes"] >= 95, m["failure_classes"]
    assert m["log_vs_supervisor_disagreements"] == []
    assert m["table_counts"]["airborne_deployment"] == 100
