"""Fuzz: truncated and byte-flipped logs end in a clean error or a valid result, never a crash.

Library level: ``analyze`` + ``write_outputs`` either raise ``InputFileError`` or produce a
``metrics.json`` that parses, with ``status`` "ok" exactly when no error was recorded.
CLI level: exit code 0 or 2, and on 2 exactly one ``skydock: error:`` line on stderr.
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skydock.cli import main
from skydock.errors import InputFileError
from skydock.fieldlog.analysis import analyze, write_outputs
from skydock.fieldlog.config import FieldLogConfig

CFG = FieldLogConfig()


@st.composite
def mutation(draw: st.DrawFn, size: int) -> dict[str, object]:
    kind = draw(st.sampled_from(["truncate", "flip", "both", "zero_block"]))
    m: dict[str, object] = {"kind": kind, "target": draw(st.sampled_from(["carrier", "child", "both"]))}
    if kind in ("truncate", "both"):
        m["cut"] = draw(st.integers(min_value=0, max_value=size))
    if kind in ("flip", "both"):
        m["flips"] = draw(st.lists(st.tuples(st.integers(0, size - 1), st.integers(1, 255)), min_size=1, max_size=24))
    if kind == "zero_block":
        start = draw(st.integers(0, size - 1))
        m["block"] = (start, start + draw(st.integers(1, 4096)))
    return m


def _mutate(data: bytes, m: dict[str, object]) -> bytes:
    buf = bytearray(data)
    for pos, x in m.get("flips", []):  # type: ignore[attr-defined]
        if pos < len(buf):
            buf[pos] ^= x
    if "block" in m:
        a, b = m["block"]  # type: ignore[misc]
        buf[a:b] = bytes(len(buf[a:b]))
    if "cut" in m:
        buf = buf[: int(m["cut"])]  # type: ignore[call-overload]
    return bytes(buf)


def _check_one(carrier: bytes, child: bytes, m: dict[str, object]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        c = d / "carrier.ulg"
        ch = d / "child.ulg"
        c.write_bytes(_mutate(carrier, m) if m["target"] in ("carrier", "both") else carrier)
        ch.write_bytes(_mutate(child, m) if m["target"] in ("child", "both") else child)
        # library level: no exception other than InputFileError
        try:
            res = analyze(c, ch, CFG)
        except InputFileError as exc:
            assert "\n" not in str(exc)
            res = None
        if res is not None:
            write_outputs(res, d / "lib", figures=False)
            data = json.loads((d / "lib" / "metrics.json").read_text())
            assert data["status"] == ("partial" if res.errors() else "ok")
            assert set(data["metrics"]) >= {"independent_flight_s", "mission_success"}
        # CLI level: exit code and one error line
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["logs", "analyze", str(c), str(ch), "--out", str(d / "cli"), "--no-figures"])
        assert rc in (0, 2)
        if rc == 2:
            lines = err.getvalue().strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("skydock: error: "), err.getvalue()
        else:
            assert err.getvalue() == ""
        assert "unexpected" not in err.getvalue(), err.getvalue()  # the CLI's safety net never fired


def _fuzz(tiny_pair: tuple[Path, Path], n: int) -> None:
    carrier, child = (p.read_bytes() for p in tiny_pair)

    @settings(max_examples=n, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(m=mutation(min(len(carrier), len(child))))
    def run(m: dict[str, object]) -> None:
        _check_one(carrier, child, m)

    run()


def test_fuzz_truncate_and_flip(tiny_pair: tuple[Path, Path]) -> None:
    _fuzz(tiny_pair, 40)


@pytest.mark.slow
def test_fuzz_truncate_and_flip_long(tiny_pair: tuple[Path, Path]) -> None:
    _fuzz(tiny_pair, 600)


def test_header_and_definition_damage(tiny_pair: tuple[Path, Path]) -> None:
    """Targeted damage: header magic, flag bits, format messages, every cut in the definitions."""
    carrier, child = (p.read_bytes() for p in tiny_pair)
    cases: list[dict[str, object]] = [
        {"kind": "flip", "target": "carrier", "flips": [(0, 1)]},  # magic
        {"kind": "flip", "target": "carrier", "flips": [(16 + 3 + 8, 2)]},  # incompat flag bit
        {"kind": "flip", "target": "carrier", "flips": [(16 + 3 + 16, 0x80)]},  # appended offset
        {"kind": "flip", "target": "child", "flips": [(7, 0x40)]},  # version byte
    ]
    cases += [{"kind": "truncate", "target": "carrier", "cut": c} for c in (0, 8, 16, 17, 40, 59, 100, 300, 1000, 3000)]
    cases += [{"kind": "flip", "target": "carrier", "flips": [(p, 0x5A)]} for p in range(60, 3000, 97)]
    for m in cases:
        _check_one(carrier, child, m)
