"""A retried mission in the MuJoCo world, read back from its logs attempt by attempt (slow).

Reproduction: fly a short translating mission once to find its touchdown, then fly it again
with a scripted telemetry outage starting 0.3 s after that touchdown for 4.5 s. The carrier
cannot confirm the seated child (q_M needs the child's shared state, younger than 0.5 s)
within the 4 s verification window, the child aborts ("docking not confirmed in time"),
restarts its motors, climbs back and docks on its second attempt -- the issue's retried
mission. The logs alone must report both touchdowns, the first aborted, docking at the
second, and agree with the supervisor per attempt.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from skydock.config import SkydockConfig, load_config
from skydock.controllers.registry import make_controller
from skydock.mission.campaign import simulate_missions
from skydock.mission.trace import MissionTrace
from skydock.mission.ulog_export import analyze_mission_logs, supervisor_disagreements, write_mission_logs

from .test_mission_e2e import SHORT

T_EVENT_S = 1.0


@pytest.mark.slow
def test_a_simulated_retried_mission_is_read_per_attempt(tmp_path: Path) -> None:
    def fly(extra: list[str]) -> tuple[SkydockConfig, MissionTrace]:
        cfg = load_config(None, [*SHORT, "mission.batch=1", *extra])
        (tr,) = simulate_missions(cfg, "translating", 1, seed=0, controller=make_controller("ppo", cfg))
        return cfg, tr

    _, nominal = fly([])
    child = [t for t in nominal.transitions if t.vehicle == "child"]
    release = next(t.t_s for t in child if t.dst == "release")
    touchdown = next(t.t_s for t in child if t.dst == "verify")
    cfg, tr = fly(
        [f"mission.link.outage_start_s={touchdown - release + 0.3:.2f}", "mission.link.outage_duration_s=4.5"]
    )
    moves = [(t.t_s, t.src, t.dst) for t in tr.transitions if t.vehicle == "child"]
    verify = [t for t, _, dst in moves if dst == "verify"]
    aborts = [t for t, src, dst in moves if src == "verify" and dst == "abort_climb"]
    assert len(verify) == 2 and len(aborts) == 1, moves  # the retried mission happened
    row = analyze_mission_logs(*write_mission_logs(tr, tmp_path), cfg.fieldlog)
    att = row["attempts"]
    assert [a["outcome"] for a in att] == ["aborted", "docked"]
    assert [a["touchdown_t_s"] for a in att] == pytest.approx(verify, abs=T_EVENT_S)
    assert att[0]["liftoff_t_s"] == pytest.approx(aborts[0], abs=T_EVENT_S)
    assert row["docking_t_s"] == pytest.approx(verify[1], abs=T_EVENT_S)
    assert row["independent_flight_s"] == pytest.approx(verify[1] - release, abs=T_EVENT_S)
    assert row["attempt_agreement"]["agree"] is True
    assert supervisor_disagreements(row, True) == []
