"""The ULog writer, checked by reading back with pyulog."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from skydock.fieldlog import px4_topics
from skydock.fieldlog.reader import check_structure
from skydock.fieldlog.ulog_writer import ULogWriter


def _read(data: bytes) -> ULog:
    return ULog(io.BytesIO(data))


def test_roundtrip_types_arrays_instances_info_params_and_strings() -> None:
    w = ULogWriter(1_000, info={"sys_name": "PX4", "ver_sw": "abc123", "time_ref_utc": 0}, parameters={"MAV_TYPE": 13})
    w.add_parameter("MPC_THR_HOVER", 0.42)
    w.add_topic(
        "demo",
        [
            ("uint64_t", "timestamp"),
            ("int8_t", "i8"),
            ("uint16_t", "u16"),
            ("int32_t", "i32"),
            ("int64_t", "i64"),
            ("double", "d"),
            ("bool", "flag"),
            ("float[3]", "v"),
        ],
    )
    t = np.array([2_000, 3_000, 4_000], dtype=np.uint64)
    w.append(
        "demo",
        {
            "timestamp": t,
            "i8": [-5, 0, 7],
            "u16": 65535,
            "i32": [-(2**31), 0, 2**31 - 1],
            "i64": [-(2**62), 1, 2**62],
            "d": [47.123456789012, -8.5, 0.0],
            "flag": [1, 0, 1],
            "v": np.arange(9.0).reshape(3, 3),
        },
    )
    w.append("demo", {"timestamp": t + 500, "v[1]": [9.0, 8.0, 7.0]}, multi_id=1)
    w.add_logged_message("[commander] Takeoff detected", 3_500)
    u = _read(w.to_bytes())
    assert not u.file_corruption
    assert u.start_timestamp == 1_000
    assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["ver_sw"] == "abc123"
    assert u.initial_parameters["MAV_TYPE"] == 13
    assert u.initial_parameters["MPC_THR_HOVER"] == pytest.approx(0.42)
    d = u.get_dataset("demo", 0).data
    assert d["timestamp"].tolist() == [2_000, 3_000, 4_000]
    assert d["i8"].tolist() == [-5, 0, 7]
    assert d["u16"].tolist() == [65535] * 3
    assert d["i32"].tolist() == [-(2**31), 0, 2**31 - 1]
    assert d["i64"].tolist() == [-(2**62), 1, 2**62]
    assert d["d"][0] == 47.123456789012  # float64 kept exactly (v1.15 GNSS layout)
    assert d["flag"].tolist() == [1, 0, 1]
    assert d["v[2]"].tolist() == [2.0, 5.0, 8.0]
    d1 = u.get_dataset("demo", 1).data
    assert d1["v[1]"].tolist() == [9.0, 8.0, 7.0] and d1["v[0]"].tolist() == [0.0] * 3
    assert [m.message for m in u.logged_messages] == ["[commander] Takeoff detected"]


def test_data_messages_are_in_timestamp_order_and_structure_is_clean() -> None:
    w = ULogWriter()
    w.append("vehicle_attitude", {"timestamp": np.arange(0, 1_000_000, 10_000)})
    w.append("vehicle_thrust_setpoint", {"timestamp": np.arange(5_000, 1_000_000, 20_000)})
    data = w.to_bytes()
    assert check_structure(data) == ("ok", "")
    # walk the data messages and check monotonic timestamps across topics
    import struct

    pos, stamps = 16, []
    while pos < len(data):
        size, typ = struct.unpack_from("<HB", data, pos)
        if typ == ord("D"):
            stamps.append(struct.unpack_from("<Q", data, pos + 5)[0])
        pos += 3 + size
    assert stamps == sorted(stamps) and len(stamps) == 100 + 50


@pytest.mark.parametrize("name", sorted(px4_topics.PRESETS))
def test_every_preset_round_trips(name: str) -> None:
    w = ULogWriter()
    w.append(name, {"timestamp": [10, 20]})
    u = _read(w.to_bytes())
    assert u.get_dataset(name).data["timestamp"].tolist() == [10, 20]


def test_v115_gps_layout_round_trips() -> None:
    w = ULogWriter()
    w.add_topic("sensor_gps", px4_topics.GPS_V115)
    w.append("sensor_gps", {"timestamp": [1], "latitude_deg": [36.1234567891], "altitude_msl_m": [100.25]})
    d = _read(w.to_bytes()).get_dataset("sensor_gps").data
    assert d["latitude_deg"][0] == 36.1234567891 and d["altitude_msl_m"][0] == 100.25


def test_bad_definitions_raise() -> None:
    w = ULogWriter()
    with pytest.raises(ValueError, match="timestamp"):
        w.add_topic("x", [("float", "a")])
    with pytest.raises(ValueError, match="unsupported"):
        w.add_topic("x", [("uint64_t", "timestamp"), ("quad", "a")])
    with pytest.raises(ValueError, match="no preset"):
        w.add_topic("not_a_px4_topic")
    w.add_topic("vehicle_attitude")
    with pytest.raises(ValueError, match="no field"):
        w.append("vehicle_attitude", {"timestamp": [1], "nope": [2]})
    with pytest.raises(ValueError, match="already defined"):
        w.add_topic("vehicle_attitude", [("uint64_t", "timestamp")])


def test_write_is_atomic_and_readable(tmp_path: Path) -> None:
    w = ULogWriter()
    w.append("vehicle_magnetometer", {"timestamp": [1, 2, 3], "magnetometer_ga": np.ones((3, 3))})
    p = w.write(tmp_path / "sub" / "log.ulg")
    assert p.exists() and not list(p.parent.glob(".*.tmp"))
    assert ULog(str(p)).get_dataset("vehicle_magnetometer").data["magnetometer_ga[2]"].tolist() == [1.0] * 3


def test_docs_list_every_fieldlog_parameter() -> None:
    """docs/fieldlog.md documents every ``fieldlog.*`` key with its default."""
    import dataclasses

    from skydock.fieldlog.config import FieldLogConfig

    doc = (Path(__file__).resolve().parents[2] / "docs" / "fieldlog.md").read_text(encoding="utf-8")

    def keys(obj: object, prefix: str) -> list[str]:
        out: list[str] = []
        for f in dataclasses.fields(obj):  # type: ignore[arg-type]
            v = getattr(obj, f.name)
            out += keys(v, f"{prefix}{f.name}.") if dataclasses.is_dataclass(v) else [f"{prefix}{f.name}"]
        return out

    missing = [k for k in keys(FieldLogConfig(), "fieldlog.") if f"`{k}`" not in doc]
    assert not missing, missing
