"""Wall time of the main job ``skydock reproduce`` on built-in defaults; prints JSON.

Target (issue 10): under 3 minutes on an idle 2-core machine, the whole report included, with
training, PD tuning and evaluation in MuJoCo. Runs the real command in a temporary folder and
reports its own phase timings, the headline results, and, measured in the same run, the raw
``mj_step`` rate of a 128-pair rigid-world shard set and the load average, so that runs on
machines of different speed (or shared ones) can be compared.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def raw_mujoco_rate(seconds: float = 2.0) -> float:
    """Control steps/s of bare ``mj_step`` on the rigid world's shard models (128 pairs, serial), in their state."""
    import numpy as np

    from skydock.bench import raw_mj_step_rate
    from skydock.config import SkydockConfig
    from skydock.sim.rigid.world import RigidRecoveryWorld

    world = RigidRecoveryWorld(128, SkydockConfig(), seed=1)
    for _ in range(5):
        world.step(np.zeros((128, 3)))
    try:
        return raw_mj_step_rate(world, seconds)
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--target-s", type=float, default=180.0)
    ap.add_argument("args", nargs="*", help="extra arguments for skydock reproduce (after --)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    raw = raw_mujoco_rate()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "reproduce"
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "skydock.cli", "reproduce", "--out", str(out), "--quiet", *args.args],
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - t0
        report: dict[str, object] = {
            "benchmark": "reproduce",
            "returncode": proc.returncode,
            "wall_s": round(wall, 1),
            "raw_mj_step_control_steps_per_s_128_pairs": round(raw),
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in os.getloadavg()],
            "cpus": os.cpu_count(),
        }
        if proc.returncode == 0:
            phases = json.loads((out / "reproduce.json").read_text())["timing"]
            metrics = json.loads((out / "metrics.json").read_text())
            report["phases_s"] = {k: round(v, 1) for k, v in phases.items()}
            report["world"] = metrics["world"]
            ctrl = metrics["controllers"]
            report["success_rate"] = {k: v["success_rate"] for k, v in ctrl.items()}
            report["median_planar_error_m"] = {k: v["median_planar_error_m"] for k, v in ctrl.items()}
            report["unsafe_contacts"] = {k: v["unsafe_contacts"] for k, v in ctrl.items()}
            report["paper_targets"] = {t["key"]: t["verdict"] for t in metrics["paper_targets"]}
        else:
            report["stderr_tail"] = proc.stderr[-2000:]
        report["target_s"] = args.target_s
        report["meets_target"] = proc.returncode == 0 and wall < args.target_s
        print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
