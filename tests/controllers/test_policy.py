"""The numpy policy runtime: round trip, validation of files, registry, shipped policy."""

from __future__ import annotations

import itertools
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from skydock.config import SkydockConfig
from skydock.controllers.policy import MLPPolicy, load_policy, shipped_policy_path
from skydock.controllers.registry import make_controller
from skydock.errors import InputFileError, SkydockError


def random_policy(seed: int = 0, obs_dim: int = 12, act_dim: int = 3) -> MLPPolicy:
    g = np.random.default_rng(seed)
    sizes = [obs_dim, 64, 64, act_dim]
    weights = [(g.normal(0, 0.3, (a, b)), g.normal(0, 0.1, b)) for a, b in itertools.pairwise(sizes)]
    return MLPPolicy(weights, obs_mean=np.zeros(obs_dim), obs_std=np.ones(obs_dim), log_std=np.full(3, -2.0))


def test_save_load_round_trip_gives_identical_actions(tmp_path: Path) -> None:
    p = random_policy()
    p.save(tmp_path / "p.npz")
    q = load_policy(tmp_path / "p.npz")
    obs = np.random.default_rng(1).normal(size=(100, 12)).astype(np.float32)
    np.testing.assert_array_equal(p.act(obs), q.act(obs))
    assert np.all(np.abs(q.act(obs)) <= 1.0)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="does not exist"):
        load_policy(tmp_path / "nope.npz")


def test_not_a_policy_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(InputFileError, match="not a readable"):
        load_policy(bad)


def test_truncated_policy_file(tmp_path: Path) -> None:
    random_policy().save(tmp_path / "p.npz")
    data = (tmp_path / "p.npz").read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError):
        load_policy(tmp_path / "t.npz")


def _rewrite_meta(src: Path, dst: Path, **changes: object) -> None:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    meta.update(changes)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(dst, **arrays)


def test_wrong_observation_layout_is_rejected(tmp_path: Path) -> None:
    random_policy().save(tmp_path / "p.npz")
    _rewrite_meta(tmp_path / "p.npz", tmp_path / "q.npz", obs_names=["a"] * 12)
    with pytest.raises(InputFileError, match="observation layout"):
        load_policy(tmp_path / "q.npz")


def test_wrong_format_is_rejected(tmp_path: Path) -> None:
    random_policy().save(tmp_path / "p.npz")
    _rewrite_meta(tmp_path / "p.npz", tmp_path / "q.npz", format="something-else")
    with pytest.raises(InputFileError, match="format"):
        load_policy(tmp_path / "q.npz")


def test_wrong_shapes_are_rejected(tmp_path: Path) -> None:
    g = np.random.default_rng(0)
    arrays = {"W0": g.normal(size=(10, 64)), "b0": np.zeros(64), "W1": g.normal(size=(64, 3)), "b1": np.zeros(3)}
    meta = json.loads(json.dumps({"format": "skydock-mlp-policy", "version": 1, "layers": 2, "activation": "tanh"}))
    from skydock.autonomy.observation import OBS_NAMES
    from skydock.controllers.policy import ACTION_NAMES

    meta.update(obs_names=list(OBS_NAMES), action_names=list(ACTION_NAMES))
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "w.npz", **arrays)
    with pytest.raises(InputFileError, match="expects 10 inputs"):
        load_policy(tmp_path / "w.npz")


def test_a_plain_zip_without_meta(tmp_path: Path) -> None:
    with zipfile.ZipFile(tmp_path / "z.npz", "w") as z:
        z.writestr("x.npy", b"")
    with pytest.raises(InputFileError):
        load_policy(tmp_path / "z.npz")


def test_unknown_controller_name() -> None:
    with pytest.raises(SkydockError, match="unknown controller 'lqr'"):
        make_controller("lqr", SkydockConfig())


def test_shipped_policy_keeps_its_success_rate() -> None:
    """Regression: a real held-out evaluation of the shipped policy on a small fixed set."""
    from skydock.learning.rollouts import run_episodes
    from skydock.rng import SEED_SPACE_EVAL
    from skydock.sim.outcomes import Outcome

    path = shipped_policy_path()
    assert path.is_file(), "the repository ships a trained policy"
    cfg = SkydockConfig()
    policy = make_controller("ppo", cfg)
    table, _ = run_episodes(policy.act, cfg, 400, seed=12345, seed_space=SEED_SPACE_EVAL)
    assert (table["outcome"] == Outcome.SUCCESS).mean() >= 0.97
    prov = load_policy(path).meta["provenance"]
    assert "command" in prov and "seeds" in prov


# ---------------------------------------------------------------------------- validation of damaged files


def _base_arrays() -> dict[str, np.ndarray]:
    """The arrays of a valid policy file (3 layers, normalisation, log_std) as ``np.savez`` takes them."""
    from skydock.autonomy.observation import OBS_NAMES
    from skydock.controllers.policy import ACTION_NAMES

    p = random_policy()
    arrays: dict[str, np.ndarray] = {}
    for i, (W, b) in enumerate(p.weights):
        arrays[f"W{i}"], arrays[f"b{i}"] = W.astype(np.float64), b.astype(np.float64)
    arrays["obs_mean"], arrays["obs_std"] = np.zeros(12), np.ones(12)
    arrays["log_std"] = np.full(3, -2.0)
    meta = {
        "format": "skydock-mlp-policy",
        "version": 1,
        "obs_names": list(OBS_NAMES),
        "action_names": list(ACTION_NAMES),
        "activation": "tanh",
        "layers": 3,
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    return arrays


def _meta_of(arrays: dict[str, np.ndarray]) -> dict[str, object]:
    return dict(json.loads(bytes(arrays["meta"]).decode()))


def _with_meta(arrays: dict[str, np.ndarray], meta: object) -> dict[str, np.ndarray]:
    return {**arrays, "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)}


def _nan_at(a: np.ndarray, value: float) -> np.ndarray:
    b = np.array(a, dtype=np.float64)
    b.flat[len(b.flat) // 2] = value
    return b


def _overflowing(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Finite float32 weights that overflow: at 3 sigma two ReLU units are +inf, the next layer subtracts them."""
    w0, w1 = np.zeros((12, 64)), np.zeros((64, 64))
    w0[:, :2] = 3e38  # 3 x 3e38 is beyond float32's 3.4e38: each product is +inf
    w1[0, 0], w1[1, 0] = 1.0, -1.0  # inf - inf = NaN, whatever the summation order
    return _with_meta({**a, "W0": w0, "W1": w1}, {**_meta_of(a), "activation": "relu"})


def _damaged_policies() -> dict[str, tuple[dict[str, np.ndarray], str]]:
    """name -> (arrays, text the error must contain)."""
    a = _base_arrays()
    meta = _meta_of(a)
    cases: dict[str, tuple[dict[str, np.ndarray], str]] = {
        "meta_is_a_list": (_with_meta(a, [meta]), "'meta' is a JSON list"),
        "meta_is_a_number": (_with_meta(a, 3), "'meta' is a JSON int"),
        "layers_is_a_string": (_with_meta(a, {**meta, "layers": "3"}), "meta 'layers' is '3'"),
        "layers_is_a_float": (_with_meta(a, {**meta, "layers": 3.0}), "meta 'layers' is 3.0"),
        "layers_is_true": (_with_meta(a, {**meta, "layers": True}), "meta 'layers' is True"),
        "layers_is_negative": (_with_meta(a, {**meta, "layers": -1}), "meta 'layers' is -1"),
        "layers_too_few": (_with_meta(a, {**meta, "layers": 2}), "holds W2, b2 but its meta says 2 layers"),
        "layers_too_many": (_with_meta(a, {**meta, "layers": 4}), "missing array W3"),
        "unknown_activation": (_with_meta(a, {**meta, "activation": "swish"}), "unknown activation 'swish'"),
        "activation_not_a_string": (_with_meta(a, {**meta, "activation": 1}), "unknown activation 1"),
        "version_true": (_with_meta(a, {**meta, "version": True}), "version True"),
        "obs_names_a_number": (_with_meta(a, {**meta, "obs_names": 12}), "observation layout 12"),
        "action_names_a_dict": (_with_meta(a, {**meta, "action_names": {}}), "action layout {}"),
        "meta_not_bytes": ({**a, "meta": np.arange(5, dtype=np.float64)}, "unreadable 'meta' entry"),
        "meta_not_json": ({**a, "meta": np.frombuffer(b"{not json", dtype=np.uint8)}, "unreadable 'meta' entry"),
        "weights_are_strings": ({**a, "W1": a["W1"].astype(str)}, "W1 has dtype <U"),
        "weights_are_complex": ({**a, "W0": a["W0"] + 1j}, "W0 has dtype complex128"),
        "weights_are_integers": ({**a, "b2": np.zeros(3, dtype=np.int64)}, "b2 has dtype int64"),
        "weights_are_bools": ({**a, "b0": np.ones(64, dtype=bool)}, "b0 has dtype bool"),
        "nan_weight": ({**a, "W1": _nan_at(a["W1"], np.nan)}, "W1 holds 1 non-finite value"),
        "inf_bias": ({**a, "b0": _nan_at(a["b0"], np.inf)}, "b0 holds 1 non-finite value"),
        "weight_beyond_float32": ({**a, "W2": _nan_at(a["W2"], 1e39)}, "W2 holds 1 non-finite value"),
        "nan_obs_mean": ({**a, "obs_mean": _nan_at(a["obs_mean"], np.nan)}, "obs_mean holds 1 non-finite"),
        "inf_obs_std": ({**a, "obs_std": _nan_at(a["obs_std"], np.inf)}, "obs_std holds 1 non-finite"),
        "zero_obs_std": ({**a, "obs_std": _nan_at(a["obs_std"], 0.0)}, "obs_std must be positive"),
        "negative_obs_std": ({**a, "obs_std": _nan_at(a["obs_std"], -1.0)}, "obs_std must be positive"),
        "obs_std_underflows_float32": ({**a, "obs_std": _nan_at(a["obs_std"], 1e-50)}, "obs_std must be positive"),
        "nan_log_std": ({**a, "log_std": _nan_at(a["log_std"], np.nan)}, "log_std holds 1 non-finite"),
        "complex_obs_mean": ({**a, "obs_mean": a["obs_mean"] + 0j}, "obs_mean has dtype complex128"),
        "obs_mean_wrong_shape": ({**a, "obs_mean": np.zeros(11)}, "obs_mean has shape (11,), expected (12,)"),
        "log_std_wrong_shape": ({**a, "log_std": np.zeros((3, 1))}, "log_std has shape (3, 1), expected (3,)"),
        "only_obs_mean": ({k: v for k, v in a.items() if k != "obs_std"}, "only one of obs_mean / obs_std"),
        "W0_wrong_inputs": ({**a, "W0": np.zeros((10, 64))}, "layer 0 expects 10 inputs"),
        "b1_wrong_length": ({**a, "b1": np.zeros(5)}, "layer 1 has inconsistent shapes"),
        "scalar_weight": ({**a, "W2": np.float64(1.0)}, "layer 2 has inconsistent shapes"),
        "wrong_action_count": ({**a, "W2": np.zeros((64, 4)), "b2": np.zeros(4)}, "outputs 4 actions, expected 3"),
        "overflowing_network": (_overflowing(a), "non-finite actions"),
        "obs_std_too_small": ({**a, "obs_std": _nan_at(a["obs_std"], 1e-7)}, "at least 1e-06 (got min 1e-07)"),
    }
    return cases


@pytest.mark.parametrize("case", sorted(_damaged_policies()))
def test_damaged_policy_files_are_refused_with_the_reason(tmp_path: Path, case: str) -> None:
    arrays, needle = _damaged_policies()[case]
    np.savez(tmp_path / "p.npz", **arrays)  # type: ignore[arg-type]
    with pytest.raises(InputFileError) as info:
        load_policy(tmp_path / "p.npz")
    msg = str(info.value)
    assert needle in msg and str(tmp_path / "p.npz") in msg and "\n" not in msg, msg


def test_the_unchanged_base_arrays_load(tmp_path: Path) -> None:
    """The damaged cases differ from a loadable file only in what each one names."""
    np.savez(tmp_path / "p.npz", **_base_arrays())  # type: ignore[arg-type]
    q = load_policy(tmp_path / "p.npz")
    obs = np.random.default_rng(2).normal(size=(50, 12)).astype(np.float32)
    np.testing.assert_allclose(q.act(obs), random_policy().act(obs), atol=1e-6)


def test_an_array_header_larger_than_its_data_is_refused_before_allocation(tmp_path: Path) -> None:
    """A .npy header declaring 10^12 floats in a 100-byte member: refused, nothing allocated."""
    arrays = _base_arrays()
    np.savez(tmp_path / "p.npz", **arrays)  # type: ignore[arg-type]
    src = zipfile.ZipFile(tmp_path / "p.npz")
    with zipfile.ZipFile(tmp_path / "q.npz", "w") as dst:
        for info in src.infolist():
            raw = src.read(info)
            if info.filename == "b0.npy":
                raw = raw.replace(b"(64,)", b"(1000000000000,)".ljust(5))
                head_len = int.from_bytes(raw[8:10], "little")
                raw = (
                    raw[:10]
                    + raw[10 : 10 + head_len].rstrip(b"\n ")[: head_len - 1].ljust(head_len - 1)
                    + b"\n"
                    + raw[10 + head_len :]
                )
            dst.writestr(info.filename, raw)
    with pytest.raises(InputFileError, match="array b0"):
        load_policy(tmp_path / "q.npz")


def test_a_npy_file_that_is_not_an_archive(tmp_path: Path) -> None:
    np.save(tmp_path / "p.npy", np.zeros(3))
    with pytest.raises(InputFileError, match="not a readable skydock policy"):
        load_policy(tmp_path / "p.npy")


@pytest.mark.parametrize("kind", ["fifo", "folder", "device"])
def test_special_files_are_refused_unopened(tmp_path: Path, kind: str) -> None:
    import os

    path = {"fifo": tmp_path / "p.fifo", "folder": tmp_path, "device": Path("/dev/null")}[kind]
    if kind == "fifo":
        os.mkfifo(path)  # opening it for reading would block forever
    with pytest.raises(InputFileError, match={"fifo": "FIFO", "folder": "folder", "device": "character device"}[kind]):
        load_policy(path)
