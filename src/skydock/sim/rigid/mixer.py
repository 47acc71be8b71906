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

The allocation itself is :func:`skydock.sim.rigid.kernels.mixer_kernel` (numba, per row).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid import kernels as kn
from skydock.sim.rigid.vehicles import VehicleParams

__all__ = ["Allocation", "Mixer", "allocation_matrix"]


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


class Mixer:
    """Wrench -> rotor speed commands for one airframe, batched over N vehicles."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self.A = allocation_matrix(params)
        self.B = np.linalg.pinv(self.A)  # (n, 4)
        self.u_min = params.omega_min_rad_s**2
        self.u_max = params.omega_max_rad_s**2
        self.A_k, self.B_k = self.A.copy(), self.B.copy()  # the kernels' (writable) copies
        self.A.flags.writeable = False
        self.B.flags.writeable = False
        # Round-off tolerance per wrench axis for the saturation flags.
        w = params.weight_N
        self.tol = 1e-7 * np.array([w, w * params.arm_length_m, w * params.arm_length_m, w * 0.05])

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
        n = T.shape[0]
        request = np.empty((n, 4))
        request[:, 0] = T
        request[:, 1:] = np.asarray(torque_B_N_m, dtype=np.float64).reshape(n, 3)
        omega = np.empty((n, self.n_rotors))
        wrench = np.empty((n, 4))
        miss = np.empty((n, 4))
        sat = np.empty((n, 4), dtype=bool)
        kn.mixer_kernel(request, self.A_k, self.B_k, self.u_min, self.u_max, self.tol, omega, wrench, miss, sat)
        return Allocation(omega_rad_s=omega, wrench=wrench, unachieved=miss, saturated=sat)

    def omega_cmd(self, thrust_N: np.ndarray, torque_B_N_m: np.ndarray) -> np.ndarray:
        """Rotor speed commands (N, n_rotors) in [omega_min, omega_max] (see :meth:`allocate`)."""
        return self.allocate(thrust_N, torque_B_N_m).omega_rad_s
