"""Throughput measurements (printed as JSON by ``skydock bench`` and ``benchmarks/``).

Speeds are measured in one process, one after the other, and reported with the
machine's core count; compare them as ratios measured in the same run.
"""

from __future__ import annotations

import os
import platform
import time
from typing import Any

import numpy as np

from skydock.config import SkydockConfig
from skydock.controllers import TeacherController
from skydock.sim.terminal import TerminalRecoverySim


def terminal_throughput(
    n_envs: int, cfg: SkydockConfig, seconds: float = 1.0, repeats: int = 3, with_teacher: bool = False
) -> dict[str, Any]:
    """Env-steps/s of the batched terminal simulator (auto-reset on, training settings).

    The actions are the teacher's when ``with_teacher`` (controller cost included), else a
    fixed descent command (simulator cost only). Best and median of ``repeats`` timed
    windows of at least ``seconds`` each, after a warm-up.
    """
    sim = TerminalRecoverySim(n_envs, cfg, seed=12345, track_stats=False)
    teacher = TeacherController(cfg.autonomy)
    obs = sim.reset()
    fixed = np.zeros((n_envs, 3), dtype=np.float32)
    fixed[:, 2] = -0.3
    for _ in range(20):
        obs = sim.step(teacher.act(obs) if with_teacher else fixed).obs
    rates = []
    for _ in range(repeats):
        steps = 0
        t0 = time.perf_counter()
        while True:
            for _ in range(20):
                obs = sim.step(teacher.act(obs) if with_teacher else fixed).obs
            steps += 20
            elapsed = time.perf_counter() - t0
            if elapsed >= seconds:
                break
        rates.append(steps * n_envs / elapsed)
    sim.close()
    return {
        "n_envs": n_envs,
        "with_teacher": with_teacher,
        "env_steps_per_s_best": round(max(rates)),
        "env_steps_per_s_median": round(float(np.median(rates))),
        "simulated_s_per_s_best": round(max(rates) * cfg.timing.control_dt_s, 1),
    }


def machine_info() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__}


def run_terminal_bench(cfg: SkydockConfig, seconds: float = 1.0) -> dict[str, Any]:
    """The ``skydock bench`` report for the terminal simulator, with the targets."""
    targets = {128: 300_000, 4096: 2_000_000}
    results = []
    for n, target in targets.items():
        r = terminal_throughput(n, cfg, seconds=seconds)
        r["target_env_steps_per_s"] = target
        r["meets_target"] = r["env_steps_per_s_best"] >= target
        results.append(r)
        results.append(terminal_throughput(n, cfg, seconds=seconds, with_teacher=True))
    return {"benchmark": "terminal_simulator", "machine": machine_info(), "results": results}


def raw_mj_step_rate(world: Any, seconds: float, threads: int = 1) -> float:
    """Bare ``mj_step`` rate of a rigid world's shard models in their own state, in control steps/s of all pairs.

    Without the controllers the held forces would make the models diverge, so the state is restored
    every 25 steps (0.1 s) and only the ``mj_step`` calls are timed; ``threads`` > 1 steps the shards
    in a thread pool.
    """
    from concurrent.futures import ThreadPoolExecutor

    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    snapshots = []
    for sh in world.shards:
        snap = np.empty(mujoco.mj_stateSize(sh.model, spec))
        mujoco.mj_getState(sh.model, sh.data, snap, spec)
        snapshots.append(snap)

    def step25(sh: Any) -> None:
        for _ in range(25):
            mujoco.mj_step(sh.model, sh.data)

    per_control = world.cfg.timing.control_dt_s / world.cfg.timing.physics_dt_s
    k, spent = 0, 0.0
    with ThreadPoolExecutor(max_workers=max(1, min(threads, len(world.shards)))) as pool:
        while spent < seconds:
            for sh, snap in zip(world.shards, snapshots, strict=True):
                mujoco.mj_setState(sh.model, sh.data, snap, spec)
            t0 = time.perf_counter()
            if threads > 1:
                list(pool.map(step25, world.shards))
            else:
                for sh in world.shards:
                    step25(sh)
            spent += time.perf_counter() - t0
            k += 25
    for sh, snap in zip(world.shards, snapshots, strict=True):
        mujoco.mj_setState(sh.model, sh.data, snap, spec)
    return k / spent / per_control * world.n


def rigid_throughput(
    n_envs: int, cfg: SkydockConfig, seconds: float = 2.0, threads: tuple[int, ...] = (1, 2), rounds: int = 4
) -> dict[str, Any]:
    """Control steps/s of the MuJoCo world (all loops, fixed action) with each thread count of ``threads``
    and, in the same run, the raw ``mj_step`` rate of the same shard models (serial and with the largest
    thread count), expressed in control steps/s.

    The thread counts are timed in ``rounds`` interleaved windows (``seconds / rounds`` each, the same
    world switched between them), so that the machine's load drifts into every count alike; the
    ratio to one thread is reported as the ratio of the totals and the median of the per-round ratios.
    """

    from skydock.sim.rigid.world import RigidRecoveryWorld

    world = RigidRecoveryWorld(n_envs, cfg, seed=12345, auto_reset=True, track_stats=False)
    action = np.zeros((n_envs, 3))
    action[:, 2] = -0.2
    steps = dict.fromkeys(threads, 0)
    spent = dict.fromkeys(threads, 0.0)
    per_round: dict[int, list[float]] = {k: [] for k in threads}
    used = {}
    for k in threads:  # warm-up of every thread count
        world.threads = k
        used[k] = world.threads
        for _ in range(3):
            world.step(action)
    for _ in range(rounds):
        for k in threads:
            world.threads = k
            done, t0 = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - t0) < seconds / rounds:
                world.step(action)
                done += 1
            steps[k] += done
            spent[k] += elapsed
            per_round[k].append(done * n_envs / elapsed)
    rate = {k: steps[k] * n_envs / spent[k] for k in threads}
    world.threads = 1
    raw: dict[str, float] = {"serial": raw_mj_step_rate(world, seconds / 2)}
    k_max = max(threads)
    if k_max > 1:
        raw[f"threads_{k_max}"] = raw_mj_step_rate(world, seconds / 2, threads=k_max)
    world.close()
    base = rate[threads[0]]
    best = max(threads, key=lambda t: rate[t])
    return {
        "n_envs": n_envs,
        "shards": len(world.shards),
        "shard_pairs": cfg.rigid_world.shard_pairs,
        "threads_used": {f"threads_{k}": used[k] for k in threads},
        "control_steps_per_s": {f"threads_{k}": round(rate[k]) for k in threads},
        "speedup_vs_threads_1": {
            f"threads_{k}": {
                "total": round(rate[k] / base, 3),
                "median_of_rounds": round(
                    float(np.median(np.array(per_round[k]) / np.array(per_round[threads[0]]))), 3
                ),
            }
            for k in threads[1:]
        },
        "simulated_s_per_s": round(rate[best] * cfg.timing.control_dt_s, 1),
        "raw_mujoco_control_steps_per_s": {name: round(v) for name, v in raw.items()},
        "fraction_of_raw_serial": {f"threads_{k}": round(rate[k] / raw["serial"], 3) for k in threads},
        "target_control_steps_per_s": 20_000,
        "target_fraction_of_raw": 0.40,
        "meets_target": rate[best] >= 20_000 and rate[threads[0]] / raw["serial"] >= 0.40,
    }
