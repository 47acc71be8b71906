"""Terminal-simulator throughput at 128 and 4096 environments; prints JSON.

Targets (issue 2): >= 300,000 env-steps/s at 128 envs and >= 2,000,000 at 4,096 envs on
the 2-core development machine. Same measurement as ``skydock bench``.
"""

from __future__ import annotations

import argparse
import json

from skydock.bench import run_terminal_bench
from skydock.config import SkydockConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=1.0, help="length of each timed window (s)")
    args = ap.parse_args()
    print(json.dumps(run_terminal_bench(SkydockConfig(), seconds=args.seconds), indent=2))


if __name__ == "__main__":
    main()
