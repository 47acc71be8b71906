"""``skydock mission``: randomised deploy–sortie–return–recover–descend missions in MuJoCo."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import config_int, config_int_from, input_file, output_dir
from skydock.config import MARKER_MODELS, load_config, to_toml, with_overrides
from skydock.errors import SkydockError
from skydock.mission.config import SCENARIOS
from skydock.runio import write_text_atomic
from skydock.runstate import CampaignState, controller_identity

# what a mission campaign writes into its run folder (removed by --force before a new campaign)
MISSION_OUTPUTS = (
    "config.toml",
    "metrics.json",
    "timing.json",
    "results.csv",
    "report.md",
    "logs",
    "traces",
    "trial*_analysis",
)


def _mission(args: argparse.Namespace) -> int:
    from skydock.controllers.registry import make_controller
    from skydock.mission.campaign import InvariantViolationError, run_campaign

    cfg = load_config(args.config, args.overrides)
    if args.marker is not None:
        cfg = with_overrides(cfg, {"sensors.marker.model": args.marker})
    if args.trial is not None and args.trials is not None:
        raise SkydockError("give --trials N (a campaign) or --trial K (its trial K alone), not both")
    if args.trials is None:
        args.trials = cfg.mission.trials
    trial_ids = None if args.trial is None else [args.trial]
    scenarios = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    for s in scenarios:
        cfg.mission.scenario(s)
    controller = make_controller(args.controller, cfg, args.policy)
    identity = {
        "config": to_toml(cfg),
        "scenarios": scenarios,
        "trials": args.trials if trial_ids is None else None,
        "trial": args.trial,
        "seed": args.seed,
        "controller": controller_identity(controller),
        "gps_layout": args.gps_layout,
        "keep_traces": bool(args.keep_traces),
    }
    outputs = MISSION_OUTPUTS + (tuple(scenarios) if len(scenarios) > 1 else ())
    state = CampaignState(args.out, "mission", identity, resume=args.resume, force=args.force, outputs=outputs)
    out = state.out
    write_text_atomic(out / "config.toml", to_toml(cfg))
    broken: list[str] = []
    summary: dict[str, Any] = {}
    per_scenario: dict[str, dict[str, Any]] = {}
    for s in scenarios:
        sub = out / s if len(scenarios) > 1 else out
        sub.mkdir(parents=True, exist_ok=True)
        try:
            m = run_campaign(
                cfg, s, args.trials, args.seed, controller, sub, gps_layout=args.gps_layout,
                keep_traces=args.keep_traces, progress=not args.quiet, state=state, trial_ids=trial_ids,
            )  # fmt: skip
        except InvariantViolationError as exc:
            broken.append(str(exc))
            m = json.loads((sub / "metrics.json").read_text())
            m["wall_s"] = json.loads((sub / "timing.json").read_text())["wall_s"]
        lo, hi = m["success_ci95"]
        print(
            f"{s:12s} success {m['successes']}/{m['trials']} = {100 * m['success_rate']:.1f} % "
            f"[{100 * lo:.1f}, {100 * hi:.1f}]  invariants {'ok' if m['invariants_ok'] else 'BROKEN'}  "
            f"({m['wall_s']:.1f} s)"
        )
        summary[s] = {k: m[k] for k in ("trials", "successes", "success_rate", "success_ci95", "invariants_ok")}
        per_scenario[s] = m
    if len(scenarios) > 1:
        from skydock.mission.report import write_overview_report

        write_overview_report(out, per_scenario)  # OUT/report.md above the scenarios' own reports
        write_text_atomic(out / "metrics.json", json.dumps(summary, indent=2) + "\n")
    state.finish()
    print(f"wrote {out}")
    if broken:
        raise SkydockError("; ".join(broken))
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "mission",
        help="run randomised full missions (deploy, sortie, return, recover, descend) in MuJoCo; "
        "writes ULog files per vehicle and the paper's outdoor results table",
    )
    add_config_arguments(p)
    p.add_argument("--scenario", choices=(*SCENARIOS, "all"), default="near", help="outdoor condition to simulate")
    p.add_argument(
        "--trials",
        type=config_int("mission.trials"),
        default=None,
        help="randomised missions per scenario (default: mission.trials, 100)",
    )
    p.add_argument(
        "--trial",
        type=config_int_from("mission.trials", 0),
        default=None,
        metavar="K",
        help="run trial K of the campaign alone (exactly that mission: a trial depends on --seed and K only)",
    )
    p.add_argument("--seed", type=config_int("evaluation.seed"), default=0, help="campaign seed (mission seed space)")
    p.add_argument("--controller", default="ppo", help="terminal controller: ppo (shipped policy), pd, mpc or teacher")
    p.add_argument("--policy", type=input_file("policy file"), default=None, help="policy file for --controller ppo")
    p.add_argument(
        "--marker",
        choices=MARKER_MODELS,
        default=None,
        help="marker measurements of the terminal phase: paper (statistical model), fitted, or rendered (camera "
        "frames read by the real detector) (default: sensors.marker.model, paper)",
    )
    p.add_argument("--gps-layout", choices=("v115", "legacy"), default="v115", help="GNSS message layout of the logs")
    p.add_argument("--keep-traces", action="store_true", help="also save each mission's trace (.npz, for render)")
    p.add_argument("--out", type=output_dir, default=Path("runs/mission"), help="run folder")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the results (complete or partial, logs included) of an earlier campaign in --out",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run of the same campaign in --out from its completed batches",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_mission)
