"""Held-out evaluation throughput: 2,000 common episodes for PPO, PD and the teacher.

Target: under 10 s for all three controllers on a 2-core machine. Prints JSON.

    .venv/bin/python benchmarks/bench_evaluate.py [--episodes 2000] [--policy FILE]

The PPO policy is the shipped one if present (or ``--policy``), else an untrained
2x64 tanh MLP of the paper's shape: an untrained policy rarely docks, so its episodes
run longer, which is the slower case.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

from skydock.bench import machine_info
from skydock.config import SkydockConfig
from skydock.controllers import MLPPolicy, PDController, TeacherController, load_policy
from skydock.controllers.policy import shipped_policy_path
from skydock.evaluation.campaign import evaluate_controllers
from skydock.evaluation.failure_classes import label_failures
from skydock.evaluation.metrics import all_paired_comparisons, controller_metrics

TARGET_S = 10.0


def untrained_policy(seed: int = 0) -> MLPPolicy:
    g = np.random.default_rng(seed)
    sizes = [12, 64, 64, 3]
    layers = [(g.normal(0.0, 1.0 / np.sqrt(a), (a, b)), np.zeros(b)) for a, b in itertools.pairwise(sizes)]
    return MLPPolicy(layers, name="ppo")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy", type=Path, default=None)
    args = ap.parse_args()

    cfg = SkydockConfig()
    path = args.policy or shipped_policy_path()
    if path.is_file():
        ppo, policy = load_policy(path), str(path)
    else:
        ppo, policy = untrained_policy(), "untrained 2x64 tanh MLP (no shipped policy found)"
    controllers = [ppo, PDController(cfg.autonomy), TeacherController(cfg.autonomy)]

    t0 = time.perf_counter()
    tables = evaluate_controllers(controllers, cfg, episodes=args.episodes, seed=args.seed, batch=args.batch)
    t_sim = time.perf_counter() - t0
    per = {}
    for name, t in tables.items():
        m = controller_metrics(t)
        labels = label_failures(t)
        per[name] = {
            "wall_s": round(t.meta["wall_s"], 3),
            "success_rate": m["success_rate"],
            "mean_episode_s": round(float(np.mean(t["length_s"])), 3),
            "failure_classes": labels.counts(),
        }
    all_paired_comparisons(tables)
    total = time.perf_counter() - t0
    report = {
        "benchmark": "heldout_evaluation",
        "machine": machine_info(),
        "episodes_per_controller": args.episodes,
        "batch": args.batch,
        "controllers": per,
        "ppo_policy": policy,
        "simulation_s": round(t_sim, 3),
        "total_s_with_metrics_and_labels": round(total, 3),
        "target_s": TARGET_S,
        "meets_target": total < TARGET_S,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
