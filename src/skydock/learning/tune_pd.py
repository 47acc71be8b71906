"""Honest tuning of the PD baseline's gains (``skydock tune-pd``).

Optuna's TPE sampler searches the six PD gains on *tuning* seeds only (their own seed
space, disjoint from training and from the held-out evaluation), at full difficulty,
in the same world (``tuning.world``, MuJoCo by default, as the policy's training) and with
the same safety gate, sensors, time limit and randomisation as the learned policy. Every trial is scored on
the same episodes (common random numbers), by success rate, ties broken by the median
planar error. The budget is ``trials x episodes_per_trial`` episodes, about the number
of episodes the PPO run sees. The search history and the chosen gains are written to
the run folder.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from skydock.config import PDConfig, SkydockConfig, to_toml
from skydock.controllers.pd import PDController
from skydock.learning.rollouts import run_episodes
from skydock.progress import progress_bar
from skydock.rng import SEED_SPACE_TUNE
from skydock.runio import write_json_atomic, write_text_atomic
from skydock.sim.outcomes import Outcome

# Search ranges (inside the config's allowed ranges): wide enough to contain every
# sensible PD law for this plant, from sluggish to aggressive.
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "kp_xy_1_s": (0.2, 8.0, True),  # (low, high, log scale)
    "kd_xy": (0.0, 4.0, False),  # damping must reach k_p x latency (0.4 s) without latency compensation
    "kp_z_1_s": (0.1, 4.0, True),
    "vz_max_m_s": (0.1, 0.35, False),  # at most the capture envelope's 0.35 m/s touchdown speed
    "vz_min_m_s": (0.0, 0.4, False),
    "descend_radius_m": (0.03, 0.5, True),
}


def score_pd(
    cfg: SkydockConfig, gains: PDConfig, episodes: int, seed: int, world: str = "terminal"
) -> dict[str, float]:
    """Success rate and median planar error of the PD law with ``gains`` on tuning episodes of ``world``."""
    c = dataclasses.replace(cfg, autonomy=dataclasses.replace(cfg.autonomy, pd=gains))
    table, _ = run_episodes(
        PDController(c.autonomy).act, c, episodes, seed, SEED_SPACE_TUNE, difficulty=1.0, world=world
    )
    ok = table["outcome"] == Outcome.SUCCESS
    return {
        "success_rate": float(ok.mean()),
        "median_planar_error_m": float(np.median(table["planar_error_m"][ok])) if ok.any() else float("nan"),
    }


def tune_pd(cfg: SkydockConfig, out_dir: Path | None = None, progress: bool = False) -> dict[str, Any]:
    """Run the search; returns the chosen gains, their score and the trial history."""
    tc = cfg.tuning
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=tc.seed)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    episode_seed = int(np.random.SeedSequence([tc.seed, 8001]).generate_state(1)[0])
    # the configured gains are trial 0, so tuning can only improve on them
    study.enqueue_trial({k: getattr(cfg.autonomy.pd, k) for k in SEARCH_SPACE})
    t0 = time.perf_counter()

    def objective(trial: optuna.Trial) -> float:
        values = {k: trial.suggest_float(k, lo, hi, log=log) for k, (lo, hi, log) in SEARCH_SPACE.items()}
        s = score_pd(cfg, dataclasses.replace(cfg.autonomy.pd, **values), tc.episodes_per_trial, episode_seed, tc.world)
        trial.set_user_attr("median_planar_error_m", s["median_planar_error_m"])
        trial.set_user_attr("success_rate", s["success_rate"])
        err = s["median_planar_error_m"] if np.isfinite(s["median_planar_error_m"]) else 1.0
        return s["success_rate"] - 1e-3 * err  # success first; the error only breaks ties

    # one bar step per trial (Optuna's own bar is experimental and ignores the TTY rule)
    with progress_bar(total=tc.trials, desc=f"tune-pd ({tc.world})", unit="trial", enabled=progress) as bar:

        def tick(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
            best_ok = study.best_trial.user_attrs.get("success_rate")
            if best_ok is not None:
                bar.set_postfix_str(f"best success {100 * best_ok:.1f} %", refresh=False)
            bar.update(1)

        study.optimize(objective, n_trials=tc.trials, callbacks=[tick])
    best = study.best_trial
    gains = dataclasses.replace(cfg.autonomy.pd, **best.params)
    history = [
        {
            "trial": t.number,
            "params": t.params,
            "success_rate": t.user_attrs.get("success_rate"),
            "median_planar_error_m": t.user_attrs.get("median_planar_error_m"),
        }
        for t in study.trials
    ]
    result = {"gains": dataclasses.asdict(gains), **tuning_record(best, tc, episode_seed, SEARCH_SPACE, t0, history)}
    if out_dir is not None:
        write_json_atomic(out_dir / "pd_tuning.json", result)
        write_text_atomic(out_dir / "pd_gains.toml", "[autonomy.pd]\n" + to_toml(gains))
    return result


def tuning_record(
    best: Any, tc: Any, episode_seed: int, search_space: dict[str, Any], t0: float, history: list[dict[str, Any]]
) -> dict[str, Any]:
    """The fields every Optuna tuning record shares (the PD's and the MPC's): best trial, budget, seeds,
    search space, wall time and history."""
    return {
        "best_trial": best.number,
        "tuning_success_rate": best.user_attrs["success_rate"],
        "tuning_median_planar_error_m": best.user_attrs["median_planar_error_m"],
        "trials": tc.trials,
        "episodes_per_trial": tc.episodes_per_trial,
        "episodes_total": tc.trials * tc.episodes_per_trial,
        "difficulty": 1.0,
        "world": tc.world,
        "seeds": {"sampler": tc.seed, "episodes": episode_seed, "seed_space": SEED_SPACE_TUNE},
        "search_space": {k: {"low": lo, "high": hi, "log": log} for k, (lo, hi, log) in search_space.items()},
        "wall_time_s": time.perf_counter() - t0,
        "history": history,
    }


def pd_config_from_file(path: Path, cfg: SkydockConfig) -> SkydockConfig:
    """Config with the PD gains of a ``pd_gains.toml`` (or a ``pd_tuning.json``) file."""
    import json
    import tomllib

    from skydock.config import with_overrides
    from skydock.errors import InputFileError

    if not path.is_file():
        raise InputFileError(f"PD gains file {path} does not exist or is not a regular file")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputFileError(f"cannot read PD gains file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputFileError(f"PD gains file {path} is not UTF-8 text") from None
    try:
        gains = json.loads(text)["gains"] if path.suffix == ".json" else tomllib.loads(text)["autonomy"]["pd"]
    except (ValueError, KeyError, TypeError, tomllib.TOMLDecodeError):
        raise InputFileError(f"PD gains file {path} has no [autonomy.pd] table / 'gains' entry") from None
    if not isinstance(gains, dict):
        raise InputFileError(
            f"PD gains file {path}: the gains must be a table of key = value, got {type(gains).__name__}"
        )
    return with_overrides(cfg, {f"autonomy.pd.{k}": v for k, v in gains.items()})
