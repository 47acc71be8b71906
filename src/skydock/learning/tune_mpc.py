"""Honest tuning of the MPC baseline (``skydock tune-mpc``), the same machinery as ``tune-pd``.

Optuna's TPE sampler searches the MPC's weights, its corridor and its estimate-lag
compensation (:data:`SEARCH_SPACE`) on *tuning* seeds only, at full difficulty, in
``tuning.world`` (MuJoCo by default, as the policy's training and the PD's tuning), with the
same safety gate, sensors, time limit and randomisation as every other controller. The budget
is ``tuning.trials x tuning.episodes_per_trial`` and the episodes are the PD tuning's own
(the same ``tuning.seed`` gives the same episodes: a matched search). Every trial is scored on
the same episodes by success rate, ties broken by the median planar error; the configured
parameters are trial 0. The horizon, the limits and the solver's settings are not searched. The history (with each trial's solver failures) and the chosen
parameters are written to the run folder: ``mpc_tuning.json`` and ``mpc_params.toml``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from skydock.config import SkydockConfig, to_toml
from skydock.controllers.mpc import MPCController
from skydock.controllers.mpc_config import MPCConfig
from skydock.learning.rollouts import run_episodes
from skydock.learning.tune_pd import tuning_record
from skydock.progress import progress_bar
from skydock.rng import SEED_SPACE_TUNE
from skydock.runio import write_json_atomic, write_text_atomic
from skydock.sim.outcomes import Outcome

# Search ranges (inside the config's allowed ranges), (low, high, log scale).
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "q_xy_1_m2": (1.0, 200.0, True),
    "q_v_xy_s2_m2": (0.1, 50.0, True),
    "q_z_1_m2": (0.1, 50.0, True),
    "q_v_z_s2_m2": (0.1, 50.0, True),
    "r_du_s2_m2": (0.01, 20.0, True),
    "estimate_lag_s": (0.0, 0.9, False),  # the tuned PD's kd / kp is 0.51 s, the teacher's 0.5 s
    "tau_s": (0.1, 0.5, False),  # the rigid world's cascaded control is not exactly first order
    "corridor_radius_m": (0.04, 0.3, False),
    "corridor_slope": (0.1, 1.5, False),
}


def tuning_episode_seed(tuning_seed: int) -> int:
    """The campaign seed of the tuning episodes for ``tuning.seed`` (the PD tuning's: the same episodes)."""
    return int(np.random.SeedSequence([tuning_seed, 8001]).generate_state(1)[0])


def score_mpc(
    cfg: SkydockConfig, params: MPCConfig, episodes: int, seed: int, world: str = "terminal"
) -> dict[str, float]:
    """Success rate, median planar error and solver failures of the MPC with ``params`` on tuning episodes."""
    c = dataclasses.replace(cfg, autonomy=dataclasses.replace(cfg.autonomy, mpc=params))
    mpc = MPCController(c.autonomy, dt_s=c.timing.control_dt_s)
    table, _ = run_episodes(mpc.act, c, episodes, seed, SEED_SPACE_TUNE, difficulty=1.0, world=world)
    ok = table["outcome"] == Outcome.SUCCESS
    return {
        "success_rate": float(ok.mean()),
        "median_planar_error_m": float(np.median(table["planar_error_m"][ok])) if ok.any() else float("nan"),
        "solver_failures": float(mpc.failures),
        "solves": float(mpc.solves),
        "mean_iterations": mpc.iterations / max(mpc.solves, 1),
    }


def tune_mpc(cfg: SkydockConfig, out_dir: Path | None = None, progress: bool = False) -> dict[str, Any]:
    """Run the search; returns the chosen parameters, their score and the trial history."""
    tc = cfg.tuning
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=tc.seed))
    episode_seed = tuning_episode_seed(tc.seed)
    study.enqueue_trial({k: getattr(cfg.autonomy.mpc, k) for k in SEARCH_SPACE})  # the configured ones first
    t0 = time.perf_counter()

    def objective(trial: optuna.Trial) -> float:
        values: dict[str, Any] = {
            k: trial.suggest_float(k, lo, hi, log=log) for k, (lo, hi, log) in SEARCH_SPACE.items()
        }
        s = score_mpc(
            cfg, dataclasses.replace(cfg.autonomy.mpc, **values), tc.episodes_per_trial, episode_seed, tc.world
        )
        for k, v in s.items():
            trial.set_user_attr(k, v)
        err = s["median_planar_error_m"] if np.isfinite(s["median_planar_error_m"]) else 1.0
        return s["success_rate"] - 1e-3 * err  # success first; the error only breaks ties

    with progress_bar(total=tc.trials, desc=f"tune-mpc ({tc.world})", unit="trial", enabled=progress) as bar:

        def tick(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
            best_ok = study.best_trial.user_attrs.get("success_rate")
            if best_ok is not None:
                bar.set_postfix_str(f"best success {100 * best_ok:.1f} %", refresh=False)
            bar.update(1)

        study.optimize(objective, n_trials=tc.trials, callbacks=[tick])
    best = study.best_trial
    params = dataclasses.replace(cfg.autonomy.mpc, **best.params)
    history = [{"trial": t.number, "params": t.params, **t.user_attrs} for t in study.trials]
    result = {
        "params": dataclasses.asdict(params),
        "tuning_solver_failures": best.user_attrs["solver_failures"],
        **tuning_record(best, tc, episode_seed, SEARCH_SPACE, t0, history),
    }
    if out_dir is not None:
        write_json_atomic(out_dir / "mpc_tuning.json", result)
        write_text_atomic(out_dir / "mpc_params.toml", "[autonomy.mpc]\n" + to_toml(params))
    return result
