"""Take-off/landing by both rules, duration from the data present, self-pairs, frames in figures, empty panels.

Expectations come from the constructed inputs: the synthetic trial's known take-off and landing
(its land detector is sampled at 1 Hz, so 1.5 s tolerance), a log written with a known hole,
and the figure code's own "no data" and cross-frame paths observed through the warnings it adds.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from skydock.errors import InputFileError
from skydock.fieldlog import figures
from skydock.fieldlog.analysis import analyze, write_outputs
from skydock.fieldlog.config import EventsConfig, FieldLogConfig
from skydock.fieldlog.reader import read_log
from skydock.fieldlog.synthetic import SyntheticTrial, write_pair
from skydock.fieldlog.ulog_writer import ULogWriter

from ._common import SHARED_LOGS, SMALL, TINY, require_shared

CFG = FieldLogConfig()
SHORT = TINY.replace(duration_s=60.0, release_s=16.0, independent_flight_s=24.0)
T_LD_S = 1.5  # 1 Hz land detector + the time the synthetic climb takes to 5 cm
T_H_S = 1.0


def _landing_truth_s(tr: SyntheticTrial) -> float:
    """End of the synthetic carrier's descent: docking + 5 s, then max(4 s, post-deployment AGL / descent rate)."""
    return tr.docking_s + 5.0 + max(4.0, tr.post_deploy_agl_m / tr.descent_rate_m_s)


def test_takeoff_and_landing_from_the_land_detector_with_the_height_rule_beside(
    small_pair: tuple[Path, Path],
) -> None:
    res = analyze(*small_pair, CFG)
    assert res.events is not None
    take, land = res.events.get("takeoff"), res.events.get("landing")
    assert take is not None and land is not None
    assert take.detected_by.startswith("PX4 land detector") and land.detected_by.startswith("PX4 land detector")
    assert take.t_s == pytest.approx(SMALL.takeoff_s, abs=T_LD_S)
    assert land.t_s == pytest.approx(_landing_truth_s(SMALL), abs=T_LD_S)
    h_take, h_land = take.evidence["height_rule_takeoff_t_s"], land.evidence["height_rule_landing_t_s"]
    assert h_take == pytest.approx(SMALL.takeoff_s, abs=T_H_S)
    assert h_land == pytest.approx(_landing_truth_s(SMALL), abs=T_H_S)
    assert take.evidence["land_detector_minus_height_rule_takeoff_s"] == pytest.approx(take.t_s - h_take)
    # the height rule on request
    cfg_h = FieldLogConfig(events=EventsConfig(takeoff_landing_source="height"))
    res_h = analyze(*small_pair, cfg_h)
    assert res_h.events is not None
    take_h = res_h.events.get("takeoff")
    assert take_h is not None and take_h.t_s == h_take and "height rule" in take_h.detected_by


def test_without_a_land_detector_the_height_rule_is_used(tmp_path: Path) -> None:
    pair = write_pair(TINY.replace(carrier_omit=("vehicle_land_detected",)), tmp_path)
    res = analyze(*pair, CFG)
    assert res.events is not None
    take = res.events.get("takeoff")
    assert take is not None and "height rule" in take.detected_by and "no land detector" in take.detected_by
    assert take.t_s == pytest.approx(TINY.takeoff_s, abs=T_H_S)
    assert take.evidence["land_detector_takeoff_t_s"] is None


def test_duration_counts_the_data_present_not_the_span(tmp_path: Path) -> None:
    """Samples at 10 Hz over [0, 4.9] s and [15.0, 19.6] s: 9.5 s of data in a 19.6 s span, one gap."""
    t = np.concatenate([np.arange(0, 50), np.arange(150, 197)]) * 0.1
    ts = np.round((100.0 + t) * 1e6).astype(np.uint64)
    w = ULogWriter(int(ts[0]), info={"sys_name": "PX4"})
    w.append("vehicle_local_position", {"timestamp": ts, "z": -np.ones(t.size), "z_valid": 1, "xy_valid": 1})
    path = w.write(tmp_path / "gap.ulg")
    log = read_log(path, "carrier", FieldLogConfig(required_signals="local_position"))
    d = log.describe()
    assert d["span_s"] == pytest.approx(19.6, abs=1e-6)
    assert d["duration_s"] == pytest.approx(49 * 0.1 + 46 * 0.1, abs=1e-6)
    assert d["data_gaps_s"] == [pytest.approx([4.9, 15.0], abs=1e-6)]
    warn = [p.message for p in log.problems if p.severity == "warning" and "without data" in p.message]
    assert len(warn) == 1 and "9.5 s of data present, not the 19.6 s span" in warn[0]


def test_a_log_paired_with_itself_or_a_copy_is_refused(small_pair: tuple[Path, Path], tmp_path: Path) -> None:
    carrier = small_pair[0]
    with pytest.raises(InputFileError, match="is the carrier log"):
        analyze(carrier, carrier, CFG)
    copy = shutil.copy(carrier, tmp_path / "child.ulg")
    with pytest.raises(InputFileError, match="same content as the carrier log"):
        analyze(carrier, copy, CFG)


def test_no_common_utc_draws_each_vehicle_in_its_own_frame(tmp_path: Path) -> None:
    pair = write_pair(SHORT.replace(child_utc_shift_s=7200.0), tmp_path / "logs")
    cfg = FieldLogConfig(figure_dpi=40)
    res = analyze(*pair, cfg)
    write_outputs(res, tmp_path / "out")
    assert res.figures == ["trajectory.png", "thrust_mag.png"]
    warns = [p.message for p in res.problems if p.where == "figures"]
    assert any("trajectory.png: no common UTC time: each vehicle drawn in its own frame" in w for w in warns)
    assert any("thrust_mag.png: no common UTC time" in w for w in warns)
    # one row per vehicle (4.2 in each) instead of one overlay row (4.8 in)
    assert imread(tmp_path / "out" / "trajectory.png").shape[0] > 1.5 * 4.8 * 40


def test_empty_panels_say_no_data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    noted: list[str] = []
    real = figures._no_data

    def record(ax: object, why: str) -> None:
        noted.append(why)
        real(ax, why)

    monkeypatch.setattr(figures, "_no_data", record)
    pair = write_pair(SHORT.replace(carrier_omit=("vehicle_magnetometer",), child_omit=("sensor_mag",)), tmp_path)
    res = analyze(*pair, CFG)
    write_outputs(res, tmp_path / "out")
    assert "thrust_mag.png" in res.figures
    assert noted == ["no magnetometer (vehicle_magnetometer / sensor_mag) in either log"]


def test_require_shared_fails_in_ci_and_skips_elsewhere(monkeypatch: pytest.MonkeyPatch) -> None:
    missing = SHARED_LOGS / "no_such_log.ulg"
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match=re.escape("CI is set but real PX4 log no_such_log.ulg not found")):
        require_shared(missing)
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="see the README"):
        require_shared(missing)
