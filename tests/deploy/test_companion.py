"""The companion node against the SITL bridge over loopback: short lockstep runs, both nodes in-process.

A :class:`~skydock.deploy.sitl.SitlBridge` subclass records, as the autopilot sees them, every
offboard setpoint (its ``time_boot_ms`` and the bridge's own tick when it arrived), every command
and, per step, the world's truth (heights, arming, the latch). The carrier's and the child's
:class:`~skydock.deploy.companion.Companion` are wired as ``skydock companion`` wires them (autopilot
first, the link once the autopilot's UTC is known, through the bridge's radio relay) and run on
threads; the bridge runs in lockstep with a long ``lockstep_timeout_s``, so every step waits for both
answers and nothing depends on how busy the machine is.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skydock import cli
from skydock.autonomy.mission import PREFLIGHT_S
from skydock.config import SkydockConfig, with_overrides
from skydock.deploy import px4
from skydock.deploy.autopilot import POSITION_VELOCITY, VELOCITY_ONLY, Autopilot
from skydock.deploy.companion import Companion
from skydock.deploy.e2e import MissionPorts, MissionResult
from skydock.deploy.keys import new_key, write_key
from skydock.deploy.px4 import MAV
from skydock.deploy.sitl import SitlBridge

CARRIER, CHILD = 0, 1
# every step waits for both answers, however busy the machine; a node stalled by the load is not a lost autopilot
LOCKSTEP = {"deploy.sitl.lockstep_timeout_s": 10.0, "deploy.companion.autopilot_timeout_s": 20.0}


@dataclass
class Setpoint:
    instance: int
    time_boot_ms: int  # the stamp the companion put on it
    tick_ms: int  # the bridge's time_boot_ms when it arrived (the tick it answers in lockstep)
    type_mask: int
    v_ned: tuple[float, float, float]


@dataclass
class Command:
    instance: int
    command: int
    params: tuple[float, ...]
    tick_ms: int
    setpoints_before: int  # setpoints the vehicle had received from its companion when the command arrived


@dataclass
class StepTruth:
    t_s: float
    z_carrier_m: float
    armed: tuple[bool, bool]
    modes: tuple[str, str]
    captured: bool


class RecordingBridge(SitlBridge):
    """The SITL bridge, recording what its autopilots receive and the world's truth after each step."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.setpoints: list[Setpoint] = []
        self.commands: list[Command] = []
        self.truth: list[StepTruth] = []

    def _handle(self, ep: Any, msg: Any) -> None:
        kind, i = msg.get_type(), ep.spec.instance
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append(
                Setpoint(i, int(msg.time_boot_ms), self.time_boot_ms, int(msg.type_mask), (msg.vx, msg.vy, msg.vz))
            )
        elif kind == "COMMAND_LONG":
            n = sum(1 for s in self.setpoints if s.instance == i)
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self.commands.append(Command(i, int(msg.command), params, self.time_boot_ms, n))
        super()._handle(ep, msg)

    def record_truth(self) -> None:
        v = self.vehicles
        self.truth.append(
            StepTruth(
                self.t_s,
                float(self.world.sensed.p_true_W[CARRIER, 2]),
                (v[0].armed, v[1].armed),
                (v[0].mode, v[1].mode),
                bool(self.world.captured()[0]),
            )
        )

    def start(self) -> None:
        started = self._started
        super().start()
        if not started:
            self.record_truth()

    def step(self) -> None:
        super().step()
        self.record_truth()

    def of(self, instance: int) -> list[Setpoint]:
        return [s for s in self.setpoints if s.instance == instance]

    def offboard_requests(self, instance: int) -> list[Command]:
        main, sub = px4.main_sub("OFFBOARD")
        return [
            c
            for c in self.commands
            if c.instance == instance and c.command == MAV.MAV_CMD_DO_SET_MODE and c.params[1:3] == (main, sub)
        ]


@contextlib.contextmanager
def socket_port() -> Iterator[int]:
    """A UDP port free on 127.0.0.1 (released when the block is entered, for the caller to bind)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    yield port


def open_autopilot(cfg: SkydockConfig, ports: MissionPorts, instance: int) -> Autopilot:
    m = cfg.mission
    return Autopilot(
        f"udpin:127.0.0.1:{ports.base + instance}", instance, (m.origin_lat_deg, m.origin_lon_deg, m.origin_alt_m)
    )


@dataclass
class Flight:
    """One lockstep run: the bridge, the nodes that flew, what they returned."""

    bridge: RecordingBridge
    nodes: dict[str, Companion]
    reasons: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    companion_seen: tuple[bool, ...] = ()  # per instance: the bridge got a HEARTBEAT from a companion
    releases_t_s: list[float] = field(default_factory=list)  # the deck latch opened (world truth)


def fly(
    cfg: SkydockConfig,
    duration_s: float,
    roles: tuple[str, ...] = ("carrier", "child"),
    radio: bool = True,
    node_cfg: dict[str, SkydockConfig] | None = None,
) -> Flight:
    """Run the bridge (lockstep, ``duration_s`` simulated) with the companions of ``roles``; returns after all stop."""
    from skydock.commands.companion import _clock
    from skydock.controllers.onnx_policy import load_runtime_policy
    from skydock.controllers.policy import shipped_policy_path
    from skydock.deploy.link import LinkEndpoint

    ports = MissionPorts.allocate()
    bridge = RecordingBridge(
        cfg, "near", lockstep=True, base_port=ports.base, duration_s=duration_s,
        radio_port=ports.radio if radio else None,
    )  # fmt: skip
    key = new_key()
    aps = {r: open_autopilot(cfg, ports, CARRIER if r == "carrier" else CHILD) for r in roles}
    nodes: dict[str, Companion] = {}
    try:
        bridge.start()  # t = 0's telemetry (HEARTBEAT, SYSTEM_TIME, ...): the nodes learn the bridge's address
        for r, ap in aps.items():
            assert ap.wait_heartbeat(5.0) and ap.wait_utc(5.0), f"{r}: no HEARTBEAT / SYSTEM_TIME"
            ap.heartbeat(min_interval_s=0.0)
        deadline = time.monotonic() + 5.0
        while not all(bridge.endpoints[ap.target_system - 1].heartbeat_seen for ap in aps.values()):
            assert time.monotonic() < deadline, "the bridge saw no companion HEARTBEAT"
            bridge.poll(0.05)  # both companions known before the first step: lockstep from t = 0
        for r, ap in aps.items():
            inst = ap.target_system - 1
            c = (node_cfg or {}).get(r, cfg)
            link = None
            if radio:
                link = LinkEndpoint(
                    f"udpout:127.0.0.1:{ports.radio + inst}", key, px4.sysid(inst), px4.sysid(1 - inst),
                    c.deploy.link, _clock(ap), link_id=inst,
                )  # fmt: skip
            policy = load_runtime_policy(shipped_policy_path("ppo"), "auto") if r == "child" else None
            nodes[r] = Companion(r, c, ap, link, policy=policy)
        flight = Flight(bridge, nodes)
        stop = threading.Event()

        def node_run(r: str) -> None:
            flight.reasons[r] = nodes[r].run(stop=stop)

        threads = [threading.Thread(target=node_run, args=(r,), daemon=True) for r in nodes]
        t0 = time.monotonic()
        for th in threads:
            th.start()
        bridge.run()
        flight.wall_s = time.monotonic() - t0
        flight.companion_seen = tuple(ep.heartbeat_seen for ep in bridge.endpoints)
        flight.releases_t_s = list(bridge.world.releases)
        stop.set()
        for th in threads:
            th.join(timeout=10.0)
        assert not any(th.is_alive() for th in threads)
        return flight
    finally:
        for n in nodes.values():
            n.close()
            if n.link is not None:
                n.link.close()
        for ap in aps.values():
            ap.close()
        bridge.close()


@pytest.fixture(scope="module")
def cfg() -> SkydockConfig:
    return with_overrides(SkydockConfig(), LOCKSTEP)


@pytest.fixture(scope="module")
def carried(cfg: SkydockConfig) -> Flight:
    """Both nodes from the start to just after the release (near: the child is released at ~11.7 s of
    mission time, the mission clock starting ~1 s into the run once the nodes know their positions)."""
    return fly(cfg, 14.0)


def test_lockstep_held_on_every_step(carried: Flight) -> None:
    b = carried.bridge
    assert b.stats.end_reason == "duration reached"
    assert b.steps == round(14.0 / b.dt)
    # each node ends on the stop request or the bridge's POWEROFF HEARTBEAT, whichever it sees first
    assert set(carried.reasons.values()) <= {"stopped", "autopilot powered off"}, carried.reasons


def test_setpoints_stream_from_the_first_tick_one_per_tick(carried: Flight) -> None:
    b = carried.bridge
    ticks = [round(k * b.dt * 1000) for k in range(b.steps)]
    for i in (CARRIER, CHILD):
        sp = b.of(i)
        assert sp[0].time_boot_ms == 0 and sp[0].tick_ms == 0  # before the node knows where it is
        answered = [s.time_boot_ms for s in sp]
        assert answered[: len(ticks)] == ticks  # every tick answered exactly once, in order
        assert len(answered) <= len(ticks) + 1  # (the last telemetry may be answered after the bridge stopped)
        assert b.vehicles[i].setpoints_ignored == 0


def test_every_setpoint_is_stamped_with_the_tick_it_answers(carried: Flight) -> None:
    sp = carried.bridge.setpoints
    assert sp and all(s.time_boot_ms == s.tick_ms for s in sp)
    # and the node steps on the autopilot's clock: one control step per tick once it knows its position
    for role, node in carried.nodes.items():
        assert node.t0_ms is not None and 0 < node.t0_ms <= 1500, role  # ~20 samples to tie local to shared
        assert node.stats.ticks == carried.bridge.steps - node.t0_ms // 50 + 1 or node.stats.ticks == (
            carried.bridge.steps - node.t0_ms // 50
        )


def test_setpoint_types_per_role(carried: Flight) -> None:
    b = carried.bridge
    t0 = {r: n.t0_ms for r, n in carried.nodes.items()}
    assert t0["carrier"] is not None and t0["child"] is not None
    carrier = [s for s in b.of(CARRIER) if s.time_boot_ms >= t0["carrier"]]
    assert carrier and all(s.type_mask == POSITION_VELOCITY for s in carrier)  # deck-centre position + feed-forward
    early = [s for s in b.of(CARRIER) if s.time_boot_ms < t0["carrier"]]
    assert early and all(s.type_mask == VELOCITY_ONLY and s.v_ned == (0.0, 0.0, 0.0) for s in early)
    assert all(s.type_mask == VELOCITY_ONLY for s in b.of(CHILD))


def test_offboard_only_after_the_minimum_setpoints(carried: Flight, cfg: SkydockConfig) -> None:
    n_min = cfg.deploy.companion.offboard_min_setpoints
    b = carried.bridge
    for i in (CARRIER, CHILD):
        req = b.offboard_requests(i)
        assert req, f"instance {i} never asked for offboard"
        assert req[0].setpoints_before >= n_min
        assert b.vehicles[i].mode == "OFFBOARD"


def test_offboard_waits_for_a_longer_setpoint_stream(cfg: SkydockConfig) -> None:
    """With deploy.companion.offboard_min_setpoints above the ~40 streamed before the preflight time, the
    carrier's switch is asked for at the 60th setpoint, not at arming."""
    slow = with_overrides(cfg, {"deploy.companion.offboard_min_setpoints": 60})
    f = fly(cfg, 4.0, roles=("carrier",), radio=False, node_cfg={"carrier": slow})
    b = f.bridge
    req = b.offboard_requests(CARRIER)
    arm = [c for c in b.commands if c.command == MAV.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arm and req
    assert arm[0].setpoints_before < 60 <= req[0].setpoints_before <= 61
    modes = [(t.t_s, t.modes[0]) for t in b.truth]
    first_offboard = next(t for t, m in modes if m == "OFFBOARD")
    assert first_offboard * 1000 >= req[0].tick_ms  # the autopilot switched on the request, not before
    assert b.vehicles[CHILD].mode == "LOITER" and f.companion_seen == (True, False)  # no child node


def test_carrier_arms_and_takes_off_at_the_preflight_time(carried: Flight) -> None:
    b, node = carried.bridge, carried.nodes["carrier"]
    assert node.t0_ms is not None
    t0 = node.t0_ms * 1e-3  # the node's mission clock starts at its first control step
    dt = b.dt
    arm = [c for c in b.commands if c.instance == CARRIER and c.command == MAV.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arm and arm[0].params[0] == 1.0
    assert abs(arm[0].tick_ms * 1e-3 - t0 - (PREFLIGHT_S - dt)) < 1e-6  # the step before the preflight ends
    tr = [t for t in node.phase_log if t[1] == "carrier"]
    assert tr[0][0] == pytest.approx(PREFLIGHT_S) and tr[0][2].startswith("GROUND->TAKEOFF")
    z0 = b.truth[0].z_carrier_m
    before = [t for t in b.truth if t.t_s < t0 + PREFLIGHT_S]
    assert all(abs(t.z_carrier_m - z0) < 0.02 for t in before)  # resting on its gear until then
    assert all(not t.armed[CARRIER] for t in before if t.t_s < t0 + PREFLIGHT_S - dt - 1e-9)
    lift = next(t.t_s for t in b.truth if t.z_carrier_m > z0 + 0.1)
    assert t0 + PREFLIGHT_S < lift < t0 + PREFLIGHT_S + 1.5  # airborne right after the takeoff
    assert b.truth[-1].z_carrier_m > z0 + 3.0  # and climbing to the deployment altitude
    assert b.vehicles[CARRIER].mode_history[1]["mode"] == "OFFBOARD"  # no other mode in between


def test_child_stays_disarmed_while_carried(carried: Flight) -> None:
    b, node = carried.bridge, carried.nodes["child"]
    assert node.t0_ms is not None
    t0 = node.t0_ms * 1e-3
    release = next(t for t, who, what in node.phase_log if who == "child" and "->RELEASE" in what)
    t_release = t0 + release  # bridge time of the child's RELEASE transition
    carried_steps = [t for t in b.truth if t.t_s < t_release - 1e-9]
    assert len(carried_steps) > 150
    assert all(not t.armed[CHILD] and t.captured for t in carried_steps)  # disarmed and latched
    child_cmds = [c for c in b.commands if c.instance == CHILD]
    assert child_cmds and min(c.tick_ms for c in child_cmds) * 1e-3 >= t_release - 1e-6  # nothing asked before
    # carried, it streams zero velocity (PX4 gets a stream, the vehicle is asked for nothing)
    before = [s for s in b.of(CHILD) if s.time_boot_ms * 1e-3 < t_release - 1e-9]
    assert before and all(s.v_ned == (0.0, 0.0, 0.0) for s in before)
    # at the release it arms (and is released by the carrier's latch command) and takes over in offboard
    assert b.vehicles[CHILD].arming[0]["armed"] and b.vehicles[CHILD].arming[0]["t_s"] >= t_release - 1e-6
    assert carried.releases_t_s and carried.releases_t_s[0] >= t_release - 1e-6
    assert b.vehicles[CHILD].mode == "OFFBOARD"


def test_link_states_flow_both_ways(carried: Flight) -> None:
    """Every peer state a node used is one the peer sent; on a clean radio nothing is rejected but a few states
    the relay thread delivered late (this process runs the bridge, its relay and both nodes under one GIL)."""
    for role, node in carried.nodes.items():
        assert node.link is not None
        c = node.link.counters()
        assert c["accepted"] > 100, (role, c)
        forged = ("unsigned", "bad_signature", "replayed", "wrong_source", "implausible", "other")
        assert all(c[k] == 0 for k in forged), (role, {k: v for k, v in c.items() if v})
        assert c["stale"] <= 0.15 * c["accepted"], (role, c)  # late deliveries of a loaded machine
        peer = carried.nodes["child" if role == "carrier" else "carrier"]
        assert node.used_states and set(node.used_states) <= set(peer.sent_states)
        for t, state in node.used_states.items():
            assert np.allclose(state, peer.sent_states[t], atol=1e-3)  # as sent (float32 on the wire)


# ---------------------------------------------------------------------------------------------- the command


@pytest.fixture
def restore_signals() -> Iterator[None]:
    import signal

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def test_command_stops_with_exit_3_when_the_sitl_goes_away_and_writes_companion_json(
    cfg: SkydockConfig,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    restore_signals: None,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``skydock companion`` (child, in-process) with the carrier's node on a thread; the bridge stops after
    4 s of simulated time: autopilot_timeout_s later the child's command returns 3, having written what the
    end-to-end runner reads. The bridge starts once the command has bound its autopilot socket and steps once
    both companions are heard, so both nodes fly the same 4 s however long the command takes to start."""
    import skydock.deploy.autopilot as autopilot_module
    from skydock.commands.companion import _clock
    from skydock.deploy.e2e import forged_states_used
    from skydock.deploy.keys import load_key
    from skydock.deploy.link import LinkEndpoint

    ports = MissionPorts.allocate()
    timeout_s = 1.5  # > the 1 s HEARTBEAT interval: the bridge holds t = 0 until it has heard both nodes
    bridge = SitlBridge(cfg, "near", lockstep=True, base_port=ports.base, duration_s=4.0, radio_port=ports.radio)
    key = tmp_path / "link.key"
    write_key(key)
    carrier_ap = open_autopilot(cfg, ports, CARRIER)
    out = tmp_path / "child"
    bound = threading.Event()

    class BoundAutopilot(Autopilot):  # what the command opens: tells the bridge thread it may start
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            bound.set()

    monkeypatch.setattr(autopilot_module, "Autopilot", BoundAutopilot)

    def sitl_run() -> None:
        if not bound.wait(60.0):
            return
        bridge.start()  # t = 0 (HEARTBEAT, SYSTEM_TIME) reaches both bound sockets
        deadline = time.monotonic() + 30.0
        while not all(ep.heartbeat_seen for ep in bridge.endpoints) and time.monotonic() < deadline:
            bridge.poll(0.05)
        bridge.run()

    sitl_th = threading.Thread(target=sitl_run, daemon=True)
    stop = threading.Event()
    carrier: dict[str, Any] = {}

    def carrier_run() -> None:
        assert carrier_ap.wait_heartbeat(10.0) and carrier_ap.wait_utc(5.0)
        carrier_ap.heartbeat(min_interval_s=0.0)  # the first one went nowhere (no address before t = 0 arrived)
        link = LinkEndpoint(
            f"udpout:127.0.0.1:{ports.radio}", load_key(key), 1, 2, cfg.deploy.link, _clock(carrier_ap), link_id=0
        )
        node = Companion("carrier", cfg, carrier_ap, link)
        carrier["node"] = node
        carrier["why"] = node.run(stop=stop)
        carrier["dir"] = tmp_path / "carrier"
        carrier["dir"].mkdir()
        node.write_summary(carrier["dir"] / "companion.json")
        link.close()

    carrier_th = threading.Thread(target=carrier_run, daemon=True)
    try:
        sitl_th.start()
        carrier_th.start()
        t0 = time.monotonic()
        rc = cli.main(
            ["companion", "--role", "child", "--autopilot", f"udpin:127.0.0.1:{ports.base + CHILD}",
             "--peer", f"udpout:127.0.0.1:{ports.radio + CHILD}", "--key", str(key), "--out", str(out),
             "--set", f"deploy.companion.autopilot_timeout_s={timeout_s}",
             "--set", "deploy.sitl.lockstep_timeout_s=10", "--connect-timeout", "10"]
        )  # fmt: skip
        wall = time.monotonic() - t0
        sitl_th.join(timeout=10.0)
        stop.set()
        carrier_th.join(timeout=10.0)
    finally:
        bridge.stop_event.set()
        sitl_th.join(timeout=10.0)
        stop.set()
        carrier_th.join(timeout=10.0)
        carrier_ap.close()
        sitl_json = bridge.write_outputs(tmp_path / "sitl") if bridge.world is not None else {}
        bridge.close()
    captured = capsys.readouterr()
    assert rc == 3, captured.err
    assert captured.err == ""
    printed = json.loads(captured.out.strip().splitlines()[-1])
    # the bridge's last HEARTBEAT says POWEROFF; without it the silence timeout ends the node
    assert printed["role"] == "child"
    assert printed["stopped"] in ("autopilot powered off", f"autopilot silent for {timeout_s:g} s"), printed
    assert bridge.stats.end_reason == "duration reached" and wall < 20.0
    summary = json.loads((out / "companion.json").read_text())
    for k in ("role", "scenario", "ticks", "setpoints", "policy_steps", "setpoint_gap_max_s", "step_ms_median",
              "step_ms_p99", "commands", "final_phase", "attempts", "transitions", "link", "mode", "stopped"):  # fmt: skip
        assert k in summary, k
    assert summary["stopped"] == printed["stopped"] and summary["final_phase"] == "TAKEOFF", summary
    # counts depend on how fast a loaded machine runs the three parties in one process: lower bounds only
    assert summary["setpoints"] >= 20 and summary["ticks"] > 10 and summary["link"]["accepted"] > 10
    assert math.isfinite(summary["step_ms_p99"]) and summary["setpoint_gap_max_s"] < 10.0
    # what deploy.e2e.run_mission builds from the three processes' files
    res = MissionResult("near", 0, False, wall, sitl_json, json.loads((carrier["dir"] / "companion.json").read_text()),
                        summary)  # fmt: skip
    row = res.row()
    assert row["child_final_phase"] == "TAKEOFF" and row["carrier_final_phase"] == "TAKEOFF"
    assert row["attempts"] == 0 and row["companion_step_ms_p99"] is not None and row["setpoint_gap_max_s"] is not None
    assert row["link_child"]["accepted"] > 20 and row["link_carrier"]["accepted"] > 20
    forged = forged_states_used(tmp_path)
    assert forged["child"] == 0 and forged["carrier"] == 0 and forged["child_used"] > 20
    assert carrier["why"] in ("stopped", "autopilot powered off") or carrier["why"].startswith("autopilot silent")
    assert np.isfinite(row["sim_time_s"])


@pytest.mark.slow  # ~15-25 s: 34 s of simulated mission in one process
def test_a_child_node_that_starts_late_still_flies() -> None:
    """The carrier's node flies alone; the child's starts 14 s into the run (the carrier in RELEASE). Whatever the
    fix (the child takes up the carrier's phase, or the carrier does not take off without the child's node), the
    child must be armed and released by 34 s."""
    from skydock.commands.companion import _clock
    from skydock.controllers.onnx_policy import load_runtime_policy
    from skydock.controllers.policy import shipped_policy_path
    from skydock.deploy.link import LinkEndpoint

    cfg = SkydockConfig()  # the default lockstep timeout: the late node's start must not stall the world long
    ports = MissionPorts.allocate()
    bridge = RecordingBridge(cfg, "near", lockstep=True, base_port=ports.base, duration_s=34.0, radio_port=ports.radio)
    key = new_key()
    stop = threading.Event()
    nodes: dict[str, Companion] = {}
    aps: list[Autopilot] = []

    def node(role: str, ap: Autopilot) -> None:
        inst = CARRIER if role == "carrier" else CHILD
        assert ap.wait_heartbeat(20.0) and ap.wait_utc(5.0)
        link = LinkEndpoint(
            f"udpout:127.0.0.1:{ports.radio + inst}", key, px4.sysid(inst), px4.sysid(1 - inst), cfg.deploy.link,
            _clock(ap), link_id=inst,
        )  # fmt: skip
        policy = load_runtime_policy(shipped_policy_path("ppo"), "auto") if role == "child" else None
        nodes[role] = Companion(role, cfg, ap, link, policy=policy)
        nodes[role].run(stop=stop)
        link.close()

    def late_child() -> None:
        while bridge.t_s < 14.0 and not stop.is_set():  # the carrier is in RELEASE by now (11.6 s after ~1 s)
            time.sleep(0.01)
        ap = open_autopilot(cfg, ports, CHILD)
        aps.append(ap)
        node("child", ap)

    carrier_ap = open_autopilot(cfg, ports, CARRIER)
    aps.append(carrier_ap)
    threads = [threading.Thread(target=node, args=("carrier", carrier_ap), daemon=True)]
    threads.append(threading.Thread(target=late_child, daemon=True))
    try:
        for th in threads:
            th.start()
        bridge.run()
        stop.set()
        for th in threads:
            th.join(timeout=10.0)
        releases = list(bridge.world.releases)
    finally:
        stop.set()
        for ap in aps:
            ap.close()
        bridge.close()
    assert "child" in nodes and nodes["child"].t0_ms is not None and nodes["child"].t0_ms >= 14000
    assert any("->RELEASE" in what for _, who, what in nodes["child"].phase_log if who == "child")
    assert releases and bridge.vehicles[CHILD].arming and bridge.vehicles[CHILD].arming[0]["armed"]


class _CountingCamera:
    """A FrameSource that never has a frame and counts how often it was asked for one."""

    alive = True

    def __init__(self) -> None:
        self.reads = 0

    def read(self, timeout_s: float) -> None:
        self.reads += 1
        time.sleep(min(timeout_s, 0.01))

    def close(self) -> None:
        self.alive = False


def test_marker_worker_runs_before_the_terminal_phase(cfg: SkydockConfig) -> None:
    from skydock.controllers.policy import load_policy, shipped_policy_path

    with socket_port() as port:
        ap = Autopilot(f"udpin:127.0.0.1:{port}", CHILD, (0.0, 0.0, 0.0))
    cam = _CountingCamera()
    node = Companion("child", cfg, ap, None, policy=load_policy(shipped_policy_path("ppo")), camera=cam)
    try:
        deadline = time.monotonic() + 3.0
        while cam.reads == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert cam.reads > 0  # the detector thread is up and reading before any control step
    finally:
        node.close()
        ap.close()
