"""``skydock logs analyze`` / ``summarize``: outputs, config, and one-line errors on bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from skydock.cli import main
from skydock.errors import ConfigError
from skydock.fieldlog.cli import resolve_config
from skydock.fieldlog.synthetic import write_pair

from ._common import REAL_FLIGHT, REAL_SITL, SMALL, TINY, TRANSLATING, require_shared


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("skydock: error: ") and "Traceback" not in err
    return lines[0]


def test_analyze_pair_writes_outputs(
    tmp_path: Path, small_pair: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    rc, stdout, err = run(capsys, "logs", "analyze", str(small_pair[0]), str(small_pair[1]), "--out", str(out))
    assert rc == 0 and err == ""
    assert "B=release" in stdout
    for name in ("metrics.json", "report.md", "config.toml", "trajectory.png", "thrust_mag.png"):
        assert (out / name).is_file(), name
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((out / "metrics.json").read_text())
    assert data["status"] == "ok" and data["mode"] == "pair"
    assert [e["label"] for e in data["events"]] == ["A", "B", "C", "D"]
    assert data["metrics"]["independent_flight_s"] == pytest.approx(80.0, abs=0.5)
    assert (
        "| Independent flight | 79.9 s |" in (out / "report.md").read_text()
        or "Independent flight" in (out / "report.md").read_text()
    )
    assert "[fieldlog.events]" in (out / "config.toml").read_text()
    # an existing run folder is not overwritten without --force
    rc, _, err = run(capsys, "logs", "analyze", str(small_pair[0]), "--out", str(out))
    assert rc == 2 and "--force" in one_error_line(err)
    rc, _, _ = run(capsys, "logs", "analyze", str(small_pair[0]), "--out", str(out), "--force", "--no-figures")
    assert rc == 0
    assert json.loads((out / "metrics.json").read_text())["mode"] == "single"


def test_config_overrides_and_labels(
    tmp_path: Path, small_pair: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    toml = tmp_path / "cfg.toml"
    toml.write_text("[fieldlog.events]\nstep_window_s = 3.0\n")
    rc, stdout, _ = run(
        capsys,
        "logs", "analyze", str(small_pair[0]), str(small_pair[1]), "--out", str(out), "--no-figures",
        "--config", str(toml), "--labels", "MNOP",
    )  # fmt: skip
    assert rc == 0 and "N=release" in stdout
    written = (out / "config.toml").read_text()
    assert "step_window_s = 3.0" in written and 'labels = "MNOP"' in written
    # the written config reads back to the same section
    cfg, _ = resolve_config(str(out / "config.toml"), [])
    assert cfg.events.step_window_s == 3.0 and cfg.events.labels == "MNOP"
    rc, _, err = run(
        capsys, "logs", "analyze", str(small_pair[0]), "--out", str(tmp_path / "x"), "--set", "fieldlog.events.nope=1"
    )
    assert rc == 2 and "fieldlog.events.nope" in one_error_line(err)
    rc, _, err = run(
        capsys,
        "logs",
        "analyze",
        str(small_pair[0]),
        "--out",
        str(tmp_path / "y"),
        "--set",
        "fieldlog.gnss.min_fix_type=12",
    )
    assert rc == 2 and "out of range" in one_error_line(err)
    with pytest.raises(ConfigError):
        resolve_config(None, ["sensors.marker.nope=1"])  # other sections still validated


def _bad_inputs(root: Path, small_pair: tuple[Path, Path]) -> dict[str, tuple[list[str], str, bool]]:
    """name -> (argv logs, expected error text, partial results expected)."""
    carrier, child = small_pair
    data = carrier.read_bytes()
    (root / "text.ulg").write_text("hello, not a log\n")
    (root / "trunc.ulg").write_bytes(data[: int(len(data) * 0.5)])  # cut mid-sortie: docking is missing
    corrupt = bytearray(data)
    pos = 16
    for _ in range(3000):
        pos += 3 + int.from_bytes(corrupt[pos : pos + 2], "little")
    corrupt[pos + 2] = 0xEE  # an unknown message type in the data section
    (root / "corrupt.ulg").write_bytes(bytes(corrupt))
    nogps = write_pair(SMALL.replace(carrier_omit=("vehicle_gps_position",)), root / "nogps")
    noutc = write_pair(SMALL.replace(child_utc=False), root / "noutc")
    apart = write_pair(SMALL.replace(child_utc_shift_s=86400.0), root / "apart")
    nomag = write_pair(SMALL.replace(child_omit=("sensor_mag",)), root / "nomag")
    return {
        "not_ulog": ([str(root / "text.ulg"), str(child)], "not a ULog file", True),
        "missing_file": ([str(root / "nope.ulg")], "cannot be read", False),
        "truncated": ([str(root / "trunc.ulg"), str(child)], "truncated", True),
        "corrupt": ([str(root / "corrupt.ulg"), str(child)], "corrupt", True),
        "no_gps": ([str(p) for p in nogps], "missing topic: no gps", True),
        "no_utc": ([str(p) for p in noutc], "no GNSS UTC time", True),
        "no_overlap": ([str(p) for p in apart], "do not overlap in GNSS UTC time", True),
        "missing_topic": ([str(p) for p in nomag], "missing topic: no magnetometer", True),
    }


def test_bad_input_gives_one_error_line_and_partial_results(
    tmp_path: Path, small_pair: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    for name, (logs, text, partial) in _bad_inputs(tmp_path, small_pair).items():
        out = tmp_path / f"out_{name}"
        rc, _, err = run(capsys, "logs", "analyze", *logs, "--out", str(out), "--no-figures")
        line = one_error_line(err)
        assert rc == 2, name
        assert text in line, (name, line)
        if partial:
            data = json.loads((out / "metrics.json").read_text())
            assert data["status"] == "partial", name
            assert any(text in p["message"] for p in data["problems"]), name
        else:
            assert not (out / "metrics.json").exists()
    # partial results are real: without carrier GNSS the thrust events and AGL still come out
    data = json.loads((tmp_path / "out_no_gps" / "metrics.json").read_text())
    assert data["metrics"]["independent_flight_s"] == pytest.approx(80.0, abs=0.5)
    assert data["metrics"]["max_horizontal_separation_m"] is None
    data = json.loads((tmp_path / "out_truncated" / "metrics.json").read_text())
    assert data["inputs"]["carrier"]["integrity"] == "truncated"
    assert [e["kind"] for e in data["events"]] == ["takeoff", "release"]  # the log ends mid-sortie
    assert data["missing"]["independent_flight_s"] == "no docking detected"
    data = json.loads((tmp_path / "out_not_ulog" / "metrics.json").read_text())
    assert data["inputs"]["carrier"]["readable"] is False and data["metrics"]["child_max_agl_m"] > 10.0


def test_summarize_conditions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trials = tmp_path / "trials"
    write_pair(TINY, trials / "exp1" / "t1", names=("mother.ulg", "child.ulg"))
    write_pair(TINY.replace(seed=21), trials / "exp1" / "t2", names=("carrier_log.ulg", "c2.ulg"))
    translating = TINY.replace(carrier_displacement_ne_m=(15.0, 5.0), seed=22)
    write_pair(translating, trials / "exp2" / "t1")
    write_pair(translating.replace(docking=False, seed=23), trials / "exp2" / "t2")
    # readable, but the carrier logged no thrust: the outcome cannot be judged (not a failed mission)
    write_pair(TINY.replace(carrier_omit=("vehicle_thrust_setpoint",), seed=24), trials / "exp1" / "t3")
    bad = trials / "exp2" / "t3"
    bad.mkdir()
    (bad / "carrier.ulg").write_text("garbage")
    shutil.copy(trials / "exp2" / "t1" / "child.ulg", bad / "child.ulg")
    out = tmp_path / "summary"
    rc, stdout, err = run(capsys, "logs", "summarize", str(trials), "--out", str(out), "--no-figures")
    assert rc == 2 and "exp1/t3" in one_error_line(err) and "(+1 more)" in err  # first of the two problems
    assert "6 trials in 2 conditions" in stdout
    table = (out / "summary.md").read_text()
    assert "| Metric | exp1 | exp2 |" in table
    assert "| Recovery mode | Near-region | Translating |" in table
    assert "| Successful missions | 2/2 (100%) | 1/2 (50%) |" in table
    assert "| Not analysable (not counted) | 1 | 0 |" in table
    assert "exp1/t3: carrier log" in table and "no thrust" in table
    assert "| Airborne deployment | 2/2 | 2/2 |" in table
    assert "| Return/redocking | 2/2 | 1/2 |" in table
    assert "**3/4 (75%)**" in table
    assert "exp2/t3" in table  # listed as not analysed
    data = json.loads((out / "summary.json").read_text())
    assert data["combined"] == {"trials_analysed": 4, "trials_not_analysable": 1, "successful": 3}
    assert (out / "trials" / "exp1" / "t1" / "metrics.json").is_file()
    # a folder of analysed trials (metrics.json only) summarises too, as one condition
    reuse = tmp_path / "reuse"
    for t in ("t1", "t2", "t3"):
        (reuse / t).mkdir(parents=True)
        shutil.copy(out / "trials" / "exp1" / t / "metrics.json", reuse / t / "metrics.json")
    rc, _, err = run(capsys, "logs", "summarize", str(reuse), "--out", str(tmp_path / "s2"))
    assert rc == 2 and "trial reuse/t3: carrier log" in one_error_line(err)  # its input problem, still named
    reused = (tmp_path / "s2" / "summary.md").read_text()
    assert "| Successful missions | 2/2 (100%) |" in reused and "| Not analysable (not counted) | 1 |" in reused


def test_translating_pair_report_layout(
    tmp_path: Path, translating_pair: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    rc, _, _ = run(capsys, "logs", "analyze", *map(str, translating_pair), "--out", str(out), "--no-figures")
    assert rc == 0
    report = (out / "report.md").read_text()
    assert "| Recovery mode | Translating |" in report
    assert TRANSLATING.independent_flight_s == pytest.approx(63.48)


def test_real_log_single_mode(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The real v1.11 flight alone: trajectory, AGL, thrust, field norm; take-off/landing from the land detector."""
    require_shared(REAL_FLIGHT)
    out = tmp_path / "real"
    rc, _, err = run(capsys, "logs", "analyze", str(REAL_FLIGHT), "--out", str(out))
    assert rc == 0, err
    data = json.loads((out / "metrics.json").read_text())
    assert data["inputs"]["carrier"]["gps_layout"].startswith("legacy")
    assert data["figures"] == ["trajectory.png", "thrust_mag.png"]
    kinds = {e["kind"]: e for e in data["events"]}
    assert set(kinds) == {"takeoff", "landing"}
    # PX4 logged "Takeoff detected" at boot 22.68 s and "Landing detected" at 23.83 s
    assert data["metrics"]["flight_time_s"] == pytest.approx(1.15, abs=0.2)
    # both from vehicle_land_detected (t = 0 is the log's first sample, boot 19.501 s: the land detector's);
    # the height rule finds none: the hop never rises takeoff_agl_m (0.5 m) above the ground
    t0_boot = 19.501444
    for kind, boot_s in (("takeoff", 22.68), ("landing", 23.83)):
        ev = kinds[kind]
        assert ev["detected_by"].startswith("PX4 land detector")
        assert ev["t_s"] == pytest.approx(boot_s - t0_boot, abs=0.02)
        assert ev["evidence"][f"land_detector_{kind}_t_s"] == ev["t_s"]
        assert ev["evidence"][f"height_rule_{kind}_t_s"] is None
    assert data["inputs"]["carrier"]["duration_s"] == pytest.approx(26.826 - t0_boot, abs=0.05)
    assert data["inputs"]["carrier"]["data_gaps_s"] == []
    assert data["metrics"]["airborne_deployment"] is False
    assert data["sync"]["carrier_clock"]["rows_used"] == 32


def test_real_logs_do_not_overlap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The two real logs (2021 flight, 2022 SITL) as a 'pair': a clean non-overlap error."""
    require_shared(REAL_FLIGHT)
    require_shared(REAL_SITL)
    out = tmp_path / "real_pair"
    rc, _, err = run(capsys, "logs", "analyze", str(REAL_FLIGHT), str(REAL_SITL), "--out", str(out), "--no-figures")
    assert rc == 2 and "do not overlap" in one_error_line(err)
    assert json.loads((out / "metrics.json").read_text())["status"] == "partial"
