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

import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from skydock.autonomy.observation import OBS_DIM, OBS_NAMES
from skydock.errors import InputFileError
from skydock.runio import write_bytes_atomic

FORMAT = "skydock-mlp-policy"
VERSION = 1
ACTION_NAMES = ("v_rel_x_norm", "v_rel_y_norm", "v_rel_z_norm")


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"tanh": np.tanh, "relu": _relu}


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
        x = np.asarray(obs, dtype=np.float32)
        if self.obs_mean is not None and self.obs_std is not None:
            x = (x - self.obs_mean) / self.obs_std
        f = _ACTIVATIONS[self.activation]
        for W, b in self.weights[:-1]:
            x = f(x @ W + b)
        W, b = self.weights[-1]
        return np.clip(x @ W + b, -1.0, 1.0)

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
        import io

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


def load_policy(path: str | Path, name: str = "ppo") -> MLPPolicy:
    """Load and validate a policy file written by :meth:`MLPPolicy.save`."""
    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"policy file {p} does not exist")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise InputFileError(f"policy file {p} is not a readable skydock policy (.npz): {exc}") from None
    if "meta" not in data:
        raise InputFileError(f"policy file {p} has no 'meta' entry; not a skydock policy")
    try:
        meta = json.loads(bytes(data["meta"].astype(np.uint8)).decode("utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise InputFileError(f"policy file {p} has an unreadable 'meta' entry") from None
    if meta.get("format") != FORMAT:
        raise InputFileError(f"policy file {p} has format {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise InputFileError(f"policy file {p} has version {meta.get('version')!r}, this build reads {VERSION}")
    if tuple(meta.get("obs_names", ())) != OBS_NAMES:
        raise InputFileError(
            f"policy file {p} was trained on observation layout {meta.get('obs_names')}, this build uses {list(OBS_NAMES)}"
        )
    if tuple(meta.get("action_names", ())) != ACTION_NAMES:
        raise InputFileError(
            f"policy file {p} has action layout {meta.get('action_names')}, expected {list(ACTION_NAMES)}"
        )
    n_layers = int(meta.get("layers", 0))
    try:
        weights = [(data[f"W{i}"], data[f"b{i}"]) for i in range(n_layers)]
    except KeyError as exc:
        raise InputFileError(f"policy file {p} is missing array {exc.args[0]}") from None
    _check_shapes(weights, str(p))
    for key in ("obs_mean", "obs_std"):
        if key in data and data[key].shape != (OBS_DIM,):
            raise InputFileError(f"policy file {p}: {key} has shape {data[key].shape}, expected ({OBS_DIM},)")
    if "obs_std" in data and not np.all(data["obs_std"] > 0):
        raise InputFileError(f"policy file {p}: obs_std must be positive")
    for W, b in weights:
        if not (np.isfinite(W).all() and np.isfinite(b).all()):
            raise InputFileError(f"policy file {p} contains non-finite weights")
    return MLPPolicy(
        weights,
        activation=str(meta.get("activation", "tanh")),
        obs_mean=data.get("obs_mean"),
        obs_std=data.get("obs_std"),
        log_std=data.get("log_std"),
        meta=meta,
        name=name,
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
