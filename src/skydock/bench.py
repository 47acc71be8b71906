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


def rigid_throughput(n_envs: int, cfg: SkydockConfig, seconds: float = 2.0) -> dict[str, Any]:
    """Control steps/s of the MuJoCo world (all loops, fixed action) and, in the same run, the raw
    ``mj_step`` rate of the same model with no controller, expressed in control steps/s."""
    import mujoco

    from skydock.sim.rigid.world import RigidRecoveryWorld

    world = RigidRecoveryWorld(n_envs, cfg, seed=12345, auto_reset=True, track_stats=False)
    action = np.zeros((n_envs, 3))
    action[:, 2] = -0.2
    for _ in range(3):
        world.step(action)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        world.step(action)
        steps += 1
    full = steps * n_envs / (time.perf_counter() - t0)
    m, d = world.model, world.data
    per_control = cfg.timing.control_dt_s / cfg.timing.physics_dt_s
    # Raw stepping of the same model in the world's own state (contacts included): without
    # the controllers the held forces would make it diverge, so the state is restored every
    # 25 steps (0.1 s) and only the mj_step calls are timed.
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    snapshot = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, snapshot, spec)
    k, spent = 0, 0.0
    while spent < seconds / 2:
        mujoco.mj_setState(m, d, snapshot, spec)
        t0 = time.perf_counter()
        for _ in range(25):
            mujoco.mj_step(m, d)
        spent += time.perf_counter() - t0
        k += 25
    raw = k / spent / per_control * n_envs
    world.close()
    return {
        "n_envs": n_envs,
        "control_steps_per_s": round(full),
        "simulated_s_per_s": round(full * cfg.timing.control_dt_s, 1),
        "raw_mujoco_control_steps_per_s": round(raw),
        "fraction_of_raw": round(full / raw, 3),
        "target_control_steps_per_s": 20_000,
        "target_fraction_of_raw": 0.40,
        "meets_target": full >= 20_000 and full / raw >= 0.40,
    }
