"""The documentation names no absolute machine paths (they differ on every checkout)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MACHINE_PATH = re.compile(r"(?<![\w.])/(work|home|root|tmp|Users|mnt|farm)/")


def test_docs_and_readme_name_no_absolute_machine_paths() -> None:
    hits = [
        f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
        for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1)
        if MACHINE_PATH.search(line)
    ]
    assert not hits, "absolute machine paths in the docs (use paths relative to the checkout): " + "; ".join(hits)
