"""Control allocation (mixer) with PX4-like sequential desaturation, batched over vehicles.

The allocation matrix ``A`` maps squared rotor speeds ``u = ω²`` (rad²/s²) to the body
wrench ``[T, τ_x, τ_y, τ_z]`` (N, N m; body FLU, z up):

    A[0, i] = k_f                    collective thrust along +z_B
    A[1, i] = k_f y_i                roll torque   (r x f)_x
    A[2, i] = -k_f x_i               pitch torque  (r x f)_y   (FLU: +τ_y pitches the nose down)
    A[3, i] = -spin_i k_m            yaw reaction  (CCW rotor, spin = +1, yaws the body clockwise)

Its Moore-Penrose inverse ``B = A⁺`` (exact inverse for the quad, minimum-norm for the
hexa) gives the unsaturated allocation ``u = B w``. When ``u`` leaves
``[ω_min², ω_max²]`` the wrench is desaturated in priority order (as PX4's
``ControlAllocationSequentialDesaturation``, air-mode for roll/pitch):

1. roll, pitch and thrust are allocated first; if they alone saturate, the collective
   is shifted (up or down, never below zero thrust) to fit them, and only if the spread
   of the roll/pitch demand exceeds the available range is the roll/pitch torque scaled
   down (one common factor, so its direction is kept), followed by a second collective
   shift;
2. yaw is added last and scaled down (never reversed) until the result fits, so thrust
   and roll/pitch are preserved before yaw;
3. the result is clipped to the bounds (only round-off remains at this point).

Each desaturation step uses PX4's gain: with the actuators outside the bounds, the
shift along direction ``d`` that brings each one to its bound is ``k_i``; the applied
gain is ``min(0, min k_i) + max(0, max k_i)``, followed by a second pass at half gain,
which balances saturation at both ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid.vehicles import VehicleParams

__all__ = ["Allocation", "Mixer", "allocation_matrix"]

_EPS = 1e-12


def allocation_matrix(params: VehicleParams) -> np.ndarray:
    """``A`` (4, n_rotors): ``[T, τ_x, τ_y, τ_z] = A @ ω²`` in body FLU axes."""
    pos = params.rotor_pos_B_m
    k_f, k_m = params.k_f_N_per_rad2_s2, params.k_m_Nm_per_rad2_s2
    return np.stack(
        [
            np.full(params.n_rotors, k_f),
            k_f * pos[:, 1],
            -k_f * pos[:, 0],
            -k_m * params.rotor_spin,
        ]
    )


@dataclass(frozen=True)
class Allocation:
    """Result of one allocation, batched: rotor speed commands and the wrench they produce."""

    omega_rad_s: np.ndarray  # (N, n_rotors) within [omega_min, omega_max]
    wrench: np.ndarray  # (N, 4) achieved [T, τ_x, τ_y, τ_z]
    unachieved: np.ndarray  # (N, 4) requested minus achieved wrench
    saturated: np.ndarray  # (N, 4) bool per wrench axis: not achieved (beyond round-off)

    @property
    def any_saturated(self) -> np.ndarray:
        """(N,) bool: some part of the requested wrench was not achieved."""
        out: np.ndarray = np.asarray(self.saturated.any(axis=1))
        return out


def _desat_gain(u: np.ndarray, d: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """PX4's desaturation gain per row: shift along ``d`` that brings saturated actuators to their bounds."""
    valid = np.abs(d) > _EPS
    safe_d = np.where(valid, d, 1.0)
    k_lo = np.where(valid & (u < lo), (lo - u) / safe_d, 0.0)
    k_hi = np.where(valid & (u > hi), (hi - u) / safe_d, 0.0)
    k_min = np.minimum(k_lo.min(axis=1), k_hi.min(axis=1)).clip(max=0.0)
    k_max = np.maximum(k_lo.max(axis=1), k_hi.max(axis=1)).clip(min=0.0)
    out: np.ndarray = k_min + k_max
    return out


def _desaturate(
    u: np.ndarray, d: np.ndarray, lo: float, hi: float, g_lo: np.ndarray | float, g_hi: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Shift ``u`` along ``d`` (PX4: full gain, then half of the residual gain), total gain in [g_lo, g_hi]."""
    g1 = np.clip(_desat_gain(u, d, lo, hi), g_lo, g_hi)
    u = u + g1[:, None] * d
    g2 = np.clip(0.5 * _desat_gain(u, d, lo, hi), np.asarray(g_lo) - g1, np.asarray(g_hi) - g1)
    u = u + g2[:, None] * d
    return u, g1 + g2


class Mixer:
    """Wrench -> rotor speed commands for one airframe, batched over N vehicles."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self.A = allocation_matrix(params)
        self.B = np.linalg.pinv(self.A)  # (n, 4)
        self.u_min = params.omega_min_rad_s**2
        self.u_max = params.omega_max_rad_s**2
        self.A.flags.writeable = False
        self.B.flags.writeable = False
        # Round-off tolerance per wrench axis for the saturation flags.
        w = params.weight_N
        self._tol = 1e-7 * np.array([w, w * params.arm_length_m, w * params.arm_length_m, w * 0.05])

    @property
    def n_rotors(self) -> int:
        return self.params.n_rotors

    def wrench(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """``[T, τ_x, τ_y, τ_z]`` (N, 4) produced by rotor speeds (N, n)."""
        out: np.ndarray = np.square(omega_rad_s) @ self.A.T
        return out

    def allocate(self, thrust_N: np.ndarray, torque_B_N_m: np.ndarray) -> Allocation:
        """Rotor speeds for collective thrust ``(N,)`` and body torque ``(N, 3)``, with desaturation."""
        T = np.asarray(thrust_N, dtype=np.float64).reshape(-1)
        tau = np.asarray(torque_B_N_m, dtype=np.float64).reshape(-1, 3)
        B = self.B
        lo, hi = self.u_min, self.u_max
        d_T = np.broadcast_to(B[:, 0], (T.shape[0], B.shape[0]))
        d_rp = tau[:, 0:1] * B[None, :, 1] + tau[:, 1:2] * B[None, :, 2]
        d_y = tau[:, 2:3] * B[None, :, 3]
        u = T[:, None] * B[None, :, 0] + d_rp
        inf = np.inf
        # 1. roll/pitch/thrust: shift the collective (not below zero thrust), then scale roll/pitch, then shift again.
        # (Skipped when nothing saturates: every gain would be zero.)
        if np.any((u < lo) | (u > hi)):
            u, g_T = _desaturate(u, d_T, lo, hi, -T, inf)
            u, _ = _desaturate(u, d_rp, lo, hi, -1.0, 0.0)
            u, _ = _desaturate(u, d_T, lo, hi, -(T + g_T), inf)
        # 2. yaw last: scaled down (never reversed) to fit.
        u = u + d_y
        if np.any((u < lo) | (u > hi)):
            u, _ = _desaturate(u, d_y, lo, hi, -1.0, 0.0)
        # 3. round-off.
        u = np.clip(u, lo, hi)
        omega = np.sqrt(u)
        w = u @ self.A.T
        miss = np.concatenate([T[:, None], tau], axis=1) - w
        return Allocation(omega_rad_s=omega, wrench=w, unachieved=miss, saturated=np.abs(miss) > self._tol)

    def omega_cmd(self, thrust_N: np.ndarray, torque_B_N_m: np.ndarray) -> np.ndarray:
        """Rotor speed commands (N, n_rotors) in [omega_min, omega_max] (see :meth:`allocate`)."""
        return self.allocate(thrust_N, torque_B_N_m).omega_rad_s
