"""Resumable, identity-stable evaluation campaigns (terminal world, a few episodes).

* ``--batch`` changes nothing in the results: episode ``e`` is defined by (seed, e) alone;
* a run killed (SIGKILL) at random points and continued with ``--resume`` writes the same
  ``metrics.json`` and ``episodes.csv``, byte for byte, as an uninterrupted run;
* a run into a folder holding another campaign, or a partial one without ``--resume``, is
  refused with one error line; ``--force`` starts over.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.controllers.registry import make_controller
from skydock.evaluation.campaign import evaluate_controllers

# 5 s episodes: every batch ends within 100 control steps
SETS = ["--set", "episode.time_limit_s=5"]
RESULT_FILES = ("metrics.json", "episodes.csv")
SKYDOCK = [sys.executable, "-c", "import sys; from skydock.cli import main; sys.exit(main())"]


def _cmd(out: Path, *extra: str, batch: int = 3, episodes: int = 12) -> list[str]:
    return [
        *SKYDOCK, "evaluate", "--controllers", "pd,teacher", "--world", "terminal",
        "--episodes", str(episodes), "--batch", str(batch), "--seed", "3", "--traces", "2", "--out", str(out),
        "--quiet", *SETS, *extra,
    ]  # fmt: skip


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "SKYDOCK_PROGRESS": "0"}
    return subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)


def _results(out: Path) -> dict[str, bytes]:
    return {f: (out / f).read_bytes() for f in RESULT_FILES}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("eval_ref") / "run"
    r = _run(_cmd(out))
    assert r.returncode == 0, r.stderr
    return _results(out)


def test_results_do_not_depend_on_the_batch() -> None:
    """Every controller (the learned policy too) gives each episode the same result in batches of 3 or 10."""
    cfg = with_overrides(SkydockConfig(), {"episode.time_limit_s": 8.0})
    ctrls = [make_controller(n, cfg) for n in ("ppo", "pd", "teacher")]
    runs = [evaluate_controllers(ctrls, cfg, episodes=10, seed=9, batch=b) for b in (3, 10)]
    for name in ("ppo", "pd", "teacher"):
        ref = runs[-1][name]
        for tables in runs[:-1]:
            t = tables[name]
            for k in ref:
                if k in ("batch", "row"):
                    continue
                np.testing.assert_array_equal(t[k], ref[k], err_msg=f"{name}.{k}")
    # the campaign is not trivially constant: episodes differ from each other
    assert len(set(runs[0]["teacher"]["initial_radius_m"].tolist())) == 10


@pytest.mark.slow
def test_cli_results_do_not_depend_on_the_batch(tmp_path: Path, reference: dict[str, bytes]) -> None:
    out = tmp_path / "b7"
    r = _run(_cmd(out, batch=7))
    assert r.returncode == 0, r.stderr
    assert (out / "episodes.csv").read_bytes() == reference["episodes.csv"]
    a, b = json.loads(reference["metrics.json"]), json.loads((out / "metrics.json").read_text())
    for m in (a, b):
        m.pop("batch"), m.pop("batch_sizes")
    assert a == b


def _kill_when(args: list[str], out: Path, shards: int, extra_s: float) -> bool:
    """Start ``args``; SIGKILL it once ``shards`` shard files exist plus ``extra_s``. True if it was killed."""
    env = {**os.environ, "SKYDOCK_PROGRESS": "0"}
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        t_end = time.monotonic() + 120
        while p.poll() is None and time.monotonic() < t_end:
            if len(list((out / "shards").glob("*.npz"))) >= shards:
                time.sleep(extra_s)
                break
            time.sleep(0.01)
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            p.wait(timeout=30)
            return True
        return False
    finally:
        if p.poll() is None:  # pragma: no cover - cleanup on test failure
            p.kill()
            p.wait()


def test_killed_and_resumed_run_gives_the_same_bytes(tmp_path: Path, reference: dict[str, bytes]) -> None:
    """Two SIGKILLs at seeded random points (after a random number of completed shards, plus a random
    delay), each followed by --resume; the final files equal an uninterrupted run's."""
    rng = np.random.default_rng(20261215)
    out = tmp_path / "run"
    killed = 0
    for _ in range(2):
        shards = int(rng.integers(1, 8))  # of 8 (2 controllers x 4 batches)
        args = _cmd(out, "--resume") if (out / "campaign.json").exists() else _cmd(out)
        killed += _kill_when(args, out, shards, float(rng.uniform(0.0, 0.3)))
    assert killed >= 1  # at least one run was interrupted part-way
    assert not (out / "metrics.json").exists() or killed < 2
    r = _run(_cmd(out, "--resume"))
    assert r.returncode == 0, r.stderr
    assert _results(out) == reference
    timing = json.loads((out / "timing.json").read_text())
    assert timing["resumed_units"] >= 1
    assert json.loads((out / "campaign.json").read_text())["complete"] is True


def test_foreign_or_partial_campaign_is_refused_and_force_starts_over(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _kill_when(_cmd(out), out, 2, 0.0)  # a partial campaign
    # the same campaign without --resume
    r = _run(_cmd(out))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "partial run" in r.stderr and "--resume" in r.stderr
    # another campaign (different seed / episode count): refused, naming what differs, even with --resume
    for extra, what in ((["--seed", "4"], "seed 3 vs 4"), (["--episodes", "9"], "episodes 12 vs 9")):
        args = _cmd(out, "--resume") + extra
        r = _run(args)
        assert r.returncode == 2, r.stderr
        assert r.stderr.startswith("skydock: error:") and r.stderr.count("\n") == 1
        assert "another evaluate campaign" in r.stderr and what in r.stderr
    # --force: the old shards are gone, the new campaign runs from scratch
    r = _run(_cmd(out, "--force", "--seed", "4", episodes=5))
    assert r.returncode == 0, r.stderr
    manifest = json.loads((out / "campaign.json").read_text())
    assert manifest["identity"]["seed"] == 4 and manifest["complete"]
    assert sorted(p.name for p in (out / "shards").iterdir()) == [
        "pd-batch000000.npz",
        "pd-batch000001.npz",
        "teacher-batch000000.npz",
        "teacher-batch000001.npz",
    ]
    assert json.loads((out / "timing.json").read_text())["resumed_units"] == 0
