"""End-to-end missions over UDP loopback: ``skydock sitl`` + two ``skydock companion`` processes; prints JSON.

Per scenario, ``--missions`` missions (trials 0..N-1 of the mission seed space) each run by
:func:`skydock.deploy.e2e.run_mission` in lockstep: success (both vehicles landed and disarmed, the
child seated, the safety invariants held, both nodes ended in LANDED), attempts, simulated and wall
time, the largest setpoint gap and the companions' control-step p99, and the forged-state check (peer
states used that the peer never sent). ``--parallel K`` runs K missions at once (each on its own
ports); ``--realtime`` runs the SITL on its real-time clock instead (target: setpoints never gap by
more than 0.5 s).

Targets (issue 13): >= 95 % mission success in both scenarios over 20 missions each, in < 10 min,
lockstep; with a real-time clock, setpoint gaps <= 0.5 s.

    .venv/bin/python benchmarks/bench_e2e.py [--missions 20 --scenarios near,translating --parallel 1
        --policy teacher --out runs/bench_e2e]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from skydock.bench import machine_info
from skydock.deploy.e2e import forged_states_used, run_mission
from skydock.evaluation.metrics import wilson_interval

TARGET_SUCCESS = 0.95
TARGET_WALL_S = 600.0
TARGET_GAP_S = 0.5
# the rendered-vision configuration the terminal phase flies with (docs/vision.md): AprilTag, final approach
VISION = ("vision.fiducial.family=apriltag", "autonomy.gate.final_approach_height_m=0.4")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=20)
    ap.add_argument("--scenarios", default="near,translating")
    ap.add_argument("--parallel", type=int, default=1)
    ap.add_argument("--policy", default="teacher", help="the child's terminal controller (companion --policy)")
    ap.add_argument("--first-trial", type=int, default=0)
    ap.add_argument("--realtime", action="store_true", help="the SITL's real-time clock instead of lockstep")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="extra KEY=VALUE for all")
    ap.add_argument("--out", default="runs/bench_e2e")
    ap.add_argument("--keep", action="store_true", help="keep every mission's folder (default: failures only)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = (*VISION, *args.overrides)
    load0 = os.getloadavg()
    start = time.monotonic()
    lock = threading.Lock()
    (out / "missions.jsonl").unlink(missing_ok=True)

    def one(job: tuple[str, int]) -> dict[str, Any]:
        scenario, trial = job
        folder = out / f"{scenario}_{trial:03d}"
        r = run_mission(folder, scenario, trial, policy=args.policy, overrides=overrides, lockstep=not args.realtime)
        row = r.row()
        row["forged_states_used"] = forged_states_used(folder)
        with lock, (out / "missions.jsonl").open("a") as f:  # each mission as it ends: a stopped run keeps them
            f.write(json.dumps(row, default=str) + "\n")
        if r.success and not args.keep:
            shutil.rmtree(folder, ignore_errors=True)
        return row

    jobs = [(s, args.first_trial + k) for s in args.scenarios.split(",") for k in range(args.missions)]
    with ThreadPoolExecutor(max_workers=max(1, args.parallel)) as pool:
        rows = list(pool.map(one, jobs))
    wall = time.monotonic() - start
    per: dict[str, Any] = {}
    for s in args.scenarios.split(","):
        rs = [r for r in rows if r["scenario"] == s]
        k = sum(bool(r["success"]) for r in rs)
        lo, hi = wilson_interval(k, len(rs))
        gaps = [r["setpoint_gap_max_s"] for r in rs if r["setpoint_gap_max_s"] is not None]
        per[s] = {
            "missions": len(rs),
            "success": k,
            "success_rate": k / len(rs) if rs else math.nan,
            "success_ci95": [lo, hi],
            "meets_95": bool(rs) and k / len(rs) >= TARGET_SUCCESS,
            "attempts_mean": sum(r["attempts"] or 0 for r in rs) / max(1, len(rs)),
            "wall_s_mean": sum(r["wall_s"] for r in rs) / max(1, len(rs)),
            "sim_s_mean": sum(r["sim_time_s"] or 0.0 for r in rs) / max(1, len(rs)),
            "setpoint_gap_max_s": max(gaps) if gaps else None,
            "forged_states_used": sum(
                r["forged_states_used"]["child"] + r["forged_states_used"]["carrier"] for r in rs
            ),
            "failures": [
                {k2: r[k2] for k2 in ("trial", "end_reason", "invariants_ok", "attempts", "child_final_phase")}
                for r in rs
                if not r["success"]
            ],
        }
    result = {
        "benchmark": "e2e_missions_over_udp",
        "mode": "realtime" if args.realtime else "lockstep",
        "policy": args.policy,
        "overrides": list(overrides),
        "parallel": args.parallel,
        "wall_s": round(wall, 1),
        "target_wall_s": TARGET_WALL_S,
        "meets_wall": wall < TARGET_WALL_S,
        "scenarios": per,
        "setpoint_gap_target_s": TARGET_GAP_S,
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg(),
        "machine": machine_info(),
    }
    (out / "bench_e2e.json").write_text(json.dumps(result, indent=2, default=str) + "\n")
    (out / "missions.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    print(json.dumps(result, default=str))


if __name__ == "__main__":
    main()
