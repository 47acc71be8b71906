"""MuJoCo rigid-body world throughput with 128 environments; prints JSON.

Targets (issue 5): >= 20,000 control steps/s (20 Hz control, 4 ms physics, two vehicles
with contact) and >= 40 % of the raw ``mj_step`` rate of the same model measured in the
same run.
"""

from __future__ import annotations

import argparse
import json

from skydock.bench import machine_info, rigid_throughput
from skydock.config import SkydockConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--envs", type=int, default=128)
    args = ap.parse_args()
    r = rigid_throughput(args.envs, SkydockConfig(), seconds=args.seconds)
    print(json.dumps({"benchmark": "rigid_world", "machine": machine_info(), **r}, indent=2))


if __name__ == "__main__":
    main()
