"""Randomised mission campaigns: simulate, check the invariants, write field-style logs, tabulate.

:func:`run_campaign` simulates ``trials`` missions of one scenario in batches of
``mission.batch`` (one MuJoCo model per batch), checks the two safety invariants on every
mission (:func:`check_invariants`), writes each vehicle's PX4-format ULog file, and computes
the paper's outdoor results table *from those log files* with the same analysis as for
field logs (:func:`skydock.mission.ulog_export.analyze_mission_logs`). The supervisor's own
end state is kept beside it as a cross-check, never as the result.

Trials: trial ``k`` of a campaign with seed ``s`` is defined by ``(s, k)`` alone (its random
streams are keyed by the trial index in :data:`~skydock.rng.SEED_SPACE_MISSION`, and it flies
in grid cell ``k mod mission.batch`` of a model laid out by the config): trial 0 of a 3-trial
campaign is trial 0 of a 20-trial one, and ``skydock mission --trial K`` / ``render --trial K``
re-run exactly trial K. Batches bound memory only.

Streaming and resuming: :func:`run_campaign` handles one trace at a time (written as logs,
analysed, then dropped), and with a :class:`~skydock.runstate.CampaignState` saves each
batch's results as a shard, so that a killed campaign continues with ``--resume``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skydock.autonomy.mission import Phase
from skydock.config import SkydockConfig
from skydock.controllers.base import Controller
from skydock.evaluation.metrics import wilson_interval
from skydock.mission.trace import MissionTrace
from skydock.progress import plural
from skydock.rng import SEED_SPACE_MISSION
from skydock.runstate import CampaignState

TABLE_ROWS = (
    ("airborne_deployment", "Airborne deployment"),
    ("redocking", "Return/redocking"),
    ("recovered_stack_descent", "Recovered-stack descent"),
)
TABLE_VALUES = (
    ("independent_flight_s", "Independent flight", "s"),
    ("max_horizontal_separation_m", "Max. horizontal separation", "m"),
    ("carrier_agl_at_deployment_m", "Carrier alt. at deployment", "m AGL"),
    ("post_deployment_max_agl_m", "Post-deploy. max. alt.", "m AGL"),
    ("carrier_displacement_m", "Carrier displacement, release to docking", "m"),
)
# the paper's outdoor table (Experiments 1 and 2), for the report
PAPER_OUTDOOR = {
    "near": {"successful": "7/7", "independent_flight_s": 87.1, "max_horizontal_separation_m": 44.11,
             "carrier_agl_at_deployment_m": 7.65, "post_deployment_max_agl_m": 8.28},
    "translating": {"successful": "6/7", "independent_flight_s": 63.48},
}  # fmt: skip


class InvariantViolationError(Exception):
    """A safety invariant was broken in a simulated mission."""


@dataclass
class MissionResult:
    """One mission: log-derived results, supervisor cross-check, invariants and failure class."""

    trial: int
    success: bool  # from the logs: deployment, redocking and recovered-stack descent
    log: dict[str, Any]  # the log analysis' values (None where not computable)
    supervisor_success: bool  # the supervisor's own end state (cross-check)
    final_phase_carrier: str
    final_phase_child: str
    end_reason: str
    failure_class: str | None
    attempts: int
    aborts: dict[str, int]
    link_holds: int
    duration_s: float
    violations: list[str] = field(default_factory=list)
    paused_crossings: int = 0  # gate-height crossings inside the allowance after an immediate pause
    paused_crossing_depth_m: float = 0.0  # deepest of them below the gate height
    carrier_log: str = ""
    child_log: str = ""


# ---------------------------------------------------------------------------------------------- invariants


def gate_crossings(trace: MissionTrace, gate_height_m: float) -> list[tuple[int, float, float]]:
    """Downward crossings of the gate height in the terminal phase with the gate closed.

    Returns ``(k, time since the gate was last open (s, inf if never in this attempt), depth below the gate
    height until the gate opens again or the attempt ends (m))`` per crossing; ``k`` is the first sample below.
    Heights are the true landing-gear heights above the deck recorded by the simulator (``gap_true_m``).
    """
    gap, gate = trace.flags.get("gap_true_m"), trace.flags.get("gate_open")
    if gap is None or gate is None or gap.size < 2:
        return []
    t, phase = trace.t_s, trace.child.phase
    terminal = phase == Phase.TERMINAL
    out = []
    for k in np.flatnonzero(terminal[:-1] & ~gate[:-1] & (gap[:-1] >= gate_height_m) & (gap[1:] < gate_height_m)):
        j = k
        while j >= 0 and terminal[j] and not gate[j]:
            j -= 1
        since = float(t[k] - t[j]) if j >= 0 and terminal[j] and gate[j] else float("inf")
        e = k + 1
        while e < gap.size and terminal[e] and not gate[e]:
            e += 1
        depth = float(gate_height_m - np.min(gap[k + 1 : max(e, k + 2)]))
        out.append((int(k + 1), since, depth))
    return out


def check_invariants(trace: MissionTrace, gate_height_m: float, dwell_s: float, allowance_s: float) -> list[str]:
    """Both safety invariants of one mission; returns one line per violation (empty: none).

    1. Coupled descent never starts before q_dock (= q_C and q_M) has held for ``dwell_s``:
       at the first carrier DESCENT sample, the recorded q_dock must have been true for the
       ``dwell_s`` before it (``ceil(dwell / dt) + 1`` consecutive samples).
    2. The child never descends below the gate height while the gate is closed: no downward
       crossing of the gate height in the terminal phase with the gate closed, unless the gate
       was open within ``allowance_s`` before it (an immediate pause of a descent that was
       authorised; the velocity loop needs that long to stop). See :func:`gate_crossings`.
    """
    out: list[str] = []
    t = trace.t_s
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.05
    trial = trace.meta.get("trial")
    q_dock = trace.flags.get("q_dock")
    desc = np.flatnonzero(trace.carrier.phase == Phase.DESCENT)
    if desc.size:
        k = int(desc[0])
        need = math.ceil(dwell_s / dt - 1e-9) + 1
        held = 0
        while q_dock is not None and held <= k and q_dock[k - held]:
            held += 1
        if held < need:
            out.append(
                f"trial {trial}: coupled descent started at t = {t[k]:.2f} s after q_dock held "
                f"{max(held - 1, 0) * dt:.2f} s (< {dwell_s:g} s)"
            )
    for k, since, depth in gate_crossings(trace, gate_height_m):
        if since > allowance_s:
            out.append(
                f"trial {trial}: child descended {100 * depth:.1f} cm below the gate height at t = {t[k]:.2f} s with "
                f"the gate closed for {since:.2f} s (> {allowance_s:g} s)"
            )
    return out


# ---------------------------------------------------------------------------------------------- outcome


def _end_reason(trace: MissionTrace) -> str:
    return trace.transitions[-1].reason if trace.transitions else "no transition"


def classify_failure(trace: MissionTrace, success: bool) -> str | None:
    """Mission failure class from the supervisor's transitions (None for a success)."""
    if success:
        return None
    last_M, last_C = Phase(int(trace.carrier.phase[-1])), Phase(int(trace.child.phase[-1]))
    if not np.all(np.isfinite(trace.child.p_W_m)):
        return "numerical_fault"
    if last_C == Phase.SAFE_HOLD:
        aborts = [t.reason for t in trace.transitions if t.vehicle == "child" and t.dst == "abort_climb"]
        if aborts and all("docking not confirmed" in a for a in aborts):
            return "retries_exhausted_docking_not_confirmed"
        return "retries_exhausted"
    if last_C == Phase.LINK_HOLD:
        return "link_lost_hold"
    if last_M == Phase.LANDED:
        return "landed_without_verified_recovery"
    return f"timeout_in_{last_C.name.lower()}"


def summarize_trace(trace: MissionTrace) -> dict[str, Any]:
    """Supervisor-side facts of one mission (attempts, aborts by reason, link holds, end state)."""
    child = [t for t in trace.transitions if t.vehicle == "child"]
    aborts = Counter(t.reason for t in child if t.dst == "abort_climb")
    return {
        "attempts": int(trace.flags["attempt"][-1]) if "attempt" in trace.flags else 0,
        "aborts": dict(aborts),
        "link_holds": sum(1 for t in child if t.dst == "link_hold"),
        "supervisor_success": bool(trace.carrier.phase[-1] == Phase.LANDED and trace.child.phase[-1] == Phase.LANDED),
        "final_phase_carrier": Phase(int(trace.carrier.phase[-1])).name.lower(),
        "final_phase_child": Phase(int(trace.child.phase[-1])).name.lower(),
        "end_reason": _end_reason(trace),
        "duration_s": float(trace.t_s[-1]),
    }


# ---------------------------------------------------------------------------------------------- simulation


def trial_batches(trials: int | Sequence[int], batch: int) -> list[list[int]]:
    """The trial indices of a campaign (``range(trials)`` or the given list) in batches of at most ``batch``.

    Batches only bound memory and share a MuJoCo model: a trial's result does not depend on them.
    """
    ids = list(range(int(trials))) if isinstance(trials, (int, np.integer)) else [int(t) for t in trials]
    return [ids[i : i + batch] for i in range(0, len(ids), batch)]


def simulate_missions(
    cfg: SkydockConfig,
    scenario: str,
    trials: int | Sequence[int],
    seed: int,
    controller: Controller,
    on_batch: Callable[[list[MissionTrace]], None] | None = None,
    progress: Callable[[int], None] | None = None,
    on_trace: Callable[[MissionTrace], None] | None = None,
) -> list[MissionTrace]:
    """Simulate trials ``range(trials)`` (or the listed trial indices) of campaign ``seed``.

    Trial ``k`` is defined by ``(seed, k)`` alone (:data:`~skydock.rng.SEED_SPACE_MISSION`): the
    same mission in a campaign of any size and when simulated alone. ``on_trace`` receives each
    trace as its batch finishes and nothing is kept (what ``run_campaign`` uses, so memory does
    not grow with the number of trials); else ``on_batch`` receives each batch's traces and all
    are returned. ``progress(n)``: ``n`` more missions have ended (called during a batch as each
    mission's supervisor finishes, and at the batch's end for those the time limit stopped).
    """
    from skydock.sim.rigid.mission_world import MissionWorld

    out: list[MissionTrace] = []
    for ids in trial_batches(trials, cfg.mission.batch):
        k = len(ids)
        world = MissionWorld(k, cfg, scenario, controller, seed=seed, seed_space=SEED_SPACE_MISSION, trials=ids)
        ended = [0]

        def tick(_t_s: float, world: MissionWorld = world, ended: list[int] = ended) -> None:
            n = int(np.count_nonzero(world.sup.done()))
            if n > ended[0]:
                assert progress is not None
                progress(n - ended[0])
                ended[0] = n

        try:
            if on_trace is not None:
                world.run(progress=None if progress is None else tick, on_trace=on_trace)
                traces: list[MissionTrace] = []
            else:
                traces = world.run(progress=None if progress is None else tick)
        finally:
            world.close()
        if progress is not None and k > ended[0]:
            progress(k - ended[0])
        if on_trace is None:
            if on_batch is not None:
                on_batch(traces)
            out.extend(traces)
    return out


def record_mission(
    cfg: SkydockConfig, scenario: str, seed: int, controller: Controller | None = None, trial: int = 0
) -> MissionTrace:
    """Trial ``trial`` of mission campaign ``seed``, simulated alone (for the video and examples)."""
    from skydock.controllers.registry import make_controller

    ctrl = controller if controller is not None else make_controller("ppo", cfg)
    return simulate_missions(cfg, scenario, [trial], seed, ctrl)[0]


# ---------------------------------------------------------------------------------------------- results


def evaluate_trace(
    trace: MissionTrace, cfg: SkydockConfig, log_dir: Path, *, gps_layout: str = "v115"
) -> MissionResult:
    """Write the mission's two ULog files, analyse them, check the invariants and classify the outcome."""
    from skydock.mission.ulog_export import analyze_mission_logs, write_mission_logs

    trial = int(trace.meta.get("trial", 0))
    # one folder per trial, as field logs are kept: `skydock logs summarize LOG_DIR` reads them
    trial_dir = log_dir / f"trial{trial:04d}"
    carrier_path, child_path = write_mission_logs(trace, trial_dir, gps_layout=gps_layout)
    log = analyze_mission_logs(carrier_path, child_path, cfg.fieldlog)
    success = bool(log.get("mission_success"))
    sup = summarize_trace(trace)
    h_gate = cfg.autonomy.gate.gate_height_m
    violations = check_invariants(trace, h_gate, cfg.mission.docking.dwell_s, cfg.mission.gate_invariant_allowance_s)
    crossings = gate_crossings(trace, h_gate)
    return MissionResult(
        trial=trial,
        success=success,
        log=log,
        supervisor_success=sup["supervisor_success"],
        final_phase_carrier=sup["final_phase_carrier"],
        final_phase_child=sup["final_phase_child"],
        end_reason=sup["end_reason"],
        failure_class=classify_failure(trace, success),
        attempts=sup["attempts"],
        aborts=sup["aborts"],
        link_holds=sup["link_holds"],
        duration_s=sup["duration_s"],
        violations=violations,
        paused_crossings=len(crossings),
        paused_crossing_depth_m=max((c[2] for c in crossings), default=0.0),
        carrier_log=str(carrier_path.relative_to(log_dir)),
        child_log=str(child_path.relative_to(log_dir)),
    )


DOCKING_CLASS = "docking_verification"  # touched down, then q_dock was not confirmed (or off the deck centre)
_VERIFY_ABORTS = ("docking not confirmed", "touchdown off the deck centre")


def label_aborted_attempts(traces_meta: list[dict[str, Any]], cfg: SkydockConfig) -> dict[str, Any]:
    """The paper's failure classes of every terminal attempt that ended without docking.

    Each aborted attempt carries the terminal loop's per-episode log signatures up to its
    abort (``meta["aborted_attempts"]``); they are labelled with the same rules as failed
    held-out episodes (:func:`skydock.evaluation.failure_classes.label_failures`), except
    attempts that touched down and then failed the docking verification: they did not fail
    the approach and are counted as :data:`DOCKING_CLASS`.
    """
    from skydock.evaluation.failure_classes import FAILURE_CLASSES, label_failures
    from skydock.sim.outcomes import Outcome
    from skydock.sim.recovery_loop import EPISODE_FIELDS

    every = [(m.get("trial"), r) for m in traces_meta for r in m.get("aborted_attempts", [])]
    verify = [(t, r) for t, r in every if any(k in r.get("reason", "") for k in _VERIFY_ABORTS)]
    recs = [(t, r) for t, r in every if not any(k in r.get("reason", "") for k in _VERIFY_ABORTS)]
    rows = [
        {"trial": t, "attempt": r.get("attempt"), "reason": r.get("reason"), "class": DOCKING_CLASS, "signature": ""}
        for t, r in verify
    ]
    classes: dict[str, int] = dict.fromkeys(FAILURE_CLASSES, 0)
    signatures: dict[str, int] = {}
    if recs:
        table: dict[str, np.ndarray] = {}
        for k in EPISODE_FIELDS:
            if k != "outcome":
                table[k] = np.array([np.nan if r.get(k) is None else float(r.get(k, 0.0)) for _, r in recs])
        left = np.array(["left the terminal region" in r.get("reason", "") for _, r in recs])
        table["outcome"] = np.where(left, int(Outcome.LEFT_DECK), int(Outcome.GATE_TIMEOUT))
        labels = label_failures(table, cfg.evaluation.failure_classes)
        classes = labels.counts()
        signatures = labels.signature_counts()
        rows = [
            {"trial": t, "attempt": r.get("attempt"), "reason": r.get("reason"), "class": str(c), "signature": str(g)}
            for (t, r), c, g in zip(recs, labels.failure_class, labels.signature)
        ] + rows
    classes[DOCKING_CLASS] = len(verify)
    return {"attempts": len(every), "classes": classes, "signatures": signatures, "by_attempt": rows}


def _stats(values: list[Any]) -> dict[str, Any]:
    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "p05": None, "p95": None, "min": None, "max": None, "mean": None}
    return {
        "n": int(v.size),
        "median": float(np.median(v)),
        "p05": float(np.percentile(v, 5)),
        "p95": float(np.percentile(v, 95)),
        "min": float(v.min()),
        "max": float(v.max()),
        "mean": float(v.mean()),
    }


def aggregate(results: list[MissionResult], scenario: str) -> dict[str, Any]:
    """Campaign metrics: success with a 95 % Wilson interval, the outdoor table's rows, failure classes."""
    n = len(results)
    k = sum(r.success for r in results)
    lo, hi = wilson_interval(k, n)
    counts = {key: sum(bool(r.log.get(key)) for r in results) for key, _ in TABLE_ROWS}
    values = {key: _stats([r.log.get(key) for r in results]) for key, _, _ in TABLE_VALUES}
    failures = Counter(r.failure_class for r in results if not r.success)
    attempts = Counter(r.attempts for r in results)
    aborts: Counter[str] = Counter()
    for r in results:
        aborts.update(r.aborts)
    from skydock.mission.ulog_export import supervisor_disagreements

    # Per attempt (touchdowns and their outcomes against the supervisor's VERIFY entries), not only the end state.
    reasons = {r.trial: supervisor_disagreements(r.log, r.supervisor_success) for r in results}
    disagree = [trial for trial, why in reasons.items() if why]
    violations = [v for r in results for v in r.violations]
    return {
        "scenario": scenario,
        "trials": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "success_ci95": [lo, hi],
        "table_counts": counts,
        "table_values": values,
        "failure_classes": dict(failures),
        "attempts_histogram": {str(a): c for a, c in sorted(attempts.items())},
        "aborts_by_reason": dict(aborts),
        "link_holds": sum(r.link_holds for r in results),
        "log_vs_supervisor_disagreements": disagree,
        "log_vs_supervisor_disagreement_reasons": {str(k): v for k, v in reasons.items() if v},
        "invariant_violations": violations,
        "invariants_ok": not violations,
        "paper": PAPER_OUTDOOR.get(scenario, {}),
    }


# ---------------------------------------------------------------------------------------------- campaign


def _fmt_stats(s: dict[str, Any], unit: str) -> str:
    if not s or s.get("n", 0) == 0:
        return "--"
    return f"{s['median']:.2f} {unit} [{s['p05']:.2f}, {s['p95']:.2f}]"


def results_table(agg: dict[str, Any]) -> str:
    """The paper's outdoor table for one scenario, from the log-derived results (Markdown)."""
    n, paper = agg["trials"], agg.get("paper", {})
    lo, hi = agg["success_ci95"]
    rows = [
        "| Metric | skydock (simulated, from the logs) | paper (outdoor) |",
        "|---|---|---|",
        f"| Recovery mode | {agg['scenario']} | {'Near-region' if agg['scenario'] == 'near' else 'Translating'} |",
        f"| Successful missions | {agg['successes']}/{n} ({100 * agg['success_rate']:.1f} %, 95 % CI "
        f"[{100 * lo:.1f}, {100 * hi:.1f}]) | {paper.get('successful', '--')} |",
    ]
    for key, title in TABLE_ROWS:
        rows.append(f"| {title} | {agg['table_counts'][key]}/{n} | -- |")
    for key, title, unit in TABLE_VALUES:
        ref = paper.get(key)
        rows.append(
            f"| {title} (median [5th, 95th pct]) | {_fmt_stats(agg['table_values'][key], unit)} | "
            f"{'--' if ref is None else f'{ref:g} {unit}'} |"
        )
    return "\n".join(rows) + "\n"


def write_report(path: Path, agg: dict[str, Any], results: list[MissionResult], meta: dict[str, Any]) -> Path:
    from skydock.runio import write_text_atomic

    n_bad = len(agg["invariant_violations"])
    verdict = "all held" if agg["invariants_ok"] else f"{n_bad} violations"
    lines = [
        f"# Mission campaign: {agg['scenario']}",
        "",
        f"{plural(agg['trials'], 'randomised deploy-sortie-return-recover-descend mission')} in the MuJoCo "
        "rigid-body world, "
        f"controller `{meta['controller']}`, seed {meta['seed']}. Every number "
        "below except the invariants is computed from the two PX4-format ULog files of each mission "
        "(`logs/`), with the same analysis as for field logs.",
        "",
        results_table(agg),
        "## Safety invariants (checked on every mission)",
        "",
        f"* coupled descent only after q_dock held {meta['dwell_s']:g} s, and no unauthorised descent below the gate "
        f"height: **{verdict}**",
        f"* gate-height crossings right after an immediate pause (within {meta['allowance_s']:g} s of the gate "
        f"closing, allowed): {agg['paused_crossings']} in {plural(agg['missions_with_paused_crossings'], 'mission')}, deepest "
        f"{100 * agg['paused_crossing_depth_max_m']:.1f} cm below the gate height",
        "",
        "## Failures and retries",
        "",
        f"* failure classes: {agg['failure_classes'] or 'none'}",
        f"* terminal attempts per mission: {agg['attempts_histogram']}",
        f"* aborted attempts by reason: {agg['aborts_by_reason'] or 'none'}",
        f"* aborted attempts by the paper's failure classes (same labelling as held-out episodes): "
        f"{_class_line(agg.get('aborted_attempt_classes', {}))}",
        f"* link-loss holds: {agg['link_holds']}",
        f"* log-derived vs supervisor disagreements (end state and per attempt): {agg['log_vs_supervisor_disagreements'] or 'none'}",
        "",
    ]
    failed = [r for r in results if not r.success]
    if failed:
        lines += ["| trial | failure class | end | last reason |", "|---|---|---|---|"]
        lines += [
            f"| {r.trial} | {r.failure_class} | {r.final_phase_carrier}/{r.final_phase_child} | {r.end_reason} |"
            for r in failed[:50]
        ]
    for v in agg["invariant_violations"][:20]:
        lines.append(f"* VIOLATION {v}")
    return write_text_atomic(path, "\n".join(lines) + "\n")


def _class_line(labelled: dict[str, Any]) -> str:
    counts = {k: v for k, v in labelled.get("classes", {}).items() if v}
    return ", ".join(f"{k} {v}" for k, v in counts.items()) if counts else "none"


def _csv(results: list[MissionResult]) -> str:
    keys = [k for k, _ in TABLE_ROWS] + ["mission_success"] + [k for k, _, _ in TABLE_VALUES]
    head = ["trial", "success", *keys, "failure_class", "attempts", "link_holds", "duration_s", "violations"]
    out = [",".join(head)]
    for r in results:
        vals = [r.log.get(k) for k in keys]
        cells = [str(r.trial), str(int(r.success))]
        cells += ["" if v is None else (str(int(v)) if isinstance(v, bool) else f"{v:.4g}") for v in vals]
        cells += [
            r.failure_class or "",
            str(r.attempts),
            str(r.link_holds),
            f"{r.duration_s:.2f}",
            str(len(r.violations)),
        ]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def run_campaign(
    cfg: SkydockConfig,
    scenario: str,
    trials: int,
    seed: int,
    controller: Controller,
    out_dir: Path,
    *,
    gps_layout: str = "v115",
    keep_traces: bool = False,
    progress: bool = True,
    state: CampaignState | None = None,
    trial_ids: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Simulate, log, analyse and tabulate; writes ``metrics.json``, ``results.csv``, ``report.md``, ``logs/``.

    Trials ``range(trials)``, or only ``trial_ids``. Each trace is written as its two ULog files
    (``logs/trialNNNN/``), analysed and dropped as soon as its batch ends: memory does not grow
    with the number of trials. With ``state``, each batch's results are a shard of the
    campaign, loaded instead of simulated when a killed run is resumed. ``metrics.json``,
    ``results.csv`` and ``report.md`` depend only on the campaign (wall time: ``timing.json``;
    the returned dict carries ``wall_s`` besides).

    Raises :class:`InvariantViolationError` (after writing every output) if any mission broke an invariant.
    """
    import shutil
    import time

    from skydock.errors import InputFileError
    from skydock.fieldlog.analysis import analyze, write_outputs
    from skydock.progress import progress_bar
    from skydock.runio import write_json_atomic, write_text_atomic

    t0 = time.perf_counter()
    log_dir = out_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    ids_all = list(range(int(trials))) if trial_ids is None else [int(t) for t in trial_ids]
    results: list[MissionResult] = []
    metas: list[dict[str, Any]] = []
    resumed = 0
    bar = progress_bar(total=len(ids_all), desc=f"missions ({scenario})", unit="mission", enabled=progress)

    def simulate_batch(ids: list[int]) -> dict[str, Any]:
        for k in ids:  # a killed run may have left part of this batch's logs: they are rewritten
            for stale in (log_dir / f"trial{k:04d}", out_dir / "traces" / f"trial{k:04d}.npz"):
                if stale.is_dir():
                    shutil.rmtree(stale)
                elif stale.exists():
                    stale.unlink()
        rows: list[dict[str, Any]] = []
        batch_metas: list[dict[str, Any]] = []

        def on_trace(tr: MissionTrace) -> None:
            batch_metas.append({"trial": tr.meta.get("trial"), "aborted_attempts": tr.meta.get("aborted_attempts", [])})
            if keep_traces:
                (out_dir / "traces").mkdir(exist_ok=True)
                tr.save(out_dir / "traces" / f"trial{int(tr.meta['trial']):04d}.npz")
            try:
                res = evaluate_trace(tr, cfg, log_dir, gps_layout=gps_layout)
            except InputFileError as exc:  # a log the analysis rejects: the mission counts as failed, with the reason
                sup = summarize_trace(tr)
                res = MissionResult(
                    trial=int(tr.meta["trial"]),
                    success=False,
                    log={"analysis_error": str(exc)},
                    failure_class="log_analysis_failed",
                    violations=check_invariants(
                        tr, cfg.autonomy.gate.gate_height_m, cfg.mission.docking.dwell_s,
                        cfg.mission.gate_invariant_allowance_s,
                    ),
                    **{k: sup[k] for k in ("supervisor_success", "final_phase_carrier", "final_phase_child",
                                           "end_reason", "attempts", "aborts", "link_holds", "duration_s")},
                )  # fmt: skip
            rows.append(_result_json(res))

        simulate_missions(cfg, scenario, ids, seed, controller, on_trace=on_trace, progress=bar.update)
        order = np.argsort([r["trial"] for r in rows], kind="stable")
        return _json_clean({"results": [rows[i] for i in order], "metas": [batch_metas[i] for i in order]})

    try:
        for ids in trial_batches(ids_all, cfg.mission.batch):
            unit = f"{scenario}-trials{ids[0]:06d}"
            if state is not None and state.is_done(unit):
                shard = state.load_json(unit)
                resumed += len(ids)
                bar.update(len(ids))
            else:
                shard = simulate_batch(ids)
                if state is not None:
                    state.save_json(unit, shard)
            # the same JSON values whether just simulated or resumed: identical results either way
            results.extend(MissionResult(**r) for r in shard["results"])
            metas.extend(shard["metas"])
    finally:
        bar.close()
    agg = aggregate(results, scenario)
    crossings = [r.paused_crossings for r in results]
    agg["paused_crossings"] = int(sum(crossings))
    agg["missions_with_paused_crossings"] = int(sum(c > 0 for c in crossings))
    agg["paused_crossing_depth_max_m"] = float(max((r.paused_crossing_depth_m for r in results), default=0.0))
    agg["aborted_attempt_classes"] = label_aborted_attempts(metas, cfg)
    meta = {
        "controller": getattr(controller, "name", "?"),
        "seed": seed,
        "seed_space": SEED_SPACE_MISSION,
        "trial_ids": ids_all if trial_ids is not None else None,
        "dwell_s": cfg.mission.docking.dwell_s,
        "allowance_s": cfg.mission.gate_invariant_allowance_s,
        "gps_layout": gps_layout,
        "batch": cfg.mission.batch,
    }
    # the field-analysis outputs (trajectory, thrust/magnetometer figures) of the first mission
    if results:
        first = results[0]
        try:
            res0 = analyze(log_dir / first.carrier_log, log_dir / first.child_log, cfg.fieldlog)
            write_outputs(res0, out_dir / f"trial{first.trial:04d}_analysis")
        except (InputFileError, OSError, ValueError):
            pass
    wall = time.perf_counter() - t0
    metrics = {**agg, "meta": meta, "missions": [_result_json(r) for r in results]}
    write_json_atomic(out_dir / "timing.json", {"wall_s": wall, "resumed_trials": resumed})
    write_json_atomic(out_dir / "metrics.json", metrics)
    write_text_atomic(out_dir / "results.csv", _csv(results))
    write_report(out_dir / "report.md", agg, results, meta)
    if not agg["invariants_ok"]:
        raise InvariantViolationError(
            f"{plural(len(agg['invariant_violations']), 'safety-invariant violation')} in {scenario} missions "
            f"(first: {agg['invariant_violations'][0]}); results in {out_dir}"
        )
    return {**metrics, "wall_s": wall}


def _json_clean(obj: Any) -> Any:
    """``obj`` as it reads back from a JSON file (numpy values converted, non-finite floats as None)."""
    import json

    from skydock.runio import _clean, _default

    return json.loads(json.dumps(_clean(json.loads(json.dumps(obj, default=_default)))))


def _result_json(r: MissionResult) -> dict[str, Any]:
    d = {k: getattr(r, k) for k in r.__dataclass_fields__}
    d["log"] = {k: v for k, v in r.log.items() if k != "phase_events"}
    return d
