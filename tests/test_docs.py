"""The generated parameter reference in docs/ is current."""

from __future__ import annotations

from pathlib import Path

from skydock.config import parameter_reference

DOCS = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"


def test_parameter_reference_is_current() -> None:
    assert DOCS.read_text(encoding="utf-8") == parameter_reference(), (
        "docs/parameters.md is stale: run `skydock docs` (make docs) and commit it"
    )
