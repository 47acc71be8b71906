"""Policy runtime latency: one step at batch 1 (the companion's case) on ONNX Runtime and on numpy; prints JSON.

For a policy (default the shipped ``ppo``), exported in memory to ONNX
(:func:`skydock.learning.onnx_export.policy_to_onnx`) and run by
:class:`~skydock.controllers.onnx_policy.OnnxPolicy` (one intra-op thread, sequential), and
the numpy :meth:`MLPPolicy.act`: the wall time of each of ``--calls`` single-observation
calls (after a warm-up), median, p99 and mean in µs, the numpy / ONNX ratio of the medians,
and the largest absolute action difference on 10,000 verification observations. The two
runtimes alternate in ``--rounds`` rounds so a busy machine slows both alike.

Target (issue 13): ONNX Runtime < 100 µs per step.

    .venv/bin/python benchmarks/bench_policy_runtime.py [--policy ppo|bc|ppo_long|FILE] [--calls 10000]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime

from skydock.bench import machine_info
from skydock.controllers.onnx_policy import OnnxPolicy
from skydock.controllers.policy import SHIPPED_POLICIES, load_policy, shipped_policy_path
from skydock.learning.onnx_export import OPSET, save_onnx, verification_observations

TARGET_ONNX_US = 100.0


def _time_calls(act, rows: list[np.ndarray]) -> np.ndarray:
    clock = time.perf_counter_ns
    out = np.empty(len(rows))
    for i, r in enumerate(rows):
        t0 = clock()
        act(r)
        out[i] = clock() - t0
    return out / 1e3


def _stats(us: np.ndarray) -> dict:
    return {
        "calls": int(us.size),
        "median_us": round(float(np.median(us)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "mean_us": round(float(np.mean(us)), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="ppo", help=f"shipped name ({', '.join(SHIPPED_POLICIES)}) or .npz file")
    ap.add_argument("--calls", type=int, default=10_000, help="timed batch-1 calls per runtime (>= 10,000)")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds the calls are split into")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    src = shipped_policy_path(args.policy) if args.policy in SHIPPED_POLICIES else Path(args.policy)
    policy = load_policy(src, name=args.policy if args.policy in SHIPPED_POLICIES else "ppo")
    with tempfile.TemporaryDirectory() as d:
        runtime = OnnxPolicy(save_onnx(policy, Path(d) / "policy.onnx"))
    obs = verification_observations(policy, 10_000, seed=args.seed)
    diff = float(np.max(np.abs(runtime.act(obs).astype(np.float64) - policy.act(obs).astype(np.float64))))
    rows = [obs[i % len(obs)][None, :].copy() for i in range(args.calls)]
    for r in rows[:500]:  # warm-up
        runtime.act(r)
        policy.act(r)
    per_round = -(-args.calls // args.rounds)
    onnx_us, numpy_us = [], []
    for k in range(args.rounds):
        chunk = rows[k * per_round : (k + 1) * per_round]
        onnx_us.append(_time_calls(runtime.act, chunk))
        numpy_us.append(_time_calls(policy.act, chunk))
    o, n = _stats(np.concatenate(onnx_us)), _stats(np.concatenate(numpy_us))
    report = {
        "benchmark": "policy_runtime",
        "machine": machine_info(),
        "policy": str(src),
        "layers": "-".join(str(d) for d in [policy.weights[0][0].shape[0], *(W.shape[1] for W, _ in policy.weights)]),
        "activation": policy.activation,
        "batch": 1,
        "onnxruntime": {
            **o,
            "version": onnxruntime.__version__,
            "opset": OPSET,
            "intra_op_threads": 1,
            "execution": "sequential",
        },
        "numpy": n,
        "numpy_over_onnx_median": round(n["median_us"] / o["median_us"], 2),
        "verification_observations": len(obs),
        "max_abs_diff": diff,
        "target_onnx_us": TARGET_ONNX_US,
        "onnx_meets_target": bool(o["median_us"] < TARGET_ONNX_US),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
