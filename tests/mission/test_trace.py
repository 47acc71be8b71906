"""MissionTrace persistence: save/load round trip and one-line errors for missing or malformed files."""

from __future__ import annotations

import dataclasses
import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from skydock.errors import InputFileError
from skydock.mission.kinematic import kinematic_mission_trace
from skydock.mission.trace import VEHICLES, MissionTrace, PhaseTransition


@pytest.fixture(scope="module")
def base() -> MissionTrace:
    return kinematic_mission_trace(duration_s=6.0, sortie_m=5.0)


@pytest.fixture
def trace(base: MissionTrace) -> MissionTrace:
    """A full trace: both vehicles, qpos, an RTK track on the child only, flags of three dtypes, nested meta."""
    tr = dataclasses.replace(
        base,
        carrier=dataclasses.replace(base.carrier),
        child=dataclasses.replace(base.child),
        flags=dict(base.flags),
        transitions=list(base.transitions),
        meta=dict(base.meta),
    )
    T = tr.t_s.size
    tr.child.rtk_p_W_m = tr.child.p_W_m + 0.01
    tr.flags["gap_true_m"] = np.linspace(2.0, 0.0, T)
    tr.transitions.append(
        PhaseTransition(5.5, "child", "verify", "abort_climb", "abort: docking not confirmed in time")
    )
    tr.meta.update(trial=7, origin_lat_deg=47.1, gps={"layout": "v115", "ok": True}, note="ünïcode")
    return tr


def assert_traces_equal(a: MissionTrace, b: MissionTrace) -> None:
    np.testing.assert_array_equal(a.t_s, b.t_s)
    for name in VEHICLES:
        va, vb = a.vehicle(name), b.vehicle(name)
        for f in dataclasses.fields(va):
            x, y = getattr(va, f.name), getattr(vb, f.name)
            if isinstance(x, np.ndarray):
                assert isinstance(y, np.ndarray), f"{name}.{f.name}"
                assert x.dtype == y.dtype and x.shape == y.shape, f"{name}.{f.name}"
                np.testing.assert_array_equal(x, y, err_msg=f"{name}.{f.name}")
            else:
                assert x == y, f"{name}.{f.name}"
    assert a.flags.keys() == b.flags.keys()
    for k in a.flags:
        assert a.flags[k].dtype == b.flags[k].dtype, k
        np.testing.assert_array_equal(a.flags[k], b.flags[k], err_msg=k)
    if a.qpos is None:
        assert b.qpos is None
    else:
        np.testing.assert_array_equal(a.qpos, b.qpos)
    assert a.transitions == b.transitions
    assert a.meta == b.meta


def test_round_trip_preserves_everything(trace: MissionTrace, tmp_path: Path) -> None:
    path = trace.save(tmp_path / "sub" / "trace.npz")
    assert path == tmp_path / "sub" / "trace.npz" and path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["trace.npz"]  # no temporary file left behind
    loaded = MissionTrace.load(path)
    assert_traces_equal(trace, loaded)
    assert loaded.carrier.rtk_p_W_m is None and loaded.child.rtk_p_W_m is not None
    assert (loaded.carrier.range_orientation, loaded.child.range_orientation) == ("up", "down")
    assert loaded.flags["gate_open"].dtype == bool and loaded.flags["attempt"].dtype == np.int32
    assert loaded.transitions[-1].reason == "abort: docking not confirmed in time"
    assert loaded.meta["gps"] == {"layout": "v115", "ok": True}


def test_round_trip_minimal_trace(trace: MissionTrace, tmp_path: Path) -> None:
    """No qpos, no flags, no transitions, empty meta."""
    tr = dataclasses.replace(trace, qpos=None, flags={}, transitions=[], meta={})
    loaded = MissionTrace.load(tr.save(tmp_path / "min.npz"))
    assert_traces_equal(tr, loaded)
    assert loaded.qpos is None and loaded.flags == {} and loaded.transitions == [] and loaded.meta == {}


def test_save_overwrites_atomically(trace: MissionTrace, tmp_path: Path) -> None:
    path = tmp_path / "t.npz"
    trace.save(path)
    trace.meta["trial"] = 8
    trace.save(path)
    assert MissionTrace.load(path).meta["trial"] == 8


def test_saved_file_is_a_plain_npz_without_pickles(trace: MissionTrace, tmp_path: Path) -> None:
    path = trace.save(tmp_path / "t.npz")
    with np.load(path, allow_pickle=False) as z:
        assert "t_s" in z.files and "child/p_W_m" in z.files and "flags/q_dock" in z.files and "qpos" in z.files
        assert "carrier/rtk_p_W_m" not in z.files


def _error(path: Path, names_file: bool = True) -> str:
    with pytest.raises(InputFileError) as exc:
        MissionTrace.load(path)
    msg = str(exc.value)
    assert msg.startswith("mission trace") and "\n" not in msg
    if names_file:
        assert str(path) in msg
    return msg


def _rewrite_npz(src: Path, dst: Path, drop: str = "", replace: dict | None = None) -> Path:
    with np.load(src, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files if k != drop}
    data.update(replace or {})
    np.savez(dst, **data)
    return dst


def test_missing_file(tmp_path: Path) -> None:
    assert "no such file" in _error(tmp_path / "nope.npz")
    assert "no such file" in _error(tmp_path)  # a directory is not a trace either


def test_not_an_npz(tmp_path: Path) -> None:
    p = tmp_path / "trace.npz"
    p.write_text("t_s,carrier\n0.0,1\n")
    assert "not a readable .npz" in _error(p)
    p.write_bytes(b"")
    assert "not a readable .npz" in _error(p)


def test_truncated_npz(trace: MissionTrace, tmp_path: Path) -> None:
    p = trace.save(tmp_path / "t.npz")
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    assert "not a readable .npz" in _error(p)


def test_plain_npy_is_not_a_trace(tmp_path: Path) -> None:
    p = tmp_path / "trace.npy"
    np.save(p, np.zeros(3))
    _error(p)


def test_npz_missing_t_s(trace: MissionTrace, tmp_path: Path) -> None:
    p = _rewrite_npz(trace.save(tmp_path / "t.npz"), tmp_path / "no_t.npz", drop="t_s")
    msg = _error(p)
    assert "missing or malformed entry" in msg and "t_s" in msg


@pytest.mark.parametrize("key", ["child/p_W_m", "carrier/phase", "meta", "transitions"])
def test_npz_missing_other_entries(trace: MissionTrace, tmp_path: Path, key: str) -> None:
    p = _rewrite_npz(trace.save(tmp_path / "t.npz"), tmp_path / "bad.npz", drop=key)
    msg = _error(p)
    assert "missing or malformed entry" in msg
    assert key.split("/")[-1] in msg


def test_malformed_json_entries(trace: MissionTrace, tmp_path: Path) -> None:
    src = trace.save(tmp_path / "t.npz")
    p = _rewrite_npz(src, tmp_path / "meta.npz", replace={"meta": np.array("{not json")})
    assert "missing or malformed entry" in _error(p)
    p = _rewrite_npz(src, tmp_path / "tr.npz", replace={"transitions": np.array('[{"t_s": 1.0}]')})
    assert "missing or malformed entry" in _error(p)


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        ("child/range_m", "child.range_m has 5 rows, t_s has"),
        ("carrier/motor_thrust_frac", "carrier.motor_thrust_frac has 5 rows, t_s has"),
        ("child/rtk_p_W_m", "child.rtk_p_W_m has 5 rows, t_s has"),
    ],
)
def test_array_with_the_wrong_number_of_rows(trace: MissionTrace, tmp_path: Path, key: str, expected: str) -> None:
    src = trace.save(tmp_path / "t.npz")
    with np.load(src) as z:
        short = z[key][:5]
    msg = _error(_rewrite_npz(src, tmp_path / "rows.npz", replace={key: short}), names_file=False)
    assert expected in msg and str(trace.t_s.size) in msg


def test_qpos_with_the_wrong_shape(trace: MissionTrace, tmp_path: Path) -> None:
    src = trace.save(tmp_path / "t.npz")
    msg = _error(_rewrite_npz(src, tmp_path / "q.npz", replace={"qpos": trace.qpos[:, :7]}), names_file=False)
    assert "qpos has shape" in msg


def test_flag_with_the_wrong_number_of_rows(trace: MissionTrace, tmp_path: Path) -> None:
    src = trace.save(tmp_path / "t.npz")
    bad = _rewrite_npz(src, tmp_path / "f.npz", replace={"flags/q_dock": trace.flags["q_dock"][:-1]})
    msg = _error(bad, names_file=False)
    assert "flags.q_dock has shape" in msg


def test_check_in_memory(trace: MissionTrace) -> None:
    trace.check()
    trace.child.range_valid = trace.child.range_valid[:-2]
    with pytest.raises(InputFileError, match=r"^mission trace: child\.range_valid has \d+ rows, t_s has \d+$"):
        trace.check()


def test_zip_that_is_not_a_trace(tmp_path: Path) -> None:
    p = tmp_path / "x.npz"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("readme.txt", "hello")
    p.write_bytes(buf.getvalue())
    _error(p)


def test_vehicle_lookup(trace: MissionTrace) -> None:
    assert trace.vehicle("carrier") is trace.carrier and trace.vehicle("child") is trace.child
    with pytest.raises(ValueError, match="unknown vehicle"):
        trace.vehicle("drone")
