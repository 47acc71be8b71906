"""``skydock sweep``: one-at-a-time ablation and robustness curves on common held-out episodes.

Writes into the run folder: the resolved ``config.toml``, ``sweep.csv`` (one row per
parameter x value x controller), one figure per parameter (``sweep_<param>.png``),
``report.md`` and, last, ``metrics.json`` (schema ``skydock-sweep/1``; its presence marks
a complete run). The sweep itself is :mod:`skydock.evaluation.sweep`; see ``docs/sweep.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import config_int, controller_list, input_file, output_dir
from skydock.config import SkydockConfig, load_config, to_toml
from skydock.controllers.registry import CONTROLLER_NAMES, make_controller
from skydock.errors import SkydockError
from skydock.evaluation.campaign import DEFAULT_BATCH
from skydock.evaluation.sweep import (
    ALIASES,
    DEFAULT_EPISODES,
    SweepParam,
    build_grid,
    figure_name,
    plot_parameter,
    run_sweep,
    sweep_csv,
    sweep_report,
)
from skydock.runio import prepare_run_dir, write_json_atomic, write_text_atomic
from skydock.runstate import CampaignState, controller_identity
from skydock.sim.worlds import WORLDS


def parse_controllers(text: str | None) -> list[str]:
    """``"ppo,pd"`` -> ``["ppo", "pd"]`` (every registered controller when ``None``)."""
    if text is None:
        return list(CONTROLLER_NAMES)
    from skydock.commands.evaluate import parse_controller_names

    return parse_controller_names(text)


def run_sweep_to_dir(
    cfg: SkydockConfig,
    grid: Sequence[SweepParam],
    controllers: Sequence[str] | Mapping[str, str],
    out_dir: str | Path,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    world: str = "terminal",
    batch: int = DEFAULT_BATCH,
    force: bool = False,
    progress: bool = False,
    pd_gains_source: str | None = None,
    resume: bool = False,
) -> dict[str, Any]:
    """Run the sweep and write the run folder; returns the metrics dict (with ``wall_s``, seconds).

    ``pd_gains_source`` says where the PD's gains came from (recorded in ``metrics.json``).
    ``resume``: continue a killed run of the same sweep from its completed points. ``metrics.json``,
    ``sweep.csv`` and ``report.md`` depend only on the campaign; wall-clock times go to ``timing.json``.
    """
    if world not in WORLDS:
        raise SkydockError(f"unknown world {world!r}; choose from {', '.join(WORLDS)}")
    if episodes < 1:
        raise SkydockError(f"--episodes must be at least 1, got {episodes}")
    kinds = dict(controllers) if isinstance(controllers, Mapping) else {n: n for n in controllers}
    # a missing or bad policy file fails here, before anything is written
    made = {kind: make_controller(kind, cfg) for kind in dict.fromkeys(kinds.values())}
    identity = {
        "config": to_toml(cfg),
        "grid": [
            {"param": p.name, "keys": list(p.keys), "values": list(p.values), "fixed": dict(p.fixed)} for p in grid
        ],
        "controllers": kinds,
        "policies": {k: controller_identity(c) for k, c in made.items()},
        "episodes": int(episodes),
        "seed": int(seed),
        "world": world,
        "batch": int(batch),
    }
    state = CampaignState(out_dir, "sweep", identity, resume=resume, force=force, outputs=SWEEP_OUTPUTS)
    out = state.out
    t0 = time.perf_counter()
    write_text_atomic(out / "config.toml", to_toml(cfg))
    metrics = run_sweep(
        cfg, grid, controllers, episodes=episodes, seed=seed, world=world, batch=batch, progress=progress, state=state
    )
    timing = metrics.pop("timing")
    write_text_atomic(out / "sweep.csv", sweep_csv(metrics))
    figures: dict[str, str] = {}
    for spec in metrics["grid"]:
        figures[spec["param"]] = figure_name(spec["param"])
        plot_parameter(metrics, spec, out / figures[spec["param"]])
    if pd_gains_source is not None:
        from skydock.commands.evaluate import pd_gains_record

        metrics["pd_gains"] = pd_gains_record(cfg, pd_gains_source)
    metrics["files"] = {
        "config": "config.toml",
        "csv": "sweep.csv",
        "report": "report.md",
        "figures": figures,
    }
    write_text_atomic(out / "report.md", sweep_report(metrics, figures))
    timing["wall_s"] = time.perf_counter() - t0
    write_json_atomic(out / "timing.json", timing)
    write_json_atomic(out / "metrics.json", metrics)  # last: its presence marks a complete run
    state.finish()
    return {**metrics, "wall_s": timing["wall_s"], "timing": timing}


# what a sweep writes into its run folder (removed by --force before a new campaign)
SWEEP_OUTPUTS = ("config.toml", "metrics.json", "timing.json", "sweep.csv", "report.md", "sweep_*.png")


def _sweep(args: argparse.Namespace) -> int:
    names = parse_controllers(args.controllers)
    if args.episodes < 1:
        raise SkydockError(f"--episodes must be at least 1, got {args.episodes}")
    if (Path(args.out) / "metrics.json").exists() and not args.force and not args.resume:
        prepare_run_dir(args.out, force=False)  # its one-line error, before the config builds (seconds)
    from skydock.commands.evaluate import resolve_pd_gains

    # the shipped tuned PD gains unless gains are given
    cfg, pd_source = resolve_pd_gains(load_config(args.config, args.overrides), names, args.pd_gains)
    seed = cfg.evaluation.seed if args.seed is None else args.seed
    if seed < 0:
        raise SkydockError(f"--seed must be at least 0, got {seed}")
    grid = build_grid(args.params, cfg)  # every value is validated before anything runs
    metrics = run_sweep_to_dir(
        cfg,
        grid,
        names,
        args.out,
        episodes=args.episodes,
        seed=seed,
        world=args.world,
        force=args.force,
        progress=not args.quiet,
        pd_gains_source=pd_source,
        resume=args.resume,
    )
    if pd_source is not None:
        print(f"pd gains: {pd_source}", file=sys.stderr)
    if not args.quiet:
        print(
            f"wrote {args.out}: {metrics['n_points']} point{'s' * (metrics['n_points'] != 1)} x {len(names)} controller"
            f"{'s' * (len(names) != 1)} x {args.episodes} episode{'s' * (args.episodes != 1)} "
            f"({metrics['wall_s']:.1f} s)",
            file=sys.stderr,
        )
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sweep",
        help="one-at-a-time ablation/robustness sweep on common held-out episodes; metrics.json, sweep.csv, figures, report.md",
        description="Vary one parameter at a time (all others at the config) and evaluate every controller on the "
        "same held-out episodes at each point.",
    )
    add_config_arguments(p)
    p.add_argument(
        "--param",
        dest="params",
        metavar="KEY=V1,V2,...",
        action="append",
        default=[],
        help="a config key or an alias and its values (repeatable); aliases: "
        + ", ".join(ALIASES)
        + " (default: all eight over their default values)",
    )
    p.add_argument(
        "--controllers",
        type=controller_list,
        default=None,
        help=f"comma-separated controllers (default: all, {','.join(CONTROLLER_NAMES)})",
    )
    p.add_argument(
        "--episodes",
        type=config_int("evaluation.episodes"),
        default=DEFAULT_EPISODES,
        help="episodes per point and controller (default %(default)s)",
    )
    p.add_argument("--world", choices=WORLDS, default="terminal", help="simulation world (default terminal)")
    p.add_argument(
        "--pd-gains",
        metavar="FILE",
        type=input_file("PD gains file"),
        help="PD gains (pd_gains.toml / pd_tuning.json); default: the shipped tuned gains unless the config sets them",
    )
    p.add_argument(
        "--seed",
        type=config_int("evaluation.seed"),
        default=None,
        help="campaign seed in the held-out seed space, the same at every point (default: evaluation.seed)",
    )
    p.add_argument("--out", required=True, metavar="DIR", type=output_dir, help="run folder")
    p.add_argument(
        "--force", action="store_true", help="replace the results (complete or partial) in an existing run folder"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run of the same sweep in --out from its completed points",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary on stderr")
    p.set_defaults(func=_sweep)
