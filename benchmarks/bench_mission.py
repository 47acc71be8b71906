"""Mission campaign: wall time and peak memory of ``skydock mission``; prints JSON.

Default: runs ``skydock mission --scenario all --trials 100`` (the issue's case) in a child
process and reports its wall time and peak resident memory (``getrusage(RUSAGE_CHILDREN)``,
the child's high-water mark). Target (issue 11): under 1.5 GB peak for 100 missions per
condition (it was 3.8 GB when every trace was held until the end of the campaign).

``--stages``: instead, the time per mission of simulation, ULog writing and log analysis,
measured in this process (for planning campaign sizes).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from skydock.bench import machine_info


def campaign(scenario: str, trials: int, batch: int | None, extra: list[str]) -> dict[str, Any]:
    """Run the campaign in a child process; its wall time, peak RSS and results."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [
            sys.executable, "-c", "import sys; from skydock.cli import main; sys.exit(main())", "mission",
            "--scenario", scenario, "--trials", str(trials), "--out", str(out), "--quiet", *extra,
        ]  # fmt: skip
        if batch is not None:
            cmd += ["--set", f"mission.batch={batch}"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "SKYDOCK_PROGRESS": "0"})
        wall = time.perf_counter() - t0
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB on Linux: the largest child
        if r.returncode != 0:
            raise SystemExit(f"bench_mission: skydock mission failed ({r.returncode}): {r.stderr.strip()}")
        metrics = json.loads((out / "metrics.json").read_text())
    conditions = metrics if scenario == "all" else {scenario: metrics}
    n = sum(int(m["trials"]) for m in conditions.values())
    return {
        "command": " ".join(cmd[3:]).replace(str(out), "OUT"),
        "missions": n,
        "wall_s": wall,
        "wall_s_per_mission": wall / n,
        "peak_rss_mb": peak_kb / 1024.0,
        "peak_rss_is_this_child": peak_kb > before,
        "target_peak_rss_mb": 1536.0,
        "successes": {k: m["successes"] for k, m in conditions.items()},
    }


def stages(scenario: str, missions: int, batch: int) -> dict[str, Any]:
    """Simulation, ULog writing and log analysis time per mission, in this process."""
    from skydock.config import load_config
    from skydock.controllers.registry import make_controller
    from skydock.mission.campaign import simulate_missions
    from skydock.mission.ulog_export import analyze_mission_logs, write_mission_logs

    cfg = load_config(None, [f"mission.batch={batch}"])
    ctrl = make_controller("ppo", cfg)
    simulate_missions(cfg, scenario, 1, 99, ctrl)  # JIT warm-up
    t0 = time.perf_counter()
    traces = simulate_missions(cfg, scenario, missions, 0, ctrl)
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
    return {
        "missions": n,
        "batch": batch,
        "simulated_mission_s_mean": sim_s / n,
        "simulate_wall_s": t_sim,
        "simulated_s_per_wall_s": sim_s / t_sim,
        "write_logs_s_per_mission": t_write / n,
        "analyze_logs_s_per_mission": t_analyze / n,
        "total_s_per_mission": (t_sim + t_write + t_analyze) / n,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="all", help="near, translating or all (default all)")
    ap.add_argument("--trials", type=int, default=100, help="missions per condition (default 100)")
    ap.add_argument("--batch", type=int, default=None, help="mission.batch (default: the config's)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="config override for the run")
    ap.add_argument("--stages", action="store_true", help="time per mission of each stage instead (in-process)")
    args = ap.parse_args()
    out: dict[str, Any] = {"benchmark": "mission_campaign", "machine": machine_info(), "scenario": args.scenario}
    if args.stages:
        scenario = "near" if args.scenario == "all" else args.scenario
        out.update(stages(scenario, args.trials, args.batch or 50))
    else:
        extra = [a for o in args.overrides for a in ("--set", o)]
        out.update(campaign(args.scenario, args.trials, args.batch, extra))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
