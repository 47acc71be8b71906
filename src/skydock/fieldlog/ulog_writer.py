"""A small writer of PX4 ULog files (format version 1), vectorised with numpy.

The ULog format is public (PX4 "ULog File Format"): a 16-byte header (magic
``ULog\\x01\\x12\\x35``, version byte, uint64 start time in microseconds), then messages,
each a 3-byte header (uint16 payload size, uint8 type) and a payload:

* ``B`` flag bits (first message): 8 compat + 8 incompat flag bytes, 3 uint64 appended offsets;
* ``F`` format ``"name:type field;type field;..."``; ``I`` info and ``P`` parameter
  (uint8 key length, key ``"type name"``, value bytes);
* ``A`` add-logged (uint8 multi_id, uint16 msg_id, topic name) -- starts the data section;
* ``D`` data (uint16 msg_id, the packed fields, little-endian, no padding);
* ``L`` logged string (uint8 level as ASCII digit, uint64 timestamp, text).

Usage::

    w = ULogWriter(info={"sys_name": "PX4"})
    w.add_topic("vehicle_thrust_setpoint")            # preset field list (px4_topics)
    w.append("vehicle_thrust_setpoint", {"timestamp": t_us, "xyz": xyz})   # columns, arrays (n, 3)
    w.write("carrier.ulg")                            # atomic (temp file + rename)

Columns are numpy-like arrays of one length per append; an array field is given as an
``(n, k)`` array under its base name (``"xyz"``) or per element (``"xyz[2]"``); fields not
given are written as zero. Data messages of all topics are written in timestamp order.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skydock.fieldlog import px4_topics

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1

# ULog type name -> numpy little-endian dtype string
TYPE_DTYPES: dict[str, str] = {
    "int8_t": "<i1",
    "uint8_t": "<u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
    "float": "<f4",
    "double": "<f8",
    "bool": "<u1",
    "char": "S1",
}

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TYPE_RE = re.compile(r"^([a-z0-9_]+)(?:\[(\d+)\])?$")
_MAX_PAYLOAD = 0xFFFF
_CHUNK_ROWS = 65536


@dataclass
class _Topic:
    name: str
    fields: tuple[tuple[str, int, str], ...]  # (base type, array size (0 = scalar), name)
    dtype: np.dtype[Any]
    format_string: str


@dataclass
class _Subscription:
    topic: _Topic
    multi_id: int
    msg_id: int
    chunks: list[np.ndarray] = field(default_factory=list)


def _parse_fields(fields: Sequence[tuple[str, str]]) -> tuple[tuple[str, int, str], ...]:
    out: list[tuple[str, int, str]] = []
    seen: set[str] = set()
    for type_str, name in fields:
        m = _TYPE_RE.match(type_str.strip())
        if not m or m.group(1) not in TYPE_DTYPES:
            raise ValueError(f"unsupported ULog field type {type_str!r} (field {name!r})")
        if not _NAME_RE.match(name) or name in seen:
            raise ValueError(f"invalid or duplicate field name {name!r}")
        seen.add(name)
        size = int(m.group(2)) if m.group(2) else 0
        if m.group(2) is not None and size < 1:
            raise ValueError(f"array field {name!r} must have a positive size")
        out.append((m.group(1), size, name))
    if not out or out[0] != ("uint64_t", 0, "timestamp"):
        raise ValueError("the first field of a ULog topic must be 'uint64_t timestamp'")
    return tuple(out)


def _info_payload(key_type: str, key: str, value: bytes) -> bytes:
    k = f"{key_type} {key}".encode()
    if len(k) > 255:
        raise ValueError(f"info/parameter key too long: {key!r}")
    return struct.pack("<B", len(k)) + k + value


def _message(msg_type: str, payload: bytes) -> bytes:
    if len(payload) > _MAX_PAYLOAD:
        raise ValueError(f"ULog message of type {msg_type!r} too long ({len(payload)} bytes)")
    return struct.pack("<HB", len(payload), ord(msg_type)) + payload


class ULogWriter:
    """Collects topics, rows, info, parameters and log strings; writes a ULog file.

    ``start_timestamp_us`` is the header's start time (boot clock, microseconds); data
    timestamps should not precede it.
    """

    def __init__(
        self,
        start_timestamp_us: int = 0,
        *,
        info: Mapping[str, str | int | float] | None = None,
        parameters: Mapping[str, int | float] | None = None,
    ) -> None:
        self.start_timestamp_us = int(start_timestamp_us)
        self._info: list[bytes] = []
        self._params: list[bytes] = []
        self._topics: dict[str, _Topic] = {}
        self._subs: dict[tuple[str, int], _Subscription] = {}
        self._strings: list[tuple[int, bytes]] = []
        for k, v in (info or {}).items():
            self.add_info(k, v)
        for k, p in (parameters or {}).items():
            self.add_parameter(k, p)

    # ------------------------------------------------------------------ definitions

    def add_info(self, key: str, value: str | int | float, type_str: str | None = None) -> None:
        """Add an ``I`` info message (string -> ``char[n]``, int -> ``int32_t``, float -> ``float``)."""
        if type_str is None:
            if isinstance(value, str):
                type_str = f"char[{len(value.encode())}]"
            elif isinstance(value, (bool, int)):
                type_str = "int32_t" if -(2**31) <= int(value) < 2**31 else "uint64_t"
            else:
                type_str = "float"
        self._info.append(_message("I", _info_payload(type_str, key, self._encode_value(type_str, value))))

    def add_parameter(self, name: str, value: int | float) -> None:
        """Add an initial ``P`` parameter (``int32_t`` for ints, ``float`` otherwise)."""
        type_str = "int32_t" if isinstance(value, (int, np.integer)) and not isinstance(value, bool) else "float"
        self._params.append(_message("P", _info_payload(type_str, name, self._encode_value(type_str, value))))

    @staticmethod
    def _encode_value(type_str: str, value: str | int | float) -> bytes:
        if type_str.startswith("char["):
            return str(value).encode()
        m = _TYPE_RE.match(type_str)
        if not m or m.group(1) not in TYPE_DTYPES or m.group(2):
            raise ValueError(f"unsupported info type {type_str!r}")
        return np.asarray(value, dtype=TYPE_DTYPES[m.group(1)]).tobytes()

    def add_topic(self, name: str, fields: Sequence[tuple[str, str]] | None = None) -> None:
        """Define a topic (its ``F`` format); ``fields`` defaults to the preset in :mod:`px4_topics`."""
        if not _NAME_RE.match(name):
            raise ValueError(f"invalid topic name {name!r}")
        if fields is None:
            if name not in px4_topics.PRESETS:
                raise ValueError(f"no preset field list for topic {name!r}; pass fields=")
            fields = px4_topics.PRESETS[name]
        parsed = _parse_fields(fields)
        if name in self._topics:
            if self._topics[name].fields != parsed:
                raise ValueError(f"topic {name!r} already defined with other fields")
            return
        dtype = np.dtype([(n, TYPE_DTYPES[t], (s,)) if s else (n, TYPE_DTYPES[t]) for t, s, n in parsed])
        fmt = name + ":" + "".join(f"{t}[{s}] {n};" if s else f"{t} {n};" for t, s, n in parsed)
        self._topics[name] = _Topic(name, parsed, dtype, fmt)

    def topics(self) -> list[str]:
        return list(self._topics)

    # ------------------------------------------------------------------ data

    def append(self, name: str, columns: Mapping[str, Any], multi_id: int = 0) -> int:
        """Append rows to topic ``name`` (instance ``multi_id``); returns the number of rows.

        ``columns["timestamp"]`` (microseconds, boot clock) is required; its length sets the
        row count. Scalars broadcast. Array fields: ``(n, k)`` under the base name or
        ``"name[i]"`` columns. Unknown column names raise ``ValueError``.
        """
        if name not in self._topics:
            self.add_topic(name)
        topic = self._topics[name]
        if not 0 <= multi_id <= 255:
            raise ValueError("multi_id must be in [0, 255]")
        if "timestamp" not in columns:
            raise ValueError(f"append to {name!r} needs a 'timestamp' column")
        ts = np.asarray(columns["timestamp"])
        n = int(ts.size)
        rows = np.zeros(n, dtype=topic.dtype)
        by_name = {f[2]: f for f in topic.fields}
        for key, value in columns.items():
            base, idx = key, None
            m = re.match(r"^(\w+)\[(\d+)\]$", key)
            if m:
                base, idx = m.group(1), int(m.group(2))
            if base not in by_name:
                raise ValueError(f"topic {name!r} has no field {key!r}")
            t, size, _ = by_name[base]
            arr = np.asarray(value)
            if t != "char" and arr.dtype.kind == "f" and TYPE_DTYPES[t][1] in "iu":
                arr = np.rint(np.nan_to_num(arr, nan=0.0))
            if idx is not None:
                if not size or idx >= size:
                    raise ValueError(f"field {key!r} is out of the array size of {base!r}")
                rows[base][:, idx] = arr
            else:
                rows[base] = arr
        sub = self._subs.get((name, multi_id))
        if sub is None:
            sub = _Subscription(topic, multi_id, msg_id=len(self._subs))
            self._subs[(name, multi_id)] = sub
        sub.chunks.append(rows)
        return n

    def add_logged_message(self, text: str, timestamp_us: int, level: int = 6) -> None:
        """Add an ``L`` logged string (``level`` 0 emergency ... 7 debug; 6 = info)."""
        payload = struct.pack("<BQ", ord(str(int(level))[0]), int(timestamp_us)) + text.encode()
        self._strings.append((int(timestamp_us), _message("L", payload)))

    # ------------------------------------------------------------------ output

    def _header(self) -> bytes:
        head = MAGIC + struct.pack("<B", FILE_VERSION) + struct.pack("<Q", self.start_timestamp_us)
        flags = _message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        formats = b"".join(_message("F", t.format_string.encode()) for t in self._topics.values())
        return head + flags + b"".join(self._info) + formats + b"".join(self._params)

    def _data_section(self) -> bytes:
        subs = list(self._subs.values())
        adds = b"".join(_message("A", struct.pack("<BH", s.multi_id, s.msg_id) + s.topic.name.encode()) for s in subs)
        # every data message as a row of a per-subscription uint8 matrix, plus the log strings
        blocks: list[np.ndarray] = []
        stamps: list[np.ndarray] = []
        for s in subs:
            rows = np.concatenate(s.chunks) if len(s.chunks) > 1 else s.chunks[0]
            payload = rows.dtype.itemsize + 2
            rec_dtype = np.dtype([("size", "<u2"), ("type", "u1"), ("msg_id", "<u2"), ("body", rows.dtype)])
            rec = np.zeros(rows.size, dtype=rec_dtype)
            rec["size"] = payload
            rec["type"] = ord("D")
            rec["msg_id"] = s.msg_id
            rec["body"] = rows
            blocks.append(rec.view(np.uint8).reshape(rows.size, rec_dtype.itemsize))
            stamps.append(rows["timestamp"].astype(np.uint64))
        for t, msg in self._strings:
            blocks.append(np.frombuffer(msg, dtype=np.uint8).reshape(1, len(msg)))
            stamps.append(np.array([t], dtype=np.uint64))
        if not blocks:
            return adds
        sizes = np.concatenate([np.full(b.shape[0], b.shape[1], dtype=np.int64) for b in blocks])
        t_all = np.concatenate(stamps)
        order = np.argsort(t_all, kind="stable")
        offsets_sorted = np.concatenate([[0], np.cumsum(sizes[order])[:-1]])
        offsets = np.empty_like(offsets_sorted)
        offsets[order] = offsets_sorted
        out = np.empty(int(sizes.sum()), dtype=np.uint8)
        start = 0
        for b in blocks:
            n, width = b.shape
            cols = np.arange(width, dtype=np.int64)
            for lo in range(0, n, _CHUNK_ROWS):
                hi = min(n, lo + _CHUNK_ROWS)
                idx = offsets[start + lo : start + hi, None] + cols[None, :]
                out[idx] = b[lo:hi]
            start += n
        return adds + out.tobytes()

    def to_bytes(self) -> bytes:
        """The complete ULog file as bytes."""
        return self._header() + self._data_section()

    def write(self, path: str | Path) -> Path:
        """Write the file atomically (temporary name in the same folder, then rename)."""
        from skydock.runio import write_bytes_atomic

        return write_bytes_atomic(path, self.to_bytes())
