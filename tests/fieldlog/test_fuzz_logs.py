"""Fuzz: mutated ULogs end in a clean error or a valid result, never a traceback or a hang.

A seeded generator mutates real PX4 logs (``../shared/data/px4_logs``) and synthetic logs
from :mod:`skydock.fieldlog.synthetic` by region (file header, flag bits, definitions, data):
truncations, byte flips, zeroed blocks, message sizes and types, format strings (types,
array lengths, self-reference), the appended-data flag and offsets, inserted garbage. Each
case runs under a time limit (``CASE_LIMIT_S``, a SIGALRM that raises a ``BaseException`` so
no ``except Exception`` can hide it) and is checked at two levels:

* library: ``analyze`` + ``write_outputs`` either raise ``InputFileError`` (one line) or write
  a ``metrics.json`` that parses, with ``status`` "ok" exactly when no error was recorded;
* CLI: exit code 0 or 2, on 2 exactly one ``skydock: error:`` line on stderr, never the CLI's
  "unexpected" safety net.

The fast subset (default suite) takes every ``FAST_STRIDE``-th case of each source; the full
set (>= 300 cases) runs under ``-m slow``. Tests that need the real logs fail when the ``CI``
environment variable is set and ``../shared`` is missing, and skip with the reason otherwise.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import signal
import struct
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

import numpy as np
import pytest

from skydock.cli import main
from skydock.errors import InputFileError
from skydock.fieldlog.analysis import analyze, write_outputs
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.synthetic import write_pair

from ._common import REAL_FLIGHT, REAL_SITL, TINY, require_shared

CFG = FieldLogConfig()
CASE_LIMIT_S = 30.0  # a normal case takes ~0.2 s; only a hang reaches this
CASES_PER_SOURCE = 90  # 4 sources -> 360 cases in the full set
FAST_STRIDE = 17  # 6 cases per source in the default suite (odd: carrier and child cases)
SEED = 20261215

# Synthetic pair with the other PX4 layouts and topics (GNSS v1.15 floats, actuator_outputs PWM, sensor_mag).
TINY_ALT = TINY.replace(
    carrier_gps_topic="sensor_gps",
    carrier_gps_layout="v115",
    child_gps_topic="vehicle_gps_position",
    child_gps_layout="legacy",
    carrier_thrust_topic="actuator_motors",
    child_thrust_topic="actuator_outputs",
    carrier_mag_topic="sensor_mag",
    child_mag_topic="vehicle_magnetometer",
    seed=11,
)


class Hang(BaseException):
    """A case ran past its time limit (a BaseException: the CLI's ``except Exception`` cannot swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`Hang` in the main thread after ``seconds`` (wall clock), even inside a blocking read."""

    def on_alarm(signum: int, frame: FrameType | None) -> None:
        raise Hang(f"no result after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


# ---------------------------------------------------------------------------- the generator


def messages(data: bytes) -> list[tuple[int, int, int]]:
    """``(offset, size, type)`` of each well-formed message after the 16-byte file header."""
    out: list[tuple[int, int, int]] = []
    pos = 16
    while pos + 3 <= len(data):
        size, typ = struct.unpack_from("<HB", data, pos)
        if pos + 3 + size > len(data):
            break
        out.append((pos, size, typ))
        pos += 3 + size
    return out


@dataclass(frozen=True)
class Regions:
    """Byte ranges of a ULog: file header, flag-bits message, definitions, data section."""

    header: tuple[int, int]
    flags: tuple[int, int]
    definitions: tuple[int, int]
    data: tuple[int, int]

    @classmethod
    def of(cls, data: bytes, msgs: list[tuple[int, int, int]]) -> Regions:
        flags_end = 16 + 3 + msgs[0][1] if msgs and msgs[0][2] == ord("B") else 16
        first_data = next((p for p, _, t in msgs if t in (ord("A"), ord("D"))), len(data))
        return cls((0, 16), (16, flags_end), (flags_end, first_data), (first_data, len(data)))


@dataclass(frozen=True)
class Case:
    """One mutated log: ``name`` says what was done (it is the test's failure label)."""

    name: str
    data: bytes
    role: str = "carrier"  # which log of the pair is the mutated one


Mutator = Callable[[np.random.Generator, bytes, Regions, list[tuple[int, int, int]]], tuple[str, bytes]]


def _pos(rng: np.random.Generator, region: tuple[int, int]) -> int:
    lo, hi = region
    return int(rng.integers(lo, max(lo + 1, hi)))


def _region(rng: np.random.Generator, reg: Regions) -> tuple[str, tuple[int, int]]:
    name = str(rng.choice(["header", "flags", "definitions", "data"], p=[0.1, 0.15, 0.3, 0.45]))
    return name, getattr(reg, name)


def m_truncate(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    name, region = _region(rng, reg)
    cut = _pos(rng, region)
    return f"truncate in {name} at byte {cut}", d[:cut]


def m_flip(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    name, region = _region(rng, reg)
    buf = bytearray(d)
    n = int(rng.integers(1, 17))
    for _ in range(n):
        p = min(_pos(rng, region), len(buf) - 1)
        buf[p] ^= int(rng.integers(1, 256))
    return f"{n} byte flips in {name}", bytes(buf)


def m_zero_block(
    rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]
) -> tuple[str, bytes]:
    name, region = _region(rng, reg)
    a = _pos(rng, region)
    b = min(len(d), a + int(rng.integers(1, 4097)))
    return f"zero bytes {a}-{b} in {name}", d[:a] + bytes(b - a) + d[b:]


def m_size(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    pos, size, typ = msgs[int(rng.integers(0, len(msgs)))]
    new = int(rng.choice([0, 1, 2, size - 1, size + 1, 2 * size, 0xFFFF, int(rng.integers(0, 0x10000))])) & 0xFFFF
    buf = bytearray(d)
    struct.pack_into("<H", buf, pos, new)
    return f"size of {chr(typ)!r} message at byte {pos}: {size} -> {new}", bytes(buf)


def m_type(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    pos, _, typ = msgs[int(rng.integers(0, len(msgs)))]
    new = int(rng.choice([*b"FDIMPQARSOLCB", 0, 0x7F, int(rng.integers(0, 256))]))
    buf = bytearray(d)
    buf[pos + 2] = new
    return f"type of message at byte {pos}: {chr(typ)!r} -> {new}", bytes(buf)


def m_msg_id(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    """The msg_id of a subscription or data message (which topic a row belongs to)."""
    cands = [(p, t) for p, s, t in msgs if t in (ord("A"), ord("D")) and s >= 3]
    if not cands:
        return m_flip(rng, d, reg, msgs)
    pos, typ = cands[int(rng.integers(0, len(cands)))]
    off = pos + 3 + (1 if typ == ord("A") else 0)
    new = int(rng.choice([0, 1, 0xFFFF, int(rng.integers(0, 0x10000))]))
    buf = bytearray(d)
    struct.pack_into("<H", buf, off, new)
    return f"msg_id of {chr(typ)!r} message at byte {pos} -> {new}", bytes(buf)


def m_format(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    """Rewrite one format definition: a type, an array length, a self-reference, or junk."""
    fmts = [(p, s) for p, s, t in msgs if t == ord("F")]
    if not fmts:  # an earlier mutation broke the definitions
        return m_flip(rng, d, reg, msgs)
    pos, size = fmts[int(rng.integers(0, len(fmts)))]
    text = d[pos + 3 : pos + 3 + size].decode("latin-1")
    topic = text.split(":", 1)[0]
    kind = str(rng.choice(["type", "array", "self", "junk", "drop_field"]))
    if kind == "type":
        new = re.sub(r"\b(float|uint64_t|int32_t|uint8_t|double|bool)\b", "floot", text, count=1)
    elif kind == "array":
        n = int(rng.choice([0, 1, 65535, 10**9, 2**63]))
        new = re.sub(r"\[\d+\]", f"[{n}]", text, count=1) if "[" in text else text.replace(";", f"[{n}];", 1)
    elif kind == "self":
        new = text.replace(";", f";{topic} me;", 1)  # a type that contains itself
    elif kind == "junk":
        new = text[: len(text) // 2] + "::;;[[" + text[len(text) // 2 :]
    else:
        new = ";".join(text.split(";")[:-2]) + ";"
    payload = new.encode("latin-1")[:0xFFFF]
    msg = struct.pack("<HB", len(payload), ord("F")) + payload
    return f"format of {topic!r} ({kind})", d[:pos] + msg + d[pos + 3 + size :]


def m_appended(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    """The flag bits: the 'data appended' incompat bit with offsets in, at and beyond the data; unknown bits."""
    if not msgs or msgs[0][2] != ord("B") or msgs[0][1] < 40:
        return "no flag-bits message (unchanged)", d
    base = 16 + 3
    buf = bytearray(d)
    kind = str(
        rng.choice(["append_copy", "offset_random", "offset_beyond", "offset_boundary", "unknown_bit", "compat"])
    )
    tail = b""
    if kind == "unknown_bit":
        struct.pack_into("<Q", buf, base + 8, 1 << int(rng.integers(1, 64)))
        return "unknown incompat flag bit", bytes(buf)
    if kind == "compat":
        struct.pack_into("<Q", buf, base, int(rng.integers(0, 2**63)))
        return "random compat flags", bytes(buf)
    buf[base + 8] |= 1  # DATA_APPENDED
    if kind == "append_copy":  # a real appended section: data messages copied to the end
        data_msgs = [(p, s) for p, s, t in msgs if t == ord("D")]
        k = int(rng.integers(0, max(1, len(data_msgs) - 50)))
        tail = b"".join(d[p : p + 3 + s] for p, s in data_msgs[k : k + 50])
        offset = len(d)
    elif kind == "offset_random":
        offset = int(rng.integers(0, len(d)))
    elif kind == "offset_beyond":
        offset = len(d) + int(rng.integers(1, 2**40))
    else:
        offset = int(msgs[int(rng.integers(1, len(msgs)))][0])
    struct.pack_into("<Q", buf, base + 16, offset)
    if rng.random() < 0.3:
        struct.pack_into("<Q", buf, base + 24, int(rng.integers(0, len(d) + 1)))  # a second offset
    return f"appended-data flag, {kind}, offset {offset}", bytes(buf) + tail


def m_insert(rng: np.random.Generator, d: bytes, reg: Regions, msgs: list[tuple[int, int, int]]) -> tuple[str, bytes]:
    name, region = _region(rng, reg)
    p = _pos(rng, region)
    junk = rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
    return f"{len(junk)} random bytes inserted in {name} at {p}", d[:p] + junk + d[p:]


MUTATORS: tuple[tuple[Mutator, float], ...] = (
    (m_truncate, 0.14),
    (m_flip, 0.22),
    (m_zero_block, 0.08),
    (m_size, 0.12),
    (m_type, 0.1),
    (m_msg_id, 0.07),
    (m_format, 0.1),
    (m_appended, 0.12),
    (m_insert, 0.05),
)


def ulog_case(data: bytes, i: int, seed: int, base_msgs: list[tuple[int, int, int]] | None = None) -> Case:
    """Case ``i`` of ``data``: one or two mutations drawn from its own stream ``(seed, i)``, so any subset
    of the cases is the same whichever others are generated."""
    rng = np.random.default_rng([seed, i])
    funcs = [f for f, _ in MUTATORS]
    weights = np.array([w for _, w in MUTATORS])
    d = data
    names: list[str] = []
    for k in range(1 if rng.random() < 0.7 else 2):
        msgs = base_msgs if k == 0 and base_msgs is not None else messages(d)
        if len(msgs) < 2:
            break
        f = funcs[int(rng.choice(len(funcs), p=weights / weights.sum()))]
        what, d = f(rng, d, Regions.of(d, msgs), msgs)
        names.append(what)
    return Case(f"#{i}: " + "; ".join(names), d)


def ulog_cases(data: bytes, indices: range | list[int], seed: int) -> list[Case]:
    """The cases ``indices`` of ``data`` (see :func:`ulog_case`)."""
    base = messages(data)
    return [ulog_case(data, i, seed, base) for i in indices]


# ---------------------------------------------------------------------------- running one case


@dataclass
class Tally:
    """What the cases did; ``failures`` are tracebacks and hangs with their case names."""

    cases: int = 0
    clean_errors: int = 0
    results: int = 0
    tracebacks: int = 0
    hangs: int = 0
    wall_s: float = 0.0
    failures: list[str] | None = None

    def add_failure(self, kind: str, text: str) -> None:
        if self.failures is None:
            self.failures = []
        self.failures.append(text)
        if kind == "hang":
            self.hangs += 1
        else:
            self.tracebacks += 1


def check_case(case: Case, role: str, other: Path | None, work: Path, tally: Tally, cli: bool) -> None:
    """Run one mutated log (as ``role``, beside the unmutated ``other`` log) at library and CLI level."""
    tally.cases += 1
    d = work / f"case{tally.cases}"
    d.mkdir()
    mutated = d / f"{role}.ulg"
    mutated.write_bytes(case.data)
    carrier, child = (mutated, other) if role == "carrier" else (other, mutated)
    assert carrier is not None
    try:
        with time_limit(CASE_LIMIT_S):
            try:
                res = analyze(carrier, child, CFG)
            except InputFileError as exc:
                assert "\n" not in str(exc), str(exc)
                tally.clean_errors += 1
            else:
                write_outputs(res, d / "lib", figures=False)
                data = json.loads((d / "lib" / "metrics.json").read_text())
                assert data["status"] == ("partial" if res.errors() else "ok"), data["status"]
                tally.results += 1
            if cli:
                err = io.StringIO()
                argv = ["logs", "analyze", str(carrier), *([str(child)] if child else []), "--out", str(d / "cli")]
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    rc = main([*argv, "--no-figures"])
                text = err.getvalue()
                lines = text.strip().splitlines()
                assert rc in (0, 2), f"exit code {rc}: {text}"
                assert (rc == 0 and text == "") or (len(lines) == 1 and lines[0].startswith("skydock: error: ")), text
                assert "unexpected" not in text and "Traceback" not in text, text
    except Hang as exc:
        tally.add_failure("hang", f"{role} {case.name}: {exc}")
    except Exception as exc:
        tally.add_failure("traceback", f"{role} {case.name}: {type(exc).__name__}: {exc}")


def run_source(cases: list[Case], pair: tuple[Path, Path] | None, cli_every: int) -> Tally:
    """Every case of one source (mutated carrier or child beside the intact ``pair`` log, or a log alone
    when ``pair`` is None); the CLI level on every ``cli_every``-th case."""
    tally = Tally()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for i, case in enumerate(cases):
            other = None if pair is None else pair[1] if case.role == "carrier" else pair[0]  # None: a log alone
            check_case(case, case.role, other, work, tally, cli=i % cli_every == 0)
    tally.wall_s = time.perf_counter() - t0
    return tally


# ---------------------------------------------------------------------------- sources

SOURCES = ("synthetic", "synthetic_alt", "real_flight", "real_sitl")


@pytest.fixture(scope="module")
def pairs(tiny_pair: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    """The synthetic sources: the tiny trial and the same with the other PX4 layouts and topics."""
    return {"synthetic": tiny_pair, "synthetic_alt": write_pair(TINY_ALT, tmp_path_factory.mktemp("fuzz") / "alt")}


def source_cases(source: str, pairs: dict[str, tuple[Path, Path]], indices: range) -> list[Case]:
    """The cases ``indices`` of a source, the same on every run (seeded per source); for a synthetic pair
    the carrier is mutated at even indices, the child at odd ones."""
    idx = SOURCES.index(source)
    if source.startswith("real"):
        path = REAL_FLIGHT if source == "real_flight" else REAL_SITL
        require_shared(path)
        return ulog_cases(path.read_bytes(), indices, SEED + idx)
    carrier, child = pairs[source]
    c_data, ch_data = carrier.read_bytes(), child.read_bytes()
    c_base, ch_base = messages(c_data), messages(ch_data)
    return [
        ulog_case(c_data, i, SEED + idx, c_base)
        if i % 2 == 0
        else dataclasses.replace(ulog_case(ch_data, i, SEED + 100 + idx, ch_base), role="child")
        for i in indices
    ]


def _assert_clean(source: str, tally: Tally) -> None:
    print(
        f"\nfuzz {source}: {tally.cases} cases, {tally.clean_errors} clean errors, {tally.results} results, "
        f"{tally.tracebacks} tracebacks, {tally.hangs} hangs, {tally.wall_s:.1f} s"
    )
    assert tally.tracebacks == 0 and tally.hangs == 0, "\n".join(tally.failures or [])


# ---------------------------------------------------------------------------- tests


def test_generator_is_seeded_and_covers_every_region_and_kind(tiny_pair: tuple[Path, Path]) -> None:
    carrier, _ = tiny_pair
    data = carrier.read_bytes()
    a, b = ulog_cases(data, range(120), 1), ulog_cases(data, range(0, 120, 7), 1)
    assert [c.data for c in a[::7]] == [c.data for c in b]  # the same seed gives the same cases, in any subset
    names = " ".join(c.name for c in a)
    for needle in ("in header", "in flags", "in definitions", "in data", "size of", "type of", "format of",
                   "appended-data flag", "msg_id of", "inserted"):  # fmt: skip
        assert needle in names, needle
    assert sum(c.data != data for c in a) >= 110  # (almost) every case changes the file


def test_the_full_set_has_at_least_300_cases() -> None:
    assert CASES_PER_SOURCE * len(SOURCES) >= 300
    assert len(range(0, CASES_PER_SOURCE, FAST_STRIDE)) * len(SOURCES) <= 24


@pytest.mark.parametrize("source", SOURCES)
def test_fuzz_fast_subset(source: str, pairs: dict[str, tuple[Path, Path]]) -> None:
    cases = source_cases(source, pairs, range(0, CASES_PER_SOURCE, FAST_STRIDE))
    _assert_clean(source, run_source(cases, pairs.get(source), cli_every=3))


@pytest.mark.slow
@pytest.mark.parametrize("source", SOURCES)
def test_fuzz_full_set(source: str, pairs: dict[str, tuple[Path, Path]]) -> None:
    cases = source_cases(source, pairs, range(CASES_PER_SOURCE))
    _assert_clean(source, run_source(cases, pairs.get(source), cli_every=3))


def test_header_and_definition_damage(tiny_pair: tuple[Path, Path]) -> None:
    """Targeted damage: header magic, flag bits, appended offset, version byte, every cut in the definitions."""
    carrier, child = tiny_pair
    data = carrier.read_bytes()

    def flip(pos: int, x: int) -> bytes:
        buf = bytearray(data)
        buf[pos] ^= x
        return bytes(buf)

    cases = [Case("magic", flip(0, 1)), Case("incompat bit", flip(16 + 3 + 8, 2))]
    cases += [Case("appended offset", flip(16 + 3 + 16, 0x80)), Case("version byte", flip(7, 0x40))]
    cases += [Case(f"cut at {c}", data[:c]) for c in (0, 8, 16, 17, 40, 59, 100, 300, 1000)]
    cases += [Case(f"flip at {p}", flip(p, 0x5A)) for p in range(60, 1800, 150)]
    tally = Tally()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for i, case in enumerate(cases):
            check_case(case, "carrier", child, Path(tmp), tally, cli=i % 6 == 0)
    tally.wall_s = time.perf_counter() - t0
    _assert_clean("targeted", tally)


def test_a_hang_is_caught_and_counted(tmp_path: Path) -> None:
    """The time limit works inside a blocking read (a FIFO opened without a writer blocks forever)."""
    fifo = tmp_path / "x.fifo"
    os.mkfifo(fifo)
    with pytest.raises(Hang), time_limit(0.5):
        fifo.read_bytes()
    # and the reader refuses the FIFO before opening it, well inside the limit
    with time_limit(CASE_LIMIT_S), pytest.raises(InputFileError, match="FIFO"):
        analyze(fifo, None, CFG)


def test_a_log_ending_in_an_oversized_definition_header_does_not_hang(tiny_pair: tuple[Path, Path]) -> None:
    """pyulog 1.3 seeks back 2 + msg_size after a header claiming > 10000 bytes; at the file's end that is
    before the header and its definitions loop never ended (found by this fuzz test)."""
    from skydock.fieldlog.reader import read_log

    data = tiny_pair[0].read_bytes()
    defs_end = Regions.of(data, messages(data)).definitions[1]
    key = b"char[12000] long_note"  # a long info message puts the damaged header > 10 kB into the file
    info = bytes([len(key)]) + key + b"n" * 12000
    damaged = data[:defs_end] + struct.pack("<HB", len(info), ord("I")) + info
    damaged += struct.pack("<HB", 20000, ord("X")) + b"x" * 100  # unknown type, 100 of its 20000 bytes
    path = tiny_pair[0].parent / "oversized_definition.ulg"
    path.write_bytes(damaged)
    with time_limit(CASE_LIMIT_S), pytest.raises(InputFileError, match="holds no data"):
        read_log(path, "carrier", CFG)
