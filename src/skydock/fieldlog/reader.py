"""Reading one PX4 ``.ulg`` log with pyulog into plain, time-sorted numpy series.

Signals and their sources, in order of preference:

* GNSS: ``vehicle_gps_position`` or ``sensor_gps``, in the legacy layout (``lat``/``lon`` int32
  1e-7 deg, ``alt``/``alt_ellipsoid`` int32 mm) or the v1.15+ layout (``latitude_deg``,
  ``longitude_deg``, ``altitude_msl_m``, ``altitude_ellipsoid_m`` float64), with
  ``time_utc_usec`` and ``timestamp_time_relative``.
* Thrust (normalised, 0..1): ``vehicle_thrust_setpoint`` (norm of ``xyz``), ``actuator_motors``
  (mean of the motor channels; NaN = stopped = 0), ``actuator_controls_0`` (``control[3]``,
  PX4 <= 1.13) or ``actuator_outputs`` (PWM mapped by ``pwm_min_us``/``pwm_max_us``).
* Magnetic-field norm (gauss): ``vehicle_magnetometer`` or ``sensor_mag``.
* Attitude (``vehicle_attitude`` quaternion, FRD body to NED), local position
  (``vehicle_local_position``, NED, the estimator's own origin), downward range
  (``distance_sensor``), ``vehicle_land_detected`` and logged strings where present.

Times are seconds of the vehicle's boot clock (``t_s``). A file that cannot be read at all
raises :class:`~skydock.errors.InputFileError`; what is merely missing or damaged is
recorded as a :class:`Problem` and the signal is ``None``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import stat
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skydock.errors import InputFileError
from skydock.fieldlog import px4_topics
from skydock.fieldlog.config import FieldLogConfig
from skydock.runio import check_input_file

GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")
THRUST_TOPICS = ("vehicle_thrust_setpoint", "actuator_motors", "actuator_controls_0", "actuator_outputs")
MAG_TOPICS = ("vehicle_magnetometer", "sensor_mag")
OTHER_TOPICS = ("vehicle_attitude", "vehicle_local_position", "distance_sensor", "vehicle_land_detected")
ALL_TOPICS = GPS_TOPICS + THRUST_TOPICS + MAG_TOPICS + OTHER_TOPICS

_MAGIC = b"ULog\x01\x12\x35"
_KNOWN_TYPES = frozenset(b"FDIMPQARSOLCB")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with the input: ``error`` (non-zero exit) or ``warning``."""

    severity: str
    where: str
    message: str

    def line(self) -> str:
        return f"{self.where}: {self.message}"


@dataclass
class Signal:
    """A 1-D series: ``t_s`` (boot clock, s), ``v`` (unit in ``unit``), and where it came from."""

    t_s: np.ndarray
    v: np.ndarray
    source: str
    unit: str


@dataclass
class GpsTrack:
    """All GNSS rows, time-sorted; ``utc_us`` is 0 where unknown; NaN where a field is absent."""

    topic: str
    layout: str  # "legacy-int (lat/lon 1e-7 deg, alt mm)" | "v1.15-float64 (deg, m)"
    t_s: np.ndarray  # boot time of the position (timestamp)
    t_utc_ref_s: np.ndarray  # boot time the UTC stamp refers to (timestamp + timestamp_time_relative)
    utc_us: np.ndarray  # float64 microseconds since 1970
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_msl_m: np.ndarray
    alt_ellipsoid_m: np.ndarray
    fix_type: np.ndarray
    eph_m: np.ndarray


@dataclass
class Attitude:
    """Roll, pitch, yaw (rad, FRD body relative to NED) and tilt (angle of body z to down)."""

    t_s: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    tilt_rad: np.ndarray


@dataclass
class LocalPosition:
    """Estimator position/velocity/acceleration in its own NED frame (m, m/s, m/s^2)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    vz_m_s: np.ndarray
    az_m_s2: np.ndarray  # NaN where the log has no acceleration
    xy_valid: np.ndarray
    z_valid: np.ndarray


@dataclass
class VehicleLog:
    """One vehicle's log, reduced to the signals fieldlog uses."""

    role: str
    path: Path
    info: dict[str, Any]
    start_s: float
    end_s: float
    integrity: str  # "ok" | "truncated" | "corrupt"
    topics: list[str]
    gps: GpsTrack | None = None
    thrust: Signal | None = None
    mag: Signal | None = None
    attitude: Attitude | None = None
    local: LocalPosition | None = None
    distance: Signal | None = None
    landed: Signal | None = None
    messages: list[tuple[float, str]] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    data_s: float | None = None  # time covered by samples (s): the span less its gaps without data
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (from, to) boot s, no sample of any topic read

    def describe(self) -> dict[str, Any]:
        """Summary of what was read, for ``metrics.json``."""
        return {
            "path": str(self.path),
            "role": self.role,
            "sys_name": self.info.get("sys_name"),
            "ver_hw": self.info.get("ver_hw"),
            "ver_sw": self.info.get("ver_sw"),
            "ver_sw_branch": self.info.get("ver_sw_branch"),
            "duration_s": self.data_s if self.data_s is not None else self.end_s - self.start_s,
            "span_s": self.end_s - self.start_s,
            "data_gaps_s": [[a - self.start_s, b - self.start_s] for a, b in self.gaps],
            "integrity": self.integrity,
            "gps_topic": self.gps.topic if self.gps else None,
            "gps_layout": self.gps.layout if self.gps else None,
            "thrust_source": self.thrust.source if self.thrust else None,
            "mag_source": self.mag.source if self.mag else None,
            "distance_sensor": self.distance is not None,
            "attitude": self.attitude is not None,
            "local_position": self.local is not None,
        }


# ---------------------------------------------------------------------------- integrity


def check_structure(data: bytes) -> tuple[str, str]:
    """Walk the message headers: ``("ok"|"truncated"|"corrupt", detail)``."""
    unpack = struct.Struct("<HB").unpack_from
    n = len(data)
    pos = 16
    while pos + 3 <= n:
        size, typ = unpack(data, pos)
        if typ not in _KNOWN_TYPES or (size == 0 and typ in b"FDAIP"):
            return "corrupt", f"unknown or empty message at byte {pos} (type {typ}, size {size})"
        if pos + 3 + size > n:
            return "truncated", f"last message at byte {pos} needs {size} bytes, file ends after {n - pos - 3}"
        pos += 3 + size
    if pos != n:
        return "truncated", f"file ends inside a message header at byte {pos}"
    return "ok", ""


class _ForwardStream(io.BytesIO):
    """The log bytes for pyulog, guarded against its resynchronisation going backwards.

    After a header with an implausible size pyulog (1.3) seeks back ``2 + msg_size`` to resume
    one byte after the header; when the payload read came up short (the file ends there) that
    lands *before* the header and the definitions loop never ends. A relative seek that would
    land before the last header read is moved to one byte after it, which is what pyulog means.
    """

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self._header_pos = 0

    def read(self, size: int | None = -1, /) -> bytes:
        if size == 3:  # pyulog reads every message header with read(3)
            self._header_pos = self.tell()
        return super().read(size)

    def seek(self, pos: int, whence: int = 0, /) -> int:
        if whence == io.SEEK_CUR and self.tell() + pos < self._header_pos:
            return super().seek(self._header_pos + 1)
        return super().seek(pos, whence)


# ---------------------------------------------------------------------------- helpers


def _col(d: Mapping[str, np.ndarray], name: str, n: int, dtype: Any = np.float64) -> np.ndarray:
    if name in d:
        return np.asarray(d[name]).astype(dtype)
    return np.full(n, np.nan) if np.dtype(dtype).kind == "f" else np.zeros(n, dtype=dtype)


def _array_cols(d: Mapping[str, np.ndarray], base: str) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    i = 0
    while f"{base}[{i}]" in d:
        out.append(np.asarray(d[f"{base}[{i}]"], dtype=np.float64))
        i += 1
    return out


def _sorted(t_s: np.ndarray, *cols: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sort by time and drop rows with a non-finite time (damaged rows)."""
    ok = np.isfinite(t_s)
    order = np.argsort(t_s[ok], kind="stable")
    return tuple(np.asarray(c)[ok][order] for c in (t_s, *cols))


def _dataset(ulog: Any, name: str, instance: int = 0) -> dict[str, np.ndarray] | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == instance and "timestamp" in d.data and len(d.data["timestamp"]):
            return dict(d.data)
    return None


def _instances(ulog: Any, name: str) -> list[int]:
    return sorted(d.multi_id for d in ulog.data_list if d.name == name)


def _time_s(d: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.asarray(d["timestamp"], dtype=np.float64) * 1e-6


# ---------------------------------------------------------------------------- signals


def _read_gps(ulog: Any) -> GpsTrack | None:
    for topic in GPS_TOPICS:
        d = _dataset(ulog, topic)
        if d is None:
            continue
        n = len(d["timestamp"])
        t = _time_s(d)
        if "latitude_deg" in d:
            layout = "v1.15-float64 (deg, m)"
            lat = _col(d, "latitude_deg", n)
            lon = _col(d, "longitude_deg", n)
            alt = _col(d, "altitude_msl_m", n)
            alt_e = _col(d, "altitude_ellipsoid_m", n)
        elif "lat" in d:
            layout = "legacy-int (lat/lon 1e-7 deg, alt mm)"
            lat = _col(d, "lat", n) * 1e-7
            lon = _col(d, "lon", n) * 1e-7
            alt = _col(d, "alt", n) * 1e-3
            alt_e = _col(d, "alt_ellipsoid", n) * 1e-3
        else:
            continue
        rel = _col(d, "timestamp_time_relative", n, np.int64).astype(np.float64) * 1e-6
        utc = _col(d, "time_utc_usec", n, np.uint64).astype(np.float64)
        fix = _col(d, "fix_type", n, np.int64)
        eph = _col(d, "eph", n)
        t, t_ref, utc, lat, lon, alt, alt_e, fix, eph = _sorted(t, t + rel, utc, lat, lon, alt, alt_e, fix, eph)
        return GpsTrack(topic, layout, t, t_ref, utc, lat, lon, alt, alt_e, fix, eph)
    return None


def _mean_active(channels: list[np.ndarray], count: int) -> np.ndarray:
    """Mean over the motor channels of each row; NaN (stopped) counts as 0."""
    if count > 0:
        channels = channels[:count]
    active = [c for c in channels if np.any(np.isfinite(c) & (c != 0.0))]
    if not active:
        active = channels
    m = np.nan_to_num(np.vstack(active), nan=0.0, posinf=0.0, neginf=0.0)
    return np.asarray(m.mean(axis=0))


def _read_thrust(ulog: Any, cfg: FieldLogConfig) -> Signal | None:
    tc = cfg.thrust
    order = THRUST_TOPICS if tc.source == "auto" else (tc.source,)
    for topic in order:
        d = _dataset(ulog, topic)
        if d is None:
            continue
        t = _time_s(d)
        if topic == "vehicle_thrust_setpoint":
            xyz = _array_cols(d, "xyz")
            if not xyz:
                continue
            v = np.sqrt(sum(np.nan_to_num(c, nan=0.0, posinf=0.0, neginf=0.0) ** 2 for c in xyz))
        elif topic == "actuator_motors":
            ch = _array_cols(d, "control")
            if not ch:
                continue
            v = _mean_active(ch, tc.motor_count)
        elif topic == "actuator_controls_0":
            ch = _array_cols(d, "control")
            if len(ch) < 4:
                continue
            v = np.nan_to_num(ch[3], nan=0.0)
        else:
            ch = _array_cols(d, "output")
            if not ch:
                continue
            if "noutputs" in d and tc.motor_count == 0:
                n_out = int(np.median(np.asarray(d["noutputs"], dtype=np.float64)))
                ch = ch[: max(1, min(len(ch), n_out))]
            pwm = [(c - tc.pwm_min_us) / (tc.pwm_max_us - tc.pwm_min_us) for c in ch]
            v = np.clip(_mean_active(pwm, tc.motor_count), 0.0, 1.0)
        t, v = _sorted(t, np.clip(v, 0.0, 2.0))
        ok = np.isfinite(v)
        return Signal(t[ok], v[ok], topic, "1 (normalised)")
    return None


def _read_mag(ulog: Any) -> Signal | None:
    d = _dataset(ulog, "vehicle_magnetometer")
    if d is not None:
        comps = _array_cols(d, "magnetometer_ga")
        if len(comps) == 3:
            t, v = _sorted(_time_s(d), np.sqrt(comps[0] ** 2 + comps[1] ** 2 + comps[2] ** 2))
            ok = np.isfinite(v)
            return Signal(t[ok], v[ok], "vehicle_magnetometer", "gauss")
    best: dict[str, np.ndarray] | None = None
    for inst in _instances(ulog, "sensor_mag"):
        cand = _dataset(ulog, "sensor_mag", inst)
        if cand is None or not all(k in cand for k in ("x", "y", "z")):
            continue
        if best is None or (np.any(np.asarray(cand.get("is_external", [0])) != 0) and "is_external" in cand):
            best = cand
    if best is None:
        return None
    v = np.sqrt(sum(np.asarray(best[k], dtype=np.float64) ** 2 for k in ("x", "y", "z")))
    t, v = _sorted(_time_s(best), v)
    ok = np.isfinite(v)
    return Signal(t[ok], v[ok], "sensor_mag", "gauss")


def _read_attitude(ulog: Any) -> Attitude | None:
    d = _dataset(ulog, "vehicle_attitude")
    if d is None:
        return None
    q = _array_cols(d, "q")
    if len(q) != 4:
        return None
    t, w, x, y, z = _sorted(_time_s(d), *q)
    norm = np.sqrt(w**2 + x**2 + y**2 + z**2)
    ok = np.isfinite(norm) & (norm > 0.5) & (norm < 1.5)
    t, w, x, y, z = (a[ok] for a in (t, w, x, y, z))
    norm = norm[ok]
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x**2 + y**2))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y**2 + z**2))
    tilt = np.arccos(np.clip(1 - 2 * (x**2 + y**2), -1.0, 1.0))
    return Attitude(t, roll, pitch, yaw, tilt)


def _read_local(ulog: Any) -> LocalPosition | None:
    d = _dataset(ulog, "vehicle_local_position")
    if d is None or "z" not in d:
        return None
    n = len(d["timestamp"])
    cols = _sorted(
        _time_s(d),
        _col(d, "x", n),
        _col(d, "y", n),
        _col(d, "z", n),
        _col(d, "vz", n),
        _col(d, "az", n),
        _col(d, "xy_valid", n, np.int64) if "xy_valid" in d else np.ones(n, dtype=np.int64),
        _col(d, "z_valid", n, np.int64) if "z_valid" in d else np.ones(n, dtype=np.int64),
    )
    t, x, y, z, vz, az, xy_valid, z_valid = cols
    ok = np.isfinite(z) & (np.abs(z) < 1e5)
    return LocalPosition(
        t[ok], x[ok], y[ok], z[ok], vz[ok], az[ok], xy_valid[ok].astype(bool), z_valid[ok].astype(bool)
    )


def _read_distance(ulog: Any) -> Signal | None:
    chosen: dict[str, np.ndarray] | None = None
    for inst in _instances(ulog, "distance_sensor"):
        d = _dataset(ulog, "distance_sensor", inst)
        if d is None or "current_distance" not in d:
            continue
        down = "orientation" not in d or np.any(np.asarray(d["orientation"]) == px4_topics.ROTATION_DOWNWARD_FACING)
        if chosen is None or down:
            chosen = d
            if down:
                break
    if chosen is None:
        return None
    n = len(chosen["timestamp"])
    dist = _col(chosen, "current_distance", n)
    ok = np.isfinite(dist) & (dist >= 0.0)
    lo, hi = _col(chosen, "min_distance", n), _col(chosen, "max_distance", n)
    sane = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    ok &= ~sane | ((dist >= lo) & (dist <= hi))
    if "signal_quality" in chosen:
        ok &= np.asarray(chosen["signal_quality"]) != 0
    t, dist, ok = _sorted(_time_s(chosen), dist, ok)
    ok = ok.astype(bool)
    return Signal(t[ok], dist[ok], "distance_sensor", "m")


def _read_landed(ulog: Any) -> Signal | None:
    d = _dataset(ulog, "vehicle_land_detected")
    if d is None or "landed" not in d:
        return None
    t, v = _sorted(_time_s(d), np.asarray(d["landed"], dtype=np.float64))
    return Signal(t, v, "vehicle_land_detected", "bool")


def robust_span(t_s: np.ndarray, gap_s: float = 60.0) -> tuple[float, float]:
    """Time span of the bulk of the samples: clusters separated by gaps over ``gap_s`` that hold
    under 1 % of the samples (damaged timestamps) are left out."""
    t = np.sort(t_s[np.isfinite(t_s)])
    if t.size == 0:
        return 0.0, 0.0
    cuts = np.flatnonzero(np.diff(t) > gap_s) + 1
    bounds = np.concatenate([[0], cuts, [t.size]])
    sizes = np.diff(bounds)
    keep = np.flatnonzero(sizes >= max(1, 0.01 * t.size))
    if keep.size == 0:
        keep = np.array([int(np.argmax(sizes))])
    return float(t[bounds[keep[0]]]), float(t[bounds[keep[-1] + 1] - 1])


def data_coverage(t_s: np.ndarray, lo: float, hi: float, gap_s: float) -> tuple[float, list[tuple[float, float]]]:
    """Seconds of ``[lo, hi]`` covered by samples, and the gaps longer than ``gap_s`` between samples.

    ``t_s`` are the sample times of every topic read (boot s); a stretch with no sample for more
    than ``gap_s`` is a gap and does not count as data.
    """
    t = np.unique(t_s[np.isfinite(t_s) & (t_s >= lo) & (t_s <= hi)])
    if t.size < 2:
        return 0.0, []
    d = np.diff(t)
    big = d > gap_s
    gaps = [(float(t[i]), float(t[i + 1])) for i in np.flatnonzero(big)]
    return float(d[~big].sum()), gaps


def _crop(log: VehicleLog) -> None:
    """Drop samples outside the log's span (damaged timestamps)."""
    lo, hi = log.start_s - 1.0, log.end_s + 1.0
    for name in ("thrust", "mag", "distance", "landed"):
        sig = getattr(log, name)
        if sig is not None:
            k = (sig.t_s >= lo) & (sig.t_s <= hi)
            setattr(log, name, Signal(sig.t_s[k], sig.v[k], sig.source, sig.unit) if k.any() else None)
    for name in ("gps", "attitude", "local"):
        obj = getattr(log, name)
        if obj is None:
            continue
        k = (obj.t_s >= lo) & (obj.t_s <= hi)
        if not k.any():
            setattr(log, name, None)
            continue
        for f in dataclasses.fields(obj):
            val = getattr(obj, f.name)
            if isinstance(val, np.ndarray):
                setattr(obj, f.name, val[k])


# ---------------------------------------------------------------------------- entry point


def check_distinct_logs(carrier: str | Path, child: str | Path | None) -> None:
    """Refuse a trial whose child log is the carrier log: the same file, or a copy of the same bytes.

    Only two regular files are compared (anything else is left to :func:`read_log` to report,
    unopened); nothing is read when the sizes differ.
    """
    if child is None:
        return
    c, ch = Path(carrier), Path(child)
    try:
        sc, sch = c.stat(), ch.stat()
    except (OSError, ValueError):
        return
    if not (stat.S_ISREG(sc.st_mode) and stat.S_ISREG(sch.st_mode)):
        return
    if (sc.st_dev, sc.st_ino) == (sch.st_dev, sch.st_ino):
        raise InputFileError(f"child log {ch} is the carrier log {c} (the same file); give each vehicle's own log")
    try:
        same = sc.st_size == sch.st_size and c.read_bytes() == ch.read_bytes()
    except OSError:
        return
    if same:
        raise InputFileError(
            f"child log {ch} has the same content as the carrier log {c} (a copy); give each vehicle's own log"
        )


def read_log(path: str | Path, role: str, cfg: FieldLogConfig) -> VehicleLog:
    """Read one ULog file; raise :class:`InputFileError` if nothing usable can be read."""
    path = Path(path)
    where = f"{role} log {path}"
    if path.exists():  # a FIFO, socket or device is refused before it is opened
        try:
            check_input_file(path, f"{role} log")
        except InputFileError as exc:
            raise InputFileError(f"{where}: {str(exc).removeprefix(where).lstrip(': ')}") from None
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise InputFileError(f"{where}: is a folder, not a .ulg file") from None
    except OSError as exc:
        raise InputFileError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if len(data) < 16:
        raise InputFileError(f"{where}: not a ULog file (only {len(data)} bytes)")
    if data[:7] != _MAGIC:
        raise InputFileError(f"{where}: not a ULog file (no 'ULog' header magic)")
    integrity, detail = check_structure(data)

    from pyulog import ULog

    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            ulog = ULog(_ForwardStream(data), message_name_filter_list=list(ALL_TOPICS), disable_str_exceptions=True)
    except Exception as exc:  # pyulog raises many kinds on damaged input
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputFileError(f"{where}: cannot be parsed as ULog ({msg})") from None
    if integrity == "ok" and ulog.file_corruption:
        integrity, detail = "corrupt", "pyulog reports damaged messages"

    problems: list[Problem] = []
    if integrity != "ok":
        sev = "error" if cfg.strict_integrity else "warning"
        problems.append(Problem(sev, where, f"file is {integrity} ({detail}); analysed what could be read"))

    topics = sorted({d.name for d in ulog.data_list})
    stamps = [_time_s(d.data) for d in ulog.data_list if len(d.data.get("timestamp", ()))]
    if not stamps:
        raise InputFileError(f"{where}: holds no data of the topics fieldlog reads ({', '.join(ALL_TOPICS[:6])}, ...)")
    all_t = np.concatenate(stamps)
    start_s, end_s = robust_span(all_t)

    info = {k: v for k, v in ulog.msg_info_dict.items() if isinstance(v, (str, int, float))}
    log = VehicleLog(role, path, info, start_s, end_s, integrity, topics, problems=problems)
    log.data_s, log.gaps = data_coverage(all_t, start_s, end_s, cfg.data_gap_s)
    if log.gaps:
        longest = max(log.gaps, key=lambda g: g[1] - g[0])
        problems.append(
            Problem(
                "warning",
                where,
                f"{len(log.gaps)} stretch(es) without data longer than {cfg.data_gap_s:g} s (longest "
                f"{longest[1] - longest[0]:.1f} s from t = {longest[0] - start_s:.1f} s); the duration counts the "
                f"{log.data_s:.1f} s of data present, not the {end_s - start_s:.1f} s span",
            )
        )
    log.gps = _read_gps(ulog)
    log.thrust = _read_thrust(ulog, cfg)
    log.mag = _read_mag(ulog)
    log.attitude = _read_attitude(ulog)
    log.local = _read_local(ulog)
    log.distance = _read_distance(ulog)
    log.landed = _read_landed(ulog)
    log.messages = [(m.timestamp * 1e-6, m.message) for m in ulog.logged_messages]
    _crop(log)

    required = cfg.required()
    present = {
        "gps": log.gps is not None,
        "thrust": log.thrust is not None,
        "magnetometer": log.mag is not None,
        "local_position": log.local is not None,
        "attitude": log.attitude is not None,
        "distance_sensor": log.distance is not None,
    }
    topic_names = {
        "gps": " or ".join(GPS_TOPICS),
        "thrust": " / ".join(THRUST_TOPICS) if cfg.thrust.source == "auto" else cfg.thrust.source,
        "magnetometer": " or ".join(MAG_TOPICS),
        "local_position": "vehicle_local_position",
        "attitude": "vehicle_attitude",
        "distance_sensor": "distance_sensor",
    }
    for sig, ok in present.items():
        if not ok and (sig in required or sig in ("attitude",)):
            sev = "error" if sig in required else "warning"
            problems.append(Problem(sev, where, f"missing topic: no {sig.replace('_', ' ')} ({topic_names[sig]})"))
    return log
