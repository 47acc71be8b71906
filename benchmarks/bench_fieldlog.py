"""Benchmark: ``skydock logs analyze`` on a synthetic pair of 20-minute PX4 logs (target < 10 s).

The pair is written with skydock's ULog writer at PX4-like rates (GNSS 10 Hz, attitude and
thrust 100 Hz, magnetometer and local position 50 Hz, range 20 Hz, land detector 1 Hz):
about 0.5 M messages and 30-40 MB per log. Timed end to end as a user runs it -- a fresh
``python -m skydock.cli logs analyze CARRIER CHILD --out DIR --force`` process, imports and
figures included -- median of ``--repeats`` runs; an in-process breakdown (read, analysis,
outputs) is given too. Prints one JSON object.

    .venv/bin/python benchmarks/bench_fieldlog.py [--repeats 3] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.synthetic import SyntheticTrial, expected, write_pair

TRIAL_20_MIN = SyntheticTrial(
    duration_s=1200.0,
    takeoff_s=30.0,
    release_s=120.0,
    independent_flight_s=900.0,
    child_log_start_s=-20.0,
    gps_hz=10.0,
    attitude_hz=100.0,
    thrust_hz=100.0,
    mag_hz=50.0,
    local_hz=50.0,
    range_hz=20.0,
    seed=2024,
)


def _count_messages(path: Path) -> int:
    """Number of data messages (a walk over the message headers)."""
    data = path.read_bytes()
    pos, n = 16, 0
    unpack = struct.Struct("<HB").unpack_from
    while pos + 3 <= len(data):
        size, typ = unpack(data, pos)
        n += typ == ord("D")
        pos += 3 + size
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--keep", metavar="DIR", help="keep the logs and outputs in DIR")
    args = ap.parse_args()
    tmp_ctx = tempfile.TemporaryDirectory(prefix="bench_fieldlog_")
    root = Path(args.keep) if args.keep else Path(tmp_ctx.name)
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    carrier, child = write_pair(TRIAL_20_MIN, root / "logs")
    gen_s = time.perf_counter() - t0
    out = root / "out"

    wall: list[float] = []
    env = dict(os.environ, MPLBACKEND="Agg")
    for _ in range(max(1, args.repeats)):
        t0 = time.perf_counter()
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "skydock.cli",
                "logs",
                "analyze",
                str(carrier),
                str(child),
                "--out",
                str(out),
                "--force",
            ],
            capture_output=True,
            text=True,
            env=env,
            check=False,
        )
        wall.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            print(json.dumps({"benchmark": "fieldlog_analyze_pair_20min", "error": proc.stderr.strip()}))
            return 1

    # in-process breakdown (modules already imported after the first phase)
    from skydock.fieldlog.analysis import analyze, write_outputs
    from skydock.fieldlog.reader import read_log

    cfg = FieldLogConfig()
    t0 = time.perf_counter()
    read_log(carrier, "carrier", cfg)
    read_log(child, "child", cfg)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = analyze(carrier, child, cfg)
    t_analyze = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_outputs(res, root / "out_inproc", figures=True)
    t_out = time.perf_counter() - t0

    truth = expected(TRIAL_20_MIN)
    metrics = json.loads((out / "metrics.json").read_text())
    events = {e["kind"]: round(e["t_s"], 2) for e in metrics["events"]}
    result = {
        "benchmark": "fieldlog_analyze_pair_20min",
        "seconds": round(statistics.median(wall), 3),
        "target_s": 10,
        "passed": statistics.median(wall) < 10.0,
        "runs_s": [round(w, 3) for w in wall],
        "measured": "fresh 'skydock logs analyze' process incl. imports, both figures, metrics.json, report.md",
        "in_process_s": {
            "read_both_logs": round(t_read, 3),
            "analyze": round(t_analyze, 3),
            "outputs_with_figures": round(t_out, 3),
        },
        "logs": {
            "duration_s": TRIAL_20_MIN.duration_s,
            "carrier_mb": round(carrier.stat().st_size / 1e6, 1),
            "child_mb": round(child.stat().st_size / 1e6, 1),
            "carrier_messages": _count_messages(carrier),
            "child_messages": _count_messages(child),
            "generation_s": round(gen_s, 2),
        },
        "events_t_s": events,
        "truth_t_s": {"release": truth["release_s"], "docking": truth["docking_s"]},
        "independent_flight_s": metrics["metrics"]["independent_flight_s"],
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
    }
    print(json.dumps(result))
    tmp_ctx.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
