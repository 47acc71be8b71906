"""The recorded history of one simulated mission (:class:`MissionTrace`), saved as ``.npz``.

A trace is what a simulated mission leaves behind, in the simulator's frame: the inputs of
the field-style ULog writer (:mod:`skydock.mission.ulog_export`) and of the video renderer
(:mod:`skydock.mission.render`). Nothing downstream reads the simulator's private state.

Frames and units: world ENU, z up, metres, with the origin on the ground below the
carrier's start position (the mission's geodetic origin, ``mission.origin_*``); bodies
FLU; quaternions ``wxyz`` body -> world. Rows are samples at the control rate (20 Hz by
default), ``t_s`` seconds since the mission start (the carrier at rest on the ground).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from skydock.errors import InputFileError

VEHICLES = ("carrier", "child")


@dataclass
class VehicleTrace:
    """One vehicle's samples (T rows); every array has T rows."""

    p_W_m: np.ndarray  # (T, 3) centre of mass, ENU
    v_W_m_s: np.ndarray  # (T, 3) velocity, ENU
    quat_wxyz: np.ndarray  # (T, 4) attitude, body FLU -> world ENU
    omega_B_rad_s: np.ndarray  # (T, 3) body rates, FLU
    motor_thrust_frac: np.ndarray  # (T, n_rotors) each rotor's thrust / its maximum thrust, 0..1
    armed: np.ndarray  # (T,) bool: motors armed (False: rotors stopped)
    range_m: np.ndarray  # (T,) range-sensor reading (child: downward; carrier: upward from the deck centre)
    range_valid: np.ndarray  # (T,) bool: the reading is a valid return
    phase: np.ndarray  # (T,) uint8 :class:`skydock.autonomy.mission.Phase` value of this vehicle's state machine
    range_orientation: str = "down"  # "down" or "up"
    rtk_p_W_m: np.ndarray | None = None  # (T, 3) the vehicle's RTK position fix (noisy), ENU; None: use p_W_m

    def __len__(self) -> int:
        return int(self.p_W_m.shape[0])


@dataclass
class PhaseTransition:
    """A logged state-machine transition."""

    t_s: float
    vehicle: str  # "carrier" or "child"
    src: str  # phase name before
    dst: str  # phase name after
    reason: str


@dataclass
class MissionTrace:
    """Both vehicles of one mission plus its events (see the module docstring for frames)."""

    t_s: np.ndarray  # (T,) seconds since the mission start
    carrier: VehicleTrace
    child: VehicleTrace
    transitions: list[PhaseTransition] = field(default_factory=list)
    # supervisor signals of the child/carrier pair, (T,) bool each: gate authorised, q_C, q_M, q_dock, link up
    flags: dict[str, np.ndarray] = field(default_factory=dict)
    qpos: np.ndarray | None = None  # (T, 14) MuJoCo qpos of the pair [carrier pos, quat, child pos, quat], ENU
    meta: dict[str, Any] = field(default_factory=dict)  # scenario, seed, trial, origin lat/lon/alt, utc_start_us, ...

    def vehicle(self, name: str) -> VehicleTrace:
        if name not in VEHICLES:
            raise ValueError(f"unknown vehicle {name!r}; expected one of {VEHICLES}")
        return self.carrier if name == "carrier" else self.child

    # ------------------------------------------------------------------ persistence

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` (atomic)."""
        from skydock.runio import write_bytes_atomic

        arrays: dict[str, Any] = {"t_s": self.t_s}
        for name in VEHICLES:
            v = self.vehicle(name)
            for f in fields(v):
                val = getattr(v, f.name)
                if isinstance(val, np.ndarray):
                    arrays[f"{name}/{f.name}"] = val
            arrays[f"{name}/range_orientation"] = np.array(v.range_orientation)
        for k, arr in self.flags.items():
            arrays[f"flags/{k}"] = arr
        if self.qpos is not None:
            arrays["qpos"] = self.qpos
        arrays["transitions"] = np.array(json.dumps([t.__dict__ for t in self.transitions]))
        arrays["meta"] = np.array(json.dumps(self.meta))
        import io

        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return write_bytes_atomic(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> MissionTrace:
        """Read a trace written by :meth:`save`; a missing or malformed file is an :class:`InputFileError`."""
        p = Path(path)
        if not p.is_file():
            raise InputFileError(f"mission trace {p}: no such file")
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # zip/npz errors come in many types
            raise InputFileError(f"mission trace {p}: not a readable .npz ({exc.__class__.__name__})") from None
        try:
            vehicles = {}
            for name in VEHICLES:
                kw: dict[str, Any] = {}
                for f in fields(VehicleTrace):
                    key = f"{name}/{f.name}"
                    if key in data:
                        kw[f.name] = str(data[key]) if f.name == "range_orientation" else data[key]
                vehicles[name] = VehicleTrace(**kw)
            trace = cls(
                t_s=data["t_s"],
                carrier=vehicles["carrier"],
                child=vehicles["child"],
                transitions=[PhaseTransition(**t) for t in json.loads(str(data["transitions"]))],
                flags={k.split("/", 1)[1]: v for k, v in data.items() if k.startswith("flags/")},
                qpos=data.get("qpos"),
                meta=json.loads(str(data["meta"])),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputFileError(f"mission trace {p}: missing or malformed entry ({exc})") from None
        trace.check()
        return trace

    def check(self) -> None:
        """Shapes agree; raise :class:`InputFileError` naming the first array that does not."""
        n = self.t_s.shape[0]
        for name in VEHICLES:
            v = self.vehicle(name)
            for f in fields(v):
                val = getattr(v, f.name)
                if isinstance(val, np.ndarray) and val.shape[0] != n:
                    raise InputFileError(f"mission trace: {name}.{f.name} has {val.shape[0]} rows, t_s has {n}")
        for k, arr in self.flags.items():
            if np.shape(arr)[:1] != (n,):
                raise InputFileError(f"mission trace: flags.{k} has shape {np.shape(arr)}, expected ({n},)")
        if self.qpos is not None and self.qpos.shape != (n, 14):
            raise InputFileError(f"mission trace: qpos has shape {self.qpos.shape}, expected ({n}, 14)")
