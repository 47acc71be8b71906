"""MuJoCo rigid-body world throughput with 128 environments; prints JSON.

The world's shards stepped serially (``--threads`` 1) and in parallel threads (2), timed in
interleaved rounds of one run, with the ratio; and the raw ``mj_step`` rate of the same
shard models (serial and threaded) as the reference. The machine may be shared and noisy:
compare the ratios of one run.

Targets (issue 5): >= 20,000 control steps/s (20 Hz control, 4 ms physics, two vehicles
with contact) and >= 40 % of the raw serial ``mj_step`` rate of the same models measured in
the same run.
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
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts, the first is the base")
    ap.add_argument("--rounds", type=int, default=4, help="interleaved timing rounds")
    args = ap.parse_args()
    r = rigid_throughput(
        args.envs, SkydockConfig(), seconds=args.seconds, threads=tuple(args.threads), rounds=args.rounds
    )
    print(json.dumps({"benchmark": "rigid_world", "machine": machine_info(), **r}, indent=2))


if __name__ == "__main__":
    main()
