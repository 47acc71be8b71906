"""The policy on ONNX Runtime: equality with numpy, batch invariance, bad models, runtime choice."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from onnx import TensorProto, helper, numpy_helper

from skydock.controllers.base import Controller
from skydock.controllers.onnx_policy import OnnxPolicy, load_runtime_policy, policy_from_onnx
from skydock.controllers.policy import MLPPolicy, load_policy, shipped_policy_path
from skydock.errors import InputFileError, SkydockError
from skydock.learning.onnx_export import save_onnx, verification_observations

TOL = 1e-5


def relu_policy(seed: int = 5) -> MLPPolicy:
    g = np.random.default_rng(seed)
    sizes = [12, 40, 40, 3]
    weights = [  # He-scaled hidden layers, a small last layer: actions O(0.5) on typical observations
        (g.normal(0, (2.0 if b != 3 else 0.3) / np.sqrt(a), (a, b)), g.normal(0, 0.05, b))
        for a, b in itertools.pairwise(sizes)
    ]
    return MLPPolicy(weights, activation="relu", obs_mean=g.normal(0, 1, 12), obs_std=g.uniform(0.2, 2, 12))


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[MLPPolicy, Path]]:
    d = tmp_path_factory.mktemp("onnx")
    out = {}
    for name, policy in (
        ("ppo", load_policy(shipped_policy_path("ppo"), name="ppo")),
        ("bc", load_policy(shipped_policy_path("bc"), name="bc")),
        ("relu", relu_policy()),
    ):
        out[name] = (policy, save_onnx(policy, d / f"{name}.onnx"))
    return out


@pytest.mark.parametrize("name", ["ppo", "bc", "relu"])
def test_onnx_runtime_equals_numpy_on_10000_observations(
    name: str, exported: dict[str, tuple[MLPPolicy, Path]]
) -> None:
    policy, path = exported[name]
    runtime = OnnxPolicy(path)
    obs = verification_observations(policy, 10_000, seed=2)
    got = runtime.act(obs)
    assert got.dtype == np.float32 and got.shape == (10_000, 3)
    np.testing.assert_allclose(got, policy.act(obs), rtol=0, atol=TOL)
    assert np.all(np.abs(got) <= 1.0) and np.any(np.abs(got) == 1.0)


@pytest.mark.parametrize("name", ["ppo", "relu"])
def test_batch_sizes_give_the_same_rows(name: str, exported: dict[str, tuple[MLPPolicy, Path]]) -> None:
    policy, path = exported[name]
    runtime = OnnxPolicy(path)
    obs = verification_observations(policy, 2000, seed=3)
    full = runtime.act(obs)
    for batch in (1, 7, 64, 1000):
        rows = np.vstack([runtime.act(obs[i : i + batch]) for i in range(0, len(obs), batch)])
        np.testing.assert_array_equal(rows, full, err_msg=f"batch {batch}")


def test_interface_matches_mlp_policy(exported: dict[str, tuple[MLPPolicy, Path]]) -> None:
    policy, path = exported["ppo"]
    runtime = OnnxPolicy(path)
    assert isinstance(runtime, Controller) and runtime.name == "ppo"
    assert runtime.meta["provenance"] == policy.meta["provenance"]
    assert runtime.metadata["training_config_digest"] == policy.meta["provenance"]["training_config_digest"]
    assert OnnxPolicy(path, name="other").name == "other"
    assert runtime.act(np.zeros((0, 12))).shape == (0, 3)
    x64 = np.random.default_rng(0).normal(size=(5, 12))  # float64 in, float32 out
    assert runtime.act(x64).dtype == np.float32
    np.testing.assert_allclose(runtime.act(x64), policy.act(x64), atol=TOL)
    with pytest.raises(ValueError, match="shape"):
        runtime.act(np.zeros((4, 11), np.float32))


def _model(
    tmp_path: Path,
    name: str,
    in_name: str = "obs",
    out_name: str = "action",
    in_dim: int = 12,
    out_dim: int = 3,
    batch: str | int = "N",
) -> Path:
    W = numpy_helper.from_array(np.zeros((in_dim, out_dim), np.float32), name="W")
    graph = helper.make_graph(
        [helper.make_node("MatMul", [in_name, "W"], [out_name])],
        "g",
        [helper.make_tensor_value_info(in_name, TensorProto.FLOAT, [batch, in_dim])],
        [helper.make_tensor_value_info(out_name, TensorProto.FLOAT, [batch, out_dim])],
        initializer=[W],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    path = tmp_path / name
    path.write_bytes(model.SerializeToString())
    return path


def _one_line(exc: pytest.ExceptionInfo[BaseException], *needles: str) -> None:
    text = str(exc.value)
    assert "\n" not in text, text
    for needle in needles:
        assert needle in text, text


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputFileError) as exc:
        OnnxPolicy(tmp_path / "none.onnx")
    _one_line(exc, "none.onnx", "does not exist")


def test_text_file_named_onnx(tmp_path: Path) -> None:
    bad = tmp_path / "notes.onnx"
    bad.write_text("this is a text file, not a model\n" * 20)
    with pytest.raises(InputFileError) as exc:
        OnnxPolicy(bad)
    _one_line(exc, "notes.onnx", "not a readable ONNX model")
    with pytest.raises(SkydockError):
        load_runtime_policy(bad, "numpy")


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"in_dim": 11}, "input 'obs' has shape [N, 11], expected [N, 12]"),
        ({"out_dim": 4}, "output 'action' has shape [N, 4], expected [N, 3]"),
        ({"in_name": "x"}, "input is named 'x', expected 'obs'"),
        ({"out_name": "y"}, "output is named 'y', expected 'action'"),
        ({"batch": 1}, "fixed batch of 1"),
    ],
)
def test_models_of_another_interface_are_refused(tmp_path: Path, kwargs: dict, needle: str) -> None:
    path = _model(tmp_path, "other.onnx", **kwargs)
    with pytest.raises(InputFileError) as exc:
        OnnxPolicy(path)
    _one_line(exc, str(path), needle)


def test_runtime_choice(exported: dict[str, tuple[MLPPolicy, Path]], tmp_path: Path) -> None:
    policy, path = exported["bc"]
    npz = shipped_policy_path("bc")
    obs = verification_observations(policy, 1000, seed=4)
    assert isinstance(load_runtime_policy(path), OnnxPolicy)
    assert isinstance(load_runtime_policy(path, "onnx"), OnnxPolicy)
    on_numpy = load_runtime_policy(path, "numpy")
    assert isinstance(on_numpy, MLPPolicy) and on_numpy.name == "bc"
    np.testing.assert_array_equal(on_numpy.act(obs), policy.act(obs))
    assert isinstance(load_runtime_policy(npz), MLPPolicy)
    assert isinstance(load_runtime_policy(npz, "numpy"), MLPPolicy)
    npz_on_onnx = load_runtime_policy(npz, "onnx", name="bc")
    assert isinstance(npz_on_onnx, OnnxPolicy) and npz_on_onnx.name == "bc"
    np.testing.assert_allclose(npz_on_onnx.act(obs), policy.act(obs), atol=TOL)
    with pytest.raises(SkydockError, match="unknown policy runtime 'gpu'"):
        load_runtime_policy(path, "gpu")
    other = tmp_path / "p.pt"
    other.write_bytes(b"x")
    with pytest.raises(InputFileError, match=r"suffix '\.pt'; expected \.onnx or \.npz"):
        load_runtime_policy(other)


def test_auto_falls_back_to_numpy_without_onnxruntime(
    exported: dict[str, tuple[MLPPolicy, Path]], monkeypatch: pytest.MonkeyPatch
) -> None:
    policy, path = exported["relu"]
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime raises ImportError
    fallback = load_runtime_policy(path)
    assert isinstance(fallback, MLPPolicy) and fallback.activation == "relu"
    obs = verification_observations(policy, 1000, seed=5)
    np.testing.assert_array_equal(fallback.act(obs), policy.act(obs))
    with pytest.raises(SkydockError, match="onnxruntime cannot be imported"):
        load_runtime_policy(path, "onnx")
    with pytest.raises(SkydockError, match="onnxruntime cannot be imported"):
        OnnxPolicy(path)


def test_numpy_runs_only_models_skydock_wrote(tmp_path: Path) -> None:
    path = _model(tmp_path, "foreign.onnx")
    with pytest.raises(InputFileError, match="holds no weights W0"):
        policy_from_onnx(path)


def test_importing_controllers_does_not_load_onnxruntime() -> None:
    code = "import sys, skydock.controllers; print('onnxruntime' in sys.modules, 'onnx' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
