"""``skydock reproduce``: the main job, on built-in defaults (the paper's configuration, in MuJoCo).

1. train the recovery policy (warm start + PPO) in ``training.world`` (MuJoCo) into
   ``OUT/train/`` (or take ``--policy``); the warm start alone is kept (``policy_bc.npz``);
2. tune the PD baseline's gains with Optuna on tuning seeds in ``tuning.world`` into
   ``OUT/tune_pd/`` (or take ``--pd-gains``);
3. evaluate, on the same held-out episodes in ``evaluation.world``: the teacher, the warm
   start alone (``bc``), PPO at the paper's budget (``ppo``), PPO at the longer shipped
   budget (``ppo_long``) and the tuned PD, with McNemar tests PPO vs BC and PPO vs PD;
4. the same controllers with skydock's latency-compensated estimator on the first batch of
   those episodes (``compensated_episodes`` of them: the main evaluation runs in batches of
   that size, so they are exactly the same episodes), paired (McNemar) with the paper's
   configuration and reported beside it, not instead of it (``OUT/compensated/``);
5. fly ``mission_trials`` randomised full missions per outdoor condition (near,
   translating) in the MuJoCo world with the trained policy into ``OUT/missions/``
   (ULog files, the outdoor table computed from them, invariants checked);
6. write ``OUT/metrics.json``, ``OUT/episodes.csv``, the figures (training curves per
   curriculum difficulty, checkpoint success, held-out comparison, failure classes, traces)
   and ``OUT/report.md`` with the comparison against the paper's figures.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from skydock.config import SkydockConfig, to_toml, with_overrides
from skydock.controllers.base import Controller
from skydock.controllers.pd import PDController
from skydock.controllers.policy import MLPPolicy, load_policy
from skydock.controllers.teacher import TeacherController
from skydock.errors import SkydockError
from skydock.progress import phase, plural
from skydock.runio import write_json_atomic, write_text_atomic


def _training_section(train_metrics: dict[str, Any] | None, rows: list[dict[str, Any]] | None) -> str:
    if train_metrics is None:
        return "Training was skipped: the policy was given with `--policy`."
    m = train_metrics
    ws = m.get("warm_start", {})
    lines = [
        f"- warm start: {ws.get('actor_updates')} behaviour-cloning updates from the teacher over "
        f"{len(ws.get('rounds', []))} DAgger rounds ({ws.get('transitions')} labelled transitions), "
        f"critic warm start {ws.get('value_updates')} updates",
        f"- PPO: {m['ppo_updates']} updates, {m['ppo_transitions']} transitions; curriculum at full difficulty "
        f"from update {m['full_difficulty_update']}",
        f"- policy kept: {m['selected']} (update {m['selected_update']}), checkpoint success "
        f"{100 * m['selected_checkpoint_success_rate']:.2f} % on independent episodes",
        f"- seeds: {json.dumps(m['seeds'])}",
        f"- wall time: {m['wall_time_s']:.1f} s",
    ]
    if rows:
        lines.append("")
        lines.append("| update | transitions | difficulty | mean step reward | checkpoint success |")
        lines.append("|---|---|---|---|---|")
        for r in rows:
            rew = r.get("mean_step_reward")
            rew_s = "" if rew is None or rew != rew else f"{rew:.3f}"
            lines.append(
                f"| {r['update']} | {r['transitions']} | {r['difficulty']:.2f} | {rew_s} | "
                f"{100 * r['checkpoint_success_rate']:.2f} % |"
            )
    return "\n".join(lines)


def _tuning_section(tuning: dict[str, Any] | None, ppo_episodes: int | None) -> str:
    if tuning is None:
        return "PD tuning was skipped: the gains were given with `--pd-gains`."
    gains = ", ".join(f"{k} = {v:.4g}" for k, v in tuning["gains"].items())
    budget = f"{tuning['episodes_total']} episodes ({tuning['trials']} trials x {tuning['episodes_per_trial']})"
    same = "" if ppo_episodes is None else f"; the PPO run (warm start + PPO) saw {ppo_episodes} episodes"
    return (
        f"- search: Optuna TPE, {budget} at full difficulty on tuning seeds (seed space {tuning['seeds']['seed_space']}), "
        f"same gate and sensors as the policy{same}\n"
        f"- chosen (trial {tuning['best_trial']}): {gains}\n"
        f"- tuning success {100 * tuning['tuning_success_rate']:.2f} %, "
        f"wall time {tuning['wall_time_s']:.1f} s; history in `tune_pd/pd_tuning.json`"
    )


def _compensated_comparison(
    comp: dict[str, Any], comp_tables: dict[str, Any], main_tables: dict[str, Any]
) -> dict[str, Any]:
    """Per controller: success in the paper's configuration and with the compensated estimator on the
    same episodes (the main campaign's first batch), with McNemar's exact test."""
    from skydock.evaluation.metrics import paired_comparison

    n = int(comp["episodes"])
    out: dict[str, Any] = {}
    for name, t in comp_tables.items():
        base = {k: v[:n] for k, v in main_tables[name].columns.items()}
        if not np.array_equal(base["initial_radius_m"], t["initial_radius_m"]):
            raise RuntimeError(f"{name}: the compensated campaign did not run the main campaign's first episodes")
        pair = paired_comparison("compensated", t, "paper", base)
        m = comp["controllers"][name]
        out[name] = {
            "episodes": n,
            "paper_success_rate": float(np.mean(np.asarray(base["outcome"]) == 1)),
            "compensated_success_rate": m["success_rate"],
            "compensated_ci95": m["success_ci95"],
            "compensated_unsafe_contacts": m["unsafe_contacts"],
            "mcnemar_exact_p": pair["mcnemar_exact_p"],
            "compensated_only": pair["a_only_success"],
            "paper_only": pair["b_only_success"],
        }
    return out


def _compensated_section(rows: dict[str, Any]) -> str:
    """Markdown: each controller in the paper's configuration and with the compensated estimator."""
    n = next(iter(rows.values()))["episodes"] if rows else 0
    lines = [
        f"skydock's improvement, not the paper's configuration: marker detections compared with the RTK estimate "
        f"at their capture time (`autonomy.estimator.latency_compensation = true`). The same controllers on the "
        f"same {n} held-out episodes (the main campaign's first batch; `compensated/`); the policies were "
        "trained without it.",
        "",
        "| controller | paper's configuration | compensated estimator | only compensated / only paper | McNemar p "
        "| unsafe contacts (compensated) |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lo, hi = r["compensated_ci95"]
        lines.append(
            f"| {name} | {100 * r['paper_success_rate']:.2f} % | {100 * r['compensated_success_rate']:.2f} % "
            f"[{100 * lo:.2f}, {100 * hi:.2f}] | {r['compensated_only']} / {r['paper_only']} | "
            f"{r['mcnemar_exact_p']:.3g} | {r['compensated_unsafe_contacts']} |"
        )
    return "\n".join(lines)


def reproduce(
    cfg: SkydockConfig,
    out: Path,
    policy_path: Path | None = None,
    pd_gains_path: Path | None = None,
    episodes: int | None = None,
    progress: bool = True,
    command: str = "",
    mission_trials: int = 0,
    compensated_episodes: int = 0,
) -> list[str]:
    """Run the whole job into the prepared folder ``out``; returns summary lines."""
    from skydock.commands.evaluate import run_evaluation
    from skydock.controllers.policy import shipped_policy_path
    from skydock.evaluation.campaign import DEFAULT_BATCH
    from skydock.evaluation.report import (
        FIG_CHECKPOINT_SUCCESS,
        FIG_TRAINING_REWARD,
        plot_checkpoint_success,
        plot_training_reward,
    )
    from skydock.learning.train import training_config_digest
    from skydock.learning.tune_pd import pd_config_from_file, tune_pd

    t0 = time.perf_counter()
    ev = cfg.evaluation
    n_eval_planned = ev.episodes if episodes is None else episodes
    # the named phases of this run, announced on stderr as they start (progress.phase; bars inside them)
    plan = [
        ("training", f"warm start + PPO in {cfg.training.world}" if policy_path is None else None),
        ("PD tuning", f"{cfg.tuning.trials} Optuna trials in {cfg.tuning.world}" if pd_gains_path is None else None),
        ("missions", f"{plural(mission_trials, 'mission')} per condition in rigid" if mission_trials > 0 else None),
        (
            "compensated estimator",
            f"{plural(min(compensated_episodes, n_eval_planned), 'episode')} per controller in {ev.world}"
            if compensated_episodes > 0
            else None,
        ),
        ("evaluation", f"{plural(n_eval_planned, 'held-out episode')} per controller in {ev.world}"),
    ]
    steps = [(name, what) for name, what in plan if what is not None]

    def announce(name: str) -> None:
        k = next(i for i, (n, _) in enumerate(steps) if n == name)
        phase(f"reproduce [{k + 1}/{len(steps)}] {name}: {steps[k][1]} ({time.perf_counter() - t0:.0f} s)", progress)

    # inputs are checked before minutes of training: a bad file is one error line at once
    given_pd_cfg = None if pd_gains_path is None else pd_config_from_file(pd_gains_path, cfg)
    if policy_path is not None:
        load_policy(policy_path, name="ppo")
    write_text_atomic(out / "config.toml", to_toml(cfg))
    train_metrics: dict[str, Any] | None = None
    rows: list[dict[str, Any]] | None = None
    if policy_path is None:
        from skydock.learning.train import train

        (out / "train").mkdir(exist_ok=True)
        announce("training")
        res = train(cfg, out / "train", progress=progress, command=command)
        train_metrics, rows = res.metrics, res.rows
        policy_path = out / "train" / "policy.npz"
        ppo = cfg.training.ppo
        full = train_metrics["full_difficulty_update"] * ppo.n_envs * ppo.n_steps
        plot_training_reward(rows[1:], full, out / FIG_TRAINING_REWARD)
        plot_checkpoint_success(
            rows,
            out / FIG_CHECKPOINT_SUCCESS,
            episodes=cfg.training.checkpoint_episodes,
            selected_update=int(train_metrics["selected_update"]),
        )
    policy = load_policy(policy_path, name="ppo")
    # the warm start alone: this run's, or the one saved beside a given policy (never a mismatched shipped one)
    bc_path = policy_path.parent / "policy_bc.npz"
    if policy_path == shipped_policy_path("ppo"):
        bc_path = shipped_policy_path("bc")
    learned: dict[str, MLPPolicy] = {"ppo": policy}
    paths: dict[str, Path] = {"ppo": policy_path}
    if bc_path.is_file():
        learned["bc"] = load_policy(bc_path, name="bc")
        paths["bc"] = bc_path
    # PPO at the longer shipped budget, only if it was trained on this run's training problem
    long_path = shipped_policy_path("ppo_long")
    long_note = "not evaluated: no shipped ppo_long.npz"
    if long_path.is_file():
        long_policy = load_policy(long_path, name="ppo_long")
        if long_policy.meta.get("provenance", {}).get("training_config_digest") == training_config_digest(cfg):
            learned["ppo_long"] = long_policy
            paths["ppo_long"] = long_path
            long_note = f"the shipped {long_path.name}"
        else:
            long_note = f"not evaluated: the shipped {long_path.name} was trained on another configuration"
    t_train = time.perf_counter() - t0

    tuning: dict[str, Any] | None = None
    if pd_gains_path is None:
        (out / "tune_pd").mkdir(exist_ok=True)
        announce("PD tuning")
        tuning = tune_pd(cfg, out / "tune_pd", progress=progress)
        eval_cfg = dataclasses.replace(
            cfg, autonomy=dataclasses.replace(cfg.autonomy, pd=type(cfg.autonomy.pd)(**tuning["gains"]))
        )
        pd_source = f"tuned in this run (tune_pd/pd_gains.toml, {cfg.tuning.world} world)"
    else:
        assert given_pd_cfg is not None
        eval_cfg = given_pd_cfg
        pd_source = f"tuned gains from {pd_gains_path}"
    t_tune = time.perf_counter() - t0 - t_train

    ppo_episodes = None
    if train_metrics is not None:
        ppo_episodes = int(train_metrics["train_episodes"] + train_metrics["warm_start"]["episodes"])
    sections = [
        (
            "Training (warm start + PPO)",
            _training_section(train_metrics, rows) + f"\n- PPO at a longer budget: {long_note}",
        ),
        ("PD baseline tuning", _tuning_section(tuning, ppo_episodes)),
    ]
    missions: dict[str, Any] = {}
    if mission_trials > 0:
        from skydock.mission.campaign import InvariantViolationError, results_table, run_campaign
        from skydock.mission.config import SCENARIOS

        announce("missions")
        blocks = [
            f"{mission_trials} randomised missions per condition in the MuJoCo rigid-body world with the trained "
            "policy (`missions/<condition>/`: PX4 ULog files per vehicle, `report.md`); every number is computed "
            "from the logs. `skydock mission --trials 100` gives tighter intervals."
        ]
        for scenario in SCENARIOS:
            sub = out / "missions" / scenario
            sub.mkdir(parents=True, exist_ok=True)
            try:
                m = run_campaign(eval_cfg, scenario, mission_trials, 0, policy, sub, progress=progress)
            except InvariantViolationError as exc:
                m = json.loads((sub / "metrics.json").read_text())
                m["error"] = str(exc)
            missions[scenario] = m
            verdict = "held on every mission" if m["invariants_ok"] else f"BROKEN: {m.get('error', '')}"
            blocks.append(f"### {scenario}\n\n{results_table(m)}\nSafety invariants: {verdict}.")
        from skydock.mission.report import write_overview_report

        write_overview_report(out / "missions", missions, command="skydock reproduce")
        blocks.append("Overview of the conditions: [`missions/report.md`](missions/report.md).")
        sections.append(("Full missions (paper, outdoor table)", "\n\n".join(blocks)))
    t_missions = time.perf_counter() - t0 - t_train - t_tune
    ev = eval_cfg.evaluation
    n_eval = ev.episodes if episodes is None else episodes
    controllers: dict[str, Controller] = {"teacher": TeacherController(eval_cfg.autonomy)}
    controllers.update({k: learned[k] for k in ("bc", "ppo", "ppo_long") if k in learned})
    controllers["pd"] = PDController(eval_cfg.autonomy)
    comp_metrics: dict[str, Any] | None = None
    comp_tables: dict[str, Any] = {}
    main_tables: dict[str, Any] = {}
    batch = min(compensated_episodes, n_eval) if compensated_episodes > 0 else DEFAULT_BATCH
    if compensated_episodes > 0:
        announce("compensated estimator")
        comp_cfg = with_overrides(eval_cfg, {"autonomy.estimator.latency_compensation": True})
        comp_metrics = run_evaluation(
            comp_cfg,
            controllers,
            out / "compensated",
            episodes=batch,
            batch=batch,
            tables_out=comp_tables,
            seed=ev.seed,
            difficulty=ev.difficulty,
            force=True,
            policy_path=policy_path,
            world=ev.world,
            policy_paths=paths,
            pd_gains_source=pd_source,
            progress=progress,
        )
    t_comp = time.perf_counter() - t0 - t_train - t_tune - t_missions
    # the main evaluation last: its metrics.json marks the run complete
    announce("evaluation")
    metrics = run_evaluation(
        eval_cfg,
        controllers,
        out,
        episodes=n_eval,
        seed=ev.seed,
        difficulty=ev.difficulty,
        force=True,  # the folder was prepared (and checked) by the command
        batch=batch,
        tables_out=main_tables,
        policy_path=policy_path,
        world=ev.world,
        extra_sections=sections,
        policy_paths=paths,
        pd_gains_source=pd_source,
        progress=progress,
    )
    from skydock.evaluation.report import PAPER_TARGETS, write_report

    if comp_metrics is not None:
        comparison = _compensated_comparison(comp_metrics, comp_tables, main_tables)
        sections.append(
            ("skydock's compensated estimator (beside the paper's configuration)", _compensated_section(comparison))
        )
        metrics["compensated"] = comparison
    # the report again, titled as this run (the evaluation wrote one titled as an evaluation), then the metrics
    write_report(out, metrics, PAPER_TARGETS, sections, command="skydock reproduce")
    if comp_metrics is not None:
        write_json_atomic(out / "metrics.json", metrics)
    total = time.perf_counter() - t0
    timing = {
        "train_s": t_train,
        "tune_pd_s": t_tune,
        "missions_s": t_missions,
        "compensated_s": t_comp,
        "evaluate_s": total - t_train - t_tune - t_missions - t_comp,
        "total_s": total,
    }
    summary = {
        "timing": timing,
        "command": command,
        "policy": str(policy_path),
        "pd_gains": dataclasses.asdict(eval_cfg.autonomy.pd),
        "world": {"training": cfg.training.world, "tuning": cfg.tuning.world, "evaluation": ev.world},
        "compensated": metrics.get("compensated"),
        "missions": {
            k: {f: m[f] for f in ("trials", "successes", "success_rate", "success_ci95", "invariants_ok")}
            for k, m in missions.items()
        },
    }
    write_json_atomic(out / "reproduce.json", summary)

    lines = []
    for name, m in metrics["controllers"].items():
        lo, hi = m["success_ci95"]
        med = m["median_planar_error_m"]
        med_s = "n/a" if med is None else f"{100 * med:.2f} cm"
        lines.append(
            f"{name:8s} success {100 * m['success_rate']:6.2f} % [{100 * lo:.2f}, {100 * hi:.2f}]  median r_xy {med_s}"
        )
    for t in metrics.get("paper_targets", []):
        lines.append(f"paper target {t['key']}: {t['verdict']}")
    for k, m in missions.items():
        lo, hi = m["success_ci95"]
        lines.append(
            f"missions {k:11s} {m['successes']}/{m['trials']} successful [{100 * lo:.1f}, {100 * hi:.1f}] %, "
            f"invariants {'held' if m['invariants_ok'] else 'BROKEN'}"
        )
    lines.append(f"report: {out / 'report.md'}  ({total:.1f} s)")
    broken = [m["error"] for m in missions.values() if "error" in m]
    if broken:  # everything is written; now fail loudly
        for line in lines:
            print(line)
        raise SkydockError("; ".join(broken))
    return lines
