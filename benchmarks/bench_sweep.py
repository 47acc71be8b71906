"""Sweep wall time: the default grid x 4 controllers x 500 episodes in the terminal world.

Target: under 10 min on a 2-core machine. Runs what ``skydock sweep`` runs (grid validation,
the sweep, sweep.csv, one figure per parameter, report.md, metrics.json) and prints JSON.

    .venv/bin/python benchmarks/bench_sweep.py [--episodes 500] [--out DIR]

Controllers: ppo, pd, teacher and the first other registered controller that can be built
(a policy whose file is missing is skipped); if there is none, the teacher runs a second time
under the name ``teacher_repeat``. The JSON says which, so the episode count is always that
of four controllers. The default grid has 5 values for each of five
parameters and 2 for each of three booleans: 31 points.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from skydock.bench import machine_info
from skydock.commands.sweep import run_sweep_to_dir
from skydock.config import SkydockConfig
from skydock.controllers.registry import CONTROLLER_NAMES, make_controller
from skydock.errors import SkydockError
from skydock.evaluation.sweep import build_grid, sweep_points

TARGET_S = 600.0
BASE_CONTROLLERS = ("ppo", "pd", "teacher")


def controllers(cfg: SkydockConfig) -> tuple[dict[str, str], str]:
    """Column name -> registry name, and how the fourth controller was chosen (the first that builds)."""
    kinds = {n: n for n in BASE_CONTROLLERS if n in CONTROLLER_NAMES}
    skipped: list[str] = []
    for name in (n for n in CONTROLLER_NAMES if n not in kinds):
        try:
            make_controller(name, cfg)
        except SkydockError as exc:  # e.g. a policy file that is not there yet
            skipped.append(f"{name} ({exc})")
            continue
        kinds[name] = name
        return kinds, f"fourth controller: {name}" + (f"; skipped {', '.join(skipped)}" if skipped else "")
    kinds["teacher_repeat"] = "teacher"
    note = "no fourth controller available: the teacher runs twice (teacher, teacher_repeat)"
    return kinds, note + (f"; skipped {', '.join(skipped)}" if skipped else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="keep the run folder here (default: a temporary one)")
    ap.add_argument("--progress", action="store_true", help="progress bar on stderr")
    args = ap.parse_args()

    cfg = SkydockConfig()
    kinds, note = controllers(cfg)
    out = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    t0 = time.perf_counter()
    grid = build_grid([], cfg)
    t_grid = time.perf_counter() - t0
    try:
        m = run_sweep_to_dir(
            cfg, grid, kinds, out, episodes=args.episodes, seed=args.seed, force=True, progress=args.progress
        )
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    total = time.perf_counter() - t0
    points = len(sweep_points(grid))
    episodes = points * len(kinds) * args.episodes
    timing = m["timing"]  # wall-clock times live in timing.json, not in the campaign's metrics
    point_wall = [w if w is not None else float("nan") for w in timing["points_wall_s"]]
    k_slow = max(range(len(point_wall)), key=lambda i: point_wall[i])
    slowest = {**m["points"][k_slow], "wall_s": point_wall[k_slow]}
    report = {
        "benchmark": "sweep_default_grid",
        "machine": machine_info(),
        "world": m["world"],
        "parameters": [p.name for p in grid],
        "points": points,
        "controllers": kinds,
        "controllers_note": note,
        "episodes_per_point_and_controller": args.episodes,
        "episodes": episodes,
        "grid_validation_s": round(t_grid, 3),
        "simulation_s": round(timing["sweep_wall_s"], 3),
        "wall_s": round(total, 3),
        "episodes_per_s": round(episodes / total, 1),
        "slowest_point": {"param": slowest["param"], "value": slowest["label"], "wall_s": round(slowest["wall_s"], 3)},
        "out": str(out) if args.out is not None else None,
        "target_s": TARGET_S,
        "meets_target": total < TARGET_S,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
