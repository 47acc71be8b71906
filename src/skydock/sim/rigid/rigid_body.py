"""Batched numpy 6-DoF multirotor integrator: the reference model for tests and for cross-checking MuJoCo.

Frames: world ENU (z up), body FLU (x forward, y left, z up), origin at the centre of
mass. Quaternions are Hamilton, scalar first ``(w, x, y, z)`` as in MuJoCo, and
``q_WB`` rotates body vectors into the world: ``v_W = R(q_WB) v_B``.

Dynamics (the paper's Eq. dynamics, without contact terms)::

    m dv_W/dt     = m g_W + R (f_T,B + f_D,B) + f_ext,W
    J dω_B/dt     = τ_T,B + τ_ext,B - ω_B x (J ω_B)
    dq_WB/dt      = ½ q_WB ⊗ (0, ω_B)
    dω_rotor/dt   = (clip(ω_cmd) - ω_rotor) / τ_m

Stepping at the physics rate ``dt`` (4 ms) in MuJoCo's order (semi-implicit Euler):
rotor speeds first (exact first-order lag over the step), then the accelerations from
the updated rotors, velocities, and positions/attitude from the *new* velocities; the
attitude update is the exact exponential for a constant body rate over the step, and
the quaternion is renormalised every step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from skydock.rotations import (
    quat_conj,
    quat_from_rotmat,
    quat_from_yaw,
    quat_mul,
    quat_normalize,
    quat_to_rotmat,
    quat_to_rpy,
    quat_z_axis,
)
from skydock.sim.rigid.vehicles import VehicleParams, drag_force_B, motor_lag_step, rotor_wrench_B

__all__ = [
    "RigidBodySim",
    "cross3",
    "quat_conj",
    "quat_from_rotmat",
    "quat_from_yaw",
    "quat_integrate_body_rate",
    "quat_mul",
    "quat_normalize",
    "quat_to_rotmat",
    "quat_to_rpy",
    "quat_z_axis",
    "rotate_W_to_B",
]


# --------------------------------------------------------------------------- vectors (quaternions: skydock.rotations)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (``np.cross`` without its overhead)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def quat_integrate_body_rate(q: np.ndarray, omega_B: np.ndarray, dt_s: float) -> np.ndarray:
    """``q ⊗ exp(ω_B dt / 2)``: exact attitude update for a body rate held over ``dt_s``, renormalised."""
    rot = omega_B * dt_s
    angle = np.linalg.norm(rot, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a with its series near zero
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48.0)
    dq = np.concatenate([np.cos(half), k * rot], axis=-1)
    return quat_normalize(quat_mul(q, dq))


def rotate_W_to_B(R_WB: np.ndarray, v_W: np.ndarray) -> np.ndarray:
    """``R_WBᵀ v_W`` for (N, 3, 3) and (N, 3)."""
    out: np.ndarray = np.einsum("nji,nj->ni", R_WB, v_W)
    return out


# --------------------------------------------------------------------------- integrator


class RigidBodySim:
    """N identical multirotors in free flight (no contact), numpy, semi-implicit Euler at ``dt``.

    State (all (N, ...) float arrays, world ENU / body FLU): ``p_W`` (m), ``v_W`` (m/s),
    ``q_WB`` (wxyz), ``omega_B`` (rad/s), ``omega_rotor`` (rad/s, (N, n_rotors)).
    """

    def __init__(self, params: VehicleParams, n: int) -> None:
        self.params = params
        self.n = int(n)
        self.J = np.array(params.inertia_B_kg_m2)
        self.J_inv = np.linalg.inv(self.J)
        self.g_W = np.array([0.0, 0.0, -params.gravity_m_s2])
        self.p_W = np.zeros((self.n, 3))
        self.v_W = np.zeros((self.n, 3))
        self.q_WB = np.tile([1.0, 0.0, 0.0, 0.0], (self.n, 1))
        self.omega_B = np.zeros((self.n, 3))
        self.omega_rotor = np.full((self.n, params.n_rotors), params.omega_hover_rad_s)
        self.t_s = 0.0
        # last accelerations, for inspection
        self.a_W = np.zeros((self.n, 3))
        self.alpha_B = np.zeros((self.n, 3))

    def reset(
        self,
        idx: np.ndarray | slice | None = None,
        *,
        p_W: ArrayLike | None = None,
        v_W: ArrayLike | None = None,
        q_WB: ArrayLike | None = None,
        omega_B: ArrayLike | None = None,
        omega_rotor: ArrayLike | None = None,
    ) -> None:
        """Reset rows ``idx`` (all if None): zeros, level, rotors at hover speed, unless given."""
        sel = slice(None) if idx is None else idx
        self.p_W[sel] = 0.0 if p_W is None else p_W
        self.v_W[sel] = 0.0 if v_W is None else v_W
        self.q_WB[sel] = np.array([1.0, 0.0, 0.0, 0.0]) if q_WB is None else q_WB
        self.omega_B[sel] = 0.0 if omega_B is None else omega_B
        self.omega_rotor[sel] = self.params.omega_hover_rad_s if omega_rotor is None else omega_rotor

    def step(
        self,
        omega_cmd: np.ndarray,
        dt_s: float,
        *,
        f_ext_W: np.ndarray | None = None,
        tau_ext_B: np.ndarray | None = None,
        wind_W: np.ndarray | None = None,
    ) -> None:
        """Advance one physics step with rotor speed commands ``omega_cmd`` (N, n_rotors)."""
        p = self.params
        self.omega_rotor = motor_lag_step(self.omega_rotor, omega_cmd, p, dt_s)
        f_B, tau_B = rotor_wrench_B(p, self.omega_rotor)
        R = quat_to_rotmat(self.q_WB)
        v_air_W = self.v_W if wind_W is None else self.v_W - wind_W
        f_B = f_B + drag_force_B(p, rotate_W_to_B(R, v_air_W))
        f_W = np.einsum("nij,nj->ni", R, f_B)
        if f_ext_W is not None:
            f_W = f_W + f_ext_W
        self.a_W = self.g_W + f_W / p.mass_kg
        if tau_ext_B is not None:
            tau_B = tau_B + tau_ext_B
        Jw = self.omega_B @ self.J.T
        self.alpha_B = (tau_B - cross3(self.omega_B, Jw)) @ self.J_inv.T
        self.v_W = self.v_W + self.a_W * dt_s
        self.omega_B = self.omega_B + self.alpha_B * dt_s
        self.p_W = self.p_W + self.v_W * dt_s
        self.q_WB = quat_integrate_body_rate(self.q_WB, self.omega_B, dt_s)
        self.t_s += dt_s
