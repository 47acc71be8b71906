"""``skydock sweep --resume``: a sweep killed at a seeded random point and resumed gives the same bytes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SKYDOCK = [sys.executable, "-c", "import sys; from skydock.cli import main; sys.exit(main())"]
RESULT_FILES = ("metrics.json", "sweep.csv", "report.md")


def _cmd(out: Path, *extra: str) -> list[str]:
    return [
        *SKYDOCK, "sweep", "--out", str(out), "--controllers", "teacher,pd", "--episodes", "4", "--seed", "2",
        "--param", "dropout=0,0.45", "--param", "blend=true", "--set", "episode.time_limit_s=3",
        "--quiet", *extra,
    ]  # fmt: skip


def _env() -> dict[str, str]:
    return {**os.environ, "SKYDOCK_PROGRESS": "0"}


def test_killed_sweep_resumes_to_the_same_bytes(tmp_path: Path) -> None:
    ref = tmp_path / "ref"
    r = subprocess.run(_cmd(ref), capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0, r.stderr
    out = tmp_path / "run"
    rng = np.random.default_rng(7)
    need = int(rng.integers(1, 3))  # completed points (of 3) before the kill
    p = subprocess.Popen(_cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env())
    t_end = time.monotonic() + 200
    while p.poll() is None and time.monotonic() < t_end and len(list((out / "shards").glob("*.json"))) < need:
        time.sleep(0.01)
    time.sleep(float(rng.uniform(0.0, 0.2)))
    killed = p.poll() is None
    if killed:
        p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert killed and not (out / "metrics.json").exists()
    # without --resume: refused (a partial run of the same sweep)
    r = subprocess.run(_cmd(out), capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 2 and "partial run" in r.stderr and r.stderr.count("\n") == 1
    r = subprocess.run(_cmd(out, "--resume"), capture_output=True, text=True, timeout=300, env=_env())
    assert r.returncode == 0, r.stderr
    for f in RESULT_FILES:
        assert (out / f).read_bytes() == (ref / f).read_bytes(), f
    assert json.loads((out / "timing.json").read_text())["resumed_points"] >= need
