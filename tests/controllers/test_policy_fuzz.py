"""Fuzz: mutated policy files end in one clean error line or a policy with finite actions, never a traceback or a hang.

A seeded generator mutates the shipped policies (``src/skydock/data/policies/*.npz``): byte
flips by region of the archive (zip local headers, ``.npy`` headers, array data, the ``meta``
entry, the central directory, the end record), truncations, zeroed blocks, the ``meta`` JSON
(values of other types, missing keys, deep nesting), the arrays (dtype, shape, NaN / inf /
huge values, 0-d and empty), the members (missing, renamed, extra, compressed and damaged).
Each case runs under a time limit; ``load_policy`` must raise ``InputFileError`` (one line
naming the file) or return a policy whose actions are finite and in [-1, 1]; for refused
files, ``skydock evaluate --policy`` must exit 2 with exactly one ``skydock: error:`` line.
"""

from __future__ import annotations

import contextlib
import io
import json
import signal
import time
import warnings
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

import numpy as np
import pytest

from skydock.cli import main
from skydock.controllers.policy import SHIPPED_POLICIES, load_policy, shipped_policy_path
from skydock.errors import InputFileError

CASE_LIMIT_S = 20.0  # a case takes milliseconds; only a hang reaches this
CASES_PER_POLICY_FAST = 12  # 3 shipped policies -> 36 cases by default
CASES_PER_POLICY_FULL = 120  # 360 under -m slow
SEED = 20261215


class Hang(BaseException):
    """A case ran past its time limit (a BaseException: no ``except Exception`` can swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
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


def _arrays(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed entry time: np.savez and ZipFile.writestr stamp the wall clock


def _entry(name: str, compressed: bool = False) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=ZIP_TIME)
    info.compress_type = zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED
    return info


def _npz(arrays: dict[str, np.ndarray], compressed: bool = False) -> bytes:
    """The bytes of an .npz archive of ``arrays`` (what np.savez writes), independent of the time of day."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, arr in arrays.items():
            with zf.open(_entry(f"{key}.npy", compressed), "w") as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def _regions(blob: bytes) -> dict[str, list[tuple[int, int]]]:
    """Byte ranges of the archive: local headers, .npy headers, array data, meta, central directory, end record."""
    out: dict[str, list[tuple[int, int]]] = {"local_header": [], "npy_header": [], "data": [], "meta": []}
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        infos = zf.infolist()
        for info in infos:
            o = info.header_offset
            name_len = int.from_bytes(blob[o + 26 : o + 28], "little")
            extra_len = int.from_bytes(blob[o + 28 : o + 30], "little")
            start = o + 30 + name_len + extra_len
            out["local_header"].append((o, start))
            head_len = int.from_bytes(blob[start + 8 : start + 10], "little") + 10
            out["npy_header"].append((start, start + head_len))
            body = (start + head_len, start + info.compress_size)
            out["meta" if info.filename == "meta.npy" else "data"].append(body)
    eocd = blob.rfind(b"PK\x05\x06")
    out["central_directory"] = [(blob.find(b"PK\x01\x02"), eocd)]
    out["end_record"] = [(eocd, len(blob))]
    return out


@dataclass(frozen=True)
class Case:
    name: str
    data: bytes


Mutator = Callable[[np.random.Generator, bytes], tuple[str, bytes]]


def _in(rng: np.random.Generator, blob: bytes) -> tuple[str, int, int]:
    regions = _regions(blob)
    name = str(rng.choice(sorted(regions)))
    lo, hi = regions[name][int(rng.integers(0, len(regions[name])))]
    return name, lo, max(lo + 1, hi)


def m_flip(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    name, lo, hi = _in(rng, blob)
    buf = bytearray(blob)
    n = int(rng.integers(1, 9))
    for _ in range(n):
        buf[min(int(rng.integers(lo, hi)), len(buf) - 1)] ^= int(rng.integers(1, 256))
    return f"{n} byte flips in {name}", bytes(buf)


def m_truncate(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    name, lo, hi = _in(rng, blob)
    cut = int(rng.integers(lo, hi))
    return f"truncated in {name} at byte {cut}", blob[:cut]


def m_zero(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    name, lo, hi = _in(rng, blob)
    a = int(rng.integers(lo, hi))
    b = min(len(blob), a + int(rng.integers(1, 512)))
    return f"zero bytes {a}-{b} in {name}", blob[:a] + bytes(b - a) + blob[b:]


def m_payload(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    """Byte flips inside one member's .npy bytes (header or values) with a valid CRC: the loader sees them."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(blob)) as src, zipfile.ZipFile(out, "w") as dst:
        infos = src.infolist()
        target = infos[int(rng.integers(0, len(infos)))]
        what = ""
        for info in infos:
            raw = bytearray(src.read(info))
            if info.filename == target.filename:
                head = int.from_bytes(raw[8:10], "little") + 10
                region = str(rng.choice(["npy_header", "values"]))
                lo, hi = (0, head) if region == "npy_header" else (head, max(head + 1, len(raw)))
                n = int(rng.integers(1, 5))
                for _ in range(n):
                    raw[min(int(rng.integers(lo, hi)), len(raw) - 1)] ^= int(rng.integers(1, 256))
                what = f"{n} byte flips in the {region} of {info.filename} (CRC rewritten)"
            dst.writestr(_entry(info.filename), bytes(raw))
    return what, out.getvalue()


_ODD_VALUES: tuple[object, ...] = ([], {}, "3", 3.5, None, True, -1, 2**70, "nan", [1, 2], {"a": 1}, "")


def m_meta(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    arrays = _arrays(blob)
    meta = json.loads(bytes(arrays["meta"]).decode())
    kind = str(rng.choice(["value", "drop", "not_object", "nesting", "not_json"]))
    if kind == "value":
        key = str(rng.choice(sorted(meta)))
        meta[key] = _ODD_VALUES[int(rng.integers(0, len(_ODD_VALUES)))]
        text, what = json.dumps(meta), f"meta {key!r} = {meta[key]!r}"
    elif kind == "drop":
        key = str(rng.choice(sorted(meta)))
        del meta[key]
        text, what = json.dumps(meta), f"meta without {key!r}"
    elif kind == "not_object":
        text, what = json.dumps([meta]), "meta a list"
    elif kind == "nesting":
        depth = int(rng.choice([50, 100_000]))
        text, what = "[" * depth + "]" * depth, f"meta nested {depth} deep"
    else:
        text, what = json.dumps(meta)[: int(rng.integers(1, 200))], "meta cut JSON"
    arrays["meta"] = np.frombuffer(text.encode(), dtype=np.uint8)
    return what, _npz(arrays)


def _odd_array(rng: np.random.Generator, a: np.ndarray) -> tuple[str, np.ndarray]:
    kind = str(rng.choice(["nan", "inf", "huge", "int", "complex", "str", "bool", "shape", "empty", "scalar", "f16"]))
    b = np.array(a, dtype=np.float64)
    i = int(rng.integers(0, max(1, b.size)))
    if kind in ("nan", "inf", "huge") and b.size:
        b.flat[i] = {"nan": np.nan, "inf": -np.inf, "huge": 1e300}[kind]
        return f"{kind} at {i}", b
    if kind == "int":
        return kind, b.astype(np.int32)
    if kind == "complex":
        return kind, b + 1j
    if kind == "str":
        return kind, b.astype(str)
    if kind == "bool":
        return kind, b > 0
    if kind == "shape":
        return kind, b.reshape(-1)[: max(0, b.size - 1)]
    if kind == "empty":
        return kind, np.zeros((0,))
    if kind == "f16":
        return kind, b.astype(np.float16)  # loadable: real floats, finite in float32
    return kind, np.float64(1.0)


def m_array(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    arrays = _arrays(blob)
    key = str(rng.choice(sorted(k for k in arrays if k != "meta")))
    what, arrays[key] = _odd_array(rng, arrays[key])
    return f"array {key}: {what}", _npz(arrays)


def m_member(rng: np.random.Generator, blob: bytes) -> tuple[str, bytes]:
    arrays = _arrays(blob)
    kind = str(rng.choice(["drop", "rename", "extra", "compressed_flip", "duplicate"]))
    key = str(rng.choice(sorted(arrays)))
    if kind == "drop":
        del arrays[key]
        return f"member {key} removed", _npz(arrays)
    if kind == "rename":
        arrays[key + "_old"] = arrays.pop(key)
        return f"member {key} renamed", _npz(arrays)
    if kind == "extra":
        n = sum(k.startswith("W") for k in arrays)
        arrays[f"W{n}"], arrays[f"b{n}"] = np.zeros((3, 3)), np.zeros(3)
        return "an extra layer beyond meta's count", _npz(arrays)
    if kind == "duplicate":
        buf = io.BytesIO(blob)
        with warnings.catch_warnings(), zipfile.ZipFile(buf, "a") as zf:
            warnings.simplefilter("ignore")  # zipfile warns about the duplicate name
            zf.writestr(_entry(f"{key}.npy"), b"\x93NUMPY garbage")
        return f"member {key} duplicated with garbage", buf.getvalue()
    packed = bytearray(_npz(arrays, compressed=True))
    for _ in range(int(rng.integers(1, 6))):
        p = int(rng.integers(0, len(packed)))
        packed[p] ^= int(rng.integers(1, 256))
    return "compressed archive with byte flips", bytes(packed)


MUTATORS: tuple[tuple[Mutator, float], ...] = (
    (m_flip, 0.15),
    (m_payload, 0.2),
    (m_truncate, 0.08),
    (m_zero, 0.08),
    (m_meta, 0.17),
    (m_array, 0.2),
    (m_member, 0.12),
)


def policy_cases(blob: bytes, n: int, seed: int) -> list[Case]:
    rng = np.random.default_rng(seed)
    weights = np.array([w for _, w in MUTATORS])
    cases = []
    for i in range(n):
        f = MUTATORS[int(rng.choice(len(MUTATORS), p=weights / weights.sum()))][0]
        what, data = f(rng, blob)
        cases.append(Case(f"#{i}: {what}", data))
    return cases


def all_cases(per_policy: int) -> list[tuple[str, Case]]:
    out: list[tuple[str, Case]] = []
    for k, name in enumerate(sorted(SHIPPED_POLICIES)):
        blob = shipped_policy_path(name).read_bytes()
        out += [(name, c) for c in policy_cases(blob, per_policy, SEED + k)]
    return out


# ---------------------------------------------------------------------------- running


@dataclass
class Tally:
    cases: int = 0
    refused: int = 0
    loaded: int = 0
    cli_checked: int = 0
    tracebacks: int = 0
    hangs: int = 0
    wall_s: float = 0.0
    failures: list[str] = field(default_factory=list)


OBS = np.random.default_rng(5).normal(0.0, 1.0, (256, 12)).astype(np.float32)


def run_cases(cases: list[tuple[str, Case]], tmp: Path, cli_every: int) -> Tally:
    tally = Tally()
    t0 = time.perf_counter()
    for i, (source, case) in enumerate(cases):
        tally.cases += 1
        path = tmp / f"case{i}.npz"
        path.write_bytes(case.data)
        label = f"{source} {case.name}"
        try:
            with time_limit(CASE_LIMIT_S):
                try:
                    policy = load_policy(path)
                except InputFileError as exc:
                    msg = str(exc)
                    assert "\n" not in msg and str(path) in msg, msg
                    tally.refused += 1
                    if i % cli_every == 0:
                        _check_cli(path, tmp / f"run{i}")
                        tally.cli_checked += 1
                else:
                    with np.errstate(all="ignore"):
                        act = policy.act(OBS)
                    assert act.shape == (256, 3) and np.isfinite(act).all() and np.abs(act).max() <= 1.0
                    tally.loaded += 1
        except Hang as exc:
            tally.hangs += 1
            tally.failures.append(f"{label}: {exc}")
        except Exception as exc:
            tally.tracebacks += 1
            tally.failures.append(f"{label}: {type(exc).__name__}: {exc}")
    tally.wall_s = time.perf_counter() - t0
    return tally


def _check_cli(policy: Path, out: Path) -> None:
    err = io.StringIO()
    argv = ["evaluate", "--controllers", "ppo", "--policy", str(policy), "--episodes", "1", "--world", "terminal"]
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([*argv, "--out", str(out), "--quiet"])
    lines = err.getvalue().strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("skydock: error: "), err.getvalue()
    assert "Traceback" not in err.getvalue() and not out.exists()


def _assert_clean(label: str, tally: Tally) -> None:
    print(
        f"\npolicy fuzz {label}: {tally.cases} cases, {tally.refused} refused ({tally.cli_checked} via the CLI), "
        f"{tally.loaded} loaded, {tally.tracebacks} tracebacks, {tally.hangs} hangs, {tally.wall_s:.1f} s"
    )
    assert tally.tracebacks == 0 and tally.hangs == 0, "\n".join(tally.failures)


# ---------------------------------------------------------------------------- tests


def test_generator_is_seeded_and_covers_every_kind() -> None:
    a, b = all_cases(40), all_cases(40)
    assert [c.data for _, c in a] == [c.data for _, c in b]
    names = " ".join(c.name for _, c in a)
    for needle in ("in local_header", "in npy_header", "in data", "in meta", "in central_directory", "meta ",
                   "array ", "member ", "truncated", "CRC rewritten"):  # fmt: skip
        assert needle in names, needle
    originals = {shipped_policy_path(n).read_bytes() for n in SHIPPED_POLICIES}
    assert sum(c.data not in originals for _, c in a) >= 0.95 * len(a)
    assert len(a) >= 30


def test_policy_fuzz_fast_subset(tmp_path: Path) -> None:
    cases = all_cases(CASES_PER_POLICY_FAST)
    assert len(cases) >= 30
    tally = run_cases(cases, tmp_path, cli_every=3)
    _assert_clean("fast", tally)
    assert tally.refused > 0 and tally.loaded > 0  # both outcomes occur: the checks are not vacuous


@pytest.mark.slow
def test_policy_fuzz_full_set(tmp_path: Path) -> None:
    _assert_clean("full", run_cases(all_cases(CASES_PER_POLICY_FULL), tmp_path, cli_every=1))
