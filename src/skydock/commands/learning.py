"""``skydock train``, ``skydock tune-pd``, ``skydock tune-mpc`` and ``skydock reproduce`` (the main job)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import config_int, config_int_from, input_file, output_dir
from skydock.config import SkydockConfig, load_config, to_toml, with_overrides
from skydock.runio import prepare_run_dir, write_text_atomic


def _command_line() -> str:
    return "skydock " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _cfg(args: argparse.Namespace) -> SkydockConfig:
    cfg = load_config(args.config, args.overrides)
    if getattr(args, "seed", None) is not None:
        cfg = with_overrides(cfg, {"training.seed": args.seed})
    if getattr(args, "world", None) is not None:
        cfg = with_overrides(cfg, {"training.world": args.world})
    return cfg


def _train(args: argparse.Namespace) -> int:
    from skydock.learning.train import train

    cfg = _cfg(args)
    out = prepare_run_dir(args.out, args.force, marker="train_metrics.json")
    res = train(cfg, out, progress=not args.quiet, command=_command_line())
    m = res.metrics
    print(
        f"trained: selected update {m['selected_update']} "
        f"(checkpoint success {m['selected_checkpoint_success_rate']:.4f}), "
        f"{m['ppo_transitions']} PPO transitions in {m['wall_time_s']:.1f} s; policy: {out / 'policy.npz'}"
    )
    return 0


def _tune(args: argparse.Namespace) -> int:
    from skydock.learning.tune_pd import tune_pd

    cfg = load_config(args.config, args.overrides)
    if args.seed is not None:
        cfg = with_overrides(cfg, {"tuning.seed": args.seed})
    if args.world is not None:
        cfg = with_overrides(cfg, {"tuning.world": args.world})
    out = prepare_run_dir(args.out, args.force, marker="pd_tuning.json")
    write_text_atomic(out / "config.toml", to_toml(cfg))
    r = tune_pd(cfg, out, progress=not args.quiet)
    print(
        f"tuned PD: success {r['tuning_success_rate']:.4f} on {r['episodes_per_trial']} tuning episodes "
        f"(trial {r['best_trial']} of {r['trials']}); gains: {out / 'pd_gains.toml'}"
    )
    return 0


def _tune_mpc(args: argparse.Namespace) -> int:
    from skydock.learning.tune_mpc import tune_mpc

    cfg = load_config(args.config, args.overrides)
    if args.seed is not None:
        cfg = with_overrides(cfg, {"tuning.seed": args.seed})
    if args.world is not None:
        cfg = with_overrides(cfg, {"tuning.world": args.world})
    out = prepare_run_dir(args.out, args.force, marker="mpc_tuning.json")
    write_text_atomic(out / "config.toml", to_toml(cfg))
    r = tune_mpc(cfg, out, progress=not args.quiet)
    print(
        f"tuned MPC: success {r['tuning_success_rate']:.4f} on {r['episodes_per_trial']} tuning episodes "
        f"(trial {r['best_trial']} of {r['trials']}, {int(r['tuning_solver_failures'])} solver failures); "
        f"parameters: {out / 'mpc_params.toml'}"
    )
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from skydock.reproduce import reproduce

    cfg = load_config(args.config, args.overrides)
    out = prepare_run_dir(args.out, args.force, marker="metrics.json")
    summary = reproduce(
        cfg,
        out,
        policy_path=Path(args.policy) if args.policy else None,
        pd_gains_path=Path(args.pd_gains) if args.pd_gains else None,
        episodes=args.episodes,
        progress=not args.quiet,
        command=_command_line(),
        mission_trials=args.mission_trials,
        compensated_episodes=args.compensated_episodes,
    )
    for line in summary:
        print(line)
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("train", help="behaviour-cloning warm start + PPO, in MuJoCo (default) or the surrogate")
    add_config_arguments(p)
    p.add_argument("--out", required=True, type=output_dir, help="run folder")
    p.add_argument(
        "--seed", type=config_int("training.seed"), default=None, help="training seed (overrides training.seed)"
    )
    p.add_argument(
        "--world",
        choices=("rigid", "terminal"),
        default=None,
        help="training world: the MuJoCo rigid-body world (rigid, as the paper) or the first-order surrogate "
        "(terminal, fast); default training.world (rigid)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)

    p = sub.add_parser("tune-pd", help="tune the PD baseline's gains (Optuna) on tuning seeds")
    add_config_arguments(p)
    p.add_argument(
        "--world", choices=("rigid", "terminal"), default=None, help="tuning world (default tuning.world, rigid)"
    )
    p.add_argument("--seed", type=config_int("tuning.seed"), default=None, help="tuning seed (overrides tuning.seed)")
    p.add_argument("--out", required=True, type=output_dir, help="run folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_tune)

    p = sub.add_parser(
        "tune-mpc", help="tune the MPC baseline's weights and corridor (Optuna) on the PD tuning's episodes"
    )
    add_config_arguments(p)
    p.add_argument(
        "--world", choices=("rigid", "terminal"), default=None, help="tuning world (default tuning.world, rigid)"
    )
    p.add_argument("--seed", type=config_int("tuning.seed"), default=None, help="tuning seed (overrides tuning.seed)")
    p.add_argument("--out", required=True, type=output_dir, help="run folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_tune_mpc)

    p = sub.add_parser(
        "reproduce", help="the main job: train, tune the PD baseline, evaluate held-out, write the report"
    )
    add_config_arguments(p)
    p.add_argument("--out", type=output_dir, default="runs/reproduce", help="run folder (default runs/reproduce)")
    p.add_argument(
        "--policy", type=input_file("policy file"), default=None, help="skip training and evaluate this policy file"
    )
    p.add_argument(
        "--pd-gains",
        type=input_file("PD gains file"),
        default=None,
        help="skip tuning and use these PD gains (pd_gains.toml)",
    )
    p.add_argument(
        "--episodes",
        type=config_int("evaluation.episodes"),
        default=None,
        help="held-out episodes (default evaluation.episodes)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--mission-trials",
        type=config_int_from("mission.trials", 0),
        default=20,
        help="full missions per outdoor condition in MuJoCo with the trained policy (0: skip; default 20)",
    )
    p.add_argument(
        "--compensated-episodes",
        type=config_int_from("evaluation.episodes", 0),
        default=500,
        help="held-out episodes of the same controllers with skydock's latency-compensated estimator, reported "
        "beside the paper's configuration (0: skip; default 500)",
    )
    p.set_defaults(func=_reproduce)
