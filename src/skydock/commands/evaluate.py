"""``skydock evaluate``: held-out evaluation of controllers on common episodes.

Writes into the run folder: the resolved ``config.toml``, ``metrics.json`` (per-controller
metrics, paired comparisons, paper targets, seeds), ``episodes.csv`` (one row per
controller x episode, with outcome and failure class), the figures and ``report.md``.
:func:`run_evaluation` is the same thing as a function, for ``skydock reproduce``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import config_float, config_int, config_int_from, controller_list, input_file, output_dir
from skydock.config import MARKER_MODELS, SkydockConfig, load_config, to_toml, with_overrides
from skydock.controllers.base import Controller
from skydock.controllers.registry import CONTROLLER_NAMES, make_controller
from skydock.errors import SkydockError
from skydock.evaluation.campaign import (
    DEFAULT_BATCH,
    DEFAULT_EPISODES,
    DEFAULT_SEED,
    EpisodeTable,
    evaluate_controllers,
)
from skydock.evaluation.failure_classes import (
    FailureClassConfig,
    FailureLabels,
    label_failures,
    signature_details,
    signature_rates,
)
from skydock.evaluation.metrics import all_paired_comparisons, controller_metrics
from skydock.evaluation.report import (
    FIG_FAILURES,
    FIG_HELDOUT,
    FIG_TRACES,
    PAPER_TARGETS,
    PaperTarget,
    check_paper_targets,
    plot_failure_classes,
    plot_heldout_comparison,
    plot_traces,
    write_report,
)
from skydock.rng import SEED_SPACE_EVAL, SEED_SPACE_TRAIN, SEED_SPACE_TUNE
from skydock.runio import write_json_atomic, write_text_atomic
from skydock.runstate import CampaignState, controller_identity
from skydock.sim.outcomes import Outcome
from skydock.sim.terminal import EPISODE_FIELDS
from skydock.sim.worlds import WORLDS

METRICS_SCHEMA = "skydock-evaluation/1"
_SPACE_NAMES = {SEED_SPACE_TRAIN: "train", SEED_SPACE_TUNE: "tune", SEED_SPACE_EVAL: "eval"}
_OUTCOME_LABELS = {int(o): o.label for o in Outcome}


def parse_controller_names(text: str) -> list[str]:
    """``"ppo,pd"`` -> ``["ppo", "pd"]``; unknown or empty names raise :class:`SkydockError`."""
    names: list[str] = []
    for part in text.split(","):
        name = part.strip().lower()
        if not name:
            continue
        if name not in CONTROLLER_NAMES:
            raise SkydockError(
                f"unknown controller {name!r} in --controllers; choose from {', '.join(CONTROLLER_NAMES)}"
            )
        if name not in names:
            names.append(name)
    if not names:
        raise SkydockError(f"--controllers is empty; choose from {', '.join(CONTROLLER_NAMES)}")
    return names


def failure_class_config(cfg: SkydockConfig) -> FailureClassConfig:
    """The thresholds from the root config once it has an ``evaluation.failure_classes`` section, else defaults."""
    section = getattr(getattr(cfg, "evaluation", None), "failure_classes", None)
    return section if isinstance(section, FailureClassConfig) else FailureClassConfig()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _fmt(v: float) -> str:
    return "" if not np.isfinite(v) else f"{v:.6g}"


def episodes_csv(tables: Mapping[str, EpisodeTable], labels: Mapping[str, FailureLabels]) -> str:
    """One row per controller x episode: index, outcome, failure class and signature, every field.

    Nothing in it depends on how the episodes were batched (an episode is defined by its index).
    """
    fields = [k for k in EPISODE_FIELDS if k != "outcome"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["controller", "episode", "outcome", "success", "failure_class", "failure_signature", *fields])
    for name, t in tables.items():
        lab = labels[name]
        outcome = t.outcome
        cols = [np.asarray(t[k], dtype=float) for k in fields]
        ep = t["episode"]
        for i in range(t.n):
            o = int(outcome[i])
            w.writerow(
                [
                    name,
                    int(ep[i]),
                    _OUTCOME_LABELS[o],
                    int(o == Outcome.SUCCESS),
                    lab.failure_class[i],
                    lab.signature[i],
                    *(_fmt(c[i]) for c in cols),
                ]
            )
    return buf.getvalue()


def build_metrics(
    tables: Mapping[str, EpisodeTable],
    labels: Mapping[str, FailureLabels],
    cfg: SkydockConfig,
    fc: FailureClassConfig,
    world: str = "terminal",
    policy: Mapping[str, Any] | None = None,
    targets: Sequence[PaperTarget] = PAPER_TARGETS,
) -> dict[str, Any]:
    """The ``metrics.json`` dict."""
    meta = next(iter(tables.values())).meta
    controllers: dict[str, Any] = {}
    for name, t in tables.items():
        m = controller_metrics(t)
        lab = labels[name]
        m["failure_classes"] = lab.counts()
        m["failure_signatures"] = lab.signature_counts()
        m["failure_signature_details"] = signature_details(lab, t.outcome)
        m["signature_rates"] = signature_rates(lab, t.outcome)
        controllers[name] = m
    metrics: dict[str, Any] = {
        "schema": METRICS_SCHEMA,
        "world": world,
        "episodes": meta["episodes"],
        "seed": meta["seed"],
        "seed_space": meta["seed_space"],
        "seed_space_name": _SPACE_NAMES.get(meta["seed_space"], "custom"),
        "difficulty": meta["difficulty"],
        "batch": meta["batch"],
        "batch_sizes": meta["batch_sizes"],
        "max_steps": meta["max_steps"],
        "control_dt_s": cfg.timing.control_dt_s,
        "time_limit_s": cfg.episode.time_limit_s,
        "policy": dict(policy) if policy else None,
        "failure_class_thresholds": fc.as_dict(),
        "controllers": controllers,
        "paired": all_paired_comparisons(tables),
    }
    metrics["paper_targets"] = check_paper_targets(metrics, targets)
    return metrics


def run_evaluation(
    cfg: SkydockConfig,
    controllers: Sequence[Controller] | Mapping[str, Controller],
    out_dir: str | Path,
    episodes: int = DEFAULT_EPISODES,
    seed: int = DEFAULT_SEED,
    difficulty: float = 1.0,
    batch: int = DEFAULT_BATCH,
    trace_episodes: int = 6,
    force: bool = False,
    policy_path: str | Path | None = None,
    world: str = "terminal",
    extra_sections: Mapping[str, str] | Sequence[tuple[str, str]] | None = None,
    figures: bool = True,
    policy_paths: Mapping[str, str | Path] | None = None,
    pd_gains_source: str | None = None,
    progress: bool = False,
    tables_out: dict[str, EpisodeTable] | None = None,
    resume: bool = False,
    pair_statistical_marker: bool = True,
) -> dict[str, Any]:
    """Evaluate in the held-out seed space and write the run folder; returns the metrics dict.

    ``policy_paths``: the file of each learned controller by name (recorded with its digest);
    ``policy_path`` is the ``ppo`` one. ``pd_gains_source`` says where the PD's gains came from.
    ``tables_out``: filled with each controller's episode table. ``resume``: continue a killed
    run of the same campaign from its completed shards (:mod:`skydock.runstate`).

    With ``sensors.marker.model = rendered`` and ``pair_statistical_marker``, every controller also
    runs the same episodes with the paper's statistical marker model, and ``metrics.json`` /
    the report compare the two (:mod:`skydock.evaluation.marker_models`).

    ``metrics.json`` and ``episodes.csv`` depend only on the campaign (byte for byte, resumed
    or not, whatever ``batch``); wall-clock times go to ``timing.json``. The returned dict
    carries ``wall_s`` besides.
    """
    if world not in WORLDS:
        raise SkydockError(f"unknown world {world!r}; choose from {', '.join(WORLDS)}")
    if episodes < 1:
        raise SkydockError(f"--episodes must be at least 1, got {episodes}")
    if batch < 1:
        raise SkydockError(f"--batch must be at least 1, got {batch}")
    if not 0.0 <= difficulty <= 1.0:
        raise SkydockError(f"--difficulty must be in [0, 1], got {difficulty}")
    ctrl_list = list(controllers.values()) if isinstance(controllers, Mapping) else list(controllers)
    identity = {
        "config": to_toml(cfg),
        "controllers": [controller_identity(c) for c in ctrl_list],
        "episodes": int(episodes),
        "seed": int(seed),
        "seed_space": SEED_SPACE_EVAL,
        "difficulty": float(difficulty),
        "batch": int(batch),
        "trace_episodes": int(trace_episodes),
        "world": world,
    }
    state = CampaignState(out_dir, "evaluate", identity, resume=resume, force=force, outputs=EVALUATE_OUTPUTS)
    out = state.out
    t0 = time.perf_counter()
    write_text_atomic(out / "config.toml", to_toml(cfg))
    tables = evaluate_controllers(
        controllers,
        cfg,
        episodes=episodes,
        seed=seed,
        seed_space=SEED_SPACE_EVAL,
        difficulty=difficulty,
        batch=batch,
        trace_episodes=trace_episodes,
        world=world,
        progress=progress,
        state=state,
    )
    if tables_out is not None:
        tables_out.update(tables)
    marker_comparison = None
    if cfg.sensors.marker.model == "rendered" and pair_statistical_marker:
        marker_comparison = _pair_with_statistical_marker(
            cfg, controllers, tables, episodes, seed, difficulty, batch, world, progress, state
        )
        extra_sections = [
            *_sections(extra_sections),
            ("Rendered vision vs the statistical marker model", marker_comparison[1]),
        ]
    fc = failure_class_config(cfg)
    labels = {name: label_failures(t, fc) for name, t in tables.items()}
    policy = None
    if policy_path is not None:
        p = Path(policy_path)
        policy = {"path": str(p), "sha256": _sha256(p)}
    metrics = build_metrics(tables, labels, cfg, fc, world=world, policy=policy)
    paths = dict(policy_paths or {})
    if policy_path is not None:
        paths.setdefault("ppo", policy_path)
    metrics["policies"] = {n: {"path": str(Path(f)), "sha256": _sha256(Path(f))} for n, f in paths.items()}
    if "pd" in tables:
        metrics["pd_gains"] = pd_gains_record(cfg, pd_gains_source or "config")
    if marker_comparison is not None:
        metrics["marker_model_comparison"] = marker_comparison[0]
    write_text_atomic(out / "episodes.csv", episodes_csv(tables, labels))
    if figures:
        plot_heldout_comparison(metrics, tables, out / FIG_HELDOUT)
        plot_failure_classes(metrics, out / FIG_FAILURES)
        g = cfg.autonomy.gate
        plot_traces(tables, out / FIG_TRACES, tau_max_s=g.tau_max_s, r_gate_m=g.r_gate_m)
    wall = time.perf_counter() - t0
    timing = {
        "wall_s": wall,
        "controllers_wall_s": {n: t.meta.get("wall_s") for n, t in tables.items()},
        "resumed_units": state.resumed,
    }
    write_report(out, {**metrics, "wall_s": wall}, PAPER_TARGETS, extra_sections)
    write_json_atomic(out / "timing.json", timing)
    write_json_atomic(out / "metrics.json", metrics)  # last: its presence marks a complete run
    state.finish()
    return {**metrics, "wall_s": wall}


def _sections(extra: Mapping[str, str] | Sequence[tuple[str, str]] | None) -> list[tuple[str, str]]:
    if extra is None:
        return []
    return list(extra.items()) if isinstance(extra, Mapping) else list(extra)


def _pair_with_statistical_marker(
    cfg: SkydockConfig,
    controllers: Sequence[Controller] | Mapping[str, Controller],
    rendered: Mapping[str, EpisodeTable],
    episodes: int,
    seed: int,
    difficulty: float,
    batch: int,
    world: str,
    progress: bool,
    state: CampaignState,
) -> tuple[dict[str, Any], str]:
    """Run the controllers again on the same episodes with the paper's marker model; the comparison and its section."""
    from skydock.evaluation.marker_models import PAPER_SUFFIX, marker_comparison_section, marker_model_comparison

    paper_cfg = with_overrides(cfg, {"sensors.marker.model": "paper"})
    ctrl = dict(controllers) if isinstance(controllers, Mapping) else {c.name: c for c in controllers}
    stat = evaluate_controllers(
        {f"{n}{PAPER_SUFFIX}": c for n, c in ctrl.items()},
        paper_cfg,
        episodes=episodes,
        seed=seed,
        seed_space=SEED_SPACE_EVAL,
        difficulty=difficulty,
        batch=batch,
        trace_episodes=0,
        world=world,
        progress=progress,
        state=state,
    )
    statistical = {n.removesuffix(PAPER_SUFFIX): t for n, t in stat.items()}
    comp = marker_model_comparison(rendered, statistical, cfg)
    return comp, marker_comparison_section(comp)


EVALUATE_OUTPUTS = (
    "config.toml",
    "metrics.json",
    "timing.json",
    "episodes.csv",
    "report.md",
    FIG_HELDOUT,
    FIG_FAILURES,
    FIG_TRACES,
)


def resolve_pd_gains(
    cfg: SkydockConfig, names: Sequence[str], pd_gains: str | None
) -> tuple[SkydockConfig, str | None]:
    """The config with the PD gains to evaluate, and where they came from (None without a ``pd`` controller).

    ``pd_gains`` (a ``pd_gains.toml`` / ``pd_tuning.json`` file) wins; else gains the user set in the
    config are kept ("config gains"); else, where the config holds the built-in untuned defaults, the
    shipped tuned gains are used. ``pd_gains`` without ``pd`` in ``names`` is an error.
    """
    from skydock.config import PDConfig
    from skydock.controllers.policy import shipped_pd_gains_path
    from skydock.learning.tune_pd import pd_config_from_file

    if "pd" not in names:
        if pd_gains is not None:
            raise SkydockError("--pd-gains is only used by the pd controller, which is not in --controllers")
        return cfg, None
    if pd_gains is not None:
        return pd_config_from_file(Path(pd_gains), cfg), f"tuned gains from {pd_gains}"
    if cfg.autonomy.pd != PDConfig():
        return cfg, "config gains (set by the user)"
    shipped = shipped_pd_gains_path()
    if shipped.is_file():
        return pd_config_from_file(shipped, cfg), f"shipped tuned gains ({shipped.name})"
    return cfg, "config gains (built-in defaults, untuned)"


def pd_gains_record(cfg: SkydockConfig, source: str | None) -> dict[str, Any] | None:
    """The ``metrics.json`` entry for the PD's gains and their source (None without a PD)."""
    from dataclasses import asdict

    return None if source is None else {"source": source, "gains": asdict(cfg.autonomy.pd)}


def _evaluate(args: argparse.Namespace) -> int:
    from skydock.controllers.policy import shipped_policy_path
    from skydock.controllers.registry import POLICY_CONTROLLERS

    names = parse_controller_names(args.controllers)
    files = {"ppo": args.policy, "bc": args.bc_policy, "ppo_long": args.long_policy}
    for name, path in files.items():
        if path is not None and name not in names:
            flag = {"ppo": "--policy", "bc": "--bc-policy", "ppo_long": "--long-policy"}[name]
            raise SkydockError(f"{flag} is only used by the {name} controller, which is not in --controllers")
    cfg, pd_source = resolve_pd_gains(load_config(args.config, args.overrides), names, args.pd_gains)
    episodes = cfg.evaluation.episodes if args.episodes is None else args.episodes
    seed = cfg.evaluation.seed if args.seed is None else args.seed
    difficulty = cfg.evaluation.difficulty if args.difficulty is None else args.difficulty
    world = cfg.evaluation.world if args.world is None else args.world
    if args.marker is not None:
        cfg = with_overrides(cfg, {"sensors.marker.model": args.marker})
    if cfg.sensors.marker.model == "rendered" and world != "rigid":
        raise SkydockError("--marker rendered needs the MuJoCo world's camera poses: use --world rigid")
    if episodes < 1:
        raise SkydockError(f"--episodes must be at least 1, got {episodes}")
    controllers = [make_controller(n, cfg, files.get(n)) for n in names]
    policy_paths = {
        n: Path(files[n]) if files.get(n) is not None else shipped_policy_path(n)
        for n in names
        if n in POLICY_CONTROLLERS
    }
    metrics = run_evaluation(
        cfg,
        controllers,
        args.out,
        episodes=episodes,
        seed=seed,
        difficulty=difficulty,
        batch=args.batch,
        trace_episodes=args.traces,
        force=args.force,
        policy_path=policy_paths.get("ppo"),
        world=world,
        policy_paths=policy_paths,
        pd_gains_source=pd_source,
        progress=not args.quiet,
        resume=args.resume,
    )
    for name, m in metrics["controllers"].items():
        lo, hi = m["success_ci95"]
        med = m["median_planar_error_m"]
        print(
            f"{name:8s} success {100 * m['success_rate']:6.2f} % [{100 * lo:.2f}, {100 * hi:.2f}]  "
            f"median r_xy {'n/a' if med is None else f'{100 * med:.2f} cm'}  failures {m['failures']}  "
            f"unsafe contacts {m['unsafe_contacts']}"
        )
    if pd_source is not None:
        print(f"pd gains: {pd_source}")
    for t in metrics["paper_targets"]:
        print(f"paper target {t['key']}: {t['verdict']}")
    print(f"wrote {args.out} ({metrics['wall_s']:.1f} s)", file=sys.stderr)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "evaluate",
        help="held-out evaluation of controllers on common episodes; writes metrics.json, episodes.csv, figures, report.md",
    )
    add_config_arguments(p)
    p.add_argument(
        "--policy",
        metavar="FILE",
        type=input_file("policy file"),
        help="policy file for the ppo controller (default: the shipped policy)",
    )
    p.add_argument(
        "--bc-policy",
        metavar="FILE",
        type=input_file("policy file"),
        help="policy file for the bc controller (default: the shipped one)",
    )
    p.add_argument(
        "--long-policy",
        metavar="FILE",
        type=input_file("policy file"),
        help="policy file for the ppo_long controller (default: the shipped one)",
    )
    p.add_argument(
        "--pd-gains",
        metavar="FILE",
        type=input_file("PD gains file"),
        help="PD gains (pd_gains.toml or pd_tuning.json from skydock tune-pd); default: the shipped tuned gains "
        "unless the config sets autonomy.pd",
    )
    p.add_argument(
        "--controllers",
        type=controller_list,
        default=",".join(CONTROLLER_NAMES),
        help=f"comma-separated controllers to compare (default {','.join(CONTROLLER_NAMES)})",
    )
    p.add_argument(
        "--episodes",
        type=config_int("evaluation.episodes"),
        default=None,
        help="episodes per controller (default: evaluation.episodes, 2000)",
    )
    p.add_argument(
        "--seed",
        type=config_int("evaluation.seed"),
        default=None,
        help="campaign seed, drawn in the held-out seed space (default: evaluation.seed, 0)",
    )
    p.add_argument(
        "--difficulty",
        type=config_float("evaluation.difficulty"),
        default=None,
        help="curriculum difficulty of the episodes, 0..1 (default: evaluation.difficulty, 1)",
    )
    p.add_argument(
        "--batch",
        type=config_int_from("evaluation.episodes", 1),
        default=DEFAULT_BATCH,
        help="episodes simulated at once, a memory/speed trade-off only: results do not "
        "depend on it (rigid world: rounded up to whole MuJoCo shards, docs/runs.md) "
        "(default %(default)s)",
    )
    p.add_argument(
        "--traces",
        type=config_int_from("evaluation.episodes", 0),
        default=6,
        help="episodes with per-step traces for the figure (default 6)",
    )
    p.add_argument(
        "--world",
        choices=WORLDS,
        default=None,
        help="simulation world: the MuJoCo rigid-body model (rigid) or the first-order terminal surrogate "
        "(default: evaluation.world, rigid)",
    )
    p.add_argument(
        "--marker",
        choices=MARKER_MODELS,
        default=None,
        help="marker measurements: paper (the statistical model), fitted (its fit to the detector), rendered "
        "(camera frames read by the real detector, rigid world; paired with the paper model on the same "
        "episodes) (default: sensors.marker.model, paper)",
    )
    p.add_argument("--out", required=True, metavar="DIR", type=output_dir, help="run folder")
    p.add_argument(
        "--force", action="store_true", help="replace the results (complete or partial) in an existing run folder"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run of the same campaign in --out from its completed shards",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_evaluate)
