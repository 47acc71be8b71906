"""ONNX export of the numpy policy: the graph, its metadata, equality with numpy, atomic writes."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from skydock import __version__
from skydock.controllers.policy import MLPPolicy, load_policy, shipped_policy_path
from skydock.errors import SkydockError
from skydock.learning.onnx_export import (
    IR_VERSION,
    OPSET,
    policy_to_onnx,
    save_onnx,
    verification_observations,
)

TOL = 1e-5


def relu_policy(seed: int = 3, normalised: bool = True) -> MLPPolicy:
    g = np.random.default_rng(seed)
    sizes = [12, 32, 48, 3]
    weights = [  # He-scaled hidden layers, a small last layer: actions O(0.5) on typical observations
        (g.normal(0, (2.0 if b != 3 else 0.3) / np.sqrt(a), (a, b)), g.normal(0, 0.05, b))
        for a, b in itertools.pairwise(sizes)
    ]
    mean = g.normal(0, 1, 12) if normalised else None
    std = g.uniform(0.1, 2.0, 12) if normalised else None
    return MLPPolicy(weights, activation="relu", obs_mean=mean, obs_std=std, name="relu_test")


def _policies() -> dict[str, MLPPolicy]:
    return {
        "ppo": load_policy(shipped_policy_path("ppo"), name="ppo"),
        "bc": load_policy(shipped_policy_path("bc"), name="bc"),
        "relu": relu_policy(),
        "relu_unnormalised": relu_policy(4, normalised=False),
    }


POLICIES = _policies()


def _session(model: onnx.ModelProto) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    return ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])


def test_graph_is_checker_clean_with_dynamic_batch_and_named_io() -> None:
    model = policy_to_onnx(POLICIES["ppo"])
    onnx.checker.check_model(model, full_check=True)
    assert model.ir_version == IR_VERSION
    assert [(o.domain, o.version) for o in model.opset_import] == [("", OPSET)]
    (inp,), (out,) = model.graph.input, model.graph.output
    assert inp.name == "obs" and out.name == "action"
    assert inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT == out.type.tensor_type.elem_type
    in_dims = inp.type.tensor_type.shape.dim
    out_dims = out.type.tensor_type.shape.dim
    assert in_dims[0].dim_param == "N" and in_dims[1].dim_value == 12
    assert out_dims[0].dim_param == "N" and out_dims[1].dim_value == 3
    ops = [n.op_type for n in model.graph.node]
    assert ops == ["Sub", "Div", "MatMul", "Add", "Tanh", "MatMul", "Add", "Tanh", "MatMul", "Add", "Clip"]


def test_relu_and_unnormalised_graphs() -> None:
    ops = [n.op_type for n in policy_to_onnx(POLICIES["relu_unnormalised"]).graph.node]
    assert ops == ["MatMul", "Add", "Relu", "MatMul", "Add", "Relu", "MatMul", "Add", "Clip"]


def test_metadata_names_the_policy_and_its_training_digest() -> None:
    policy = POLICIES["ppo"]
    props = {p.key: p.value for p in policy_to_onnx(policy).metadata_props}
    assert props["skydock_version"] == __version__
    assert props["policy_name"] == "ppo"
    assert props["obs_dim"] == "12" and props["action_dim"] == "3"
    assert json.loads(props["obs_names"]) == policy.meta["obs_names"]
    assert props["activation"] == "tanh" and props["normalised"] == "true"
    prov = policy.meta["provenance"]
    assert props["training_config_digest"] == prov["training_config_digest"]
    assert props["config_digest"] == prov["config_digest"]
    assert json.loads(props["policy_meta"]) == json.loads(json.dumps(policy.meta))


def test_metadata_without_provenance_has_no_digest() -> None:
    props = {p.key: p.value for p in policy_to_onnx(POLICIES["relu"]).metadata_props}
    assert "training_config_digest" not in props and props["policy_name"] == "relu_test"
    assert props["activation"] == "relu"


@pytest.mark.parametrize("name", list(POLICIES))
def test_onnx_equals_numpy_on_10000_observations(name: str) -> None:
    policy = POLICIES[name]
    obs = verification_observations(policy, 10_000, seed=1)
    want = policy.act(obs)
    got = _session(policy_to_onnx(policy)).run(None, {"obs": obs})[0]
    assert got.dtype == np.float32 and got.shape == (10_000, 3)
    np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
    # the observations exercise both the linear range and the final clip
    saturated = np.mean(np.abs(want) == 1.0)
    assert 0.01 < saturated < 0.9, saturated
    assert np.mean(np.all(np.abs(want) < 1.0, axis=1)) > 0.05


def test_verification_observations_are_reproducible_and_spread() -> None:
    policy = POLICIES["ppo"]
    a = verification_observations(policy, 10_000, seed=0)
    np.testing.assert_array_equal(a, verification_observations(policy, 10_000, seed=0))
    assert a.shape == (10_000, 12) and a.dtype == np.float32 and np.isfinite(a).all()
    z = np.abs((a - policy.obs_mean) / policy.obs_std)
    assert np.mean(np.max(z, axis=1) < 4) > 0.7  # mostly realistic
    assert np.max(z) > 40  # some extreme


def test_save_onnx_is_atomic_and_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "p.onnx"
    save_onnx(POLICIES["bc"], out)
    first = out.read_bytes()
    assert onnx.load(str(out)).graph.input[0].name == "obs"
    with pytest.raises(SkydockError, match=r"already exists; use --force"):
        save_onnx(POLICIES["ppo"], out)
    assert out.read_bytes() == first
    save_onnx(POLICIES["ppo"], out, force=True)
    assert out.read_bytes() != first
    assert sorted(p.name for p in out.parent.iterdir()) == ["p.onnx"]  # no temp files left


def test_save_onnx_same_policy_same_bytes(tmp_path: Path) -> None:
    save_onnx(POLICIES["ppo"], tmp_path / "a.onnx")
    save_onnx(POLICIES["ppo"], tmp_path / "b.onnx")
    assert (tmp_path / "a.onnx").read_bytes() == (tmp_path / "b.onnx").read_bytes()


def test_save_onnx_to_a_folder_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(SkydockError, match="is a folder"):
        save_onnx(POLICIES["ppo"], tmp_path, force=True)
