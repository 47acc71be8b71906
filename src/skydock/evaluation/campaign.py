"""Held-out evaluation campaigns: every controller on exactly the same episodes.

:func:`evaluate_controllers` runs each controller on ``episodes`` terminal-recovery
episodes in the held-out seed space (:data:`~skydock.rng.SEED_SPACE_EVAL`). Episode ``e``
is defined by ``(seed, seed_space, e)`` alone (and the config and difficulty): all its
random numbers come from streams keyed by its index (:class:`~skydock.rng.EpisodeStreams`),
so its result does not depend on the batch it runs in, its row, or the number of episodes.
The episodes are split into batches of at most ``batch`` rows only to bound memory: batch
``b`` is one world of that many rows running episodes ``b * batch ...``, every row reset
together at t = 0 and no auto-reset, stepped until every row has ended (at most
``max_steps``). Because every stream is drawn whatever the controller does, the controllers
see the same initial conditions, disturbances and sensor noise (common random numbers);
this is checked after the run.

Every episode is kept (none is dropped); per-episode arrays hold every field of
:data:`~skydock.sim.terminal.EPISODE_FIELDS` plus ``episode``, ``batch`` and ``row``.
Optionally, short per-step traces of the first ``trace_episodes`` episodes are recorded
for figures (true planar error, height gap, s_V, tau_V, gate authorisation).

Controllers are called on whole batches, and, once most rows have ended, on the running
rows only: a controller must act on each row independently and give each row the same
result whatever the batch (as every :class:`~skydock.controllers.base.Controller` does).
With a :class:`~skydock.runstate.CampaignState`, each (controller, batch) is a shard: a
resumed run loads the completed ones. Results are bit-for-bit reproducible.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.autonomy.observation import S_V, TAU_V
from skydock.config import SkydockConfig
from skydock.controllers.base import Controller
from skydock.evaluation.metrics import unsafe_contact_flags
from skydock.rng import SEED_SPACE_EVAL
from skydock.runstate import CampaignState
from skydock.sim.outcomes import Outcome
from skydock.sim.terminal import EPISODE_FIELDS, TerminalRecoverySim
from skydock.sim.worlds import make_world

DEFAULT_EPISODES = 2000
DEFAULT_SEED = 0  # seeds are drawn in SEED_SPACE_EVAL, disjoint from training and tuning
DEFAULT_BATCH = 2000
INDEX_FIELDS: tuple[str, ...] = ("episode", "batch", "row")
TRACE_FIELDS: tuple[str, ...] = ("t_s", "planar_error_m", "gap_m", "s_V", "tau_V_s", "gate_authorized")
# Fields that depend only on the episode (not on the controller): equal across controllers.
CRN_FIELDS: tuple[str, ...] = ("initial_radius_m", "initial_height_m")


@dataclass
class EpisodeTable(Mapping[str, np.ndarray]):
    """One controller's episodes: a mapping field -> array over episodes.

    ``traces`` (when recorded): each of :data:`TRACE_FIELDS` as an array
    (trace episodes, max_steps + 1), NaN after the episode ended.
    """

    controller: str
    columns: dict[str, np.ndarray]
    traces: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        return len(self.columns)

    @property
    def n(self) -> int:
        return int(self.columns["outcome"].shape[0])

    @property
    def outcome(self) -> np.ndarray:
        return self.columns["outcome"].astype(np.int64)

    @property
    def success(self) -> np.ndarray:
        return self.outcome == int(Outcome.SUCCESS)


def batch_sizes(episodes: int, batch: int) -> list[int]:
    """Rows per batch: full batches of ``batch`` rows, the remainder last."""
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    if batch < 1:
        raise ValueError("batch must be >= 1")
    full, rest = divmod(episodes, batch)
    return [batch] * full + ([rest] if rest else [])


def _as_mapping(controllers: Sequence[Controller] | Mapping[str, Controller]) -> dict[str, Controller]:
    if isinstance(controllers, Mapping):
        out = dict(controllers)
    else:
        out = {}
        for c in controllers:
            if c.name in out:
                raise ValueError(f"two controllers are named {c.name!r}")
            out[c.name] = c
    if not out:
        raise ValueError("no controllers to evaluate")
    return out


def _run_batch(
    sim: TerminalRecoverySim,
    seed: int,
    first: int,
    controller: Controller,
    n_trace: int,
    bar: Any = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Episodes ``first ... first + N - 1`` of campaign ``seed``, one per row; the per-episode arrays and traces."""
    n = sim.n
    cols = {k: np.full(n, np.nan) for k in EPISODE_FIELDS}
    ended = np.zeros(n, dtype=bool)
    obs = sim.reset(seed=seed, episodes=first + np.arange(n))
    T = sim.max_steps + 1
    tr = {k: np.full((n_trace, T), np.nan) for k in TRACE_FIELDS}
    rows = np.arange(n_trace)
    alive = np.ones(n_trace, dtype=bool)

    def record(step: int) -> None:
        e = sim.p_M[rows] - sim.p_C[rows]
        a = alive
        tr["t_s"][a, step] = step * sim.dt
        tr["planar_error_m"][a, step] = np.hypot(e[a, 0], e[a, 1])
        tr["gap_m"][a, step] = -e[a, 2]
        tr["s_V"][a, step] = obs[rows[a], S_V]
        tr["tau_V_s"][a, step] = obs[rows[a], TAU_V]
        tr["gate_authorized"][a, step] = sim.gate.authorized[rows[a]]

    if n_trace:
        record(0)
    for step in range(1, sim.max_steps + 1):
        live = ~ended
        if 2 * int(np.count_nonzero(live)) > n:
            action = controller.act(obs)
        else:  # most rows have ended (they are frozen): act for the running ones only
            action = np.zeros((n, 3), dtype=np.float32)
            action[live] = controller.act(obs[live])
        res = sim.step(action)
        obs = res.obs
        if bar is not None:
            bar.update(1)
        if n_trace:
            record(step)  # the step that ends an episode is still recorded
        if res.done_rows.size:
            for k, v in res.episodes.items():  # worlds may add fields (e.g. the rigid world's contacts)
                cols.setdefault(k, np.full(n, np.nan))[res.done_rows] = v
            ended[res.done_rows] = True
            if n_trace:
                alive &= ~ended[:n_trace]
            if ended.all():
                if bar is not None:
                    bar.update(sim.max_steps - step)
                break
    if not ended.all():  # cannot happen: the time limit truncates every running row
        raise RuntimeError(f"{int((~ended).sum())} episodes did not end within {sim.max_steps} steps")
    return cols, tr


def evaluate_controllers(
    controllers: Sequence[Controller] | Mapping[str, Controller],
    cfg: SkydockConfig | None = None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = DEFAULT_SEED,
    seed_space: int = SEED_SPACE_EVAL,
    difficulty: float = 1.0,
    batch: int = DEFAULT_BATCH,
    trace_episodes: int = 0,
    world: str = "terminal",
    progress: bool = False,
    state: CampaignState | None = None,
) -> dict[str, EpisodeTable]:
    """Run every controller on the same ``episodes`` episodes; one table per controller name.

    ``progress``: a progress bar (stderr) over the control steps of every controller and batch.
    ``state``: the run folder's campaign state; each (controller, batch) is saved as a shard
    when done, and shards already done are loaded instead of run. ``meta["wall_s"]`` is the
    time spent running (not loading) that controller's batches.
    """
    cfg = cfg if cfg is not None else SkydockConfig()
    ctrl = _as_mapping(controllers)
    run_episodes, run_batch = int(episodes), int(batch)
    if world == "rigid":
        # Whole MuJoCo shards: episode e always shares its model with episodes P*(e // P) ... +P-1 in
        # the same slot, whatever the campaign size or batch (the extra episodes are run and dropped).
        per = max(1, int(cfg.rigid_world.shard_pairs))
        run_episodes = -(-run_episodes // per) * per
        run_batch = -(-run_batch // per) * per
    sizes = batch_sizes(run_episodes, run_batch)
    firsts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int).tolist()
    n_trace = max(0, min(int(trace_episodes), sizes[0], int(episodes)))
    max_steps = math.ceil(cfg.episode.time_limit_s / cfg.timing.control_dt_s - 1e-9)
    sims: dict[int, TerminalRecoverySim] = {}
    tables: dict[str, EpisodeTable] = {}
    todo = {name: [b for b in range(len(sizes)) if state is None or not state.is_done(_unit(name, b))] for name in ctrl}
    bar = None
    if progress:
        from skydock.progress import bars_enabled, plural, progress_bar

        if bars_enabled(progress):  # stderr a terminal (or SKYDOCK_PROGRESS=1); see skydock.progress
            bar = progress_bar(
                total=sum(len(v) for v in todo.values()) * max_steps,
                desc=f"evaluate ({world}, {plural(int(episodes), 'episode')} x {len(ctrl)})",
                unit="step",
                leave=True,
            )
    try:
        for name, controller in ctrl.items():
            wall = 0.0
            parts: list[dict[str, np.ndarray]] = []
            traces: dict[str, np.ndarray] = {}
            for b, (rows, first) in enumerate(zip(sizes, firsts)):
                unit = _unit(name, b)
                if state is not None and state.is_done(unit):
                    z = state.load_npz(unit)
                    cols = {k[2:]: v for k, v in z.items() if k.startswith("c:")}
                    tr = {k[2:]: v for k, v in z.items() if k.startswith("t:")}
                else:
                    t0 = time.perf_counter()
                    sim = sims.get(rows)
                    if sim is None:
                        sim = make_world(world, rows, cfg, seed, seed_space, difficulty, auto_reset=False)
                        if world != "rigid":  # a MuJoCo world keeps solver state across resets: a fresh one per unit
                            sims[rows] = sim
                    if bar is not None:
                        bar.set_postfix_str(name)
                    cols, tr = _run_batch(sim, seed, first, controller, n_trace if b == 0 else 0, bar)
                    cols["batch"] = np.full(rows, b, dtype=np.int64)
                    cols["row"] = np.arange(rows, dtype=np.int64)
                    wall += time.perf_counter() - t0
                    if state is not None:
                        arrays = {f"c:{k}": v for k, v in cols.items()}
                        arrays.update({f"t:{k}": v for k, v in tr.items()} if b == 0 else {})
                        state.save_npz(unit, arrays)
                parts.append(cols)
                if b == 0:
                    traces = tr if n_trace else {}
            keys = list(dict.fromkeys(k for p in parts for k in p))
            columns = {k: np.concatenate([p[k] for p in parts])[: int(episodes)] for k in keys}
            columns["outcome"] = columns["outcome"].astype(np.int64)
            columns["episode"] = np.arange(int(episodes), dtype=np.int64)
            columns["unsafe_contact"] = unsafe_contact_flags(columns).astype(np.float64)
            meta = {
                "seed": int(seed),
                "seed_space": int(seed_space),
                "difficulty": float(np.clip(difficulty, 0.0, 1.0)),
                "episodes": int(episodes),
                "batch": int(batch),
                "batch_sizes": sizes,
                "max_steps": max_steps,
                "wall_s": wall,
            }
            tables[name] = EpisodeTable(name, columns, traces, meta)
    finally:
        for sim in sims.values():
            sim.close()
        if bar is not None:
            bar.close()
    check_common_episodes(tables)
    return tables


def _unit(controller: str, batch: int) -> str:
    """Name of one (controller, batch) unit of an evaluation campaign."""
    return f"{controller}-batch{batch:06d}"


def check_common_episodes(tables: Mapping[str, Mapping[str, np.ndarray]]) -> None:
    """Raise if the controllers did not see the same episodes (or an episode was dropped)."""
    names = list(tables)
    if not names:
        return
    ref = tables[names[0]]
    for name in names:
        t = tables[name]
        o = np.asarray(t["outcome"])
        if np.any(o == int(Outcome.RUNNING)) or np.any(np.isnan(np.asarray(t["length_s"], dtype=float))):
            raise RuntimeError(f"controller {name}: some episodes have no outcome")
        for k in CRN_FIELDS:
            if not np.array_equal(np.asarray(t[k]), np.asarray(ref[k])):
                raise RuntimeError(f"controllers {names[0]} and {name} did not see the same episodes ({k} differs)")
