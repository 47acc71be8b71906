"""``skydock.fieldlog`` knows no simulator: what its modules import, checked statically and at run time.

Static: every import statement of every module (also those inside functions and under
``TYPE_CHECKING``) names only the standard library, third-party packages, ``skydock.fieldlog``
itself or the few shared skydock modules in ``ALLOWED``; the imports among fieldlog's own
modules form no circle. Run time: a fresh interpreter that analyses a synthetic log pair and
writes its outputs has loaded no module of ``skydock.sim``, ``skydock.mission`` or
``skydock.autonomy``.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import skydock.fieldlog

PKG_DIR = Path(skydock.fieldlog.__file__).parent
MODULES = sorted(p for p in PKG_DIR.glob("*.py"))
# shared skydock modules fieldlog may use (none imports a simulator or the mission code)
ALLOWED = {"skydock.errors", "skydock.config_base", "skydock.runio", "skydock.rotations"}
# the command layer reads the root config (which aggregates every section); only fieldlog.cli may
CLI_ONLY = {"skydock.config", "skydock.cli"}
FORBIDDEN_AT_RUN_TIME = ("skydock.sim", "skydock.mission", "skydock.autonomy")


def _imports(path: Path) -> set[str]:
    """Absolute names of every module imported anywhere in ``path`` (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg = "skydock.fieldlog"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}".startswith(pkg + "."))
    return out


def _own(name: str) -> str | None:
    """The fieldlog module a name refers to (``skydock.fieldlog.x`` or an attribute of it), else None."""
    parts = name.split(".")
    if parts[:2] != ["skydock", "fieldlog"] or len(parts) < 3:
        return None
    return parts[2] if (PKG_DIR / f"{parts[2]}.py").exists() else None


def test_the_module_list_is_complete() -> None:
    names = {p.stem for p in MODULES}
    assert {"analysis", "events", "figures", "reader", "report", "result", "ulog_writer"} <= names
    assert "sim_logs" not in names  # the simulated-mission export lives in skydock.mission.ulog_export


def test_fieldlog_imports_only_itself_and_the_shared_modules() -> None:
    bad: list[str] = []
    for path in MODULES:
        for name in sorted(_imports(path)):
            if not name.startswith("skydock") or name.startswith("skydock.fieldlog") or name == "skydock":
                continue
            allowed = ALLOWED | (CLI_ONLY if path.stem == "cli" else set())
            if not any(name == a or name.startswith(a + ".") for a in allowed):
                bad.append(f"{path.name}: {name}")
    assert not bad, "fieldlog imports outside its allowed set: " + ", ".join(bad)


def test_fieldlog_modules_import_each_other_without_a_circle() -> None:
    graph = {p.stem: {m for n in _imports(p) if (m := _own(n)) and m != p.stem} for p in MODULES}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                raise AssertionError("import circle: " + " -> ".join([*stack[stack.index(nxt) :], nxt]))
            if nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert "analysis" not in graph["figures"]
    assert "analysis" not in graph["report"]


_PROBE = r"""
import importlib, json, sys, tempfile
from pathlib import Path
out = Path(sys.argv[1])
from skydock.fieldlog.synthetic import SyntheticTrial, write_pair
from skydock.fieldlog.config import FieldLogConfig
from skydock.fieldlog.analysis import analyze, write_outputs
for name in sys.argv[2:]:
    importlib.import_module("skydock.fieldlog." + name)
trial = SyntheticTrial(duration_s=60.0, takeoff_s=4.0, release_s=16.0, independent_flight_s=24.0,
                       child_log_start_s=-2.0, gps_hz=5.0, attitude_hz=10.0, thrust_hz=10.0, mag_hz=5.0,
                       local_hz=10.0, range_hz=5.0, seed=2)
c, ch = write_pair(trial, out / "logs")
res = analyze(c, ch, FieldLogConfig())
write_outputs(res, out / "run", figures=False)
print(json.dumps({"events": [e.kind for e in res.events.events], "modules": sorted(m for m in sys.modules if m.startswith("skydock"))}))
"""


def test_analysing_a_log_pair_loads_no_simulator_module(tmp_path: Path) -> None:
    names = [p.stem for p in MODULES if p.stem not in ("__init__", "cli")]
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(tmp_path), *names], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["events"] == ["takeoff", "release", "docking", "landing"]
    loaded = [m for m in got["modules"] if m.startswith(FORBIDDEN_AT_RUN_TIME)]
    assert not loaded, f"fieldlog loaded simulator/mission modules: {loaded}"
