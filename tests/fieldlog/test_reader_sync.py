"""Reading PX4 logs (both GNSS layouts, thrust fallbacks) and synchronising them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pymap3d
import pytest

from skydock.errors import InputFileError
from skydock.fieldlog.config import FieldLogConfig, GnssConfig
from skydock.fieldlog.reader import GpsTrack, check_structure, read_log, robust_span
from skydock.fieldlog.sync import fit_utc_clock, interp_gapped, rolling_median
from skydock.fieldlog.ulog_writer import ULogWriter

from ._common import REAL_FLIGHT, REAL_SITL, require_shared

CFG = FieldLogConfig()


def _gps(t: np.ndarray, utc_us: np.ndarray, rel_s: float = 0.0, fix: int = 3) -> GpsTrack:
    n = t.size
    return GpsTrack(
        "vehicle_gps_position",
        "test",
        t,
        t + rel_s,
        utc_us.astype(np.float64),
        np.full(n, 47.0),
        np.full(n, 8.0),
        np.full(n, 400.0),
        np.full(n, 440.0),
        np.full(n, fix),
        np.full(n, 0.02),
    )


def test_utc_clock_offset_drift_time_relative_and_bad_rows() -> None:
    t = np.arange(0.0, 1200.0, 0.2) + 7.0
    rel = -0.04  # the UTC stamp refers to 40 ms before the row's timestamp
    drift = 30e-6
    utc_s = 1.7e9 + (t + rel) * (1 + drift) + 0.123
    utc = np.round(utc_s * 1e6)
    utc[:20] = 0  # no UTC before the receiver knows the time
    utc[500] += 3.6e9  # one wildly wrong row
    clock, why = fit_utc_clock(_gps(t, utc, rel), CFG)
    assert clock is not None, why
    assert clock.drift * 1e6 == pytest.approx(30.0, abs=0.5)
    assert clock.n_used == t.size - 21
    err = clock.to_utc_s(t + rel) - utc_s
    assert np.max(np.abs(err[20:])) < 2e-6
    assert clock.to_boot_s(clock.to_utc_s(123.4)) == pytest.approx(123.4, abs=1e-6)
    # without drift fitting, an offset alone leaves the drift's error (18 ms over 1200 s)
    cfg = FieldLogConfig(gnss=GnssConfig(fit_clock_drift=False))
    c2, _ = fit_utc_clock(_gps(t, utc, rel), cfg)
    assert c2 is not None and c2.drift == 0.0


def test_utc_clock_needs_valid_utc() -> None:
    t = np.arange(0.0, 10.0, 0.2)
    clock, why = fit_utc_clock(_gps(t, np.zeros(t.size)), CFG)
    assert clock is None and "UTC" in why
    assert fit_utc_clock(None, CFG)[0] is None


def test_interp_gapped_and_rolling_median() -> None:
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    v = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    q = np.array([-1.0, 0.5, 1.5, 5.0, 10.5, 12.0])
    out = interp_gapped(t, v, q, max_gap_s=2.0)
    assert np.isnan(out[[0, 3, 5]]).all()
    assert out[[1, 2, 4]] == pytest.approx([0.5, 1.5, 10.5])
    x = np.array([0.0, 0.0, 9.0, 0.0, 0.0])
    assert rolling_median(x, 3).tolist() == [0.0, 0.0, 0.0, 0.0, 0.0]


def test_robust_span_ignores_isolated_damaged_stamps() -> None:
    t = np.concatenate([np.arange(10.0, 100.0, 0.01), [1e9]])
    assert robust_span(t) == pytest.approx((10.0, 99.99))


def test_both_gnss_layouts_read_to_the_same_coordinates(small_pair: tuple[Path, Path]) -> None:
    carrier, child = (read_log(p, r, CFG) for p, r in zip(small_pair, ("carrier", "child")))
    assert carrier.gps is not None and child.gps is not None
    assert carrier.gps.layout.startswith("legacy") and carrier.gps.topic == "vehicle_gps_position"
    assert child.gps.layout.startswith("v1.15") and child.gps.topic == "sensor_gps"
    fixed_c = carrier.gps.fix_type >= 3
    fixed_ch = child.gps.fix_type >= 3
    # before release the child sits on the carrier: same coordinates to RTK noise
    c0 = np.median(carrier.gps.lat_deg[fixed_c][:20]), np.median(carrier.gps.lon_deg[fixed_c][:20])
    ch0 = np.median(child.gps.lat_deg[fixed_ch][40:60]), np.median(child.gps.lon_deg[fixed_ch][40:60])
    n, e, _ = pymap3d.geodetic2ned(ch0[0], ch0[1], 0.0, c0[0], c0[1], 0.0)
    assert np.hypot(n, e) < 0.05
    # mm / 1e-7 deg integers are converted to m / deg
    assert 80.0 < np.median(carrier.gps.alt_ellipsoid_m[fixed_c]) < 100.0
    assert 80.0 < np.median(child.gps.alt_ellipsoid_m[fixed_ch]) < 100.0


def test_thrust_and_mag_sources(small_pair: tuple[Path, Path], translating_pair: tuple[Path, Path]) -> None:
    c = read_log(small_pair[0], "carrier", CFG)
    ch = read_log(small_pair[1], "child", CFG)
    tc = read_log(translating_pair[0], "carrier", CFG)
    tch = read_log(translating_pair[1], "child", CFG)
    assert c.thrust and c.thrust.source == "vehicle_thrust_setpoint"
    assert ch.thrust and ch.thrust.source == "actuator_motors"
    assert tc.thrust and tc.thrust.source == "actuator_motors"
    assert tch.thrust and tch.thrust.source == "actuator_outputs"
    assert c.mag and c.mag.source == "vehicle_magnetometer" and ch.mag and ch.mag.source == "sensor_mag"
    # hover thrust of the carrier with the child on board (0.55 in the synthetic trial)
    k = (c.thrust.t_s > 25.0) & (c.thrust.t_s < 38.0)
    assert np.median(c.thrust.v[k]) == pytest.approx(0.55, abs=0.02)
    # the child's PWM outputs (1000-2000 us) map back to its hover thrust 0.45
    k = (tch.thrust.t_s > 80.0) & (tch.thrust.t_s < 90.0)
    assert np.median(tch.thrust.v[k]) == pytest.approx(0.45, abs=0.03)
    assert 0.45 < np.median(c.mag.v) < 0.56
    # range: docked on the deck 0.12 m; out-of-range samples dropped
    assert ch.distance is not None and np.min(ch.distance.v) > 0.05 and np.max(ch.distance.v) <= 12.0


def test_pwm_thrust_uses_config(tmp_path: Path) -> None:
    w = ULogWriter()
    out = np.zeros((3, 16))
    out[:, :4] = 1500.0
    w.append("actuator_outputs", {"timestamp": [1, 2, 3], "noutputs": 4, "output": out})
    w.append("vehicle_local_position", {"timestamp": [1, 2, 3]})
    p = w.write(tmp_path / "pwm.ulg")
    log = read_log(p, "carrier", FieldLogConfig(required_signals="thrust"))
    assert log.thrust is not None and log.thrust.v.tolist() == pytest.approx([0.5] * 3)
    from skydock.fieldlog.config import ThrustConfig

    cfg = FieldLogConfig(required_signals="thrust", thrust=ThrustConfig(pwm_min_us=1100.0, pwm_max_us=1900.0))
    log = read_log(p, "carrier", cfg)
    assert log.thrust is not None and log.thrust.v.tolist() == pytest.approx([0.5] * 3)


def test_structure_check_and_unreadable_files(tmp_path: Path, small_pair: tuple[Path, Path]) -> None:
    data = small_pair[0].read_bytes()
    assert check_structure(data)[0] == "ok"
    assert check_structure(data[:-7])[0] == "truncated"
    bad = bytearray(data)
    pos = 16
    for _ in range(200):  # the 200th message header gets an unknown type
        pos += 3 + int.from_bytes(bad[pos : pos + 2], "little")
    bad[pos + 2] = 0xFF
    status, detail = check_structure(bytes(bad))
    assert status == "corrupt" and str(pos) in detail
    (tmp_path / "text.ulg").write_text("not a log\n")
    (tmp_path / "empty.ulg").write_bytes(b"")
    for name, msg in (
        ("text.ulg", "not a ULog file"),
        ("empty.ulg", "only 0 bytes"),
        ("missing.ulg", "cannot be read"),
    ):
        with pytest.raises(InputFileError, match=msg):
            read_log(tmp_path / name, "carrier", CFG)
    with pytest.raises(InputFileError, match="folder"):
        read_log(tmp_path, "carrier", CFG)


def test_real_flight_log_legacy_layout() -> None:
    require_shared(REAL_FLIGHT)
    log = read_log(REAL_FLIGHT, "carrier", CFG)
    assert log.integrity == "ok" and not [p for p in log.problems if p.severity == "error"]
    assert log.info["ver_sw_branch"] == "v1.11.2_w_rc_sysid"
    assert log.gps is not None and log.gps.layout.startswith("legacy") and log.gps.t_s.size == 32
    assert log.gps.lat_deg[0] == pytest.approx(63.4170622, abs=1e-9)
    assert log.gps.alt_msl_m[0] == pytest.approx(66.814) and log.gps.alt_ellipsoid_m[0] == pytest.approx(106.766)
    assert log.thrust is not None and log.thrust.source == "actuator_controls_0"  # PX4 1.11: no thrust setpoint
    assert log.mag is not None and log.mag.v.mean() == pytest.approx(0.45, abs=0.02)
    clock, _ = fit_utc_clock(log.gps, CFG)
    assert clock is not None and clock.n_used == 32 and clock.residual_rms_s < 0.01
    assert [m for _, m in log.messages if "Takeoff" in m]


def test_real_sitl_log_rows_without_fix() -> None:
    require_shared(REAL_SITL)
    log = read_log(REAL_SITL, "carrier", CFG)
    assert log.gps is not None and log.gps.topic == "vehicle_gps_position"
    assert (log.gps.fix_type == 0).any() and (log.gps.fix_type == 3).any()
    clock, _ = fit_utc_clock(log.gps, CFG)
    assert clock is not None  # UTC is valid before the fix
