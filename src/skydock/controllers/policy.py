"""Learned policy runtime in plain numpy (no torch at inference).

A policy file is a ``.npz`` archive with the MLP weights and a JSON ``meta`` entry:

* ``format``: ``"skydock-mlp-policy"``, ``version``: 1
* ``obs_names`` / ``action_names``: the observation and action layout the policy was
  trained with; loading checks them against this build's layout
* ``activation``: ``"tanh"``; ``layers``: number of affine layers
* ``provenance``: command, seeds, config digest and training metrics (free form)

Arrays ``W0, b0, W1, b1, ...`` map obs (12) -> hidden -> ... -> action mean (3);
``obs_mean`` / ``obs_std`` normalise the observation if present; ``log_std`` is the
Gaussian head's log standard deviation (unused for deterministic control).
A wrong or damaged file raises :class:`~skydock.errors.InputFileError` naming the file
and the problem.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from skydock.autonomy.observation import OBS_DIM, OBS_NAMES
from skydock.errors import InputFileError
from skydock.runio import check_input_file, write_bytes_atomic

FORMAT = "skydock-mlp-policy"
VERSION = 1
ACTION_NAMES = ("v_rel_x_norm", "v_rel_y_norm", "v_rel_z_norm")


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"tanh": np.tanh, "relu": _relu}

ACT_BLOCK_ROWS = 64  # rows per fixed-shape matrix product in MLPPolicy.act (batch-invariant results)


class MLPPolicy:
    """Deterministic MLP policy: observation (N, 12) -> action mean clipped to [-1, 1] (N, 3)."""

    def __init__(
        self,
        weights: list[tuple[np.ndarray, np.ndarray]],
        activation: str = "tanh",
        obs_mean: np.ndarray | None = None,
        obs_std: np.ndarray | None = None,
        log_std: np.ndarray | None = None,
        meta: dict[str, Any] | None = None,
        name: str = "ppo",
    ) -> None:
        if activation not in _ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}")
        self.weights = [(np.asarray(W, dtype=np.float32), np.asarray(b, dtype=np.float32)) for W, b in weights]
        self.activation = activation
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float32)
        self.obs_std = None if obs_std is None else np.asarray(obs_std, dtype=np.float32)
        self.log_std = None if log_std is None else np.asarray(log_std, dtype=np.float32)
        self.meta = dict(meta or {})
        self.name = name
        _check_shapes(self.weights, "<in memory>")

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action means (N, 3) for observations (N, 12); each row's result is independent of the batch.

        BLAS picks its kernels (and so the order of a dot product's additions) by matrix size,
        so ``x @ W`` gives a row different last bits in batches of different sizes. The rows go
        through the layers in blocks of :data:`ACT_BLOCK_ROWS` (zero-padded), one fixed-shape
        product per block, so an episode's actions do not depend on the batch it runs in.
        """
        x = np.asarray(obs, dtype=np.float32)
        n = x.shape[0]
        if self.obs_mean is not None and self.obs_std is not None:
            x = (x - self.obs_mean) / self.obs_std
        B = ACT_BLOCK_ROWS
        m = -(-n // B) * B
        if m != n:
            x = np.concatenate([x, np.zeros((m - n, x.shape[1]), dtype=np.float32)])
        x = x.reshape(m // B, B, x.shape[1])
        f = _ACTIVATIONS[self.activation]
        for W, b in self.weights[:-1]:
            x = f(np.matmul(x, W) + b)
        W, b = self.weights[-1]
        out = np.clip(np.matmul(x, W) + b, -1.0, 1.0).reshape(m, W.shape[1])
        return out[:n] if m != n else out

    def save(self, path: str | Path) -> Path:
        """Write the policy file atomically."""
        arrays: dict[str, np.ndarray] = {}
        for i, (W, b) in enumerate(self.weights):
            arrays[f"W{i}"], arrays[f"b{i}"] = W, b
        if self.obs_mean is not None and self.obs_std is not None:
            arrays["obs_mean"], arrays["obs_std"] = self.obs_mean, self.obs_std
        if self.log_std is not None:
            arrays["log_std"] = self.log_std
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "obs_names": list(OBS_NAMES),
            "action_names": list(ACTION_NAMES),
            "activation": self.activation,
            "layers": len(self.weights),
            **{k: v for k, v in self.meta.items() if k not in {"format", "version", "obs_names", "action_names"}},
        }
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
        buf = io.BytesIO()
        # an .npz archive (what np.savez writes) with a fixed entry time, so the same policy gives the same bytes
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
            for key, arr in arrays.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                with zf.open(info, "w") as fh:
                    np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
        return write_bytes_atomic(path, buf.getvalue())


def _check_shapes(weights: list[tuple[np.ndarray, np.ndarray]], where: str) -> None:
    if not weights:
        raise InputFileError(f"policy file {where} has no layers")
    prev = OBS_DIM
    for i, (W, b) in enumerate(weights):
        if W.ndim != 2 or b.ndim != 1 or W.shape[1] != b.shape[0]:
            raise InputFileError(f"policy file {where}: layer {i} has inconsistent shapes W{W.shape}, b{b.shape}")
        if W.shape[0] != prev:
            raise InputFileError(
                f"policy file {where}: layer {i} expects {W.shape[0]} inputs but receives {prev} "
                f"(the observation has {OBS_DIM})"
            )
        prev = W.shape[1]
    if prev != len(ACTION_NAMES):
        raise InputFileError(f"policy file {where}: outputs {prev} actions, expected {len(ACTION_NAMES)}")


# Limits of a policy file (skydock's choice): the shipped ones are ~100 KB with 3 layers.
MAX_POLICY_BYTES = 64 * 2**20
MAX_LAYERS = 64
# Smallest obs_std a policy file may hold: observations are O(1) quantities, a smaller std would
# amplify them past 1e6 (training floors it at 0.05, see learning/normalization.py).
OBS_STD_MIN = 1e-6


def _read_npy(raw: bytes, where: str, key: str) -> np.ndarray:
    """One ``.npy`` member, its header checked against its size before any array is allocated."""
    fp = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except Exception as exc:  # numpy raises ValueError, SyntaxError, ... on a damaged header
        raise InputFileError(f"policy file {where}: array {key} has a damaged header ({_first_line(exc)})") from None
    if dtype.hasobject:
        raise InputFileError(f"policy file {where}: array {key} holds Python objects, not numbers")
    need = math.prod(shape) * dtype.itemsize
    if need != len(raw) - fp.tell():
        raise InputFileError(
            f"policy file {where}: array {key} declares shape {shape} ({need} bytes) but holds "
            f"{len(raw) - fp.tell()} bytes (truncated or damaged)"
        )
    try:
        return np.asarray(np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False))
    except Exception as exc:
        raise InputFileError(f"policy file {where}: array {key} cannot be read ({_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _read_archive(p: Path) -> dict[str, np.ndarray]:
    """The arrays of a policy ``.npz`` (a zip of ``.npy`` members), every failure an :class:`InputFileError`."""
    check_input_file(p, "policy file")
    size = p.stat().st_size
    if size > MAX_POLICY_BYTES:
        raise InputFileError(f"policy file {p} is {size} bytes; a policy file is at most {MAX_POLICY_BYTES} bytes")
    try:
        blob = p.read_bytes()
    except OSError as exc:
        raise InputFileError(f"policy file {p} cannot be read ({exc.strerror or exc})") from None
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                key = info.filename[: -len(".npy")]
                if info.file_size > MAX_POLICY_BYTES:
                    raise InputFileError(f"policy file {p}: array {key} claims {info.file_size} bytes")
                with zf.open(info) as fh:
                    raw = fh.read(MAX_POLICY_BYTES + 1)
                if len(raw) > MAX_POLICY_BYTES:
                    raise InputFileError(f"policy file {p}: array {key} is larger than {MAX_POLICY_BYTES} bytes")
                arrays[key] = _read_npy(raw, str(p), key)
    except InputFileError:
        raise
    except Exception as exc:  # BadZipFile, zlib.error, EOFError, NotImplementedError, ... on damaged archives
        raise InputFileError(f"policy file {p} is not a readable skydock policy (.npz): {_first_line(exc)}") from None
    return arrays


def _real_array(a: np.ndarray, where: str, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``a`` as finite float32 (what the runtime computes in), or an :class:`InputFileError`."""
    if a.dtype.kind != "f":
        raise InputFileError(f"policy file {where}: {key} has dtype {a.dtype}; expected real floating-point numbers")
    if shape is not None and a.shape != shape:
        raise InputFileError(f"policy file {where}: {key} has shape {a.shape}, expected {shape}")
    with np.errstate(over="ignore"):
        a32 = a.astype(np.float32)
    if not np.isfinite(a32).all():
        bad = int(np.size(a32) - np.count_nonzero(np.isfinite(a32)))
        raise InputFileError(
            f"policy file {where}: {key} holds {bad} non-finite value(s) (NaN, inf, or beyond float32's range)"
        )
    return a32


def _check_meta(meta: Any, where: str) -> tuple[int, str]:
    """Validate the meta entry; returns (layers, activation)."""
    if not isinstance(meta, dict):
        raise InputFileError(f"policy file {where}: 'meta' is a JSON {type(meta).__name__}, expected an object")
    if meta.get("format") != FORMAT:
        raise InputFileError(f"policy file {where} has format {meta.get('format')!r}, expected {FORMAT!r}")
    version = meta.get("version")
    if type(version) is not int or version != VERSION:
        raise InputFileError(f"policy file {where} has version {version!r}, this build reads {VERSION}")
    obs_names = meta.get("obs_names")
    if not isinstance(obs_names, list) or tuple(obs_names) != OBS_NAMES:
        raise InputFileError(
            f"policy file {where} was trained on observation layout {obs_names!r}, this build uses {list(OBS_NAMES)}"
        )
    action_names = meta.get("action_names")
    if not isinstance(action_names, list) or tuple(action_names) != ACTION_NAMES:
        raise InputFileError(f"policy file {where} has action layout {action_names!r}, expected {list(ACTION_NAMES)}")
    layers = meta.get("layers")
    if type(layers) is not int or not 1 <= layers <= MAX_LAYERS:
        raise InputFileError(
            f"policy file {where}: meta 'layers' is {layers!r}; expected an integer in [1, {MAX_LAYERS}]"
        )
    activation = meta.get("activation", "tanh")
    if not isinstance(activation, str) or activation not in _ACTIVATIONS:
        raise InputFileError(
            f"policy file {where}: unknown activation {activation!r}; this build knows {', '.join(_ACTIVATIONS)}"
        )
    return layers, activation


def load_policy(path: str | Path, name: str = "ppo") -> MLPPolicy:
    """Load and validate a policy file written by :meth:`MLPPolicy.save`.

    Checked: the archive and each array's header; ``meta`` is a JSON object with this build's
    format, version, observation and action layout, ``layers`` an integer and a known
    ``activation``; every array real floating point, finite in float32, of the right shape;
    ``obs_mean`` and ``obs_std`` together, ``obs_std >= OBS_STD_MIN``; the policy's actions finite.
    """
    p = Path(path)
    data = _read_archive(p)
    if "meta" not in data:
        raise InputFileError(f"policy file {p} has no 'meta' entry; not a skydock policy")
    raw_meta = data["meta"]
    if raw_meta.dtype != np.uint8 or raw_meta.ndim != 1:
        raise InputFileError(f"policy file {p} has an unreadable 'meta' entry (not JSON bytes)")
    try:
        meta = json.loads(raw_meta.tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise InputFileError(f"policy file {p} has an unreadable 'meta' entry") from None
    n_layers, activation = _check_meta(meta, str(p))
    extra = sorted(k for k in data if k[:1] in "Wb" and k[1:].isdigit() and int(k[1:]) >= n_layers)
    if extra:
        raise InputFileError(f"policy file {p} holds {', '.join(extra)} but its meta says {n_layers} layers")
    try:
        raw_weights = [(data[f"W{i}"], data[f"b{i}"]) for i in range(n_layers)]
    except KeyError as exc:
        raise InputFileError(f"policy file {p} is missing array {exc.args[0]}") from None
    weights = [
        (_real_array(W, str(p), f"W{i}"), _real_array(b, str(p), f"b{i}")) for i, (W, b) in enumerate(raw_weights)
    ]
    _check_shapes(weights, str(p))
    if ("obs_mean" in data) != ("obs_std" in data):
        raise InputFileError(f"policy file {p} has only one of obs_mean / obs_std; the normalisation needs both")
    obs_mean = obs_std = log_std = None
    if "obs_mean" in data:
        obs_mean = _real_array(data["obs_mean"], str(p), "obs_mean", (OBS_DIM,))
        obs_std = _real_array(data["obs_std"], str(p), "obs_std", (OBS_DIM,))
        if not np.all(obs_std >= OBS_STD_MIN):
            raise InputFileError(
                f"policy file {p}: obs_std must be positive, at least {OBS_STD_MIN:g} (got min {float(obs_std.min()):g})"
            )
    if "log_std" in data:
        log_std = _real_array(data["log_std"], str(p), "log_std", (len(ACTION_NAMES),))
    policy = MLPPolicy(
        weights, activation=activation, obs_mean=obs_mean, obs_std=obs_std, log_std=log_std, meta=meta, name=name
    )
    _check_actions(policy, str(p))
    return policy


def _check_actions(policy: MLPPolicy, where: str) -> None:
    """The policy's actions must be finite at the zero observation, its normalisation point and 1 and 3
    standard deviations away (all components together, and each alone): finite weights can still
    overflow float32 (inf - inf)."""
    centre = np.zeros(OBS_DIM, np.float32) if policy.obs_mean is None else policy.obs_mean
    scale = np.ones(OBS_DIM, np.float32) if policy.obs_std is None else policy.obs_std
    eye = np.eye(OBS_DIM, dtype=np.float32)
    ones = np.ones((1, OBS_DIM), np.float32)
    steps = np.vstack([np.zeros((1, OBS_DIM), np.float32), ones, -ones, 3 * ones, -3 * ones, 3 * eye, -3 * eye])
    obs = np.vstack([np.zeros((1, OBS_DIM), np.float32), centre + scale * steps])
    with np.errstate(all="ignore"):
        act = policy.act(obs)
    if not np.isfinite(act).all():
        raise InputFileError(
            f"policy file {where}: the network gives non-finite actions (its weights overflow float32)"
        )


SHIPPED_DIR = Path(__file__).resolve().parent.parent / "data" / "policies"
# Shipped files (see data/policies/README.md): PPO at the paper's budget, the warm start alone
# (0 PPO updates, the same training run), PPO at a longer budget, and the tuned PD gains.
SHIPPED_POLICIES = {"ppo": "ppo_default.npz", "bc": "bc_default.npz", "ppo_long": "ppo_long.npz"}
SHIPPED_PD_GAINS = "pd_default.toml"


def shipped_policy_path(name: str = "ppo") -> Path:
    """A trained policy shipped with the package: ``ppo`` (default), ``bc`` or ``ppo_long``."""
    return SHIPPED_DIR / SHIPPED_POLICIES[name]


def shipped_pd_gains_path() -> Path:
    """The PD gains tuned with ``skydock tune-pd`` on built-in defaults, shipped beside the policies."""
    return SHIPPED_DIR / SHIPPED_PD_GAINS
