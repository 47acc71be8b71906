"""Short missions end to end in the MuJoCo world: supervisor, logs, table from the logs, invariants, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from skydock.autonomy.mission import Phase
from skydock.cli import main
from skydock.config import SkydockConfig, load_config
from skydock.controllers.registry import make_controller
from skydock.mission.campaign import check_invariants, evaluate_trace, simulate_missions
from skydock.mission.ulog_export import analyze_mission_logs

# short missions: low deployment, a short sortie, brief loiters
SHORT = [
    "mission.deploy_altitude_m=3.5",
    "mission.settle_s=1",
    "mission.near.sortie_waypoints_enu_m=8,4,1",
    "mission.near.loiter_s=1",
    "mission.translating.sortie_waypoints_enu_m=6,-6,1",
    "mission.translating.loiter_s=3",
    "mission.translating.carrier_path_enu_m=10,0,0.3",
    "mission.translating.carrier_path_delay_s=0",
    "mission.time_limit_s=150",
    "mission.batch=2",
]
TOPICS = {
    "vehicle_local_position",
    "vehicle_gps_position",
    "vehicle_attitude",
    "vehicle_thrust_setpoint",
    "actuator_motors",
    "vehicle_magnetometer",
    "distance_sensor",
    "skydock_mission_phase",
}


def _cfg(*extra: str) -> SkydockConfig:
    return load_config(None, [*SHORT, *extra])


@pytest.fixture(scope="module")
def near_traces() -> list:
    cfg = _cfg()
    return simulate_missions(cfg, "near", 2, seed=3, controller=make_controller("ppo", cfg))


def test_short_near_missions_complete_with_the_invariants(near_traces: list) -> None:
    cfg = _cfg()
    for tr in near_traces:
        assert tr.carrier.phase[-1] == Phase.LANDED and tr.child.phase[-1] == Phase.LANDED
        child_phases = [t.dst for t in tr.transitions if t.vehicle == "child"]
        for p in ("release", "sortie", "return", "terminal", "verify", "descent", "landed"):
            assert p in child_phases
        assert check_invariants(tr, cfg.autonomy.gate.gate_height_m, 0.5, cfg.mission.gate_invariant_allowance_s) == []
        # the child was physically away and came back onto the deck: seated at the end (true state)
        sep = np.linalg.norm(tr.child.p_W_m[:, :2] - tr.carrier.p_W_m[:, :2], axis=1)
        assert sep.max() > 7.0 and sep[-1] < 0.2
        assert bool(tr.flags["captured"][-1])
        # landed on the ground: the carrier's gear within a few cm of its start height
        assert abs(tr.carrier.p_W_m[-1, 2] - tr.carrier.p_W_m[0, 2]) < 0.1


def test_translating_mission_recovers_onto_the_moved_carrier() -> None:
    cfg = _cfg()
    (tr,) = simulate_missions(cfg, "translating", 1, seed=5, controller=make_controller("ppo", cfg))
    assert tr.carrier.phase[-1] == Phase.LANDED
    release = next(t.t_s for t in tr.transitions if t.dst == "release")
    dock = next(t.t_s for t in tr.transitions if t.vehicle == "child" and t.dst == "verify")
    k0, k1 = np.searchsorted(tr.t_s, [release, dock])
    moved = np.linalg.norm(tr.carrier.p_W_m[k1, :2] - tr.carrier.p_W_m[k0, :2])
    assert moved > 8.0  # recovered where the carrier is now, ~10 m from the release point
    assert np.linalg.norm(tr.child.p_W_m[k1, :2] - tr.carrier.p_W_m[k1, :2]) < 0.3


def test_logs_open_in_pyulog_and_the_table_comes_from_them(near_traces: list, tmp_path: Path) -> None:
    cfg = _cfg()
    res = evaluate_trace(near_traces[0], cfg, tmp_path)
    for name in (res.carrier_log, res.child_log):
        ulog = ULog(str(tmp_path / name))
        topics = {d.name for d in ulog.data_list}
        assert topics >= TOPICS, TOPICS - topics
        for d in ulog.data_list:
            assert np.all(np.diff(d.data["timestamp"].astype(np.int64)) > 0), d.name
    # the campaign's values are exactly what the analysis of the two files gives
    again = analyze_mission_logs(tmp_path / res.carrier_log, tmp_path / res.child_log, cfg.fieldlog)
    for key in ("independent_flight_s", "max_horizontal_separation_m", "carrier_agl_at_deployment_m"):
        assert res.log[key] == again[key]
    assert res.success and res.log["mission_success"]
    # and they agree with the simulated truth: deployment altitude and independent flight
    tr = near_traces[0]
    assert res.log["carrier_agl_at_deployment_m"] == pytest.approx(3.5, abs=0.1)
    release = next(t.t_s for t in tr.transitions if t.vehicle == "child" and t.dst == "release")
    dock = next(t.t_s for t in tr.transitions if t.vehicle == "child" and t.dst == "verify")
    assert res.log["independent_flight_s"] == pytest.approx(dock - release, abs=2.5)


def test_a_scripted_link_outage_holds_and_the_mission_still_completes() -> None:
    # the outage starts during the return (the sortie takes ~10 s after the release)
    cfg = _cfg("mission.link.outage_start_s=14", "mission.link.outage_duration_s=5")
    (tr,) = simulate_missions(cfg, "near", 1, seed=3, controller=make_controller("ppo", cfg))
    dsts = [t.dst for t in tr.transitions if t.vehicle == "child"]
    assert "link_hold" in dsts, dsts
    i = dsts.index("link_hold")
    assert dsts[i + 1] == "return"  # resumed when packets arrived again
    assert tr.carrier.phase[-1] == Phase.LANDED
    assert not np.all(tr.flags["link_up"])


def test_a_blind_marker_ends_in_a_safe_hold_without_descent() -> None:
    # no marker detection at all: the freshness condition never holds, the gate never opens
    cfg = _cfg(
        "sensors.marker.dropout_prob=1.0",
        "sensors.marker.dropout_prob_spread=0",  # every episode at 100 % (not 90-100 %)
        "mission.terminal_timeout_s=4",
        "mission.max_retries=1",
    )
    (tr,) = simulate_missions(cfg, "near", 1, seed=3, controller=make_controller("ppo", cfg))
    assert tr.child.phase[-1] == Phase.SAFE_HOLD
    assert Phase.DESCENT not in set(tr.carrier.phase.tolist())
    assert not tr.flags["gate_open"].any()
    assert int(tr.flags["attempt"][-1]) == 2
    assert check_invariants(tr, cfg.autonomy.gate.gate_height_m, 0.5, cfg.mission.gate_invariant_allowance_s) == []
    # it never went below the gate height over the deck
    terminal = tr.child.phase == Phase.TERMINAL
    assert tr.flags["gap_true_m"][terminal].min() > cfg.autonomy.gate.gate_height_m


def test_mission_cli_writes_the_table_and_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    args = ["mission", "--scenario", "near", "--trials", "2", "--out", str(out), "--quiet"]
    sets = [a for s in SHORT for a in ("--set", s)]
    assert main([*args, *sets]) == 0
    for f in ("metrics.json", "results.csv", "report.md", "config.toml"):
        assert (out / f).is_file()
    assert sorted(p.name for p in (out / "logs").rglob("*.ulg")) == ["carrier.ulg"] * 2 + ["child.ulg"] * 2
    # the field-log tools read the simulated logs as they are: one folder per trial
    assert main(["logs", "summarize", str(out / "logs"), "--out", str(tmp_path / "summary"), "--no-figures"]) == 0
    assert "Successful missions" in (out / "report.md").read_text()
    capsys.readouterr()
    assert main([*args, *sets]) == 2  # results exist: needs --force
    assert main(["mission", "--trials", "0", "--out", str(tmp_path / "x")]) == 2
    assert main(["mission", "--out", str(tmp_path / "y"), "--set", "mission.near.sortie_waypoints_enu_m=1,2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith("skydock: error:") for line in err)
