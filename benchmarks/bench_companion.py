"""The companion's control step in a lockstep SITL mission, child and carrier, ONNX Runtime and numpy; prints JSON.

Each mission is :func:`skydock.deploy.e2e.run_mission` as the end-to-end tests run it (``skydock sitl
--lockstep`` and two ``skydock companion`` processes on UDP/TCP loopback, the camera stream and the radio
relay), with the companions *instrumented*: ``run_mission`` starts its processes with ``sys.executable``,
which this script points, for the duration of the call, at a one-line shell wrapper that runs this file
with ``--as-python``. There, ``-m skydock.cli companion ...`` runs the unchanged command with two subclasses
in place of :class:`~skydock.deploy.companion.Companion` and :class:`~skydock.deploy.companion.MarkerWorker`
(``-m skydock.cli sitl ...`` runs as it is); each node writes ``bench_timing.json`` beside its
``companion.json``.

Measured per node, over the whole mission and over the terminal phase (the child's phase TERMINAL: the
child's own, the carrier's view of it over the link):

* ``tick_ms``: the control step as the issue defines it, telemetry in to setpoint out: one
  :meth:`Companion.tick` that stepped (the HEARTBEAT check, the autopilot's and the link's pending
  messages parsed, the supervisor, estimator, safety gate, observation, policy, command mapping, the link
  state and the reports sent, the setpoint sent) -- wall time, ``time.perf_counter``;
* ``tick_cpu_ms``: the same tick in the control thread's CPU time (``time.thread_time``): what the code
  costs, without the time the thread waited for a core or for the GIL (the marker thread's);
* ``step_ms``: :meth:`Companion.step` alone (what ``companion.json``'s ``step_ms_*`` report);
* ``policy_ms``: the policy's ``act`` inside those steps (child; target < 0.1 ms);
* the marker detector's time per frame on its own thread (``MarkerWorker``; not part of the step), wall
  and thread CPU, all frames and those with a detection.

The policy's batch-1 inference is also timed alone, outside the mission (``--calls`` calls per runtime,
alternating rounds), for the same two runtimes. Runtimes: ``onnx`` -- the policy exported by ``skydock
export --onnx`` and run with ``--runtime onnx``; ``numpy`` -- the shipped ``.npz`` with ``--runtime numpy``.
The 1-minute load average is recorded at the start and the end: the machine is shared and every time here
is wall-clock (three processes share its cores with whatever else runs).

Targets (issue 13): step p99 < 5 ms (judged on ``tick_ms``, wall); ONNX policy inference < 0.1 ms per step
(judged on the isolated median, as ``bench_policy_runtime.py`` does; the in-mission ``policy_ms`` also holds
the time the marker thread kept the GIL). ``summary`` gathers the p99s; ``notes`` says when a node flew no
terminal phase (then only ``whole_mission`` is measured).

    .venv/bin/python benchmarks/bench_companion.py [--scenario near --trial 0 --runtimes onnx,numpy
        --policy ppo --out runs/bench_companion]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

TARGET_STEP_P99_MS = 5.0
TARGET_POLICY_MS = 0.1
TIMING_NAME = "bench_timing.json"
PROFILE_ENV = "SKYDOCK_BENCH_COMPANION_PROFILE"  # set: each node's control loop runs under cProfile (profile.pstats)
# the rendered-vision configuration the end-to-end missions fly the terminal phase with (benchmarks/bench_e2e.py)
VISION = ("vision.fiducial.family=apriltag", "autonomy.gate.final_approach_height_m=0.4")
# a node stops when its autopilot is silent for autopilot_timeout_s of *wall* time (3 s): on this shared 2-core
# machine a > 3 s scheduling stall once stopped the carrier's node mid-mission; a measuring run waits longer
MEASURING = ("deploy.companion.autopilot_timeout_s=15",)


# ---------------------------------------------------------------------------------------------- in the node


def _instrument() -> list[Any]:
    """Replace Companion and MarkerWorker in :mod:`skydock.deploy.companion` by timing subclasses; returns the
    list the nodes built register in."""
    import skydock.deploy.companion as comp
    from skydock.autonomy.mission import Phase

    nodes: list[Any] = []

    class TimedMarkerWorker(comp.MarkerWorker):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            self.frame_s: list[float] = []
            self.frame_cpu_s: list[float] = []
            self.frame_valid: list[bool] = []
            inner = self.detector.measure

            def measure(*args: Any, **kwargs: Any) -> Any:
                c0, t0 = time.thread_time(), time.perf_counter()
                m = inner(*args, **kwargs)
                self.frame_s.append(time.perf_counter() - t0)
                self.frame_cpu_s.append(time.thread_time() - c0)
                self.frame_valid.append(bool(m.valid))
                return m

            self.detector.measure = measure  # type: ignore[method-assign]

    class TimedCompanion(comp.Companion):
        def __init__(self, *a: Any, **k: Any) -> None:
            super().__init__(*a, **k)
            self.rows: list[tuple[float, float, float, float, int, float]] = []  # see timing()["columns"]
            self._policy_s = 0.0
            nodes.append(self)
            if self.policy is not None:
                inner = self.policy.act

                def act(obs: Any) -> Any:
                    t0 = time.perf_counter()
                    a = inner(obs)
                    self._policy_s += time.perf_counter() - t0
                    return a

                self.policy.act = act

        def tick(self) -> bool:
            n = self.stats.ticks
            self._policy_s = 0.0
            c0, t0 = time.thread_time(), time.perf_counter()
            stepped = super().tick()
            dt, cpu = time.perf_counter() - t0, time.thread_time() - c0
            if self.stats.ticks > n:  # a control step (not the hold stream before the position is known)
                phase = int(self.sup.phase_C[0]) if self.sup is not None else int(Phase.GROUND)
                t = self.mission_time_s()
                self.rows.append((t, dt, self.stats.step_wall_s[-1], self._policy_s, phase, cpu))
            return stepped

        def timing(self) -> dict[str, Any]:
            vision = self._vision
            return {
                "role": self.role,
                "t0_ms": self.t0_ms,  # autopilot time of the first control step (a late node starts late)
                "policy": type(self.policy).__name__ if self.policy is not None else None,
                "columns": ["t_s", "tick_s", "step_s", "policy_s", "phase_C", "tick_cpu_s"],
                "rows": self.rows,
                "marker_frame_s": getattr(vision, "frame_s", []),
                "marker_frame_cpu_s": getattr(vision, "frame_cpu_s", []),
                "marker_valid": getattr(vision, "frame_valid", []),
            }

    comp.Companion = TimedCompanion  # type: ignore[misc]
    comp.MarkerWorker = TimedMarkerWorker  # type: ignore[misc]
    return nodes


def as_python(argv: list[str]) -> int:
    """Stand in for ``python ARGV`` as run_mission calls it: ``-m skydock.cli COMMAND ...``."""
    if argv[:2] != ["-m", "skydock.cli"]:
        os.execv(sys.executable, [sys.executable, *argv])  # anything else: the real interpreter
    from skydock import cli

    args = argv[2:]
    if not args or args[0] != "companion":
        return cli.main(args)
    nodes = _instrument()
    out = Path(args[args.index("--out") + 1]) if "--out" in args else None
    if os.environ.get(PROFILE_ENV) and out is not None:  # the control loop's thread under cProfile
        import cProfile

        prof = cProfile.Profile()
        rc = prof.runcall(cli.main, args)
        out.mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(out / "profile.pstats"))
    else:
        rc = cli.main(args)
    if out is not None and nodes:
        out.mkdir(parents=True, exist_ok=True)
        (out / TIMING_NAME).write_text(json.dumps(nodes[-1].timing()) + "\n")
    return rc


# ---------------------------------------------------------------------------------------------- the report


def _ms(xs: Any) -> dict[str, Any]:
    a = np.asarray(xs, dtype=np.float64) * 1e3
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "median_ms": round(float(np.median(a)), 4),
        "p99_ms": round(float(np.percentile(a, 99)), 4),
        "max_ms": round(float(a.max()), 4),
        "mean_ms": round(float(a.mean()), 4),
    }


def summarise_node(timing: dict[str, Any]) -> dict[str, Any]:
    from skydock.autonomy.mission import Phase

    rows = np.asarray(timing["rows"], dtype=np.float64).reshape(-1, 6)
    terminal = rows[:, 4] == int(Phase.TERMINAL)
    out: dict[str, Any] = {"steps": int(rows.shape[0]), "terminal_steps": int(terminal.sum())}
    t0 = timing.get("t0_ms")
    out["first_step_autopilot_s"] = None if t0 is None else t0 * 1e-3
    for name, sel in (("whole_mission", np.ones(rows.shape[0], dtype=bool)), ("terminal", terminal)):
        part = rows[sel]
        d: dict[str, Any] = {"tick_ms": _ms(part[:, 1]), "tick_cpu_ms": _ms(part[:, 5]), "step_ms": _ms(part[:, 2])}
        if timing["policy"] is not None:
            d["policy_ms"] = _ms(part[part[:, 3] > 0, 3])
        tick_p99 = d["tick_ms"].get("p99_ms")
        d["meets_step_p99"] = tick_p99 is not None and tick_p99 < TARGET_STEP_P99_MS
        if part.shape[0]:
            worst = np.argsort(part[:, 1])[-3:][::-1]  # when the slowest steps happened (mission time)
            d["slowest"] = [{"t_s": round(float(part[k, 0]), 2), "tick_ms": round(float(part[k, 1]) * 1e3, 2),
                             "cpu_ms": round(float(part[k, 5]) * 1e3, 2)} for k in worst]  # fmt: skip
        out[name] = d
    if timing["policy"] is not None:
        out["policy"] = timing["policy"]
    if timing["marker_frame_s"]:
        fr, cpu = np.asarray(timing["marker_frame_s"]), np.asarray(timing["marker_frame_cpu_s"])
        valid = np.asarray(timing["marker_valid"], dtype=bool)
        out["marker_detector"] = {
            "frames": int(fr.size),
            "detections": int(valid.sum()),
            "per_frame": _ms(fr),
            "per_frame_cpu": _ms(cpu),
            "per_frame_with_detection": _ms(fr[valid]),
            "per_frame_with_detection_cpu": _ms(cpu[valid]),
        }
    return out


def isolated_policy(policy: str, onnx_path: Path, calls: int, rounds: int = 5) -> dict[str, Any]:
    """Batch-1 ``act`` alone, ONNX Runtime and numpy alternating, on verification observations."""
    from skydock.controllers.onnx_policy import load_runtime_policy
    from skydock.controllers.policy import SHIPPED_POLICIES, load_policy, shipped_policy_path
    from skydock.learning.onnx_export import verification_observations

    src = shipped_policy_path(policy) if policy in SHIPPED_POLICIES else Path(policy)
    numpy_policy = load_policy(src, name="ppo")
    runtimes = {"onnx": load_runtime_policy(onnx_path, "onnx"), "numpy": load_runtime_policy(src, "numpy")}
    obs = verification_observations(numpy_policy, max(calls, 1000), seed=0)
    rows = [obs[i % len(obs)][None, :].copy() for i in range(calls)]
    for r in rows[:500]:
        for p in runtimes.values():
            p.act(r)
    times: dict[str, list[float]] = {k: [] for k in runtimes}
    per = -(-calls // rounds)
    clock = time.perf_counter
    for k in range(rounds):
        for name, p in runtimes.items():
            for r in rows[k * per : (k + 1) * per]:
                t0 = clock()
                p.act(r)
                times[name].append(clock() - t0)
    diff = float(np.max(np.abs(runtimes["onnx"].act(obs).astype(np.float64) - runtimes["numpy"].act(obs))))
    out: dict[str, Any] = {name: _ms(ts) for name, ts in times.items()}
    out["onnx"]["meets_target"] = out["onnx"]["median_ms"] < TARGET_POLICY_MS  # as bench_policy_runtime judges it
    out["max_abs_action_diff"] = diff
    return out


def _wrapper(folder: Path) -> Path:
    """A shell script that runs this file with ``--as-python`` (run_mission's ``sys.executable`` for a while)."""
    path = folder / "python-bench"
    path.write_text(f'#!/bin/sh\nexec "{sys.executable}" "{Path(__file__).resolve()}" --as-python "$@"\n')
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def run_one(
    folder: Path, scenario: str, trial: int, policy_arg: str, runtime: str, overrides: tuple[str, ...], timeout_s: float
) -> dict[str, Any]:
    from skydock.deploy import e2e

    wrapper = _wrapper(folder.parent)
    real = sys.executable
    sys.executable = str(wrapper)  # run_mission's processes: python -> this file --as-python
    try:
        r = e2e.run_mission(
            folder, scenario, trial, policy=policy_arg, overrides=overrides, lockstep=True, timeout_s=timeout_s,
            child_args=("--runtime", runtime),
        )  # fmt: skip
    finally:
        sys.executable = real
    res: dict[str, Any] = {
        "mission": {
            "success": r.success,
            "end_reason": r.sitl.get("end_reason"),
            "sim_time_s": r.sitl.get("sim_time_s"),
            "wall_s": round(r.wall_s, 1),
            "attempts": r.child.get("attempts"),
            "child_final_phase": r.child.get("final_phase"),
            "carrier_final_phase": r.carrier.get("final_phase"),
            "lockstep_timeouts": r.sitl.get("lockstep_timeouts"),
            "returncodes": r.returncodes,
            "notes": r.notes,
        }
    }
    for role in ("child", "carrier"):
        p = folder / role / TIMING_NAME
        if p.is_file():
            res[role] = summarise_node(json.loads(p.read_text()))
        else:
            res[role] = {"error": f"no {TIMING_NAME} (see {folder / (role + '.log')})"}
        res[role]["companion_json_step_ms_p99"] = (r.child if role == "child" else r.carrier).get("step_ms_p99")
    return res


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--as-python":
        sys.exit(as_python(sys.argv[2:]))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="near", choices=("near", "translating"))
    ap.add_argument("--trial", type=int, default=0)
    ap.add_argument("--policy", default="ppo", help="shipped policy name or .npz file (exported to ONNX here)")
    ap.add_argument("--runtimes", default="onnx,numpy", help="comma separated: onnx, numpy")
    ap.add_argument("--calls", type=int, default=10_000, help="isolated batch-1 policy calls per runtime")
    ap.add_argument("--timeout-s", type=float, default=900.0, help="wall limit per mission")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="extra KEY=VALUE for all")
    ap.add_argument("--out", default="runs/bench_companion")
    ap.add_argument("--keep", action="store_true", help="keep the missions' folders")
    ap.add_argument("--profile", action="store_true", help="cProfile each node's loop (profile.pstats; implies --keep)")
    args = ap.parse_args()
    if args.profile:
        os.environ[PROFILE_ENV] = "1"  # run_mission passes the environment on
        args.keep = True
    from skydock.bench import machine_info

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    start = time.monotonic()
    onnx_path = out / "policy.onnx"
    export = [sys.executable, "-m", "skydock.cli", "export", "--policy", args.policy, "--onnx", str(onnx_path)]
    subprocess.run([*export, "--force"], check=True, stdout=subprocess.DEVNULL)
    from skydock.controllers.policy import SHIPPED_POLICIES

    overrides = (*VISION, *MEASURING, *args.overrides)
    runs: dict[str, Any] = {}
    for runtime in [r.strip() for r in args.runtimes.split(",") if r.strip()]:
        if runtime not in ("onnx", "numpy"):
            raise SystemExit(f"bench_companion: unknown runtime {runtime!r} (onnx, numpy)")
        policy_arg = str(onnx_path.resolve()) if runtime == "onnx" else args.policy
        folder = out / f"{args.scenario}_{args.trial:03d}_{runtime}"
        shutil.rmtree(folder, ignore_errors=True)
        runs[runtime] = run_one(folder, args.scenario, args.trial, policy_arg, runtime, overrides, args.timeout_s)
        runs[runtime]["policy_file"] = policy_arg
        runs[runtime]["loadavg_after"] = os.getloadavg()
        if not args.keep and runs[runtime]["mission"]["success"]:
            shutil.rmtree(folder, ignore_errors=True)
    src_policy = args.policy if args.policy in SHIPPED_POLICIES else str(Path(args.policy))
    isolated = isolated_policy(src_policy, onnx_path, args.calls)
    summary: dict[str, Any] = {}
    notes: list[str] = []
    for runtime, r in runs.items():
        for role in ("child", "carrier"):
            node = r.get(role, {})
            for part in ("whole_mission", "terminal"):
                d = node.get(part, {})
                summary[f"{runtime}.{role}.{part}"] = {
                    "tick_p99_ms": d.get("tick_ms", {}).get("p99_ms"),
                    "tick_cpu_p99_ms": d.get("tick_cpu_ms", {}).get("p99_ms"),
                    "policy_median_ms": d.get("policy_ms", {}).get("median_ms"),
                    "meets_step_p99": d.get("meets_step_p99"),
                }
            if node.get("terminal_steps") == 0:
                notes.append(f"{runtime}: the {role} flew no terminal phase ({r['mission']})")
    result = {
        "benchmark": "companion_step",
        "scenario": args.scenario,
        "trial": args.trial,
        "overrides": list(overrides),
        "target_step_p99_ms": TARGET_STEP_P99_MS,
        "target_policy_ms": TARGET_POLICY_MS,
        "step_measured": "Companion.tick that stepped: telemetry + link parsed, supervisor, estimator, gate, "
        "policy, setpoint sent (wall clock)",
        "summary": summary,
        "policy_isolated_meets_target": isolated["onnx"]["meets_target"],
        "notes": notes,
        "runs": runs,
        "policy_isolated": isolated,
        "wall_s": round(time.monotonic() - start, 1),
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg(),
        "machine": machine_info(),
    }
    (out / "bench_companion.json").write_text(json.dumps(result, indent=2, default=str) + "\n")
    print(json.dumps(result, default=str))


if __name__ == "__main__":
    main()
