"""Mission trials defined by (campaign seed, index) alone; ``mission --resume``, ``--force`` and ``--trial K``.

Missions are cut short (``mission.time_limit_s``) to keep the tests small; a trial's identity
does not depend on how long it flies.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.controllers.registry import make_controller
from skydock.mission.campaign import simulate_missions
from skydock.mission.trace import MissionTrace, VehicleTrace

SKYDOCK = [sys.executable, "-c", "import sys; from skydock.cli import main; sys.exit(main())"]


def _equal(a: MissionTrace, b: MissionTrace) -> None:
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    for va, vb in ((a.carrier, b.carrier), (a.child, b.child)):
        for f in fields(VehicleTrace):
            x, y = getattr(va, f.name), getattr(vb, f.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=f.name)
    assert set(a.flags) == set(b.flags)
    for k in a.flags:
        np.testing.assert_array_equal(a.flags[k], b.flags[k], err_msg=k)
    assert a.transitions == b.transitions
    assert a.meta == b.meta


def test_a_trial_does_not_depend_on_the_campaign_size() -> None:
    """Trial 0 and trial 2 of a 3-trial campaign equal trial 0 of a 1-trial one and trial 2 simulated alone
    (bit for bit, 25 s of flight each: take-off, climb and the start of the sortie)."""
    cfg = with_overrides(SkydockConfig(), {"mission.time_limit_s": 25.0})
    ctrl = make_controller("ppo", cfg)
    three = simulate_missions(cfg, "near", 3, seed=4, controller=ctrl)
    (first,) = simulate_missions(cfg, "near", 1, seed=4, controller=ctrl)
    (alone,) = simulate_missions(cfg, "near", [2], seed=4, controller=ctrl)
    assert [t.meta["trial"] for t in three] == [0, 1, 2]
    _equal(three[0], first)
    _equal(three[2], alone)
    # the trials are different missions (different routes and noise), and another seed changes them
    assert three[0].meta["route_bearing_deg"] != three[2].meta["route_bearing_deg"]
    (other,) = simulate_missions(cfg, "near", 1, seed=5, controller=ctrl)
    assert other.meta["route_bearing_deg"] != first.meta["route_bearing_deg"]


def _cmd(out: Path, *extra: str, trials: int = 4) -> list[str]:
    return [
        *SKYDOCK, "mission", "--scenario", "near", "--trials", str(trials), "--seed", "1", "--out", str(out),
        "--quiet", "--set", "mission.time_limit_s=20", "--set", "mission.batch=2", *extra,
    ]  # fmt: skip


def _env() -> dict[str, str]:
    return {**os.environ, "SKYDOCK_PROGRESS": "0"}


def _kill_after_shards(args: list[str], out: Path, shards: int, extra_s: float) -> bool:
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env())
    t_end = time.monotonic() + 300
    while p.poll() is None and time.monotonic() < t_end and len(list((out / "shards").glob("*.json"))) < shards:
        time.sleep(0.02)
    time.sleep(extra_s)
    killed = p.poll() is None
    if killed:
        p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    return killed


@pytest.mark.slow
def test_killed_mission_campaign_resumes_to_the_same_bytes_and_force_leaves_no_stale_logs(tmp_path: Path) -> None:
    ref = tmp_path / "ref"
    r = subprocess.run(_cmd(ref), capture_output=True, text=True, timeout=600, env=_env())
    assert r.returncode == 0, r.stderr
    out = tmp_path / "run"
    rng = np.random.default_rng(11)
    assert _kill_after_shards(_cmd(out), out, 1, float(rng.uniform(0.0, 2.0)))  # killed in the second batch
    r = subprocess.run(_cmd(out, "--resume"), capture_output=True, text=True, timeout=600, env=_env())
    assert r.returncode == 0, r.stderr
    for f in ("metrics.json", "results.csv", "report.md"):
        assert (out / f).read_bytes() == (ref / f).read_bytes(), f
    for k in range(4):
        for log in ("carrier.ulg", "child.ulg"):
            name = f"logs/trial{k:04d}/{log}"
            assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert json.loads((out / "timing.json").read_text())["resumed_trials"] == 2

    # the case: a killed larger campaign, then a smaller one into the same folder
    big = tmp_path / "big"
    assert _kill_after_shards(_cmd(big), big, 1, 0.5)
    r = subprocess.run(_cmd(big, trials=2), capture_output=True, text=True, timeout=600, env=_env())
    assert r.returncode == 2 and "different trials 4 vs 2" in r.stderr and r.stderr.count("\n") == 1
    r = subprocess.run(_cmd(big, "--force", trials=2), capture_output=True, text=True, timeout=600, env=_env())
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (big / "logs").iterdir()) == ["trial0000", "trial0001"]
    summ = tmp_path / "summary"
    r = subprocess.run(
        [*SKYDOCK, "logs", "summarize", str(big / "logs"), "--out", str(summ), "--no-figures"],
        capture_output=True,
        text=True,
        timeout=600,
        env=_env(),
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((summ / "summary.json").read_text())
    counted = sum(len(c["trials"]) for c in s["conditions"])
    assert counted == 2 == json.loads((big / "metrics.json").read_text())["trials"]


@pytest.mark.slow
def test_mission_trial_k_alone_writes_the_same_logs(tmp_path: Path) -> None:
    """``mission --trial 3`` re-runs exactly trial 3 of the campaign: the same ULog bytes."""
    ref = tmp_path / "ref"
    r = subprocess.run(_cmd(ref), capture_output=True, text=True, timeout=600, env=_env())
    assert r.returncode == 0, r.stderr
    one = tmp_path / "one"
    args = [a for a in _cmd(one) if a not in ("--trials", "4")] + ["--trial", "3"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600, env=_env())
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (one / "logs").iterdir()) == ["trial0003"]
    for log in ("carrier.ulg", "child.ulg"):
        assert (one / "logs/trial0003" / log).read_bytes() == (ref / "logs/trial0003" / log).read_bytes()
    m1, mr = json.loads((one / "metrics.json").read_text()), json.loads((ref / "metrics.json").read_text())
    assert m1["missions"] == [m for m in mr["missions"] if m["trial"] == 3]
