"""The learned policy on ONNX Runtime, and the choice of runtime for a policy file.

:class:`OnnxPolicy` runs a model written by ``skydock export --onnx``
(:mod:`skydock.learning.onnx_export`) with the interface of
:class:`~skydock.controllers.policy.MLPPolicy`: ``act(obs (N, 12)) -> (N, 3)`` float32 in
[-1, 1], any batch size. Any model with one float32 input ``obs`` of shape ``[N, 12]`` (``N``
dynamic) and one float32 output ``action`` of shape ``[N, 3]`` is accepted.

The session uses one intra-op thread, one inter-op thread and sequential execution
(skydock's choice): companion computers have few cores that the flight stack, the camera and
the vision detector share, the policy is a 12-64-64-3 MLP whose batch-1 step is a few tens of
microseconds, and a thread pool would only add wake-up latency and jitter. Rows do not depend
on the batch they run in (measured: batches of 1, 7, 64 and 1000 give bit-identical rows).

:func:`load_runtime_policy` picks the runtime from the file's suffix and ``runtime``. onnxruntime
(and onnx, for the numpy fallback) are imported inside the functions that need them, so
importing :mod:`skydock.controllers` stays light.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import numpy as np

from skydock.autonomy.observation import OBS_DIM
from skydock.controllers.base import Controller
from skydock.controllers.policy import ACTION_NAMES, MAX_POLICY_BYTES, MLPPolicy, load_policy
from skydock.errors import InputFileError, SkydockError
from skydock.runio import check_input_file

INPUT_NAME = "obs"
OUTPUT_NAME = "action"
ACTION_DIM = len(ACTION_NAMES)
RUNTIMES = ("auto", "onnx", "numpy")
Runtime = Literal["auto", "onnx", "numpy"]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__


def _import_onnxruntime() -> Any:
    """The onnxruntime module, or a :class:`SkydockError` saying it is not installed."""
    try:
        import onnxruntime
    except ImportError as exc:
        raise SkydockError(
            f"onnxruntime cannot be imported ({_first_line(exc)}); install it or use runtime 'numpy'"
        ) from None
    return onnxruntime


def _read_model_bytes(p: Path) -> bytes:
    check_input_file(p, "ONNX model")
    size = p.stat().st_size
    if size > MAX_POLICY_BYTES:
        raise InputFileError(f"ONNX model {p} is {size} bytes; a policy model is at most {MAX_POLICY_BYTES} bytes")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise InputFileError(f"ONNX model {p} cannot be read ({exc.strerror or exc})") from None


def _dims(shape: Any) -> list[Any]:
    return list(shape) if isinstance(shape, (list, tuple)) else []


def _shape_text(shape: list[Any]) -> str:
    """``['N', 11]`` -> ``[N, 11]`` (a dynamic dimension by its name, ``?`` without one)."""
    return "[" + ", ".join("?" if d is None else str(d) for d in shape) + "]"


def _check_io(where: str, arg: Any, dim: int, kind: str) -> None:
    """One input or output: the expected name, float32, shape ``[N (dynamic), dim]``."""
    name = INPUT_NAME if kind == "input" else OUTPUT_NAME
    if arg.name != name:
        raise InputFileError(f"ONNX model {where}: {kind} is named {arg.name!r}, expected {name!r}")
    if arg.type != "tensor(float)":
        raise InputFileError(f"ONNX model {where}: {kind} {name!r} is {arg.type}, expected tensor(float) (float32)")
    shape = _dims(arg.shape)
    if len(shape) != 2 or shape[1] != dim:
        raise InputFileError(f"ONNX model {where}: {kind} {name!r} has shape {_shape_text(shape)}, expected [N, {dim}]")
    if isinstance(shape[0], int):
        raise InputFileError(
            f"ONNX model {where}: {kind} {name!r} has a fixed batch of {shape[0]}; skydock needs a dynamic batch [N, {dim}]"
        )


class OnnxPolicy:
    """A policy model on ONNX Runtime: observation (N, 12) -> action (N, 3) in [-1, 1], float32.

    ``path``: the ``.onnx`` file (or ``model_bytes``, with ``path`` only naming it in errors).
    ``.meta`` is the policy file's meta carried in the model (``{}`` without one), ``.metadata``
    every ``metadata_props`` entry. A missing file, a file that is not an ONNX model or one with
    other input/output names, types or dimensions raises :class:`~skydock.errors.InputFileError`.
    """

    def __init__(self, path: str | Path, name: str | None = None, model_bytes: bytes | None = None) -> None:
        self.path = Path(path)
        ort = _import_onnxruntime()
        blob = _read_model_bytes(self.path) if model_bytes is None else model_bytes
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.log_severity_level = 3  # errors only: a bad file is reported below in one line
        try:
            self.session = ort.InferenceSession(blob, sess_options=so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # InvalidProtobuf, Fail, InvalidGraph, NotImplemented, ...
            raise InputFileError(f"ONNX model {self.path} is not a readable ONNX model: {_first_line(exc)}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            raise InputFileError(
                f"ONNX model {self.path} has {len(inputs)} input(s) and {len(outputs)} output(s); "
                f"expected one input {INPUT_NAME!r} and one output {OUTPUT_NAME!r}"
            )
        _check_io(str(self.path), inputs[0], OBS_DIM, "input")
        _check_io(str(self.path), outputs[0], ACTION_DIM, "output")
        self.metadata: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map)
        try:
            meta = json.loads(self.metadata.get("policy_meta", "{}"))
        except ValueError:
            meta = {}
        self.meta: dict[str, Any] = meta if isinstance(meta, dict) else {}
        self.name = name or self.metadata.get("policy_name") or "ppo"
        self._outputs = [OUTPUT_NAME]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action means (N, 3) float32 for observations (N, 12); any N (including 0)."""
        x = np.ascontiguousarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != OBS_DIM:
            raise ValueError(f"observations must have shape (N, {OBS_DIM}), got {x.shape}")
        if x.shape[0] == 0:
            return np.zeros((0, ACTION_DIM), dtype=np.float32)
        out: np.ndarray = self.session.run(self._outputs, {INPUT_NAME: x})[0]
        return out

    def __repr__(self) -> str:
        return f"OnnxPolicy({str(self.path)!r}, name={self.name!r})"


# Operations of a graph that skydock export writes (and the numpy fallback can run).
_EXPORT_OPS = frozenset({"Sub", "Div", "MatMul", "Add", "Tanh", "Relu", "Clip"})


def policy_from_onnx(path: str | Path, name: str | None = None) -> MLPPolicy:
    """The numpy :class:`MLPPolicy` of a model written by ``skydock export`` (needs the ``onnx`` package).

    Reads the initializers ``W0, b0, ...`` (and ``obs_mean`` / ``obs_std``) and the activation from
    the metadata; a model with other operations cannot run on numpy and is refused.
    """
    p = Path(path)
    blob = _read_model_bytes(p)
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as exc:
        raise SkydockError(
            f"ONNX model {p}: neither onnxruntime nor onnx can be imported ({_first_line(exc)}); "
            "install onnxruntime, or run the policy's .npz file on numpy"
        ) from None
    try:
        model = onnx.load_model_from_string(blob)
    except Exception as exc:
        raise InputFileError(f"ONNX model {p} is not a readable ONNX model: {_first_line(exc)}") from None
    graph = model.graph
    ops = {n.op_type for n in graph.node}
    if not graph.node or not ops <= _EXPORT_OPS:
        raise InputFileError(
            f"ONNX model {p} was not written by skydock export (operations {sorted(ops)}); it needs onnxruntime"
        )
    props = {m.key: m.value for m in model.metadata_props}
    inits = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
    weights: list[tuple[np.ndarray, np.ndarray]] = []
    while f"W{len(weights)}" in inits and f"b{len(weights)}" in inits:
        i = len(weights)
        weights.append((inits[f"W{i}"], inits[f"b{i}"]))
    if not weights:
        raise InputFileError(f"ONNX model {p} holds no weights W0, b0 (not written by skydock export)")
    activation = props.get("activation", "tanh")
    try:
        meta = json.loads(props.get("policy_meta", "{}"))
    except ValueError:
        meta = {}
    try:
        return MLPPolicy(
            weights,
            activation=activation,
            obs_mean=inits.get("obs_mean"),
            obs_std=inits.get("obs_std"),
            meta=meta if isinstance(meta, dict) else {},
            name=name or props.get("policy_name") or "ppo",
        )
    except (ValueError, InputFileError) as exc:
        raise InputFileError(f"ONNX model {p}: {_first_line(exc)}") from None


def _onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def load_runtime_policy(path: str | Path, runtime: str = "auto", name: str | None = None) -> Controller:
    """A policy file on the runtime asked for: ``auto``, ``onnx`` or ``numpy``.

    * ``.onnx``: ONNX Runtime (:class:`OnnxPolicy`); with ``numpy``, or ``auto`` when onnxruntime
      cannot be imported, the model's weights on numpy (:func:`policy_from_onnx`, needs ``onnx``).
    * ``.npz``: numpy (:func:`~skydock.controllers.policy.load_policy`); with ``onnx``, the policy is
      converted in memory (:func:`skydock.learning.onnx_export.policy_to_onnx`) and run on ONNX Runtime.

    Any other suffix, an unknown runtime or a missing runtime raises a :class:`SkydockError`.
    """
    p = Path(path)
    if runtime not in RUNTIMES:
        raise SkydockError(f"unknown policy runtime {runtime!r}; choose from {', '.join(RUNTIMES)}")
    suffix = p.suffix.lower()
    if suffix == ".onnx":
        if runtime == "numpy" or (runtime == "auto" and not _onnxruntime_available()):
            return policy_from_onnx(p, name=name)
        return OnnxPolicy(p, name=name)
    if suffix == ".npz":
        policy = load_policy(p, name=name or "ppo")
        if runtime != "onnx":
            return policy
        _import_onnxruntime()
        try:
            from skydock.learning.onnx_export import policy_to_onnx
        except ImportError as exc:
            raise SkydockError(
                f"policy file {p}: runtime 'onnx' converts it with the onnx package, which cannot be imported "
                f"({_first_line(exc)}); export it with skydock export --onnx elsewhere"
            ) from None

        return OnnxPolicy(p, name=policy.name, model_bytes=policy_to_onnx(policy).SerializeToString())
    raise InputFileError(f"policy file {p} has suffix {p.suffix or '(none)'!r}; expected .onnx or .npz")
