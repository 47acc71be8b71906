"""End to end over real sockets: ``skydock sitl`` and two ``skydock companion`` processes on loopback.

The short mission (a 4 m sortie at 4 m) is in the fast suite; the full missions and the fault
injections (bad carrier states through the radio, link loss and an outage, a killed companion, a
camera that stops delivering) are marked slow. Each mission is checked from the SITL's truth: both
vehicles landed and disarmed, the child seated, the mission campaign's safety invariants, and that no
state the peer never sent was used.
"""

from __future__ import annotations

import json
import socket
import threading
from pathlib import Path

import pytest

from skydock.cli import main
from skydock.deploy.e2e import forged_states_used, run_mission

VISION = ("vision.fiducial.family=apriltag", "autonomy.gate.final_approach_height_m=0.4")
SHORT = (
    *VISION,
    "mission.deploy_altitude_m=4",
    "mission.settle_s=1",
    "mission.near.sortie_waypoints_enu_m=4,0,1",
    "mission.near.loiter_s=0.5",
    "mission.near.bearing_jitter_deg=0",
    "mission.near.scale_jitter=0",
)


def _phases(summary: dict) -> list[str]:
    return [t["what"].split(":")[0] for t in summary.get("transitions", [])]


def test_a_short_mission_flies_end_to_end_over_udp_and_its_ulogs_analyse(tmp_path: Path) -> None:
    r = run_mission(tmp_path / "m", "near", 0, policy="teacher", overrides=SHORT, timeout_s=400.0)
    assert r.success, (r.sitl.get("end_reason"), r.child.get("final_phase"), r.notes)
    assert (
        r.sitl["invariants"]["ok"]
        and "no_descent_below_gate_height_with_gate_closed" in r.sitl["invariants"]["checked"]
    )
    # the child went through the seven phases and the carrier accepted the recovery itself
    child = _phases(r.child)
    assert child[:3] == ["GROUND->TAKEOFF", "TAKEOFF->RELEASE", "RELEASE->SORTIE"] and child[-1] == "DESCENT->LANDED"
    assert any(p == "VERIFY->DESCENT" for p in _phases(r.carrier))
    assert r.child["policy_steps"] > 0 and r.child["marker_detections"] > 0
    used = forged_states_used(tmp_path / "m")
    assert used["child"] == 0 and used["carrier"] == 0 and used["child_used"] > 100 and used["carrier_used"] > 100
    # the SITL's ULogs are field logs: skydock logs analyze finds the mission in them
    logs = tmp_path / "m" / "sitl" / "logs"
    out = tmp_path / "analysis"
    assert main(["logs", "analyze", str(logs / "carrier.ulg"), str(logs / "child.ulg"), "--out", str(out)]) == 0
    analysis = json.loads((out / "metrics.json").read_text())
    assert analysis["status"] == "ok" and analysis["metrics"]["mission_success"] is True
    assert [e["kind"] for e in analysis["events"]] == ["takeoff", "release", "docking", "landing"]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["near", "translating"])
def test_a_full_mission_of_each_scenario_succeeds(tmp_path: Path, scenario: str) -> None:
    r = run_mission(tmp_path / "m", scenario, 0, policy="teacher", overrides=VISION)
    assert r.success, (r.sitl.get("end_reason"), r.child.get("final_phase"), r.notes)


@pytest.mark.slow
def test_bad_carrier_states_through_the_radio_are_all_rejected_and_none_is_used(tmp_path: Path) -> None:
    out = tmp_path / "m"
    kinds = "unsigned,wrong_key,replay,stale,jump,speed"
    inject = ("--radio-inject", kinds, "--radio-inject-rate", "20", "--radio-key", str(out / "link.key"))
    r = run_mission(out, "near", 2, policy="teacher", overrides=VISION, sitl_args=inject)
    injected = r.sitl["radio"]["injected"]["child"]
    assert all(injected[k] >= 1000 for k in kinds.split(","))  # >= 1,000 bad packets of each kind
    counts = r.child["link"]
    assert counts["unsigned"] > 0 and counts["bad_signature"] > 0 and counts["replayed"] > 0
    assert counts["stale"] > 0 and counts["implausible"] > 0
    assert counts["accepted"] <= r.sitl["radio"]["carrier_to_child"]["forwarded"]  # only genuine ones
    used = forged_states_used(out)
    assert used["child"] == 0 and used["child_used"] > 1000  # 0 setpoints from a state the carrier never sent
    assert r.success


@pytest.mark.slow
def test_link_loss_and_an_outage_lead_to_the_link_hold_and_the_mission_resumes(tmp_path: Path) -> None:
    # 30 % of the datagrams lost both ways, and no link at all for 8 s of the return
    sets = (*VISION, "deploy.sitl.radio_loss_prob=0.3", "deploy.sitl.radio_outages=82:8")
    r = run_mission(tmp_path / "m", "near", 3, policy="teacher", overrides=sets)
    child = _phases(r.child)
    assert "RETURN->LINK_HOLD" in child and "LINK_HOLD->RETURN" in child, child
    assert r.sitl["radio"]["carrier_to_child"]["lost"] > 500 and r.sitl["radio"]["carrier_to_child"]["outage"] > 100
    assert r.success, (r.sitl.get("end_reason"), r.child.get("final_phase"))


@pytest.mark.slow
def test_a_killed_child_companion_leaves_the_vehicle_to_the_sitl_failsafe(tmp_path: Path) -> None:
    r = run_mission(tmp_path / "m", "near", 4, policy="teacher", overrides=VISION, kill_companion=("child", 25.0))
    modes = r.sitl["vehicles"]["child"]["mode_history"]
    assert any(m["mode"] == "LOITER" and "offboard signal lost" in m["reason"] for m in modes), modes
    assert r.sitl["invariants"]["ok"]
    assert not r.success


class _CameraCut:
    """A TCP relay of the camera stream that stops forwarding after ``cut_bytes`` (the connection stays open)."""

    def __init__(self, upstream_port: int, cut_bytes: int) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.upstream, self.cut = upstream_port, cut_bytes
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        client, _ = self.server.accept()
        up = socket.create_connection(("127.0.0.1", self.upstream), timeout=60)
        sent = 0
        while True:
            data = up.recv(65536)
            if not data:
                return
            if sent < self.cut:
                client.sendall(data[: self.cut - sent])
                sent += len(data)


@pytest.mark.slow
def test_a_camera_that_stops_delivering_never_lets_the_child_descend_unsafely(tmp_path: Path) -> None:
    from skydock.deploy.e2e import MissionPorts

    ports = MissionPorts.allocate()
    cut = _CameraCut(ports.camera, cut_bytes=200 * 76_840)  # about the first 10 s of frames, then silence
    r = run_mission(
        tmp_path / "m",
        "near",
        5,
        policy="teacher",
        overrides=VISION,
        ports=ports,
        camera_url=f"tcp://127.0.0.1:{cut.port}",
    )
    assert r.sitl["invariants"]["ok"]
    assert r.child.get("final_phase") in ("SAFE_HOLD", "LANDED")
