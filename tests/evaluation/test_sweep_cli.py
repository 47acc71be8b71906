"""``skydock sweep``: the run folder end to end, and one-line errors with exit code 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from skydock.cli import main
from skydock.commands.sweep import run_sweep_to_dir
from skydock.config import SkydockConfig, load_config
from skydock.errors import SkydockError
from skydock.evaluation.sweep import SweepParam


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_sweep_writes_every_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["sweep", "--out", str(out), "--controllers", "teacher,pd", "--episodes", "5", "--seed", "2"]
    params = ["--param", "dropout=0,0.45", "--param", "blend=true", "--set", "episode.time_limit_s=3"]
    rc, _, err = run(capsys, *argv, *params)
    assert rc == 0, err
    assert "3 points x 2 controllers x 5 episodes" in err  # not --quiet: progress and a summary on stderr
    files = {"config.toml", "metrics.json", "sweep.csv", "report.md", "sweep_dropout.png", "sweep_blend.png"}
    assert files <= {p.name for p in out.iterdir()}
    for png in ("sweep_dropout.png", "sweep_blend.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    m = json.loads((out / "metrics.json").read_text())
    assert m["schema"] == "skydock-sweep/1" and m["controllers"] == ["teacher", "pd"]
    assert (m["episodes"], m["seed"], m["world"], m["n_points"]) == (5, 2, "terminal", 3)
    assert [(g["param"], g["labels"]) for g in m["grid"]] == [("dropout", ["0", "0.45"]), ("blend", ["true"])]
    assert m["files"]["figures"] == {"dropout": "sweep_dropout.png", "blend": "sweep_blend.png"}
    assert "wall_s" not in m and "timing" not in m  # metrics.json depends on the campaign only
    timing = json.loads((out / "timing.json").read_text())
    assert timing["wall_s"] >= timing["sweep_wall_s"] > 0
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == 3 * 2 and {r["controller"] for r in rows} == {"teacher", "pd"}
    assert load_config(out / "config.toml").episode.time_limit_s == 3.0
    report = (out / "report.md").read_text()
    assert "## `dropout`" in report and "## `blend`" in report and "(sweep_blend.png)" in report
    # the folder holds results now: a second run needs --force
    rc, _, err = run(capsys, *argv, "--param", "dropout=0", "--quiet")
    assert rc == 2 and "--force" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--param", "sensors.marker.nope=1"], "unknown sweep parameter 'sensors.marker.nope'"),
        (["--param", "latency=1,2"], "aliases: latency_steps, dropout, gust_std_n"),
        (["--param", "dropout=0,1.5"], "sensors.marker.dropout_prob = 1.5 is out of range"),
        (["--param", "wake_gain_n=1,strong"], "disturbances.wake.k_dw_min_n = 'strong' must be a number"),
        (["--param", "dropout="], "no values"),
        (["--param", "gate=true", "--param", "gate=false"], "given twice"),
        (["--param", "dropout:0.1"], "must look like KEY=V1,V2"),
        (["--controllers", "pd,mpc9"], "unknown controller 'mpc9'"),
        (["--episodes", "0"], "--episodes: 0 is out of range"),
    ],
)
def test_bad_arguments_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], needle: str
) -> None:
    out = tmp_path / "run"
    rc, stdout, err = run(capsys, "sweep", "--out", str(out), "--episodes", "2", "--quiet", *extra)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skydock: error:") and needle in lines[0], err
    assert "Traceback" not in err and stdout == ""
    assert not out.exists()  # nothing is written before the arguments are checked


def test_controllers_are_checked_before_anything_is_written(tmp_path: Path) -> None:
    grid = [SweepParam("dropout", ("sensors.marker.dropout_prob",), (0.1,), ("0.1",))]
    with pytest.raises(SkydockError, match="unknown controller 'nope'"):
        run_sweep_to_dir(SkydockConfig(), grid, {"pd": "pd", "x": "nope"}, tmp_path / "run", episodes=1)
    assert not (tmp_path / "run").exists()
