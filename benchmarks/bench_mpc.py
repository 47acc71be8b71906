"""MPC baseline cost: OSQP solve time per row, rows vs one block-diagonal problem, warm starts, episodes/s vs PD.

Prints JSON with

* ``per_row``: the wall time of each row's QP (update of the bounds, warm start, solve) on
  ``--rows`` observations from the MPC's own closed-loop terminal episodes (tuning seed space),
  median / p99 / mean in µs, OSQP's iterations, solver failures;
* ``warm_start``: mean iterations on the same rows from the shipped warm start (the optimum under
  the equality rows, a function of the row's state), from zero (cold), and from the same episode's
  previous-step solution (what a controller that tracked episodes could use; skydock's evaluation
  calls controllers on row subsets, so it cannot);
* ``block_diagonal``: the same rows as one OSQP problem of ``B`` blocks per solve (``--blocks``), µs per
  row, iterations, and the largest action difference to the row-by-row solutions;
* ``episodes``: episodes/s (per wall and per process-CPU second) of the MPC and of the PD (shipped
  gains) on the same ``--episodes`` terminal episodes (and ``--rigid-episodes`` MuJoCo ones), run as
  ``skydock evaluate`` runs them, and the CPU-time ratio.

Wall times on a shared machine include other processes' time slices (the p99 above all); the CPU
times do not.

The parameters are the registry's (``make_controller("mpc")``: the shipped tuned ones).

    .venv/bin/python benchmarks/bench_mpc.py [--rows 2000] [--episodes 200] [--rigid-episodes 0] [--blocks 16,64]
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from skydock.bench import machine_info
from skydock.config import SkydockConfig
from skydock.controllers.mpc import MPCController
from skydock.controllers.policy import shipped_pd_gains_path
from skydock.controllers.registry import make_controller
from skydock.evaluation.campaign import evaluate_controllers
from skydock.learning.rollouts import run_episodes
from skydock.learning.tune_pd import pd_config_from_file
from skydock.rng import SEED_SPACE_TUNE
from skydock.sim.outcomes import Outcome


def _stats(us: np.ndarray) -> dict[str, float]:
    return {
        "median_us": round(float(np.median(us)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
        "mean_us": round(float(np.mean(us)), 1),
    }


def closed_loop_rows(mpc: MPCController, cfg: SkydockConfig, rows: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``rows`` observations of running episodes under the MPC (sampled), and their episodes' (T, N, 12) traces."""
    _, tr = run_episodes(mpc.act, cfg, 64, seed, SEED_SPACE_TUNE, record=True, world="terminal")
    obs, alive = tr["obs"], tr["alive"]
    flat = obs[alive].astype(np.float64)
    pick = np.random.default_rng(seed).choice(len(flat), size=min(rows, len(flat)), replace=False)
    return flat[np.sort(pick)], tr


def per_row(mpc: MPCController, obs: np.ndarray) -> dict[str, Any]:
    """Per-row wall time of update + warm start + solve (the controller's own loop, one row at a time)."""
    p = mpc.problem
    lo, hi, theta = p.bounds(obs)
    x0, y0 = theta @ p.warm_x.T, theta @ p.warm_y.T
    ext, clock = p._ext, time.perf_counter_ns
    c0 = time.process_time()
    us = np.empty(len(obs))
    iters = np.empty(len(obs))
    fails = 0
    for i in range(len(obs)):
        t0 = clock()
        ext.update_data_vec(q=None, l=lo[i], u=hi[i])
        ext.warm_start(x0[i], y0[i])
        ext.solve()
        if p.adaptive and ext.info.rho_updates > 0:
            ext.update_rho(p.rho)
        us[i] = (clock() - t0) / 1e3
        iters[i] = ext.info.iter
        fails += ext.info.status_val not in p.status_ok
    cpu_us = 1e6 * (time.process_time() - c0) / len(obs)
    t0 = clock()
    mpc.act(obs.astype(np.float32))
    act_us = (clock() - t0) / 1e3 / len(obs)
    return {
        "rows": len(obs),
        **_stats(us),
        "cpu_mean_us": round(cpu_us, 1),
        "act_us_per_row": round(act_us, 1),
        "iterations_mean": round(float(iters.mean()), 1),
        "iterations_p99": float(np.percentile(iters, 99)),
        "solver_failures": int(fails),
    }


def warm_starts(mpc: MPCController, tr: dict[str, np.ndarray], steps: int = 120) -> dict[str, float]:
    """Mean iterations from the shipped warm start, from zero and from the previous step's solution (per episode)."""
    p = mpc.problem
    ext = p._ext
    obs_t, alive_t = tr["obs"][:steps], tr["alive"][:steps]
    n_rows = obs_t.shape[1]
    prev_x: list[np.ndarray | None] = [None] * n_rows
    prev_y: list[np.ndarray | None] = [None] * n_rows
    its: dict[str, list[int]] = {"shipped": [], "cold": [], "previous_solution": []}
    zx, zy = np.zeros(p.layout.n), np.zeros(p.layout.m)
    for t in range(obs_t.shape[0]):
        rows = np.flatnonzero(alive_t[t])
        lo, hi, theta = p.bounds(obs_t[t, rows].astype(np.float64))
        x0, y0 = theta @ p.warm_x.T, theta @ p.warm_y.T
        for j, i in enumerate(rows):
            starts = {"shipped": (x0[j], y0[j]), "cold": (zx, zy)}
            px, py = prev_x[i], prev_y[i]
            if px is not None and py is not None:
                starts["previous_solution"] = (px, py)
            for name, (x, y) in starts.items():
                ext.update_data_vec(q=None, l=lo[j], u=hi[j])
                ext.warm_start(x, y)
                ext.solve()
                its[name].append(ext.info.iter)
                if p.adaptive and ext.info.rho_updates > 0:
                    ext.update_rho(p.rho)
                if name == "shipped":
                    prev_x[i], prev_y[i] = ext.solution.x.copy(), ext.solution.y.copy()
    return {f"{k}_iterations_mean": round(float(np.mean(v)), 2) for k, v in its.items() if v}


def block_diagonal(mpc: MPCController, obs: np.ndarray, blocks: int) -> dict[str, Any]:
    """The rows as one OSQP problem of ``blocks`` copies of the QP per solve (the batch's last chunk padded)."""
    import osqp
    import scipy.sparse as sp

    p = mpc.problem
    lo, hi, theta = p.bounds(obs)
    x0, y0 = theta @ p.warm_x.T, theta @ p.warm_y.T
    n, m = p.layout.n, p.layout.m
    eye = sp.identity(blocks, format="csc")
    solver = osqp.OSQP()
    pad = (-len(obs)) % blocks

    def padded(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) if pad else a

    lo, hi, x0, y0 = padded(lo), padded(hi), padded(x0), padded(y0)
    solver.setup(
        sp.kron(eye, p.P, format="csc"),
        np.tile(p.q, blocks),
        sp.kron(eye, p.A, format="csc"),
        lo[:blocks].ravel(),
        hi[:blocks].ravel(),
        **p.settings,
    )
    ext = solver._solver
    iu = p.layout.u(0)
    u = np.empty((len(lo), 3))
    iters, fails = [], 0
    t0, c0 = time.perf_counter(), time.process_time()
    for s in range(0, len(lo), blocks):
        ext.update_data_vec(q=None, l=lo[s : s + blocks].ravel(), u=hi[s : s + blocks].ravel())
        ext.warm_start(x0[s : s + blocks].ravel(), y0[s : s + blocks].ravel())
        ext.solve()
        if p.adaptive and ext.info.rho_updates > 0:
            ext.update_rho(p.rho)
        iters.append(ext.info.iter)
        fails += ext.info.status_val not in p.status_ok
        x = ext.solution.x.reshape(blocks, n)
        u[s : s + blocks] = x[:, iu : iu + 3]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rows_u, ok, _ = p.solve_rows(obs)
    a = mpc.cfg.action
    scale = np.array([a.scale_xy_m_s, a.scale_xy_m_s, a.scale_z_m_s])
    diff = np.abs(u[: len(obs)] - rows_u)[ok] / scale
    return {
        "blocks": blocks,
        "us_per_row": round(1e6 * wall / len(obs), 1),
        "cpu_us_per_row": round(1e6 * cpu / len(obs), 1),
        "iterations_mean_per_solve": round(float(np.mean(iters)), 1),
        "solver_failures_of_solves": int(fails),
        "max_action_difference_vs_rows": float(diff.max()) if diff.size else 0.0,
        "kkt_variables": int(blocks * (n + m)),
    }


def episodes_per_s(cfg: SkydockConfig, episodes: int, seed: int, world: str) -> dict[str, Any]:
    """Episodes/s of the MPC and the PD (shipped gains) on the same episodes, as ``skydock evaluate`` runs them
    (:func:`~skydock.evaluation.campaign.evaluate_controllers`: controllers act on the running rows only once
    most have ended); wall and process CPU time (the CPU time is the fairer figure on a shared machine)."""
    out: dict[str, Any] = {"episodes": episodes, "world": world}
    pd_cfg = pd_config_from_file(shipped_pd_gains_path(), cfg)
    for name, c in (("pd", pd_cfg), ("mpc", cfg)):
        ctrl = make_controller(name, c)
        t0, c0 = time.perf_counter(), time.process_time()
        table = evaluate_controllers(
            {name: ctrl}, c, episodes=episodes, seed=seed, seed_space=SEED_SPACE_TUNE, trace_episodes=0, world=world
        )[name]
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[name] = {
            "episodes_per_s": round(episodes / wall, 2),
            "episodes_per_cpu_s": round(episodes / cpu, 2),
            "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2),
            "success_rate": float(np.mean(table.outcome == Outcome.SUCCESS)),
        }
    out["mpc_over_pd_cpu_time"] = round(out["pd"]["episodes_per_cpu_s"] / out["mpc"]["episodes_per_cpu_s"], 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=2000, help="closed-loop observations timed one by one")
    ap.add_argument("--episodes", type=int, default=200, help="terminal episodes per controller for episodes/s")
    ap.add_argument("--rigid-episodes", type=int, default=0, help="also time this many MuJoCo episodes (0: skip)")
    ap.add_argument("--blocks", default="16,64", help="comma-separated block counts of the block-diagonal problem")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    cfg = SkydockConfig()
    mpc = make_controller("mpc", cfg)
    assert isinstance(mpc, MPCController)
    obs, tr = closed_loop_rows(mpc, cfg, args.rows, args.seed)
    report: dict[str, Any] = {
        "benchmark": "bench_mpc",
        "machine": machine_info(),
        "params_source": mpc.params_source,
        "horizon_steps": mpc.cfg.mpc.horizon_steps,
        "step_multiple": mpc.cfg.mpc.step_multiple,
        "qp": {
            "variables": mpc.problem.layout.n,
            "constraints": mpc.problem.layout.m,
            "nnz_P": int(mpc.problem.P.nnz),
            "nnz_A": int(mpc.problem.A.nnz),
        },
        "per_row": per_row(mpc, obs),
        "warm_start": warm_starts(mpc, tr),
        "block_diagonal": [block_diagonal(mpc, obs, int(b)) for b in args.blocks.split(",") if b.strip()],
        "episodes": [episodes_per_s(cfg, args.episodes, args.seed, "terminal")]
        + ([episodes_per_s(cfg, args.rigid_episodes, args.seed, "rigid")] if args.rigid_episodes else []),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
