"""End-to-end missions over real sockets: ``skydock sitl`` plus two ``skydock companion`` processes.

:func:`run_mission` starts the SITL bridge of the MuJoCo mission world and the carrier's and the
child's companion nodes as separate processes on UDP/TCP loopback (the SITL's PX4-like endpoints, the
carrier-child radio relay, the child camera stream), waits for the mission to end, and collects what
each process wrote: the SITL's ``sitl.json`` (the world's truth: the end, the safety invariants, the
latch) and each companion's ``companion.json`` (its phases, setpoint gaps, step times, link counters).
A mission succeeds when the SITL ends it with both vehicles landed and disarmed, the child seated, the
invariants hold and both companions end in LANDED.

Faults are injected through the processes' own options: the radio relay's loss, latency and outages,
its attacker packets (``deploy.sitl.radio_inject_*``), a companion killed at a given time, and a
camera stream that stops.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

KEY_NAME = "link.key"
LOCKSTEP_AUTOPILOT_TIMEOUT_S = 20.0
SITL_START_S = 120.0  # the bridge builds the MuJoCo model and the renderer before it prints its first line


def _wait_ready(log: Path, proc: subprocess.Popen[bytes], timeout_s: float) -> tuple[float, float]:
    """Wait until the SITL has printed its start line (its sockets are bound), it has exited, or ``timeout_s``;
    returns the trial's route (bearing deg, scale) from that line ((0, 1) without one)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            text = log.read_text(errors="replace")
        except OSError:
            text = ""
        if "skydock sitl:" in text:
            m = re.search(r"route bearing (\S+) deg scale (\S+)", text)
            return (float(m.group(1)), float(m.group(2))) if m else (0.0, 1.0)
        time.sleep(0.1)
    return 0.0, 1.0


def free_port_block(size: int, lo: int = 20000, hi: int = 60000, rng: np.random.Generator | None = None) -> int:
    """A base port ``b`` such that UDP and TCP ports ``b .. b + size - 1`` are free on 127.0.0.1 now."""
    rng = rng or np.random.default_rng()
    for _ in range(200):
        base = int(rng.integers(lo, hi - size))
        ok = True
        for port in range(base, base + size):
            for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                s = socket.socket(socket.AF_INET, kind)
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    ok = False
                finally:
                    s.close()
                if not ok:
                    break
            if not ok:
                break
        if ok:
            return base
    raise RuntimeError("no free block of loopback ports found")


@dataclass
class MissionPorts:
    """Loopback ports of one end-to-end mission (PX4 SITL's layout shifted to ``base``)."""

    base: int  # autopilot offboard ports base, base + 1; the SITL binds base + 40 + i

    @property
    def camera(self) -> int:
        return self.base + 10

    @property
    def radio(self) -> int:  # carrier side; the child side is radio + 1
        return self.base + 20

    @classmethod
    def allocate(cls, rng: np.random.Generator | None = None) -> MissionPorts:
        return cls(free_port_block(48, rng=rng))


@dataclass
class MissionResult:
    """What one end-to-end mission did (see the module docstring for ``success``)."""

    scenario: str
    trial: int
    success: bool
    wall_s: float
    sitl: dict[str, Any]
    carrier: dict[str, Any]
    child: dict[str, Any]
    returncodes: dict[str, int | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def row(self) -> dict[str, Any]:
        """One flat record for a campaign table."""
        gaps = [float(c["setpoint_gap_max_s"]) for c in (self.carrier, self.child) if c.get("setpoint_gap_max_s")]
        steps = [float(c["step_ms_p99"]) for c in (self.carrier, self.child) if c.get("step_ms_p99") is not None]
        return {
            "scenario": self.scenario,
            "trial": self.trial,
            "success": self.success,
            "end_reason": self.sitl.get("end_reason"),
            "invariants_ok": bool(self.sitl.get("invariants", {}).get("ok", False)),
            "attempts": self.child.get("attempts"),
            "sim_time_s": self.sitl.get("sim_time_s"),
            "wall_s": round(self.wall_s, 3),
            "setpoint_gap_max_s": max(gaps) if gaps else None,
            "companion_step_ms_p99": max(steps) if steps else None,
            "child_final_phase": self.child.get("final_phase"),
            "carrier_final_phase": self.carrier.get("final_phase"),
            "link_child": self.child.get("link", {}),
            "link_carrier": self.carrier.get("link", {}),
            "notes": self.notes,
        }


def _read_json(path: Path) -> dict[str, Any]:
    try:
        out: dict[str, Any] = json.loads(path.read_text())
        return out
    except (OSError, ValueError):
        return {}


def _stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGTERM, wait_s: float = 20.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode


def forged_states_used(out_dir: str | Path) -> dict[str, int]:
    """How many peer states each companion used that the other never sent (a forged state that got through):
    ``{"child": n, "carrier": n, "child_used": n, "carrier_used": n}`` from the ``link_states.json`` files."""
    out = Path(out_dir)
    sent = {r: _read_json(out / r / "link_states.json").get("sent", {}) for r in ("carrier", "child")}
    used = {r: _read_json(out / r / "link_states.json").get("used", {}) for r in ("carrier", "child")}
    counts: dict[str, int] = {}
    for role, peer in (("child", "carrier"), ("carrier", "child")):
        bad = 0
        for t, state in used[role].items():
            genuine = sent[peer].get(t)
            if genuine is None or not np.allclose(genuine, state, rtol=0.0, atol=1e-3):
                bad += 1
        counts[role] = bad
        counts[f"{role}_used"] = len(used[role])
    return counts


def run_mission(
    out_dir: str | Path,
    scenario: str = "near",
    trial: int = 0,
    seed: int = 0,
    policy: str = "teacher",
    overrides: tuple[str, ...] | list[str] = (),
    lockstep: bool = True,
    ports: MissionPorts | None = None,
    camera: bool = True,
    camera_url: str | None = None,
    radio: bool = True,
    timeout_s: float = 900.0,
    kill_companion: tuple[str, float] | None = None,
    sitl_args: tuple[str, ...] = (),
    child_args: tuple[str, ...] = (),
    key: bytes | None = None,
) -> MissionResult:
    """One mission over loopback in ``out_dir`` (created; ``sitl/``, ``carrier/``, ``child/`` and the logs).

    ``overrides``: ``--set KEY=VALUE`` strings given to all three processes (one config for the world
    and both nodes); ``camera_url``: where the child reads its camera (default the SITL's stream);
    ``kill_companion``: (role, wall s after the start) at which that node is killed
    (SIGKILL);
    ``timeout_s``: wall limit for the whole mission.
    """
    from skydock.deploy.keys import write_key

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ports = ports or MissionPorts.allocate()
    key_path = out / KEY_NAME
    if not key_path.exists():
        write_key(key_path, key)
    sets = [a for kv in overrides for a in ("--set", kv)]
    py = [sys.executable, "-m", "skydock.cli"]
    env = dict(os.environ)
    logs = {name: open(out / f"{name}.log", "wb") for name in ("sitl", "carrier", "child")}  # noqa: SIM115
    procs: dict[str, subprocess.Popen[bytes]] = {}
    notes: list[str] = []
    start = time.monotonic()
    try:
        sitl_cmd = [*py, "sitl", "--scenario", scenario, "--trial", str(trial), "--seed", str(seed)]
        sitl_cmd += ["--base-port", str(ports.base), "--out", str(out / "sitl"), "--force", *sets, *sitl_args]
        if lockstep:
            sitl_cmd.append("--lockstep")
        if camera:
            sitl_cmd += ["--camera-port", str(ports.camera)]
        if radio:
            sitl_cmd += ["--radio-port", str(ports.radio)]
        procs["sitl"] = subprocess.Popen(sitl_cmd, stdout=logs["sitl"], stderr=subprocess.STDOUT, env=env)
        bearing_deg, scale = _wait_ready(out / "sitl.log", procs["sitl"], SITL_START_S)
        # the companions fly the trial's route, as the simulated missions do
        common = ["--scenario", scenario, "--connect-timeout", "30", *sets]
        if lockstep:  # a loaded machine can stall a process for seconds; simulated time waits for it anyway
            common += ["--set", f"deploy.companion.autopilot_timeout_s={LOCKSTEP_AUTOPILOT_TIMEOUT_S:g}"]
        common += ["--route-bearing-deg", repr(bearing_deg), "--route-scale", repr(scale)]
        for role, instance in (("carrier", 0), ("child", 1)):
            cmd = [*py, "companion", "--role", role, "--autopilot", f"udpin:127.0.0.1:{ports.base + instance}"]
            cmd += ["--out", str(out / role), "--force", *common]
            if radio:
                cmd += ["--peer", f"udpout:127.0.0.1:{ports.radio + instance}", "--key", str(key_path)]
            if role == "child":
                cmd += ["--policy", policy, *child_args]
                if camera:
                    cmd += ["--camera", camera_url or f"tcp://127.0.0.1:{ports.camera}"]
            procs[role] = subprocess.Popen(cmd, stdout=logs[role], stderr=subprocess.STDOUT, env=env)
        killed = False
        while time.monotonic() - start < timeout_s:
            if procs["sitl"].poll() is not None and all(procs[r].poll() is not None for r in ("carrier", "child")):
                break
            if kill_companion is not None and not killed:
                role, at_s = kill_companion
                if time.monotonic() - start >= at_s:
                    procs[role].kill()
                    killed = True
                    notes.append(f"killed the {role} companion {at_s:g} s of wall time after the start")
            if all(procs[r].poll() is not None for r in ("carrier", "child")) and procs["sitl"].poll() is None:
                # both nodes ended (mission over, or killed): let the SITL see the end, then stop it
                time.sleep(2.0)
                _stop(procs["sitl"])
            time.sleep(0.2)
        else:
            notes.append(f"wall limit {timeout_s:g} s reached")
    finally:
        codes: dict[str, int | None] = {}
        for name in ("carrier", "child", "sitl"):
            if name in procs:
                codes[name] = _stop(procs[name], signal.SIGINT if name != "sitl" else signal.SIGTERM)
        for f in logs.values():
            f.close()
    wall = time.monotonic() - start
    sitl = _read_json(out / "sitl" / "sitl.json")
    carrier = _read_json(out / "carrier" / "companion.json")
    child = _read_json(out / "child" / "companion.json")
    success = (
        sitl.get("end_reason") == "both vehicles landed and disarmed"
        and bool(sitl.get("invariants", {}).get("ok", False))
        and carrier.get("final_phase") == "LANDED"
        and child.get("final_phase") == "LANDED"
    )
    return MissionResult(scenario, trial, bool(success), wall, sitl, carrier, child, codes, notes)


__all__ = ["MissionPorts", "MissionResult", "free_port_block", "run_mission"]
