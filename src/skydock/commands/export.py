"""``skydock export``: a learned policy as an ONNX model for ONNX Runtime on the companion computer.

::

    skydock export --policy FILE|ppo|bc|ppo_long --onnx OUT.onnx [--force]

``--policy`` is a policy file (``.npz``) or the name of a shipped policy (a name wins; write
``./ppo`` for a file called ``ppo``). The model (:func:`skydock.learning.onnx_export.policy_to_onnx`)
is written atomically; an existing ``OUT.onnx`` is kept unless ``--force``. The written file is
then loaded on ONNX Runtime and checked against the numpy policy on
:data:`VERIFY_OBSERVATIONS` observations (a realistic spread and extremes that saturate the
clip); a difference above :data:`VERIFY_TOLERANCE` removes the file and exits 1. One JSON line
is printed: ``path``, ``policy`` (its source), ``observations``, ``max_abs_diff``,
``tolerance``, ``inference_us`` (median ONNX Runtime step at batch 1 over
:data:`TIMING_CALLS` calls, one thread), ``opset`` and ``bytes``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from skydock.errors import InputFileError, SkydockError
from skydock.runio import check_input_file

VERIFY_OBSERVATIONS = 10_000
VERIFY_TOLERANCE = 1e-5
TIMING_CALLS = 1000


def policy_source(text: str) -> str:
    """``--policy``: a shipped policy's name, or a readable policy file (checked at parse time)."""
    from skydock.controllers.policy import SHIPPED_POLICIES

    if text in SHIPPED_POLICIES:
        return text
    try:
        check_input_file(text, "policy file")
    except InputFileError as exc:
        raise argparse.ArgumentTypeError(
            f"{exc}; give a .npz file or a shipped name ({', '.join(SHIPPED_POLICIES)})"
        ) from None
    return text


def onnx_output(text: str) -> Path:
    """``--onnx``: a path ending in ``.onnx`` (the runtime is chosen by the suffix)."""
    p = Path(text)
    if not str(text).strip() or p.suffix.lower() != ".onnx":
        raise argparse.ArgumentTypeError(f"{text!r} does not end in .onnx; the policy runtime picks ONNX by the suffix")
    return p


def batch1_latency_us(act: Any, obs: np.ndarray, calls: int = TIMING_CALLS, warmup: int = 100) -> list[float]:
    """Wall time of each of ``calls`` single-observation ``act`` calls (µs), after ``warmup`` calls."""
    rows = [obs[i % len(obs)][None, :] for i in range(calls)]
    for r in rows[:warmup]:
        act(r)
    out = []
    clock = time.perf_counter_ns
    for r in rows:
        t0 = clock()
        act(r)
        out.append((clock() - t0) / 1e3)
    return out


def _export(args: argparse.Namespace) -> int:
    from skydock.controllers.onnx_policy import OnnxPolicy
    from skydock.controllers.policy import SHIPPED_POLICIES, load_policy, shipped_policy_path
    from skydock.learning.onnx_export import OPSET, save_onnx, verification_observations

    out: Path = args.onnx
    if out.exists() and not args.force:
        raise SkydockError(f"output file {out} already exists; use --force to overwrite")
    if args.policy in SHIPPED_POLICIES:
        src, name = shipped_policy_path(args.policy), args.policy
    else:
        src, name = Path(args.policy), "ppo"
    policy = load_policy(src, name=name)
    save_onnx(policy, out, force=args.force)
    runtime = OnnxPolicy(out, name=name)
    obs = verification_observations(policy, VERIFY_OBSERVATIONS)
    diff = float(np.max(np.abs(runtime.act(obs).astype(np.float64) - policy.act(obs).astype(np.float64))))
    if not diff <= VERIFY_TOLERANCE:
        out.unlink(missing_ok=True)
        print(
            f"skydock: error: export: {out} differs from the numpy policy by {diff:.3g} > {VERIFY_TOLERANCE:g} "
            f"on {VERIFY_OBSERVATIONS} observations; the file was removed",
            file=sys.stderr,
        )
        return 1
    latency = batch1_latency_us(runtime.act, obs)
    record = {
        "path": str(out),
        "policy": str(src),
        "observations": VERIFY_OBSERVATIONS,
        "max_abs_diff": diff,
        "tolerance": VERIFY_TOLERANCE,
        "inference_us": round(float(np.median(latency)), 2),
        "opset": OPSET,
        "bytes": out.stat().st_size,
    }
    print(json.dumps(record))
    return 0


def register(sub: Any) -> None:
    from skydock.controllers.policy import SHIPPED_POLICIES

    p = sub.add_parser(
        "export",
        help="write a learned policy as an ONNX model (for ONNX Runtime on the vehicle), verified against numpy",
    )
    p.add_argument(
        "--policy",
        metavar="FILE|NAME",
        type=policy_source,
        default="ppo",
        help=f"policy file (.npz) or a shipped policy: {', '.join(SHIPPED_POLICIES)} (default ppo)",
    )
    p.add_argument("--onnx", metavar="OUT.onnx", type=onnx_output, required=True, help="the ONNX model to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing OUT.onnx")
    p.set_defaults(func=_export)
