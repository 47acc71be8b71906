"""Wall time of the main job ``skydock reproduce`` on built-in defaults; prints JSON.

Target (issue 3): under 2 minutes on the 2-core development machine. Runs the real
command in a temporary folder and reports its own phase timings.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "reproduce"
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "skydock.cli", "reproduce", "--out", str(out), "--quiet"],
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - t0
        report: dict[str, object] = {"benchmark": "reproduce", "returncode": proc.returncode, "wall_s": round(wall, 1)}
        if proc.returncode == 0:
            phases = json.loads((out / "reproduce.json").read_text())["timing"]
            metrics = json.loads((out / "metrics.json").read_text())
            report["phases_s"] = {k: round(v, 1) for k, v in phases.items()}
            report["success_rate"] = {k: v["success_rate"] for k, v in metrics["controllers"].items()}
            report["median_planar_error_m"] = {k: v["median_planar_error_m"] for k, v in metrics["controllers"].items()}
        else:
            report["stderr_tail"] = proc.stderr[-2000:]
        report["target_s"] = 120
        report["meets_target"] = proc.returncode == 0 and wall < 120
        print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
