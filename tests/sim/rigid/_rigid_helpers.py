"""Shared helpers of the rigid-body vehicle and flight-control tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid.config import FlightControlConfig, RigidConfig
from skydock.sim.rigid.flight_control import CascadedController
from skydock.sim.rigid.rigid_body import RigidBodySim
from skydock.sim.rigid.vehicles import VehicleParams, carrier_params, child_params

DT_S = 0.004  # physics step (paper)
CONTROL_DT_S = 0.05  # velocity reference update (20 Hz)
RIGID = RigidConfig()
VEHICLES: dict[str, tuple[VehicleParams, FlightControlConfig]] = {
    "carrier": (carrier_params(RIGID), RIGID.control_carrier),
    "child": (child_params(RIGID), RIGID.control_child),
}


@dataclass
class Trace:
    t_s: np.ndarray  # (steps,)
    p_W: np.ndarray  # (steps, N, 3)
    v_W: np.ndarray
    q_WB: np.ndarray  # (steps, N, 4)
    omega_cmd: np.ndarray  # (steps, N, n_rotors)


def closed_loop(
    params: VehicleParams,
    cfg: FlightControlConfig,
    v_ref_W: np.ndarray,
    duration_s: float,
    *,
    yaw_ref: np.ndarray | float = 0.0,
    f_ext_W: np.ndarray | None = None,
    p_ref_W: np.ndarray | None = None,
    sim: RigidBodySim | None = None,
    ctl: CascadedController | None = None,
) -> Trace:
    """Fly N vehicles with a constant velocity reference (N, 3) in the reference integrator."""
    n = v_ref_W.shape[0]
    sim = sim or RigidBodySim(params, n)
    ctl = ctl or CascadedController(params, cfg, n)
    steps = round(duration_s / DT_S)
    out = Trace(
        t_s=DT_S * np.arange(1, steps + 1),
        p_W=np.empty((steps, n, 3)),
        v_W=np.empty((steps, n, 3)),
        q_WB=np.empty((steps, n, 4)),
        omega_cmd=np.empty((steps, n, params.n_rotors)),
    )
    for k in range(steps):
        w = ctl.update(sim.p_W, sim.v_W, sim.q_WB, sim.omega_B, v_ref_W, yaw_ref, DT_S, p_ref_W=p_ref_W)
        sim.step(w, DT_S, f_ext_W=f_ext_W)
        out.p_W[k], out.v_W[k], out.q_WB[k], out.omega_cmd[k] = sim.p_W, sim.v_W, sim.q_WB, w
    return out


def rise_time_63(t_s: np.ndarray, y: np.ndarray, final: float) -> float:
    """First time the response crosses 63.2 % of ``final`` (linear interpolation between samples)."""
    target = (1.0 - np.exp(-1.0)) * final
    k = int(np.argmax(y >= target))
    assert y[k] >= target, "the response never reached 63 %"
    if k == 0:
        return float(t_s[0])
    y0, y1 = y[k - 1], y[k]
    return float(t_s[k - 1] + (target - y0) / (y1 - y0) * (t_s[k] - t_s[k - 1]))
