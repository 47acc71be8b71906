"""Mission campaign timing: simulation, ULog writing and log analysis per mission; prints JSON.

No target in the issue; measured so that campaign sizes can be planned (``skydock mission``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from skydock.bench import machine_info
from skydock.config import load_config
from skydock.controllers.registry import make_controller
from skydock.mission.campaign import simulate_missions
from skydock.mission.ulog_export import analyze_mission_logs, write_mission_logs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="near")
    ap.add_argument("--missions", type=int, default=50)
    ap.add_argument("--batch", type=int, default=50)
    args = ap.parse_args()
    cfg = load_config(None, [f"mission.batch={args.batch}"])
    ctrl = make_controller("ppo", cfg)
    simulate_missions(cfg, args.scenario, 1, 99, ctrl)  # JIT warm-up
    t0 = time.perf_counter()
    traces = simulate_missions(cfg, args.scenario, args.missions, 0, ctrl)
    t_sim = time.perf_counter() - t0
    sim_s = sum(float(tr.t_s[-1]) for tr in traces)
    with tempfile.TemporaryDirectory() as tmp:
        t1 = time.perf_counter()
        paths = [write_mission_logs(tr, Path(tmp), stem=f"t{i:04d}") for i, tr in enumerate(traces)]
        t_write = time.perf_counter() - t1
        t2 = time.perf_counter()
        for c, k in paths:
            analyze_mission_logs(c, k, cfg.fieldlog)
        t_analyze = time.perf_counter() - t2
    n = len(traces)
    print(
        json.dumps(
            {
                "benchmark": "mission_campaign",
                "machine": machine_info(),
                "scenario": args.scenario,
                "missions": n,
                "batch": args.batch,
                "simulated_mission_s_mean": sim_s / n,
                "simulate_wall_s": t_sim,
                "simulated_s_per_wall_s": sim_s / t_sim,
                "write_logs_s_per_mission": t_write / n,
                "analyze_logs_s_per_mission": t_analyze / n,
                "total_s_per_mission": (t_sim + t_write + t_analyze) / n,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
