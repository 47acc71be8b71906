"""Lockstep speed of ``skydock sitl``: the bridge alone and full missions with the real companions; JSON.

(a) **bridge**: a :class:`~skydock.deploy.sitl.SitlBridge` (scenario near, ``--lockstep``) in this process,
flown by two trivial scripted pymavlink companions, each a process of its own (this script with
``--scripted``): each answers every LOCAL_POSITION_NED at once with a setpoint of its ``time_boot_ms``;
the carrier stays on the ground (disarmed) and opens the deck latch, the child switches to OFFBOARD, arms,
climbs 0.4 m/s for 4 s and holds (LOITER) about 1.6 m above the deck, where its camera sees the marker.
Run once without and once with the child camera (``--camera-port``; the scripted child then reads the
stream). Reported: steps per wall second, real-time factor, lockstep timeouts, the bridge's CPU per step
(ms) and the scripted companions' CPU per step, rendered camera frames.

(b) **mission**: ``--missions N`` full missions (trials K..K+N-1, K = ``--first-trial``) with the real
companions through :func:`skydock.deploy.e2e.run_mission` (scenario ``--scenario``, ``policy="teacher"``,
the overrides ``vision.fiducial.family=apriltag`` and ``autonomy.gate.final_approach_height_m=0.4``):
success, wall s, simulated s, real-time factor, lockstep timeouts, the companions' step median and p99,
the CPU and wall seconds of each of the three processes (through a launcher that records its own rusage)
and the child's camera frames read and marker detections.

``--profile DIR`` writes cProfile files: ``bridge_camera.prof`` / ``bridge_nocamera.prof`` for (a) (the
bridge's ``run``) and ``sitl.prof``, ``carrier.prof``, ``child.prof`` of the first mission in (b) (each
process started as ``python -m cProfile -o F -m skydock.cli ...`` through a wrapper given to
``run_mission`` as the interpreter). The machine's load average (1, 5, 15 min) is recorded at the start and
at the end: the figures are wall-clock and shrink on a shared machine.

    .venv/bin/python benchmarks/bench_sitl.py [--sim-s 30] [--missions 1] [--part bridge|mission|all]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import resource
import select
import shlex
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CLIMB_TICKS = 80  # the scripted child climbs this many steps (4 s at 0.4 m/s: ~1.6 m above the deck)
OVERRIDES = ("vision.fiducial.family=apriltag", "autonomy.gate.final_approach_height_m=0.4")


def _cpu_children_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return float(ru.ru_utime + ru.ru_stime)


def _loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _free_base_port() -> int:
    """A base port whose PX4 SITL ports (base, base + 1, base + 40, base + 41) and base + 10 (camera) are free."""
    for _ in range(500):
        base = random.randint(20000, 60000)
        socks: list[socket.socket] = []
        try:
            for p, kind in ((base, 2), (base + 1, 2), (base + 40, 2), (base + 41, 2), (base + 10, 1)):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind == 2 else socket.SOCK_STREAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")


# ---------------------------------------------------------------------- (a) scripted companion process


def scripted(base: int, instance: int, camera_port: int | None) -> int:
    """A trivial companion of one instance (module docstring); exits 3 s after the bridge falls silent."""
    from pymavlink import mavutil

    from skydock.deploy import px4
    from skydock.deploy.px4 import MAV

    sysid = px4.sysid(instance)
    conn: Any = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{base + instance}", source_system=sysid, source_component=191
    )
    cam = None
    if camera_port is not None:
        from skydock.deploy.camera_stream import CameraStreamClient

        cam = CameraStreamClient("127.0.0.1", camera_port)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    print("ready", flush=True)
    ticks, last_rx, last_hb, frames = 0, time.monotonic(), -1e9, 0
    vz, mode = 0.0, ""
    custom = float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    fd = conn.port.fileno()
    while not stop["now"] and time.monotonic() - last_rx < 3.0:
        select.select([fd], [], [], 0.05)
        while True:
            m = conn.recv_match(blocking=False)
            if m is None:
                break
            last_rx = time.monotonic()
            if m.get_type() != "LOCAL_POSITION_NED":
                continue
            now = time.monotonic()
            if now - last_hb >= 1.0:
                conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_hb = now
            ticks += 1
            if instance == 0 and ticks == 5:  # the carrier opens the latch
                conn.mav.command_long_send(sysid, 1, MAV.MAV_CMD_DO_GRIPPER, 0, 1, MAV.GRIPPER_ACTION_RELEASE,
                                           0, 0, 0, 0, 0)  # fmt: skip
            if instance == 1:
                if ticks == 10:
                    conn.mav.command_long_send(sysid, 1, MAV.MAV_CMD_DO_SET_MODE, 0, custom,
                                               *px4.main_sub("OFFBOARD"), 0, 0, 0, 0)  # fmt: skip
                elif ticks == 12:
                    conn.mav.command_long_send(sysid, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                    vz = -0.4  # NED: up
                elif ticks == 12 + CLIMB_TICKS and mode != "LOITER":
                    vz, mode = 0.0, "LOITER"
                    conn.mav.command_long_send(sysid, 1, MAV.MAV_CMD_DO_SET_MODE, 0, custom,
                                               *px4.main_sub("LOITER"), 0, 0, 0, 0)  # fmt: skip
            conn.mav.set_position_target_local_ned_send(
                m.time_boot_ms, sysid, 1, MAV.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 0, 0, vz, 0, 0, 0, 0, 0
            )
        if cam is not None:
            while cam.read(0.0) is not None:
                frames += 1
    if cam is not None:
        cam.close()
    conn.close()
    print(json.dumps({"instance": instance, "ticks": ticks, "camera_frames": frames}), flush=True)
    return 0


# ---------------------------------------------------------------------- (a) the bridge alone


def bench_bridge(sim_s: float, camera: bool, profile: Path | None) -> dict[str, Any]:
    from skydock.config import load_config
    from skydock.deploy.sitl import SitlBridge

    cfg = load_config(None, list(OVERRIDES))
    base = _free_base_port()
    cam_port = base + 10 if camera else None
    bridge = SitlBridge(cfg, "near", lockstep=True, base_port=base, duration_s=sim_s, camera_port=cam_port)
    procs: list[subprocess.Popen[str]] = []
    cpu0 = _cpu_children_s()
    try:
        for i in (0, 1):
            cmd = [sys.executable, __file__, "--scripted", str(i), "--base", str(base)]
            if camera and i == 1:
                cmd += ["--camera-port", str(cam_port)]
            procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True))
        for p in procs:
            assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        bridge.start()
        deadline = time.monotonic() + 20.0
        while not all(ep.heartbeat_seen for ep in bridge.endpoints) and time.monotonic() < deadline:
            bridge.poll(0.05)
        if not all(ep.heartbeat_seen for ep in bridge.endpoints):
            raise RuntimeError("the scripted companions did not answer")
        steps0, t0, c0 = bridge.steps, time.monotonic(), time.process_time()
        if profile is not None:
            import cProfile

            prof = cProfile.Profile()
            prof.runcall(bridge.run)
            prof.dump_stats(str(profile / f"bridge_{'camera' if camera else 'nocamera'}.prof"))
        else:
            bridge.run()
        wall, cpu = time.monotonic() - t0, time.process_time() - c0
        steps = bridge.steps - steps0
        summary = bridge.summary()
    finally:
        bridge.close()
        outs = []
        for p in procs:
            try:
                out, _ = p.communicate(timeout=15.0)
            except subprocess.TimeoutExpired:
                p.kill()
                out, _ = p.communicate()
            outs.append(out)
    cpu_comp = _cpu_children_s() - cpu0
    comp = [json.loads(o.strip().splitlines()[-1]) for o in outs if o.strip()]
    row: dict[str, Any] = {
        "camera": camera,
        "steps": steps,
        "sim_s": round(steps * bridge.dt, 3),
        "wall_s": round(wall, 3),
        "steps_per_wall_s": round(steps / wall, 1),
        "real_time_factor": round(steps * bridge.dt / wall, 2),
        "lockstep_timeouts": summary["lockstep_timeouts"],
        "bridge_cpu_ms_per_step": round(1e3 * cpu / max(steps, 1), 2),
        "scripted_companions_cpu_ms_per_step": round(1e3 * cpu_comp / max(steps, 1), 2),
        "child_final_mode": summary["vehicles"]["child"]["final_mode"],
        "scripted": comp,
    }
    if "camera" in summary:
        row["camera_frames"] = summary["camera"]
    return row


# ---------------------------------------------------------------------- (b) full missions


_LAUNCHER = """import atexit, json, resource, runpy, sys, time
t0 = time.monotonic()
folder, args = sys.argv[1], sys.argv[2:]  # args: -m skydock.cli sitl|companion ...
name = "sitl" if args[2] == "sitl" else args[args.index("--role") + 1]
def dump():
    ru = resource.getrusage(resource.RUSAGE_SELF)
    with open(f"{folder}/{name}.rusage.json", "w") as f:
        json.dump({"cpu_s": ru.ru_utime + ru.ru_stime, "wall_s": time.monotonic() - t0}, f)
atexit.register(dump)
sys.argv = [args[1], *args[2:]]
runpy.run_module(args[1], run_name="__main__", alter_sys=True)
"""


def _rusage_python(folder: Path) -> str:
    """An executable that runs ``python ARGS`` and writes ``folder/<name>.rusage.json`` (CPU s, wall s) at exit."""
    (folder / "launch.py").write_text(_LAUNCHER)
    script = folder / "python-rusage"
    script.write_text(
        f"#!/bin/sh\nexec {shlex.quote(sys.executable)} {shlex.quote(str(folder / 'launch.py'))} "
        f'{shlex.quote(str(folder))} "$@"\n'
    )
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return str(script)


def _profiling_python(folder: Path) -> str:
    """An executable that runs ``python -m cProfile -o folder/<name>.prof ARGS`` (name: sitl / carrier / child)."""
    script = folder / "python-profiled"
    script.write_text(
        "#!/bin/sh\n"
        'name=$3; case " $* " in *" --role carrier "*) name=carrier;; *" --role child "*) name=child;; esac\n'
        f'exec {shlex.quote(sys.executable)} -m cProfile -o {shlex.quote(str(folder))}/"$name".prof "$@"\n'
    )
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return str(script)


def bench_missions(n: int, scenario: str, out: Path, profile: Path | None, first: int = 0) -> dict[str, Any]:
    from skydock.deploy.e2e import run_mission

    rows = []
    for trial in range(first, first + n):
        cpu0 = _cpu_children_s()
        real_exe = sys.executable
        folder = out / f"{scenario}_{trial}"
        folder.mkdir(parents=True, exist_ok=True)
        profiled = profile is not None and trial == first
        # run_mission starts its processes with sys.executable: a wrapper that profiles them or records their CPU
        sys.executable = _profiling_python(profile) if profiled and profile is not None else _rusage_python(folder)
        try:
            res = run_mission(folder, scenario, trial, policy="teacher", overrides=OVERRIDES)
        finally:
            sys.executable = real_exe
        cpu = {}
        for name in ("sitl", "carrier", "child"):
            with contextlib.suppress(OSError, ValueError):
                cpu[name] = json.loads((folder / f"{name}.rusage.json").read_text())
        sitl = res.sitl
        comp_p99 = {r: (c.get("step_ms_p99")) for r, c in (("carrier", res.carrier), ("child", res.child))}
        rows.append(
            {
                "trial": trial,
                "success": res.success,
                "end_reason": sitl.get("end_reason"),
                "wall_s": round(res.wall_s, 2),
                "sitl_wall_s": sitl.get("wall_s"),
                "sim_time_s": sitl.get("sim_time_s"),
                "real_time_factor": sitl.get("real_time_factor"),
                "steps_per_wall_s": sitl.get("steps_per_wall_s"),
                "lockstep_timeouts": sitl.get("lockstep_timeouts"),
                "companion_step_ms_p99": comp_p99,
                "cpu_s_three_processes": round(_cpu_children_s() - cpu0, 2),
                "per_process": {
                    k: {"cpu_s": round(v["cpu_s"], 2), "wall_s": round(v["wall_s"], 2)} for k, v in cpu.items()
                },
                "companion_step_ms_median": {
                    r: c.get("step_ms_median") for r, c in (("carrier", res.carrier), ("child", res.child))
                },
                "companion_stopped": {r: c.get("stopped") for r, c in (("carrier", res.carrier), ("child", res.child))},
                "child_frames_read": res.child.get("frames_read"),
                "child_marker_detections": res.child.get("marker_detections"),
                "child_policy_steps": res.child.get("policy_steps"),
                "camera": sitl.get("camera"),
                "profiled": profiled,
            }
        )
    walls = [r["wall_s"] for r in rows]
    return {
        "scenario": scenario,
        "missions": rows,
        "success": sum(bool(r["success"]) for r in rows),
        "wall_s_total": round(sum(walls), 1),
        "wall_s_mean": round(sum(walls) / max(len(walls), 1), 2),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("bridge", "mission", "all"), default="all")
    ap.add_argument("--sim-s", type=float, default=30.0, help="(a) simulated seconds per bridge run")
    ap.add_argument("--missions", type=int, default=1, help="(b) full missions (trials K..K+N-1)")
    ap.add_argument("--first-trial", type=int, default=0, metavar="K", help="(b) the first mission trial")
    ap.add_argument("--scenario", default="near", help="(b) mission scenario")
    ap.add_argument("--out", type=Path, default=None, help="(b) folder for the missions' outputs (default: temp)")
    ap.add_argument("--profile", type=Path, default=None, help="write cProfile files into this folder")
    ap.add_argument("--scripted", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--base", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--camera-port", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scripted is not None:
        return scripted(args.base, args.scripted, args.camera_port)

    from skydock.bench import machine_info

    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"machine": machine_info(), "loadavg_start": _loadavg()}
    if args.part in ("bridge", "all"):
        report["bridge"] = [bench_bridge(args.sim_s, cam, args.profile) for cam in (False, True)]
    if args.part in ("mission", "all"):
        with contextlib.ExitStack() as stack:
            out = args.out or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bench_sitl_")))
            report["mission"] = bench_missions(args.missions, args.scenario, out, args.profile, args.first_trial)
    report["loadavg_end"] = _loadavg()
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
