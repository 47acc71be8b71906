"""One-at-a-time ablation and robustness sweeps on common held-out episodes.

A sweep varies one parameter at a time over a list of values, every other config value
staying at the (resolved) base config; a *point* is one (parameter, value). At every
point each controller is built from the point's config (``make_controller(name, cfg)``:
the PD baseline reads that config's gains, a policy its file) and all controllers run on
the same held-out episodes with :func:`~skydock.evaluation.campaign.evaluate_controllers`
(common random numbers). Every point uses the same campaign seed, so the batch seeds and
the episodes' random streams are the same at every point too.

A parameter is a full config key (``sensors.marker.dropout_prob``) or an alias of
:data:`ALIASES` that sets several keys at once (``latency_steps`` sets the smallest and
the largest marker latency; both are set in one validated override so the min <= max
check sees them together). Values are parsed like ``--set`` values (TOML scalars) and
validated by the config before any episode runs.

Per point and controller (:func:`point_metrics`): episodes, successes, success rate with
its 95 % Wilson interval, median planar error of the successes (m), median time to dock
(s), unsafe contacts and the count of every :class:`~skydock.sim.outcomes.Outcome`.
Unsafe contacts are the episodes whose ``unsafe_contact`` column is 1; a table without
that column counts ``outcome == crash`` instead, and says so (``unsafe_contact_source``).

:func:`run_sweep` returns the ``metrics.json`` dict (schema :data:`SCHEMA`);
:func:`sweep_csv`, :func:`plot_parameter` and :func:`sweep_report` turn it into
``sweep.csv``, one PNG per parameter and ``report.md``.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skydock.config import SkydockConfig, parse_overrides, with_overrides
from skydock.config_base import derived_from, get_value, iter_params
from skydock.controllers.base import Controller
from skydock.controllers.registry import make_controller
from skydock.errors import SkydockError
from skydock.evaluation.campaign import CRN_FIELDS, DEFAULT_BATCH, EpisodeTable, batch_sizes, evaluate_controllers
from skydock.evaluation.metrics import outcome_counts, wilson_interval
from skydock.progress import plural, progress_bar
from skydock.rng import SEED_SPACE_EVAL, SEED_SPACE_TRAIN, SEED_SPACE_TUNE
from skydock.runio import save_figure_atomic
from skydock.runstate import CampaignState
from skydock.sim.outcomes import Outcome

SCHEMA = "skydock-sweep/1"
DEFAULT_EPISODES = 500
UNSAFE_COLUMN = "unsafe_contact"
UNSAFE_FROM_COLUMN = "unsafe_contact column"
UNSAFE_FROM_CRASH = "outcome == crash (the episode table has no unsafe_contact column)"
_SPACE_NAMES = {SEED_SPACE_TRAIN: "train", SEED_SPACE_TUNE: "tune", SEED_SPACE_EVAL: "eval"}


@dataclass(frozen=True)
class Alias:
    """A named sweep parameter that sets several config keys at once.

    ``keys`` are all set to the swept value; ``zero_if_present`` keys are set to 0 where
    the config has them (keys other engineers are adding, e.g. a per-episode spread).
    """

    name: str
    keys: tuple[str, ...]
    defaults: tuple[Any, ...]
    doc: str
    zero_if_present: tuple[str, ...] = ()


ALIASES: dict[str, Alias] = {
    a.name: a
    for a in (
        Alias(
            "latency_steps",
            ("sensors.marker.latency_min_steps", "sensors.marker.latency_max_steps"),
            (1, 2, 4, 6, 8),
            "marker detection latency fixed at V control steps (the config samples it per episode)",
        ),
        Alias(
            "dropout",
            ("sensors.marker.dropout_prob",),
            (0.0, 0.15, 0.3, 0.45, 0.6),
            "per-frame marker dropout probability, no per-episode spread",
            zero_if_present=("sensors.marker.dropout_prob_spread",),
        ),
        Alias(
            "gust_std_n",
            ("disturbances.gust.sigma_max_n",),
            (0.0, 0.75, 1.5, 2.25, 3.0),
            "OU gust force std at full difficulty (N): every episode at V with the default "
            "disturbances.gust.level_min_fraction = 1 (uniform in [fraction V, V] otherwise)",
        ),
        Alias(
            "wake_gain_n",
            ("disturbances.wake.k_dw_min_n", "disturbances.wake.k_dw_max_n"),
            (0.5, 1.0, 2.0, 3.0, 4.0),
            "carrier-wake gain k_dw fixed at V newtons (the config samples it per episode)",
        ),
        Alias(
            "time_limit_s",
            ("episode.time_limit_s",),
            (6.0, 9.0, 12.0, 16.0, 20.0),
            "episode time limit (s)",
        ),
        Alias(
            "compensation",
            ("autonomy.estimator.latency_compensation",),
            (False, True),
            "estimator compares a marker frame with the RTK estimate at its capture time",
        ),
        Alias(
            "gate",
            ("terminal.gate_enabled", "rigid_world.gate_enabled"),
            (True, False),
            "safety gate supervises the descent (both worlds)",
        ),
        Alias(
            "blend",
            ("terminal.use_blend", "rigid_world.use_blend"),
            (False, True),
            "85/15 lateral blend of the policy with the visual servo (both worlds)",
        ),
    )
}


def value_label(value: Any) -> str:
    """A value as ``--set`` would take it: ``true``, ``0.15``, ``4``, ``down``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def parse_value(text: str) -> Any:
    """Parse one value exactly as a ``--set`` value (TOML scalar, else a bare string)."""
    return parse_overrides([f"v={text}"])["v"]


@dataclass(frozen=True)
class SweepParam:
    """One swept parameter: the keys it sets, the values (as the config holds them) and their labels.

    ``configs`` (when resolved by :func:`resolve_param`) are the validated point configs built
    from ``base``; building a config costs a few tenths of a second, so they are kept.
    """

    name: str
    keys: tuple[str, ...]
    values: tuple[Any, ...]
    labels: tuple[str, ...]
    fixed: Mapping[str, Any] = field(default_factory=dict)
    alias: bool = False
    doc: str = ""
    configs: tuple[SkydockConfig, ...] = field(default=(), compare=False, repr=False)
    base: SkydockConfig | None = field(default=None, compare=False, repr=False)

    def overrides(self, value: Any) -> dict[str, Any]:
        """The dotted-key overrides of one point."""
        return {**{k: value for k in self.keys}, **self.fixed}

    def config_at(self, cfg: SkydockConfig, index: int) -> SkydockConfig:
        """The config of point ``index`` with ``cfg`` as the base (the kept one if ``cfg`` is ``base``)."""
        if self.configs and self.base is not None and (self.base is cfg or self.base == cfg):
            return self.configs[index]
        return point_config(cfg, self, self.values[index])

    @property
    def categorical(self) -> bool:
        """Booleans and strings are drawn on a categorical axis."""
        return any(isinstance(v, (bool, str)) for v in self.values)


def config_keys(cfg: SkydockConfig) -> list[str]:
    """Every key of the config tree (dotted; derived leaves such as ``rigid.carrier.mass_kg`` are not keys)."""
    return [k for k, f, _ in iter_params(cfg) if derived_from(f) is None]


def point_config(cfg: SkydockConfig, param: SweepParam, value: Any) -> SkydockConfig:
    """The base config with only ``param`` set to ``value`` (one validated override)."""
    return with_overrides(cfg, param.overrides(value))


@dataclass(frozen=True)
class _Target:
    keys: tuple[str, ...]
    fixed: dict[str, Any]
    alias: bool
    doc: str

    @property
    def all_keys(self) -> frozenset[str]:
        return frozenset((*self.keys, *self.fixed))


def _target(name: str, keys_present: Sequence[str]) -> _Target:
    """The keys an alias or a full config key sets; unknown names raise :class:`SkydockError`."""
    known = set(keys_present)
    alias = ALIASES.get(name)
    if alias is not None:
        missing = [k for k in alias.keys if k not in known]
        if missing:
            raise SkydockError(f"sweep alias {name!r} sets {', '.join(missing)}, which this config does not have")
        return _Target(alias.keys, {k: 0 for k in alias.zero_if_present if k in known}, True, alias.doc)
    if name in known:
        return _Target((name,), {}, False, "")
    close = difflib.get_close_matches(name, [*ALIASES, *keys_present], n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    raise SkydockError(
        f"unknown sweep parameter {name!r}: neither a config key nor an alias{hint}; aliases: {', '.join(ALIASES)}"
    )


def _same_value(a: Any, b: Any) -> bool:
    return bool(a == b) and isinstance(a, bool) == isinstance(b, bool)


def resolve_param(
    name: str, values: Sequence[Any], cfg: SkydockConfig, labels: Sequence[str] | None = None
) -> SweepParam:
    """A :class:`SweepParam` of an alias or a full config key; every value validated by the config.

    Raises :class:`SkydockError` for an unknown name, no values, a repeated value, or a value
    the config rejects (wrong type, out of range; the config's message).
    """
    t = _target(name, config_keys(cfg))
    if not values:
        raise SkydockError(f"--param {name} has no values")
    labels = [value_label(v) for v in values] if labels is None else list(labels)
    for i, v in enumerate(values):
        if any(_same_value(v, w) for w in values[:i]):
            raise SkydockError(f"--param {name}: value {labels[i]} is given twice")
    configs: list[SkydockConfig] = []
    for v, label in zip(values, labels):
        try:
            configs.append(with_overrides(cfg, {**{k: v for k in t.keys}, **t.fixed}))
        except SkydockError as exc:
            raise SkydockError(f"--param {name}={label}: {exc}") from None
    resolved = tuple(get_value(c, t.keys[0]) for c in configs)  # as the config holds them (int -> float)
    return SweepParam(name, t.keys, resolved, tuple(labels), t.fixed, t.alias, t.doc, tuple(configs), cfg)


def split_param_arg(text: str) -> tuple[str, list[str]]:
    """``"dropout=0, 0.3"`` -> ``("dropout", ["0", "0.3"])``; malformed or empty lists raise."""
    if "=" not in text or not text.split("=", 1)[0].strip():
        raise SkydockError(
            f"--param {text!r} must look like KEY=V1,V2,... (a config key or one of {', '.join(ALIASES)})"
        )
    name, rest = (s.strip() for s in text.split("=", 1))
    if not rest.strip(", "):
        raise SkydockError(f"--param {name}= has no values; give a comma-separated list such as {name}=V1,V2")
    parts = [p.strip() for p in rest.split(",")]
    if any(not p for p in parts):
        raise SkydockError(f"--param {text!r} has an empty value in its list")
    return name, parts


def default_grid(cfg: SkydockConfig) -> list[SweepParam]:
    """The eight aliases over their default values."""
    return [resolve_param(a.name, a.defaults, cfg) for a in ALIASES.values()]


def build_grid(param_args: Sequence[str], cfg: SkydockConfig) -> list[SweepParam]:
    """The grid of ``--param`` arguments (the default grid when there are none); no parameter twice.

    The arguments' form, names and repeats are checked first, then every value is validated.
    """
    if not param_args:
        return default_grid(cfg)
    keys_present = config_keys(cfg)
    parsed: list[tuple[str, list[str], _Target]] = []
    for text in param_args:
        name, parts = split_param_arg(text)
        t = _target(name, keys_present)
        for other, _, u in parsed:
            if other == name or u.all_keys == t.all_keys:
                same = name if other == name else f"{other} and {name} (the same config keys)"
                raise SkydockError(f"--param {same} is given twice; give each parameter once with all its values")
        parsed.append((name, parts, t))
    return [resolve_param(name, [parse_value(p) for p in parts], cfg, labels=parts) for name, parts, _ in parsed]


def unsafe_contacts(table: Mapping[str, np.ndarray]) -> tuple[int, str]:
    """Episodes with an unsafe contact (:func:`skydock.evaluation.metrics.unsafe_contact_flags`), and where
    the count comes from."""
    from skydock.evaluation.metrics import unsafe_contact_flags

    source = UNSAFE_FROM_COLUMN if UNSAFE_COLUMN in table else UNSAFE_FROM_CRASH
    return int(np.count_nonzero(unsafe_contact_flags(table))), source


def episode_digest(table: Mapping[str, np.ndarray]) -> str:
    """Short hash of the episode-defining fields: equal digests = the same episodes."""
    h = hashlib.sha256()
    for k in CRN_FIELDS:
        h.update(np.ascontiguousarray(np.asarray(table[k], dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


def _median(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else None


def point_metrics(table: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Metrics of one controller at one point (errors in m, times in s)."""
    outcome = np.asarray(table["outcome"]).astype(np.int64)
    n = int(outcome.size)
    ok = outcome == int(Outcome.SUCCESS)
    k = int(ok.sum())
    lo, hi = wilson_interval(k, n)
    unsafe, source = unsafe_contacts(table)
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else None,
        "success_ci95": [lo, hi],
        "median_planar_error_m": _median(np.asarray(table["planar_error_m"], dtype=float)[ok]),
        "median_time_to_dock_s": _median(np.asarray(table["time_to_dock_s"], dtype=float)[ok]),
        "unsafe_contacts": unsafe,
        "unsafe_contact_source": source,
        "outcomes": outcome_counts(outcome),
        "episode_digest": episode_digest(table),
    }


@dataclass(frozen=True)
class SweepPoint:
    """One (parameter, value) of a sweep."""

    param: SweepParam
    index: int

    @property
    def value(self) -> Any:
        return self.param.values[self.index]

    @property
    def label(self) -> str:
        return self.param.labels[self.index]


def sweep_points(grid: Sequence[SweepParam]) -> list[SweepPoint]:
    """Every point of the grid, parameter by parameter, values in the given order."""
    return [SweepPoint(p, i) for p in grid for i in range(len(p.values))]


ControllerFactory = Callable[[str, SkydockConfig], Controller]
PointCallback = Callable[[SweepPoint, SkydockConfig, Mapping[str, EpisodeTable]], None]


def run_sweep(
    cfg: SkydockConfig,
    grid: Sequence[SweepParam],
    controllers: Sequence[str] | Mapping[str, str],
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    world: str = "terminal",
    batch: int = DEFAULT_BATCH,
    difficulty: float | None = None,
    progress: bool = False,
    factory: ControllerFactory | None = None,
    on_point: PointCallback | None = None,
    state: CampaignState | None = None,
) -> dict[str, Any]:
    """Run every point of ``grid``; returns the ``metrics.json`` dict (without the file names).

    ``controllers``: registry names, or a mapping column name -> registry name (the same
    controller may then run twice under two names). ``difficulty`` defaults to the
    config's ``evaluation.difficulty``. ``on_point(point, point_cfg, tables)`` is called
    after each point that runs (tests, custom analyses). ``state``: each point is a shard of
    the campaign; points already done are loaded instead of run (``--resume``). The dict
    depends on the campaign only; wall-clock times are under the key ``timing`` (for
    ``timing.json``, not ``metrics.json``).
    """
    if episodes < 1:
        raise SkydockError(f"--episodes must be at least 1, got {episodes}")
    kinds = dict(controllers) if isinstance(controllers, Mapping) else {n: n for n in controllers}
    if not kinds:
        raise SkydockError("no controllers to sweep")
    make = factory if factory is not None else make_controller
    difficulty = float(cfg.evaluation.difficulty if difficulty is None else difficulty)
    points = sweep_points(grid)
    results: list[dict[str, Any]] = []
    meta: dict[str, Any] = {}
    t0 = time.perf_counter()
    bar = progress_bar(points, desc="sweep", unit="point", enabled=progress, leave=True)
    point_wall: list[float | None] = []
    try:
        for i, pt in enumerate(bar):
            unit = f"point{i:04d}"
            if state is not None and state.is_done(unit):
                results.append(state.load_json(unit))
                point_wall.append(None)
                continue
            bar.set_postfix_str(f"{pt.param.name}={pt.label}", refresh=False)
            pcfg = pt.param.config_at(cfg, pt.index)
            ctrl = {name: make(kind, pcfg) for name, kind in kinds.items()}
            tp = time.perf_counter()
            tables = evaluate_controllers(
                ctrl,
                pcfg,
                episodes=episodes,
                seed=seed,
                seed_space=SEED_SPACE_EVAL,
                difficulty=difficulty,
                batch=batch,
                world=world,
            )
            meta = next(iter(tables.values())).meta
            row = _json_clean(
                {
                    "param": pt.param.name,
                    "value": pt.value,
                    "label": pt.label,
                    "overrides": pt.param.overrides(pt.value),
                    "max_steps": meta["max_steps"],
                    "controllers": {name: point_metrics(t) for name, t in tables.items()},
                }
            )  # as it reads back from its shard: a resumed sweep gives the same bytes
            point_wall.append(time.perf_counter() - tp)
            if state is not None:
                state.save_json(unit, row)
            results.append(row)
            if on_point is not None:
                on_point(pt, pcfg, tables)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    sources = sorted({c["unsafe_contact_source"] for r in results for c in r["controllers"].values()})
    total = episodes * len(kinds) * len(points)
    return {
        "schema": SCHEMA,
        "world": world,
        "episodes": int(episodes),
        "seed": int(seed),
        "seed_space": SEED_SPACE_EVAL,
        "seed_space_name": _SPACE_NAMES[SEED_SPACE_EVAL],
        "difficulty": difficulty,
        "batch": int(batch),
        "batch_sizes": batch_sizes(int(episodes), int(batch)),
        "controllers": list(kinds),
        "controller_kinds": kinds,
        "unsafe_contact_source": sources[0] if len(sources) == 1 else sources,
        "grid": [
            {
                "param": p.name,
                "alias": p.alias,
                "doc": p.doc,
                "keys": list(p.keys),
                "fixed": dict(p.fixed),
                "values": list(p.values),
                "labels": list(p.labels),
                "config_values": {k: get_value(cfg, k) for k in (*p.keys, *p.fixed)},
            }
            for p in grid
        ],
        "n_points": len(points),
        "total_episodes": total,
        "points": results,
        "timing": {
            "sweep_wall_s": wall,
            "points_wall_s": point_wall,
            "resumed_points": sum(w is None for w in point_wall),
            "episodes_per_s": total / wall if wall > 0 and all(w is not None for w in point_wall) else None,
        },
    }


def _json_clean(obj: Any) -> Any:
    """``obj`` as it reads back from a JSON file (numpy values converted, non-finite floats as None)."""
    import json

    from skydock.runio import _clean, _default

    return json.loads(json.dumps(_clean(json.loads(json.dumps(obj, default=_default)))))


# --------------------------------------------------------------------------- outputs


def _csv_num(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def sweep_csv(metrics: Mapping[str, Any]) -> str:
    """One row per parameter x value x controller (rates in 1, errors in m, times in s)."""
    labels = [o.label for o in Outcome]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "param",
            "value",
            "controller",
            "episodes",
            "successes",
            "success_rate",
            "success_ci95_lo",
            "success_ci95_hi",
            "median_planar_error_m",
            "median_time_to_dock_s",
            "unsafe_contacts",
            "unsafe_contact_source",
            *(f"outcome_{x}" for x in labels),
        ]
    )
    for r in metrics["points"]:
        for name, m in r["controllers"].items():
            lo, hi = m["success_ci95"]
            w.writerow(
                [
                    r["param"],
                    r["label"],
                    name,
                    m["episodes"],
                    m["successes"],
                    _csv_num(m["success_rate"]),
                    _csv_num(lo),
                    _csv_num(hi),
                    _csv_num(m["median_planar_error_m"]),
                    _csv_num(m["median_time_to_dock_s"]),
                    m["unsafe_contacts"],
                    m["unsafe_contact_source"],
                    *(m["outcomes"].get(x, 0) for x in labels),
                ]
            )
    return buf.getvalue()


def figure_name(param: str) -> str:
    """File name of a parameter's figure: ``sweep_<param>.png`` (dots and odd characters as ``_``)."""
    return "sweep_" + re.sub(r"[^A-Za-z0-9_-]+", "_", param) + ".png"


_COLORS = {"ppo": "#1f77b4", "pd": "#d62728", "teacher": "#2ca02c", "mpc": "#9467bd"}
_FALLBACK = ("#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def _style(name: str, i: int) -> tuple[str, str]:
    return _COLORS.get(name, _FALLBACK[i % len(_FALLBACK)]), _MARKERS[i % len(_MARKERS)]


def _param_points(metrics: Mapping[str, Any], param: str) -> list[dict[str, Any]]:
    return [r for r in metrics["points"] if r["param"] == param]


def _config_text(spec: Mapping[str, Any]) -> str:
    """The base config's values of a parameter's keys, short: ``true`` or ``min_steps = 1, max_steps = 8``."""
    vals = dict(spec["config_values"])
    main = [vals[k] for k in spec["keys"]]
    if len(main) > 1 and all(v == main[0] and type(v) is type(main[0]) for v in main):
        text = [value_label(main[0])]
    else:
        text = [f"{k.rsplit('.', 1)[-1]} = {value_label(vals[k])}" for k in spec["keys"]]
    text += [f"{k.rsplit('.', 1)[-1]} = {value_label(vals[k])}" for k in spec["fixed"] if k in vals]
    return ", ".join(text)


def plot_parameter(metrics: Mapping[str, Any], spec: Mapping[str, Any], path: str | Path) -> Path:
    """Success (95 % Wilson whiskers, zoomed y axis) and unsafe contacts vs the value, per controller."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator, PercentFormatter

    rows = _param_points(metrics, spec["param"])
    names = list(metrics["controllers"])
    values = list(spec["values"])
    categorical = any(isinstance(v, (bool, str)) for v in values)
    xs = np.arange(len(values), dtype=float) if categorical else np.asarray(values, dtype=float)
    span = 1.0 if categorical else float(np.ptp(xs)) or 1.0
    # Dodge the controllers sideways so their whiskers do not hide each other.
    step = (0.17 if categorical else 0.018 * span) * (4 / max(4, len(names)))
    offsets = (np.arange(len(names)) - (len(names) - 1) / 2) * step

    fig = Figure(figsize=(8.0, 6.2))
    ax, bx = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2.2, 1.0]})
    lows: list[float] = []
    highs: list[float] = []
    worst_unsafe = 0
    for i, name in enumerate(names):
        color, marker = _style(name, i)
        ms = [r["controllers"][name] for r in rows]
        rate = np.array([100.0 * (m["success_rate"] or 0.0) for m in ms])
        lo = np.array([100.0 * (m["success_ci95"][0] if m["success_ci95"][0] is not None else 0.0) for m in ms])
        hi = np.array([100.0 * (m["success_ci95"][1] if m["success_ci95"][1] is not None else 0.0) for m in ms])
        lows.extend(lo)
        highs.extend(hi)
        x = xs + offsets[i]
        ax.errorbar(
            x,
            rate,
            yerr=[rate - lo, hi - rate],
            color=color,
            marker=marker,
            ms=6,
            lw=1.4,
            capsize=3,
            ls="none" if categorical else "-",
            label=name,
        )
        unsafe = np.array([m["unsafe_contacts"] for m in ms])
        worst_unsafe = max(worst_unsafe, int(unsafe.max(initial=0)))
        if categorical:  # few points: print the numbers too
            for xi, r in zip(x, rate):
                ax.annotate(f"{r:.1f}", (xi, r), xytext=(5, 0), textcoords="offset points", va="center", fontsize=7)
            bx.bar(x, unsafe, width=step * 0.9, color=color, alpha=0.85, label=name)
            for xi, u in zip(x, unsafe):
                bx.annotate(str(int(u)), (xi, u), xytext=(0, 2), textcoords="offset points", ha="center", fontsize=7)
        else:
            bx.plot(x, unsafe, color=color, marker=marker, ms=5, lw=1.2, label=name)
    # Zoom on the data (CI included), so small differences stay visible; never past 0-100 %.
    lo_all, hi_all = min(lows), max(highs)
    pad = max(0.08 * (hi_all - lo_all), 0.25)
    y0, y1 = max(-0.5, lo_all - pad), min(100.0 + pad / 2, hi_all + pad)
    ax.set_ylim(y0, y1)
    ax.yaxis.set_major_formatter(PercentFormatter(decimals=1 if hi_all - lo_all < 5 else 0))
    ax.set_ylabel("success (95 % Wilson CI)" + ("\n[y axis zoomed]" if y1 - y0 < 90 else ""))
    ax.grid(alpha=0.3)
    cfg_vals = [spec["config_values"][k] for k in spec["keys"]]
    # a point is the config's operating point only if the keys an alias fixes (e.g. a spread) agree too
    fixed_match = all(_same_value(spec["config_values"].get(k), v) for k, v in spec["fixed"].items())
    if categorical:
        cfg_v = cfg_vals[0] if all(v == cfg_vals[0] for v in cfg_vals) else None
        ticks = [
            f"{lab}\n(config)" if fixed_match and v == cfg_v and type(v) is type(cfg_v) else lab
            for v, lab in zip(values, spec["labels"])
        ]
        bx.set_xticks(xs, ticks)
        bx.set_xlim(xs[0] - 0.5, xs[-1] + 0.5)
    else:
        nums = [float(v) for v in cfg_vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
        ticks = list(spec["labels"])
        if nums and max(nums) > min(nums):
            for a in (ax, bx):
                a.axvspan(
                    min(nums), max(nums), color="0.5", alpha=0.12, lw=0, label="config range" if a is ax else None
                )
        elif nums and fixed_match:
            for a in (ax, bx):
                a.axvline(nums[0], color="0.45", ls=":", lw=1.2, label="config value" if a is ax else None)
            ticks = [f"{lab}\n(config)" if float(v) == nums[0] else lab for v, lab in zip(values, ticks)]
        bx.set_xticks(xs, ticks)
        margin = 0.06 * span
        bx.set_xlim(xs.min() - margin, xs.max() + margin)
    ncol = min(6, len(names) + 1)
    ax.legend(fontsize=8, ncol=ncol, loc="lower center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    bx.set_ylim(-0.05 * max(1, worst_unsafe), 1.22 * max(1, worst_unsafe))
    bx.yaxis.set_major_locator(MaxNLocator(integer=True, nbins=4))
    crash = metrics.get("unsafe_contact_source") == UNSAFE_FROM_CRASH
    bx.set_ylabel(f"unsafe contacts{' (crashes)' if crash else ''}\nof {metrics['episodes']} episodes")
    bx.grid(alpha=0.3)
    keys = ", ".join(spec["keys"])
    bx.set_xlabel(f"{spec['param']}" + (f"  ({keys})" if spec["alias"] or len(spec["keys"]) > 1 else ""))
    fig.suptitle(
        f"{spec['param']}: one-at-a-time sweep, {metrics['world']} world, {metrics['episodes']} common episodes "
        f"per point\nevery other value at the config; config: {_config_text(spec)}",
        fontsize=10,
    )
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f}"


def _outcomes_text(outcomes: Mapping[str, int]) -> str:
    parts = [f"{k} {v}" for k, v in outcomes.items() if v and k != Outcome.SUCCESS.label]
    return ", ".join(parts) if parts else "–"


def sweep_report(metrics: Mapping[str, Any], figures: Mapping[str, str]) -> str:
    """``report.md``: the set-up and one table per parameter (with its figure)."""
    src = metrics["unsafe_contact_source"]
    lines = [
        "# Sweep: ablation and robustness curves",
        "",
        f"One-at-a-time sweep in the **{metrics['world']}** world: each parameter is varied over its values with "
        "every other value at the resolved config (`config.toml`). At every point all controllers "
        f"({', '.join(metrics['controllers'])}) run on the same {plural(metrics['episodes'], 'held-out episode')} "
        f"(seed {metrics['seed']}, seed space {metrics['seed_space_name']}, difficulty {metrics['difficulty']:g}); "
        "the same seed at every point.",
        "",
        f"{plural(metrics['n_points'], 'point')}, {plural(metrics['total_episodes'], 'episode')} (wall-clock times: `timing.json`).",
        "",
        "Success is given with its 95 % Wilson interval; the planar error and the time to dock are medians over the "
        f"successful episodes. Unsafe contacts: {src if isinstance(src, str) else '; '.join(src)}.",
        "",
    ]
    for spec in metrics["grid"]:
        name = spec["param"]
        lines += [f"## `{name}`", ""]
        if spec["doc"]:
            lines += [f"{spec['doc']}.", ""]
        keys = ", ".join(f"`{k}`" for k in spec["keys"])
        fixed = ", ".join(f"`{k}` = {value_label(v)}" for k, v in spec["fixed"].items())
        lines += [f"Sets {keys}" + (f" (and {fixed})" if fixed else "") + f"; config: {_config_text(spec)}.", ""]
        if name in figures:
            lines += [f"![{name}]({figures[name]})", ""]
        lines += [
            "| value | controller | success % [95 % CI] | median r_xy (cm) | median time to dock (s) | unsafe contacts "
            "| failures by outcome |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in _param_points(metrics, name):
            for c, m in r["controllers"].items():
                lo, hi = m["success_ci95"]
                err, ttd = m["median_planar_error_m"], m["median_time_to_dock_s"]
                lines.append(
                    f"| {r['label']} | {c} | {_pct(m['success_rate'])} [{_pct(lo)}, {_pct(hi)}] "
                    f"| {'–' if err is None else f'{100 * err:.2f}'} | {'–' if ttd is None else f'{ttd:.2f}'} "
                    f"| {m['unsafe_contacts']} | {_outcomes_text(m['outcomes'])} |"
                )
        lines.append("")
    return "\n".join(lines)
