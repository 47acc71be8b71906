"""Figures (PNG, matplotlib without pyplot) and the Markdown report of an evaluation.

Held-out figures: :func:`plot_heldout_comparison` (success with 95 % Wilson bars and the
CDF of the final planar error of successful episodes, per controller),
:func:`plot_failure_classes` (failure classes per controller) and :func:`plot_traces`
(representative per-step traces). Training figures, called by the training command:
:func:`plot_training_reward` (the paper's Fig. "PPO training evidence" (a)) and
:func:`plot_checkpoint_success` (panel (b)). :func:`write_report` writes ``report.md``
with a table that compares our numbers with the paper's and says whether each target is
met.

Figures are drawn on :class:`matplotlib.figure.Figure` objects directly (the Agg
renderer, no pyplot global state) and written with
:func:`~skydock.runio.save_figure_atomic`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skydock.evaluation.failure_classes import CLASS_TITLES, CONTEXT_FLAGS, FAILURE_CLASSES, SIGNATURES
from skydock.progress import plural
from skydock.rng import SEED_SPACE_CHECKPOINT, SEED_SPACE_EVAL, SEED_SPACE_MISSION, SEED_SPACE_TRAIN, SEED_SPACE_TUNE
from skydock.runio import save_figure_atomic, write_text_atomic
from skydock.sim.outcomes import Outcome

# Figure file names inside a run folder.
FIG_HELDOUT = "heldout_comparison.png"
FIG_FAILURES = "failure_classes.png"
FIG_TRACES = "episode_traces.png"
FIG_TRAINING_REWARD = "training_reward.png"
FIG_CHECKPOINT_SUCCESS = "checkpoint_success.png"

_COLORS = {"ppo": "#1f77b4", "pd": "#d62728", "teacher": "#2ca02c"}
_FALLBACK = ("#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def _color(name: str, i: int) -> str:
    return _COLORS.get(name, _FALLBACK[i % len(_FALLBACK)])


def _figure(width: float, height: float, ncols: int = 1, nrows: int = 1) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


# --------------------------------------------------------------------------- paper targets


@dataclass(frozen=True)
class PaperTarget:
    """One number of the paper and the rule by which our result meets it.

    ``rule``: ``at_least`` (ours >= paper), ``at_most`` (ours <= paper), ``within_ci``
    (the paper's value lies inside our 95 % interval: a reproduction of a baseline), or
    ``paired_better`` (``controller`` beats ``versus`` on the same episodes, exact McNemar
    p < 0.05).
    """

    key: str
    description: str
    controller: str
    metric: str
    value: float | None
    unit: str
    rule: str
    versus: str = ""


PAPER_TARGETS: tuple[PaperTarget, ...] = (
    PaperTarget("ppo_success", "PPO held-out success rate", "ppo", "success_rate", 0.9955, "%", "at_least"),
    PaperTarget(
        "ppo_median_error", "PPO median planar terminal error", "ppo", "median_planar_error_m", 0.0662, "cm", "at_most"
    ),
    PaperTarget("pd_success", "Tuned PD baseline success rate", "pd", "success_rate", 0.784, "%", "within_ci"),
    PaperTarget(
        "ppo_beats_pd", "PPO succeeds more often than PD on the same episodes", "ppo", "success_rate", None, "",
        "paired_better", versus="pd",
    ),
    PaperTarget(
        "ppo_beats_bc", "PPO beats its own warm start (BC only, 0 PPO updates) on the same episodes", "ppo",
        "success_rate", None, "", "paired_better", versus="bc",
    ),
    PaperTarget(
        "no_unsafe_contact", "The safety gate prevents every unsafe contact (all controllers)", "*",
        "unsafe_contacts", 0.0, "", "all_at_most",
    ),
)  # fmt: skip


def _fmt_value(v: float | None, unit: str) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    if unit == "%":
        return f"{100.0 * v:.2f} %"
    if unit == "cm":
        return f"{100.0 * v:.2f} cm"
    return f"{v:.4g}{(' ' + unit) if unit else ''}"


def _paired(metrics: Mapping[str, Any], a: str, b: str) -> dict[str, Any] | None:
    for p in metrics.get("paired", []):
        if p["a"] == a and p["b"] == b:
            return dict(p)
        if p["a"] == b and p["b"] == a:  # swap the roles
            q = dict(p)
            q["a"], q["b"] = a, b
            q["a_only_success"], q["b_only_success"] = p["b_only_success"], p["a_only_success"]
            if q.get("success_rate_difference") is not None:
                q["success_rate_difference"] = -q["success_rate_difference"]
            return q
    return None


def check_paper_targets(
    metrics: Mapping[str, Any], targets: Sequence[PaperTarget] = PAPER_TARGETS
) -> list[dict[str, Any]]:
    """Each target with our value, ``met`` (True/False, None if not evaluated) and a verdict."""
    ctrl = metrics.get("controllers", {})
    out: list[dict[str, Any]] = []
    for t in targets:
        row: dict[str, Any] = asdict(t)
        if t.rule == "all_at_most":  # every controller's value at most the target
            vals = {n: c.get(t.metric) for n, c in ctrl.items() if c.get(t.metric) is not None}
            if not vals or t.value is None:
                row.update(ours=None, met=None, verdict="not evaluated (no value)")
            else:
                worst = max(vals.values())
                met = worst <= t.value
                detail = ", ".join(f"{n} {v}" for n, v in vals.items())
                row.update(ours=worst, met=met, verdict=f"{'met' if met else 'not met'}: {detail}")
            out.append(row)
            continue
        m = ctrl.get(t.controller)
        if m is None or (t.versus and t.versus not in ctrl):
            missing = t.controller if m is None else t.versus
            row.update(ours=None, met=None, verdict=f"not evaluated ({missing} was not run)")
            out.append(row)
            continue
        if t.rule == "paired_better":
            p = _paired(metrics, t.controller, t.versus)
            if p is None:
                row.update(ours=None, met=None, verdict="not evaluated (no paired comparison)")
            else:
                diff, pval = p["success_rate_difference"], p["mcnemar_exact_p"]
                met = bool(diff is not None and diff > 0 and pval < 0.05)
                row.update(
                    ours=diff,
                    met=met,
                    verdict=(
                        f"{'met' if met else 'not met'}: {t.controller} - {t.versus} = {100 * diff:+.2f} points "
                        f"({p['a_only_success']} vs {p['b_only_success']} discordant episodes, McNemar p = {pval:.2g})"
                    ),
                )
            out.append(row)
            continue
        ours = m.get(t.metric)
        if ours is None or t.value is None:
            row.update(ours=ours, met=None, verdict="not evaluated (no value)")
            out.append(row)
            continue
        ours_s, paper_s = _fmt_value(ours, t.unit), _fmt_value(t.value, t.unit)
        if t.rule == "at_least":
            met = ours >= t.value
            verdict = f"{ours_s} {'>=' if met else '<'} {paper_s}"
        elif t.rule == "at_most":
            met = ours <= t.value
            verdict = f"{ours_s} {'<=' if met else '>'} {paper_s}"
        elif t.rule == "within_ci":
            lo, hi = (m.get(t.metric.replace("_rate", "_ci95")) or [None, None])[:2]
            if lo is None or hi is None:
                row.update(ours=ours, met=None, verdict="not evaluated (no interval)")
                out.append(row)
                continue
            met = lo <= t.value <= hi
            side = "inside" if met else ("below" if t.value < lo else "above")
            verdict = f"paper's {paper_s} is {side} our 95 % CI [{_fmt_value(lo, t.unit)}, {_fmt_value(hi, t.unit)}]"
        else:
            raise ValueError(f"unknown target rule {t.rule!r}")
        ci = m.get("success_ci95") if t.metric == "success_rate" else None
        if t.rule == "at_least" and not met and ci and ci[1] is not None and ci[1] >= t.value:
            verdict += " (the paper's value is inside our 95 % CI)"
        row.update(ours=ours, met=bool(met), verdict=f"{'met' if met else 'not met'}: {verdict}")
        out.append(row)
    return out


# --------------------------------------------------------------------------- held-out figures


def plot_heldout_comparison(
    metrics: Mapping[str, Any],
    tables: Mapping[str, Mapping[str, np.ndarray]],
    path: str | Path,
    targets: Sequence[PaperTarget] = PAPER_TARGETS,
) -> Path:
    """(left) success rate with 95 % Wilson bars and the paper's values; (right) CDF of the
    final planar error of successful episodes, per controller (the paper's Fig. (c))."""
    fig, axes = _figure(11.0, 4.2, ncols=2)
    ax, bx = axes[0]
    names = list(metrics["controllers"])
    lows: list[float] = []
    paper_lines: list[tuple[Any, str]] = []
    for i, name in enumerate(names):
        m = metrics["controllers"][name]
        rate = m["success_rate"] or 0.0
        lo, hi = (v if v is not None else rate for v in m["success_ci95"])
        lows.append(100 * lo)
        # a point with its interval (not a bar from zero): the axis can then zoom on the differences
        ax.errorbar(
            i,
            100 * rate,
            yerr=[[100 * (rate - lo)], [100 * (hi - rate)]],
            fmt="o",
            ms=8,
            color=_color(name, i),
            ecolor="k",
            capsize=6,
            lw=1.2,
        )
        # the value right of the paper's dash (i +- 0.25), never on it
        ax.annotate(f"{100 * rate:.2f} %", (i + 0.27, 100 * rate), ha="left", va="center", fontsize=9)
        for t in targets:
            if t.controller == name and t.metric == "success_rate" and t.value is not None:
                (line,) = ax.plot([i - 0.25, i + 0.25], [100 * t.value] * 2, "k--", lw=1.2)
                paper_lines.append((line, f"{name} {100 * t.value:.2f} %"))
                lows.append(100 * t.value)
    ax.set_xticks(range(len(names)), names)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ymin = max(0.0, min(lows) - 3.0) if lows else 0.0
    ax.set_ylim(ymin, 101.5)
    ax.set_ylabel("held-out success (%)" + ("  [axis zoomed]" if ymin > 0 else ""))
    ax.set_title(f"Success over {metrics.get('episodes', '?')} common episodes (95 % Wilson CI)")
    ax.grid(axis="y", alpha=0.3)
    if paper_lines:
        ax.legend([paper_lines[0][0]], ["the paper: " + ", ".join(lab for _, lab in paper_lines)], fontsize=8,
                  loc="lower left")  # fmt: skip

    median_paper = next((t.value for t in targets if t.metric == "median_planar_error_m" and t.value is not None), None)
    for i, name in enumerate(names):
        table = tables.get(name)
        if table is None:
            continue
        ok = np.asarray(table["outcome"]).astype(np.int64) == int(Outcome.SUCCESS)
        err = np.sort(np.asarray(table["planar_error_m"], dtype=np.float64)[ok]) * 100.0
        if err.size:
            y = np.arange(1, err.size + 1) / err.size
            med = metrics["controllers"][name]["median_planar_error_m"]
            bx.step(err, y, where="post", color=_color(name, i), label=f"{name} (median {100 * med:.2f} cm)")
    if median_paper is not None:
        bx.axvline(
            100 * median_paper, color="k", ls="--", lw=1.0, label=f"paper PPO median {100 * median_paper:.2f} cm"
        )
    bx.set_xlabel("final planar error of successful episodes (cm)")
    bx.set_ylabel("cumulative fraction")
    bx.set_ylim(0, 1.02)
    bx.set_xlim(left=0)
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8, loc="lower right")
    bx.set_title("Planar terminal error (CDF)")
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def plot_failure_classes(metrics: Mapping[str, Any], path: str | Path) -> Path:
    """Failed episodes per failure class and controller, as % of the episodes (counts on the bars)."""
    import textwrap

    fig, axes = _figure(12.0, 4.4)
    ax = axes[0][0]
    names = list(metrics["controllers"])
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(FAILURE_CLASSES))
    top = 0.0
    for i, name in enumerate(names):
        m = metrics["controllers"][name]
        n = max(int(m["episodes"]), 1)
        counts = [int(m["failure_classes"].get(c, 0)) for c in FAILURE_CLASSES]
        pct = [100.0 * k / n for k in counts]
        top = max(top, *pct)
        xs = x - 0.4 + width * (i + 0.5)
        ax.bar(xs, pct, width, color=_color(name, i), label=f"{name} ({m['failures']} failed)")
        for xi, k, p in zip(xs, counts, pct):
            if k:
                ax.text(xi, p, str(k), ha="center", va="bottom", fontsize=7)
    labels = ["\n".join(textwrap.wrap(CLASS_TITLES[c].replace(": ", ": "), 16)) for c in FAILURE_CLASSES]
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("failed episodes (% of episodes)")
    ax.set_ylim(0, max(top * 1.2, 1.0))
    ax.set_title("Failure classes from log signatures")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def plot_traces(
    tables: Mapping[str, Any], path: str | Path, tau_max_s: float | None = None, r_gate_m: float | None = None
) -> Path | None:
    """Per-step traces of the first few episodes of each controller (None if none recorded).

    Panels: true r_xy (log), gap to the deck, tau_V, and the gate's authorisation (one row per episode,
    grouped and labelled by controller). One legend, right of the panels, never over the data.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    have = [(n, t) for n, t in tables.items() if getattr(t, "traces", None)]
    if not have:
        return None
    fig = Figure(figsize=(12.0, 7.8), layout="constrained")
    axes = fig.subplots(4, 1, squeeze=False, sharex=True)
    ax_r, ax_h, ax_tau, ax_g = (a[0] for a in axes)
    handles: list[Any] = []
    centres: list[float] = []
    k_max = 0
    for i, (name, t) in enumerate(have):
        tr, c = t.traces, _color(name, i)
        k = tr["t_s"].shape[0]
        k_max = max(k_max, k)
        for j in range(k):
            ts = tr["t_s"][j]
            ax_r.plot(ts, np.maximum(100 * tr["planar_error_m"][j], 0.1), color=c, lw=0.9, alpha=0.7)
            ax_h.plot(ts, tr["gap_m"][j], color=c, lw=0.9, alpha=0.7)
            ax_tau.plot(ts, tr["tau_V_s"][j], color=c, lw=0.9, alpha=0.7)
            ax_g.step(ts, tr["gate_authorized"][j] * 0.8 + 1.0 * (i * k + j), where="post", color=c, lw=0.9)
        centres.append(i * k + 0.5 * k)
        handles.append(Line2D([], [], color=c, lw=1.5, label=f"{name} ({k} episodes)"))
    if r_gate_m is not None:
        ax_r.axhline(100 * r_gate_m, color="k", ls="--", lw=0.8)
        handles.append(Line2D([], [], color="k", ls="--", lw=0.8, label="r_gate / tau_max (gate limits)"))
    if tau_max_s is not None:
        ax_tau.axhline(tau_max_s, color="k", ls="--", lw=0.8)
        if r_gate_m is None:
            handles.append(Line2D([], [], color="k", ls="--", lw=0.8, label="tau_max (gate limit)"))
    ax_r.set_ylabel("true r_xy (cm)")
    ax_r.set_yscale("log")
    ax_h.set_ylabel("gap to deck (m)")
    ax_tau.set_ylabel("tau_V (s)")
    ax_g.set_ylabel("gate open\n(step up = open)")
    ax_g.set_yticks(centres, [n for n, _ in have], fontsize=8)
    ax_g.set_xlabel("time (s)")
    for a in (ax_r, ax_h, ax_tau, ax_g):
        a.grid(alpha=0.3)
    ax_r.set_title(
        f"Representative held-out episodes: the first {k_max} of the campaign, the same for every controller"
    )
    fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    return save_figure_atomic(fig, path)


# --------------------------------------------------------------------------- training figures


def _num(v: Any) -> float:
    """A CSV cell or number as float; empty / None / unparsable -> NaN."""
    if v is None:
        return math.nan
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return float(v)
    try:
        return float(str(v).strip())
    except ValueError:
        return math.nan


def _column(rows: Iterable[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([_num(r.get(key)) for r in rows], dtype=float)


def _thousands(v: float, _pos: int) -> str:
    """Tick label in thousands: 0, 0.5k, 16k, 1600k (never two equal labels for distinct ticks)."""
    return f"{v / 1000:g}k" if v else "0"


def _make_formatter() -> Any:
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(_thousands)


def plot_training_reward(
    csv_rows: Sequence[Mapping[str, Any]], curriculum_end_transitions: float | None, path: str | Path
) -> Path:
    """Training curves that read across the curriculum ramp (Fig. (a)).

    Left: mean step reward per PPO update; right: success of the training episodes that ended in
    each update's rollout. Each point is coloured by the update's curriculum difficulty (the ramp
    makes episodes harder, so a falling reward during the ramp is not a failure to learn); the ramp
    is shaded and ends at the dashed line, after which a rise is learning at a fixed difficulty. The
    legend sits below the panels, never over the data. ``csv_rows``: dicts (numbers or CSV strings)
    with ``transitions``, ``mean_step_reward``, ``train_success_rate`` and ``difficulty``.
    """
    from matplotlib import colormaps
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    rows = list(csv_rows)
    x, d = _column(rows, "transitions"), _column(rows, "difficulty")
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    axes = fig.subplots(1, 2, squeeze=False)
    norm = Normalize(0.0, 1.0)
    cmap = colormaps["viridis"]
    panels = (
        ("mean_step_reward", "mean step reward", 1.0, "(a) mean step reward per PPO update"),
        (
            "train_success_rate",
            "training-episode success (%)",
            100.0,
            "(b) success of the rollout episodes (sampled actions)",
        ),
    )
    ramp = curriculum_end_transitions is not None and math.isfinite(float(curriculum_end_transitions))
    scatter = None
    for ax, (key, label, scale, title) in zip(axes[0], panels):
        y = scale * _column(rows, key)
        ok = np.isfinite(x) & np.isfinite(y)
        if ramp:
            assert curriculum_end_transitions is not None
            ax.axvspan(0.0, float(curriculum_end_transitions), color="0.92", lw=0, zorder=0)
            ax.axvline(float(curriculum_end_transitions), color="k", ls="--", lw=1.0, zorder=1)
        ax.plot(x[ok], y[ok], color="0.6", lw=1.0, zorder=2)
        dd = np.where(np.isfinite(d), d, 1.0)
        scatter = ax.scatter(x[ok], y[ok], c=dd[ok], cmap=cmap, norm=norm, s=22, zorder=3, edgecolors="none")
        if not ok.any():
            why = "no training episode ended in these updates" if key == "train_success_rate" else "no rows"
            ax.text(0.5, 0.5, f"no data: {why}", transform=ax.transAxes, ha="center")
            ax.set_yticks([])
        ax.set_xlabel("PPO transitions")
        if np.isfinite(x).any():
            ax.set_xlim(0.0, 1.03 * float(np.nanmax(x)))
        ax.xaxis.set_major_formatter(_make_formatter())
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    if scatter is not None:
        cb = fig.colorbar(scatter, ax=list(axes[0]), fraction=0.025, pad=0.02)
        cb.set_label("curriculum difficulty")
    handles: list[Any] = [
        Line2D([], [], color="0.6", marker="o", mfc=cmap(0.5), mec="none", label="one PPO update (colour: difficulty)")
    ]
    if ramp:
        handles += [
            Patch(color="0.92", label="curriculum ramp (episodes get harder)"),
            Line2D([], [], color="k", ls="--", lw=1.0, label="full difficulty from here"),
        ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    return save_figure_atomic(fig, path)


def plot_checkpoint_success(
    csv_rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    episodes: int | None = None,
    selected_update: int | None = None,
) -> Path:
    """Checkpoints over training on the same independent episodes at full difficulty (Fig. (b)).

    (a) deterministic success with its 95 % Wilson interval, beside the warm start's (update 0)
    interval as a band: a checkpoint outside the band differs from the warm start; inside it, the
    difference is within the noise of ``episodes`` episodes (the title says how many; with
    ``episodes`` each point is labelled with its failure count). (b) the median final planar error
    of the successful checkpoint episodes (cm): PPO can change precision while success stays flat.
    ``selected_update``: the checkpoint kept as the policy (a star). Every checkpoint is evaluated on
    the same episodes, so the curve shows learning without the curriculum's confound. Rows without
    ``checkpoint_success_rate`` (updates not evaluated) are skipped; the x axis is ``transitions``
    where present, else ``update``. The success axis is zoomed to the data.
    """
    from matplotlib.figure import Figure

    rows = list(csv_rows)
    s = _column(rows, "checkpoint_success_rate")
    lo, hi = _column(rows, "checkpoint_success_ci95_low"), _column(rows, "checkpoint_success_ci95_high")
    err = _column(rows, "checkpoint_median_planar_error_m")
    x = _column(rows, "transitions")
    upd = _column(rows, "update")
    xlabel = "PPO transitions"
    if not np.isfinite(x[np.isfinite(s)]).all():
        x, xlabel = upd, "PPO update"
    ok = np.isfinite(s) & np.isfinite(x)
    fig = Figure(figsize=(11.0, 4.4), layout="constrained")
    ax, bx = fig.subplots(1, 2, squeeze=False)[0]
    c = _COLORS["ppo"]
    n_txt = f" ({plural(episodes, 'episode')} each)" if episodes else ""
    if ok.any():
        xs, ss = x[ok], 100 * s[ok]
        lo_ok, hi_ok = np.where(np.isfinite(lo[ok]), 100 * lo[ok], ss), np.where(np.isfinite(hi[ok]), 100 * hi[ok], ss)
        start = np.flatnonzero(ok & (upd == 0))
        if start.size:
            j = int(start[0])
            l0 = 100 * lo[j] if np.isfinite(lo[j]) else 100 * s[j]
            h0 = 100 * hi[j] if np.isfinite(hi[j]) else 100 * s[j]
            ax.axhspan(l0, h0, color="0.85", alpha=0.6, lw=0, label="warm start alone: 95 % CI")
            ax.axhline(100 * s[j], color="0.3", ls="--", lw=1.0, label="warm start alone (update 0)")
        ax.errorbar(xs, ss, yerr=[ss - lo_ok, hi_ok - ss], color=c, marker="o", ms=5, lw=1.4, capsize=3,
                    elinewidth=0.9, label="checkpoint success, 95 % Wilson CI")  # fmt: skip
        if episodes:
            fails = np.rint((1.0 - s[ok]) * episodes).astype(int)
            for xi, yi, k in zip(xs, hi_ok, fails):  # above the upper whisker, clear of the point and its bar
                ax.annotate(f"{k}", (xi, yi), xytext=(0, 3), textcoords="offset points", ha="center", va="bottom",
                            fontsize=7)  # fmt: skip
        if selected_update is not None:
            sel = np.flatnonzero(ok & (upd == selected_update))
            if sel.size:
                ax.plot(x[sel[0]], 100 * s[sel[0]], marker="*", ms=15, color="gold", mec="k", zorder=5, ls="none",
                        label=f"policy kept (update {selected_update})")  # fmt: skip
        ymin = max(0.0, float(np.nanmin(lo_ok)) - 2.0)
        ax.set_ylim(ymin, min(100.8, max(float(np.nanmax(hi_ok)) + 1.0, ymin + 5.0)))
        ok_e = ok & np.isfinite(err)
        if ok_e.any():
            bx.plot(x[ok_e], 100 * err[ok_e], color=c, marker="o", ms=5, lw=1.4, label="checkpoint")
            if start.size and np.isfinite(err[start[0]]):
                bx.axhline(100 * err[start[0]], color="0.3", ls="--", lw=1.0, label="warm start alone (update 0)")
            bx.legend(fontsize=8, loc="best")
        else:
            bx.text(0.5, 0.5, "no data: no checkpoint episode succeeded", transform=bx.transAxes, ha="center")
    else:
        ax.text(0.5, 0.5, "no checkpoint evaluations", transform=ax.transAxes, ha="center")
        bx.text(0.5, 0.5, "no checkpoint evaluations", transform=bx.transAxes, ha="center")
        ax.set_ylim(0, 102)
    for a in (ax, bx):
        a.set_xlabel(xlabel)
        if xlabel == "PPO transitions":
            a.xaxis.set_major_formatter(_make_formatter())
        a.grid(alpha=0.3)
    ax.set_ylabel("success (%)" + ("   [axis zoomed]" if ax.get_ylim()[0] > 0.0 else ""))
    ax.set_title(f"(a) checkpoint success at full difficulty{n_txt}" + ("\n(numbers: failed episodes)" if episodes else ""),
                 fontsize=10)  # fmt: skip
    if not bx.lines:  # a "no data" panel: no meaningless ticks
        bx.set_xticks([])
        bx.set_yticks([])
    bx.set_ylabel("median final planar error, successes (cm)")
    bx.set_title("(b) checkpoint precision on the same episodes", fontsize=10)
    if ok.any():
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    return save_figure_atomic(fig, path)


# --------------------------------------------------------------------------- Markdown


def _pct(v: float | None, digits: int = 2) -> str:
    return "n/a" if v is None else f"{100.0 * v:.{digits}f} %"


def _cm(v: float | None) -> str:
    return "n/a" if v is None else f"{100.0 * v:.2f}"


def _s(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _results_section(metrics: Mapping[str, Any]) -> str:
    ctrl = metrics["controllers"]
    outcome_names = [k for k in next(iter(ctrl.values()))["outcomes"] if k != "running"] if ctrl else []
    rows = []
    for name, m in ctrl.items():
        lo, hi = m["success_ci95"]
        rows.append(
            [
                name,
                m["episodes"],
                _pct(m["success_rate"]),
                f"[{_pct(lo)}, {_pct(hi)}]",
                _cm(m["median_planar_error_m"]),
                _cm(m["p90_planar_error_m"]),
                _s(m["median_time_to_dock_s"]),
                m.get("unsafe_contacts", "n/a"),
                f"{m['gate_pauses_mean']:.2f} / {m['gate_pauses_total']}"
                if m["gate_pauses_mean"] is not None
                else "n/a",
                *[m["outcomes"][k] for k in outcome_names],
            ]
        )
    header = [
        "controller",
        "episodes",
        "success",
        "95 % CI (Wilson)",
        "median r_xy (cm)",
        "p90 r_xy (cm)",
        "median time to dock (s)",
        "unsafe contacts (n)",
        "gate pauses mean / total",
        *[f"{k} (n)" for k in outcome_names],
    ]
    return (
        "## Held-out results\n\n"
        + _table(header, rows)
        + "\n\nPlanar errors are the true r_xy at the end of the *successful* episodes (as in the paper); "
        "time to dock over successful episodes. An unsafe contact is a touchdown on the deck outside the capture "
        "envelope (|v_z| >= 0.35 m/s, r_xy >= 0.16 m or v_xy >= 0.28 m/s: outcome `crash`) or, in the rigid "
        "world, a hard first foot contact or a tip-over. `gate_timeout`: the time limit ended the episode.\n"
    )


def _targets_section(checks: Sequence[Mapping[str, Any]]) -> str:
    rows = []
    for c in checks:
        paper = "yes" if c["rule"] == "paired_better" else _fmt_value(c["value"], c["unit"])
        if c["rule"] == "paired_better":
            ours = "n/a" if c["ours"] is None else f"{100 * c['ours']:+.2f} points"
        else:
            ours = _fmt_value(c["ours"], c["unit"])
        status = {True: "**met**", False: "**not met**", None: "not evaluated"}[c["met"]]
        rows.append([c["description"], paper, ours, status, c["verdict"]])
    return "## Comparison with the paper\n\n" + _table(["target", "paper", "ours", "status", "detail"], rows) + "\n"


def _paired_section(metrics: Mapping[str, Any]) -> str:
    pairs = metrics.get("paired", [])
    if not pairs:
        return ""
    rows = [
        [
            f"{p['a']} vs {p['b']}",
            p["both_success"],
            p["a_only_success"],
            p["b_only_success"],
            p["both_fail"],
            "n/a" if p["success_rate_difference"] is None else f"{100 * p['success_rate_difference']:+.2f}",
            fmt_p(p["mcnemar_exact_p"]),
        ]
        for p in pairs
    ]
    header = ["pair (A vs B)", "both succeed", "only A", "only B", "both fail", "A - B (points)", "McNemar exact p"]
    text = (
        "## Paired comparison on common episodes\n\n"
        "Every controller ran exactly the same episodes (same seeds; identical initial conditions, disturbances "
        "and sensor noise), so the comparison is paired.\n\n" + _table(header, rows) + "\n"
    )
    cont = [
        [
            f"{p['a']} vs {p['b']}",
            title,
            q["episodes"],
            fmt(q["median_a"]),
            fmt(q["median_b"]),
            fmt(q["median_difference"]),
            f"{q['a_lower']} / {q['b_lower']}",
            fmt_p(q["sign_test_p"]),
        ]
        for p in pairs
        for key, (title, fmt) in _CONTINUOUS.items()
        if (q := p.get("both_success_paired", {}).get(key)) and q["episodes"]
    ]
    if cont:
        text += (
            "\nOn the episodes both controllers capture, how fast and how accurately (lower is better for both; "
            "exact sign test on the per-episode differences):\n\n"
            + _table(
                [
                    "pair (A vs B)",
                    "quantity",
                    "episodes",
                    "median A",
                    "median B",
                    "median A - B",
                    "A lower / B lower",
                    "sign test p",
                ],
                cont,
            )
            + "\n"
        )
    return text


def fmt_p(p: float) -> str:
    """A p-value for a table: 3 significant digits; one that underflows a double is "< 1e-300"."""
    return "< 1e-300" if p < 1e-300 else f"{p:.3g}"


def _fmt_s(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f} s"


def _fmt_cm(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.2f} cm"


_CONTINUOUS = {"time_to_dock_s": ("time to dock", _fmt_s), "planar_error_m": ("planar error", _fmt_cm)}


def _failure_section(metrics: Mapping[str, Any]) -> str:
    ctrl = metrics["controllers"]
    rows = [
        [name, m["failures"], *[m["failure_classes"].get(c, 0) for c in FAILURE_CLASSES]] for name, m in ctrl.items()
    ]
    text = "## Failure classes\n\n" + _table(
        ["controller", "failed", *[CLASS_TITLES[c] for c in FAILURE_CLASSES]], rows
    )
    thr = metrics.get("failure_class_thresholds")
    if thr:
        text += (
            "\n\nEvery failed episode is labelled from its log signature (see "
            "`skydock.evaluation.failure_classes`); precedence when several classes match: the unsafe touchdowns, "
            f"then {' > '.join('class ' + d for d in str(thr.get('precedence', '2,1,3')).split(','))} (vision lost "
            "over the deck right after class 1), then left the region, then gate time-out. "
            "Thresholds: " + ", ".join(f"`{k}` = {v}" for k, v in thr.items() if k != "precedence") + ".\n"
        )
    sig_rows = []
    for name, m in ctrl.items():
        details = m.get("failure_signature_details")
        if details is not None:
            for d in details:
                outcomes = ", ".join(f"{k} {v}" for k, v in d["outcomes"].items())
                context = ", ".join(f"`{k}` {v}" for k, v in d["context"].items()) or "-"
                sig_rows.append(
                    [name, CLASS_TITLES[d["failure_class"]], f"`{d['signature']}`", d["episodes"], outcomes, context]
                )
        else:
            for sig, k in sorted(m.get("failure_signatures", {}).items(), key=lambda kv: -kv[1]):
                sig_rows.append([name, "", f"`{sig}`", k, "", ""])
    if sig_rows:
        header = ["controller", "class", "winning signature", "failed episodes", "outcomes", "context flags"]
        text += "\n### Winning signatures\n\n" + _table(header, sig_rows) + "\n"
    rate_rows = []
    for name, m in ctrl.items():
        rates = m.get("signature_rates", {})
        for sig in (*SIGNATURES, *CONTEXT_FLAGS):
            r = rates.get(sig)
            if r is not None:
                f_rate, s_rate = r["failed"], r["succeeded"]
                if sig in CONTEXT_FLAGS or f_rate is None or s_rate is None:
                    note = "context" if sig in CONTEXT_FLAGS else ""
                elif f_rate == 0.0:
                    note = ""
                else:
                    note = "yes" if f_rate >= 2.0 * s_rate else "**no**: as common in successes"
                rate_rows.append([name, f"`{sig}`", _pct(f_rate, 1), _pct(s_rate, 1), note])
    if rate_rows:
        text += (
            "\n### How discriminating is each signature?\n\n"
            "Share of failed and of successful episodes that show each signature (and context flag). A signature "
            "that is about as common in successes as in failures (here: less than twice as common in failures) "
            "does not explain a failure; the failures it labels deserve a closer look. `hard_touchdown` / "
            "`offset_touchdown` mark crashes with |v_z| or r_xy outside the capture envelope at contact.\n\n"
            + _table(
                ["controller", "signature", "in failed episodes", "in successful episodes", "discriminates"], rate_rows
            )
            + "\n"
        )
    return text


def _campaign_section(metrics: Mapping[str, Any]) -> str:
    items = [
        ("world", metrics.get("world")),
        ("episodes per controller", metrics.get("episodes")),
        ("seed", metrics.get("seed")),
        (
            "seed space",
            f"{metrics.get('seed_space')} ({SEED_SPACE_NAMES.get(metrics.get('seed_space', -1), metrics.get('seed_space_name', ''))}; "
            "disjoint from the training and tuning episodes, see the glossary)",
        ),
        ("difficulty", metrics.get("difficulty")),
        ("batches (rows)", metrics.get("batch_sizes")),
        ("time limit (s)", metrics.get("time_limit_s")),
        ("policy", (metrics.get("policy") or {}).get("path", "n/a")),
        ("policy sha256", (metrics.get("policy") or {}).get("sha256", "n/a")),
        *[
            (f"{name} policy", f"{p.get('path')} (sha256 {str(p.get('sha256'))[:16]}...)")
            for name, p in (metrics.get("policies") or {}).items()
            if name != "ppo"
        ],
        ("PD gains", (metrics.get("pd_gains") or {}).get("source")),
        ("wall time (s)", None if metrics.get("wall_s") is None else f"{metrics['wall_s']:.2f}"),
    ]
    lines = [f"- {k}: {v}" for k, v in items if v is not None]
    return "## Campaign\n\n" + "\n".join(lines) + "\n\nResolved config: [`config.toml`](config.toml).\n"


# Seed spaces (skydock.rng): disjoint streams of episodes, so no result is measured on what was trained on.
SEED_SPACE_NAMES: dict[int, str] = {
    SEED_SPACE_TRAIN: "training (warm start and PPO rollouts)",
    SEED_SPACE_TUNE: "PD tuning",
    SEED_SPACE_EVAL: "held-out evaluation",
    SEED_SPACE_CHECKPOINT: "checkpoint evaluation during training",
    SEED_SPACE_MISSION: "mission campaigns",
}


def _thr(metrics: Mapping[str, Any], key: str, unit: str) -> str:
    v = (metrics.get("failure_class_thresholds") or {}).get(key)
    return f"`{key}`" if v is None else f"`{key}` = {v:g} {unit}".rstrip()


def glossary_entries(metrics: Mapping[str, Any]) -> dict[str, str]:
    """Every term the report uses, explained (thresholds filled in from ``failure_class_thresholds``).

    Keys: the outcomes, the contact outcomes, every failure-class signature and context flag of
    :mod:`skydock.evaluation.failure_classes`, and the report's other terms.
    """

    def t(key: str, unit: str = "") -> str:
        return _thr(metrics, key, unit)

    return {
        # symbols and statistics
        "r_xy": "true planar (horizontal) distance of the child from the deck centre, m (cm in tables)",
        "s_V": "marker-visibility flag of the observation: 1 while a fresh marker detection is available, else 0",
        "tau_V": "age of the newest marker detection, s (grows while the marker is not seen)",
        "tau_max": "the safety gate's largest accepted marker age (`autonomy.gate.tau_max_s`)",
        "r_gate": "the safety gate's radius: descent below the gate height is authorised only inside it",
        "95 % CI (Wilson)": "Wilson score interval of a success proportion; reliable near 0 % and 100 %",
        "sign test p": "two-sided exact binomial test on the signs of the per-episode differences of a quantity "
        "(time to dock, planar error) over the episodes both controllers capture; p < 0.05 counts as a difference",
        "McNemar exact p": "two-sided exact binomial test on the discordant episodes of two controllers run on the "
        "same episodes (paired); p < 0.05 counts as a difference",
        "seed space": "independent episode streams (skydock.rng): "
        + ", ".join(f"{k} = {v}" for k, v in SEED_SPACE_NAMES.items())
        + "; a result is never measured in the space it was trained or tuned in",
        "gate pauses": "times per episode the safety gate withdrew the descent authorisation",
        "unsafe contact": "a touchdown outside the capture envelope (outcome `crash`), or in the rigid world a "
        "`hard_contact` or a `tip_over`, even if the episode ended otherwise",
        # outcomes
        "success": "captured inside the capture envelope (`success.*`: planar radius, planar and vertical speed)",
        "gate_timeout": "the time limit ended the episode before docking",
        "left_deck": "left the recovery region, or went below deck level off the deck",
        "crash": "touched the deck outside the capture envelope (too fast, off-centre or sliding)",
        "numerical_fault": "the state became non-finite",
        # rigid-world contacts
        "hard_contact": "rigid world: the first foot contact came faster than the envelope's vertical speed "
        "(`success.vertical_speed_max_m_s`)",
        "tip_over": "rigid world: with a foot on the deck, the child tilted past the tip-over angle",
        "bounce_off": "rigid world: after touching, the feet left the deck longer than the bounce time while not "
        "captured (not unsafe by itself)",
        "capture v_z": "vertical speed of the child relative to the deck when a successful episode ended (the "
        "capture), m/s",
        "first-contact speed": "rigid world: relative vertical speed at the first foot contact, m/s",
        # failure-class signatures
        "hard_touchdown": f"a touchdown (outcome `crash`) faster than {t('touchdown_vz_m_s', 'm/s')}",
        "offset_touchdown": f"a touchdown with r_xy above {t('touchdown_r_m', 'm')} or v_xy above "
        f"{t('touchdown_vxy_m_s', 'm/s')}",
        "marker_late": f"the first marker detection came later than {t('first_marker_late_s', 's')} after the "
        "start, or never",
        "sv0_inside": f"after first entering r_xy < 0.5 m the child waited longer than {t('sv0_run_s', 's')} with "
        "s_V = 0 for its first marker detection (the paper's class-1 signature)",
        "fast_over_deck_late": f"crossed the deck faster than {t('vxy_over_deck_m_s', 'm/s')} in a late-acquisition "
        "context (far start or late first marker)",
        "tau_inside": "the marker, once acquired, went stale again (tau_V past tau_max) inside r_xy < 0.5 m",
        "tilt_gate": f"the carrier tilted past {t('tilt_deg', 'deg')} and the gate's tilt condition failed for "
        f"more than {t('tilt_fail_s', 's')}",
        "boundary_hold": f"held near the gate radius with a fresh marker and v_xy ~ 0 for longer than "
        f"{t('boundary_hold_s', 's')} (a biased relative estimate keeps it outside)",
        "estimate_error": f"the sustained planar estimate error exceeded {t('estimate_error_m', 'm')}",
        "left_region": "outcome `left_deck` with none of the signatures above",
        "time_out": "the time limit ended a gated approach with none of the signatures above",
        "far_start": f"context flag: the episode started farther than {t('initial_radius_m', 'm')} from the deck",
        "fast_over_deck": f"context flag: crossed the deck faster than {t('vxy_over_deck_m_s', 'm/s')}",
    }


def _glossary_section(metrics: Mapping[str, Any]) -> str:
    rows = [[k if " " in k else f"`{k}`", v] for k, v in glossary_entries(metrics).items()]
    return (
        "## Glossary\n\n"
        "The terms, outcomes and failure-class signatures used above (a signature is a pattern in an episode's log; "
        "a class is labelled from the signatures it shows, see *Failure classes*).\n\n"
        + _table(["term", "meaning"], rows)
        + "\n"
    )


def _contact_section(metrics: Mapping[str, Any]) -> str:
    """Touchdowns per controller: the vertical speed at capture, and in the rigid world the contact outcomes
    and the speed at the first foot contact."""
    ctrl = metrics["controllers"]
    rigid = any("contact_outcomes" in m for m in ctrl.values())
    rows = []
    for name, m in ctrl.items():
        cap = m.get("capture_vertical_speed_m_s") or {}
        row = [
            name,
            m.get("unsafe_contacts", "n/a"),
            m["outcomes"].get("crash", 0),
            _s(cap.get("median")),
            _s(cap.get("p95")),
            _s(cap.get("max")),
        ]
        if rigid:
            co = m.get("contact_outcomes") or {}
            td = m.get("touchdown_speed_m_s") or {}
            row += [
                co.get("hard_contact", "n/a"),
                co.get("tip_over", "n/a"),
                co.get("bounce_off", "n/a"),
                td.get("contacts", "n/a"),
                _s(td.get("median")),
                _s(td.get("max")),
            ]
        rows.append(row)
    header = ["controller", "unsafe contacts", "crash", "capture v_z median (m/s)", "p95", "max"]
    if rigid:
        header += [
            "hard contact",
            "tip-over",
            "bounce-off",
            "episodes with a foot contact",
            "first-contact speed median (m/s)",
            "max",
        ]
    text = (
        "## Touchdowns and contact outcomes\n\n"
        "Capture v_z: the vertical speed relative to the deck at the end of the successful episodes (the capture "
        f"envelope allows < {_envelope_vz(metrics)} m/s). Unsafe contacts: `crash`"
    )
    if rigid:
        text += (
            ", `hard_contact` or `tip_over` (an episode counts once). From MuJoCo's foot-deck contacts: a success "
            "is judged by the capture envelope and then welded, often before the feet touch the deck, so only "
            "some episodes have a foot contact; its speed is the relative vertical speed at the first one.\n\n"
        )
    else:
        text += f" (the {metrics.get('world', '?')} world has no contact model).\n\n"
    return text + _table(header, rows) + "\n"


def _envelope_vz(metrics: Mapping[str, Any]) -> str:
    v = (metrics.get("failure_class_thresholds") or {}).get("touchdown_vz_m_s")
    return "0.35" if v is None else f"{v:g}"


def _count(n: Any, noun: str) -> str:
    return plural(int(n), noun) if isinstance(n, int) else f"{n if n is not None else '?'} {noun}s"


def report_title(metrics: Mapping[str, Any], command: str = "skydock evaluate") -> str:
    """The report's title: the command, world, controllers, episodes and seed of the run."""
    names = ", ".join(metrics.get("controllers", {})) or "no controllers"
    return (
        f"{command}: held-out evaluation in the {metrics.get('world', '?')} world; {names}; "
        f"{_count(metrics.get('episodes'), 'episode')} per controller; seed {metrics.get('seed', '?')}"
    )


def write_report(
    run_dir: str | Path,
    metrics: Mapping[str, Any],
    paper_targets: Sequence[PaperTarget] | None = PAPER_TARGETS,
    extra_sections: Mapping[str, str] | Sequence[tuple[str, str]] | None = None,
    title: str | None = None,
    command: str = "skydock evaluate",
) -> Path:
    """Write ``run_dir/report.md`` from the metrics (the ``metrics.json`` dict); returns its path.

    ``paper_targets``: the numbers to compare against (None: no comparison table);
    ``extra_sections``: ``(title, markdown)`` pairs appended at the end (e.g. training).
    ``title``: default :func:`report_title` of ``command`` (the run: world, controllers,
    episodes, seed). Figures present in ``run_dir`` are linked; a glossary of the report's terms
    closes it.
    """
    run_dir = Path(run_dir)
    parts = [f"# {title or report_title(metrics, command)}\n"]
    if metrics.get("controllers"):
        parts.append(_campaign_section(metrics))
        parts.append(_results_section(metrics))
        if paper_targets:
            parts.append(_targets_section(check_paper_targets(metrics, paper_targets)))
        parts.append(_paired_section(metrics))
        parts.append(_contact_section(metrics))
        parts.append(_failure_section(metrics))
    figs = [
        (FIG_HELDOUT, "Held-out success (95 % CI) and planar-error CDF"),
        (FIG_FAILURES, "Failure classes per controller"),
        (FIG_TRACES, "Representative episode traces"),
        (FIG_TRAINING_REWARD, "PPO training: mean step reward"),
        (FIG_CHECKPOINT_SUCCESS, "PPO training: checkpoint success"),
    ]
    present = [(f, cap) for f, cap in figs if (run_dir / f).is_file()]
    if present:
        parts.append("## Figures\n\n" + "\n\n".join(f"![{cap}]({f})" for f, cap in present) + "\n")
    if extra_sections:
        items = extra_sections.items() if isinstance(extra_sections, Mapping) else extra_sections
        for head, body in items:
            parts.append(f"## {head}\n\n{body.rstrip()}\n")
    if metrics.get("controllers"):
        parts.append(_glossary_section(metrics))
    text = "\n".join(p for p in parts if p)
    return write_text_atomic(run_dir / "report.md", text)
