"""Export a numpy :class:`~skydock.controllers.policy.MLPPolicy` to an ONNX model (no torch).

The graph is built with ``onnx.helper`` from the policy's float32 weights and computes what
:meth:`MLPPolicy.act` computes, operation for operation::

    obs [N, 12] --Sub(obs_mean)--Div(obs_std)-->          (only where the policy normalises)
        --MatMul(W0)--Add(b0)--Tanh|Relu--> ... --MatMul(Wk)--Add(bk)--Clip(-1, 1)--> action [N, 3]

Input ``obs`` (float32, ``[N, 12]``, ``N`` dynamic), output ``action`` (float32, ``[N, 3]``),
opset :data:`OPSET` (IR version :data:`IR_VERSION`; skydock's choice: old enough for every
ONNX Runtime since 1.12, which companion computers may carry, and it has every operation used).
Initializers are named ``obs_mean``, ``obs_std``, ``W0``, ``b0``, ... as in the ``.npz`` file.

``metadata_props`` (strings): ``format`` (:data:`ONNX_FORMAT`), ``format_version``,
``skydock_version``, ``policy_name``, ``obs_dim``, ``action_dim``, ``obs_names`` and
``action_names`` (JSON lists), ``activation``, ``normalised``, the training provenance's
``training_config_digest`` and ``config_digest`` when present, and ``policy_meta`` (the policy
file's whole ``meta`` JSON), so an exported model names the policy and training run it came from.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from skydock import __version__
from skydock.autonomy.observation import OBS_DIM, OBS_NAMES, S_V
from skydock.controllers.policy import ACTION_NAMES, MLPPolicy
from skydock.errors import SkydockError
from skydock.runio import write_bytes_atomic

OPSET = 17
IR_VERSION = 8  # the IR version of opset 17 (onnx 1.12)
ONNX_FORMAT = "skydock-onnx-policy"
ONNX_FORMAT_VERSION = 1
INPUT_NAME = "obs"
OUTPUT_NAME = "action"
BATCH_DIM = "N"
ACTION_DIM = len(ACTION_NAMES)
# Provenance keys copied to their own metadata entry (the whole meta is in ``policy_meta`` too).
_DIGEST_KEYS = ("training_config_digest", "config_digest")


def onnx_metadata(policy: MLPPolicy) -> dict[str, str]:
    """The ``metadata_props`` written with ``policy`` (all values strings, see the module docstring)."""
    meta = {k: v for k, v in policy.meta.items()}
    provenance = meta.get("provenance") if isinstance(meta.get("provenance"), Mapping) else {}
    props = {
        "format": ONNX_FORMAT,
        "format_version": str(ONNX_FORMAT_VERSION),
        "skydock_version": __version__,
        "policy_name": policy.name,
        "obs_dim": str(OBS_DIM),
        "action_dim": str(ACTION_DIM),
        "obs_names": json.dumps(list(OBS_NAMES)),
        "action_names": json.dumps(list(ACTION_NAMES)),
        "activation": policy.activation,
        "normalised": "true" if policy.obs_mean is not None and policy.obs_std is not None else "false",
    }
    for key in _DIGEST_KEYS:
        value = provenance.get(key) if isinstance(provenance, Mapping) else None
        if value is not None:
            props[key] = str(value)
    props["policy_meta"] = json.dumps(meta, sort_keys=True, default=str)
    return props


def policy_to_onnx(policy: MLPPolicy) -> onnx.ModelProto:
    """The ONNX model of ``policy`` (float32, dynamic batch), checked by ``onnx.checker``."""
    inits: list[TensorProto] = []
    nodes: list[onnx.NodeProto] = []

    def const(name: str, value: np.ndarray) -> str:
        inits.append(numpy_helper.from_array(np.ascontiguousarray(value, dtype=np.float32), name=name))
        return name

    x = INPUT_NAME
    if policy.obs_mean is not None and policy.obs_std is not None:
        nodes.append(helper.make_node("Sub", [x, const("obs_mean", policy.obs_mean)], ["obs_centred"]))
        nodes.append(helper.make_node("Div", ["obs_centred", const("obs_std", policy.obs_std)], ["obs_norm"]))
        x = "obs_norm"
    act_op = {"tanh": "Tanh", "relu": "Relu"}[policy.activation]
    last = len(policy.weights) - 1
    for i, (W, b) in enumerate(policy.weights):
        nodes.append(helper.make_node("MatMul", [x, const(f"W{i}", W)], [f"mm{i}"]))
        nodes.append(helper.make_node("Add", [f"mm{i}", const(f"b{i}", b)], [f"z{i}"]))
        x = f"z{i}"
        if i < last:
            nodes.append(helper.make_node(act_op, [x], [f"h{i}"]))
            x = f"h{i}"
    lo, hi = const("clip_lo", np.array(-1.0)), const("clip_hi", np.array(1.0))
    nodes.append(helper.make_node("Clip", [x, lo, hi], [OUTPUT_NAME]))
    graph = helper.make_graph(
        nodes,
        "skydock_policy",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, OBS_DIM])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, ACTION_DIM])],
        initializer=inits,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        ir_version=IR_VERSION,
        producer_name="skydock",
        producer_version=__version__,
        doc_string=f"skydock terminal policy {policy.name!r}: observation (N, {OBS_DIM}) -> action (N, {ACTION_DIM})",
    )
    helper.set_model_props(model, onnx_metadata(policy))
    onnx.checker.check_model(model, full_check=True)
    return model


def save_onnx(policy: MLPPolicy, path: str | Path, force: bool = False) -> Path:
    """Write ``policy`` as an ONNX model to ``path`` atomically (temp file + rename).

    An existing ``path`` is refused with a :class:`~skydock.errors.SkydockError` unless ``force``.
    """
    p = Path(path)
    if os.path.lexists(p) and not force:
        raise SkydockError(f"output file {p} already exists; use --force to overwrite")
    if p.is_dir():
        raise SkydockError(f"output path {p} is a folder, not a file")
    return write_bytes_atomic(p, policy_to_onnx(policy).SerializeToString())


def verification_observations(policy: MLPPolicy, n: int = 10_000, seed: int = 0) -> np.ndarray:
    """``n`` float32 observations (n, 12) to compare two runtimes of ``policy`` on.

    About 80 % a realistic spread (the policy's normalisation centre plus one standard deviation
    of normal noise, the visibility flag ``s_V`` 0 or 1), 15 % far out (8 standard deviations) and
    5 % extreme (10 to 50 standard deviations per component, either sign) that saturate the hidden
    layers and the final clip. Policies without normalisation use centre 0 and scale 1. (Far larger
    inputs are no test of the export: a ReLU network's float32 sums then round at 1e-7 of their
    magnitude in either runtime.)
    """
    g = np.random.default_rng(seed)
    centre = np.zeros(OBS_DIM) if policy.obs_mean is None else policy.obs_mean.astype(np.float64)
    scale = np.ones(OBS_DIM) if policy.obs_std is None else policy.obs_std.astype(np.float64)
    n_far, n_ext = (15 * n) // 100, (5 * n) // 100
    n_real = n - n_far - n_ext
    real = centre + scale * g.standard_normal((n_real, OBS_DIM))
    real[:, S_V] = g.integers(0, 2, n_real)
    far = centre + 8.0 * scale * g.standard_normal((n_far, OBS_DIM))
    ext = centre + scale * g.choice([-1.0, 1.0], (n_ext, OBS_DIM)) * g.uniform(10.0, 50.0, (n_ext, OBS_DIM))
    obs = np.vstack([real, far, ext]).astype(np.float32)
    return obs[g.permutation(n)]


def describe(model: onnx.ModelProto) -> dict[str, Any]:
    """A short summary of an exported model (opset, IR version, metadata) for logs and reports."""
    return {
        "opset": next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None),
        "ir_version": model.ir_version,
        "metadata": {p.key: p.value for p in model.metadata_props if p.key != "policy_meta"},
    }
