"""Cascaded PX4-like multirotor flight control, batched over N vehicles of one airframe.

Frames: world ENU (x east, y north, z up; MuJoCo's convention), body FLU (x forward,
y left, z up). ``q_WB`` is the body-to-world attitude, Hamilton ``(w, x, y, z)``.
``yaw_ref`` is the ENU heading of the body x axis: counter-clockwise from east about +z
(PX4's NED yaw is ``pi/2 - yaw_ENU``). Body rates ``omega_B`` are FLU (+x roll right side
down, +y pitch nose *down*, +z yaw left).

Loops (all run at every physics step, 4 ms; the velocity reference is whatever the
caller holds, 20 Hz in the simulator):

1. position hold (optional): ``v_ref += clip(K_pos (p_ref - p))`` (PX4 MPC_XY_P / MPC_Z_P);
2. velocity PID, world frame: ``a_sp = K_p e_v + ∫ K_i e_v - K_d dv/dt + a_ff``, with the
   D term on the measured (low-passed) acceleration, the horizontal norm limited to
   ``acc_xy_max``, the vertical to ``[-acc_down_max, acc_up_max]``; integrator
   anti-windup as PX4: tracking anti-windup horizontally (the integrated error is
   reduced by ``2/K_p`` times the part of the setpoint removed by the limits), stopped
   vertical integration while the vertical command is saturated in the error's direction,
   and a clamp;
3. thrust vector ``F_W = m (a_sp + g e_z)``, tilt limited to ``tilt_max``; desired body z
   axis ``F_W/|F_W|`` and heading ``yaw_ref`` give the attitude setpoint (PX4
   ``bodyzToAttitude``); collective thrust is ``F_W`` projected on the *current* body z
   axis, so a lagging attitude does not make the vehicle climb or sink;
4. attitude P controller on the quaternion error, PX4 style: the reduced (tilt-only)
   rotation is corrected first and the yaw error is weighted by ``yaw_weight``;
   ``ω_sp = K_att · 2 sign(q_e,w) q_e,xyz``, limited per axis;
5. rate PID in angular-acceleration units with D on the measured (low-passed) angular
   acceleration and PX4's integrator (error-dependent I factor, frozen in the direction
   the mixer saturated, clamp): ``τ_B = J α_sp + ω x Jω``;
6. mixer (:class:`~skydock.sim.rigid.mixer.Mixer`) -> rotor speed commands.

The controller knows the vehicle's nominal mass and inertia (PX4 knows its hover
thrust); model error is taken up by the integrators.

The arithmetic is in :mod:`~skydock.sim.rigid.kernels` (numba, one loop over the rows
with scalar code); this module packs gains and state for it and keeps the batched API.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid import kernels as kn
from skydock.sim.rigid.config import FlightControlConfig
from skydock.sim.rigid.mixer import Allocation, Mixer
from skydock.sim.rigid.vehicles import VehicleParams

__all__ = ["CascadedController", "ControlDebug", "attitude_from_thrust", "attitude_rate_setpoint"]


def _lpf_alpha(cutoff_hz: float, dt_s: float) -> float:
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def attitude_from_thrust(body_z_W: np.ndarray, yaw_rad: np.ndarray | float) -> np.ndarray:
    """Attitude ``q_WB`` (N, 4) whose z axis is ``body_z_W`` (unit, (N, 3)) and whose heading is ``yaw_rad``.

    PX4's ``bodyzToAttitude`` in ENU/FLU: ``x_B = y_C x z_B`` (normalised) with
    ``y_C = (-sin ψ, cos ψ, 0)``, ``y_B = z_B x x_B``. In closed form this is
    ``q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)`` where ``(a, b, c) = R_z(-ψ) z_B`` and
    ``θ = atan2(a, c)``, ``φ = atan2(-b, sqrt(a² + c²))``.
    """
    z = kn.rows(body_z_W, -1, 3)
    out = np.empty((z.shape[0], 4))
    kn.attitude_from_thrust_kernel(z, kn.rows(yaw_rad, z.shape[0]), out)
    return out


def attitude_rate_setpoint(
    q_WB: np.ndarray,
    q_sp_WB: np.ndarray,
    gain_rp: float,
    gain_yaw: float,
    yaw_weight: float,
    *,
    body_z_W: np.ndarray | None = None,
    body_z_sp_W: np.ndarray | None = None,
) -> np.ndarray:
    """PX4 ``AttitudeControl::update``: body-rate setpoint (N, 3) from the quaternion error, before limits.

    The reduced (tilt-only) rotation between the body z axes is corrected first, the yaw
    error is weighted by ``yaw_weight``; ``ω_sp = K · 2 sign(q_e,w) q_e,xyz`` (yaw gain
    divided by the weight, so a pure yaw error gets ``gain_yaw``). ``body_z_W`` /
    ``body_z_sp_W`` are the z axes of ``q_WB`` / ``q_sp_WB`` if already known.
    """
    q = kn.rows(q_WB, -1, 4)
    n = q.shape[0]
    q_sp = kn.rows(q_sp_WB, n, 4)
    e_z = kn.rows(body_z_W, n, 3) if body_z_W is not None else np.zeros((n, 3))
    e_z_sp = kn.rows(body_z_sp_W, n, 3) if body_z_sp_W is not None else np.zeros((n, 3))
    out = np.empty((n, 3))
    kn.attitude_rate_setpoint_kernel(
        q,
        q_sp,
        e_z,
        e_z_sp,
        body_z_W is not None,
        body_z_sp_W is not None,
        float(gain_rp),
        float(gain_yaw),
        float(yaw_weight),
        out,
    )
    return out


@dataclass
class ControlDebug:
    """Intermediate signals of the last :meth:`CascadedController.update` (for logging and tests)."""

    v_ref_W: np.ndarray  # (N, 3) velocity reference actually tracked (after position hold)
    a_sp_W: np.ndarray  # (N, 3) acceleration setpoint after limits
    thrust_sp_W: np.ndarray  # (N, 3) thrust vector setpoint, N
    thrust_N: np.ndarray  # (N,) collective thrust command
    q_sp_WB: np.ndarray  # (N, 4) attitude setpoint
    rate_sp_B: np.ndarray  # (N, 3) body-rate setpoint, rad/s
    alpha_sp_B: np.ndarray  # (N, 3) angular-acceleration setpoint, rad/s^2
    torque_sp_B: np.ndarray  # (N, 3) torque command, N m
    allocation: Allocation


def nominal_row_gains(cfg: FlightControlConfig) -> np.ndarray:
    """The per-row gains of the config (``kernels.R_*`` layout): velocity P (x, y, z) in 1/s, velocity I
    (x, y, z) in 1/s^2, roll/pitch attitude P in 1/s."""
    c = cfg
    return np.array([c.vel_p_xy, c.vel_p_xy, c.vel_p_z, c.vel_i_xy, c.vel_i_xy, c.vel_i_z, c.att_p_rp])


def controller_gains(params: VehicleParams, cfg: FlightControlConfig, mixer: Mixer) -> np.ndarray:
    """The gains and limits of one airframe as the kernels' float64 vector (``kernels.G_*`` layout)."""
    c = cfg
    G = np.zeros(kn.N_GAINS)
    G[kn.G_VEL_P : kn.G_VEL_P + 3] = (c.vel_p_xy, c.vel_p_xy, c.vel_p_z)
    G[kn.G_VEL_I : kn.G_VEL_I + 3] = (c.vel_i_xy, c.vel_i_xy, c.vel_i_z)
    G[kn.G_VEL_D : kn.G_VEL_D + 3] = (c.vel_d_xy, c.vel_d_xy, c.vel_d_z)
    G[kn.G_VEL_INT_LIM : kn.G_VEL_INT_LIM + 3] = (c.vel_int_lim_xy_m_s2, c.vel_int_lim_xy_m_s2, c.vel_int_lim_z_m_s2)
    G[kn.G_POS_P : kn.G_POS_P + 3] = (c.pos_p_xy, c.pos_p_xy, c.pos_p_z)
    G[kn.G_RATE_P : kn.G_RATE_P + 3] = (c.rate_p_rp, c.rate_p_rp, c.rate_p_yaw)
    G[kn.G_RATE_I : kn.G_RATE_I + 3] = (c.rate_i_rp, c.rate_i_rp, c.rate_i_yaw)
    G[kn.G_RATE_D : kn.G_RATE_D + 3] = (c.rate_d_rp, c.rate_d_rp, c.rate_d_yaw)
    G[kn.G_RATE_MAX : kn.G_RATE_MAX + 3] = np.deg2rad([c.rate_max_rp_deg_s, c.rate_max_rp_deg_s, c.rate_max_yaw_deg_s])
    G[kn.G_TAN_TILT] = math.tan(math.radians(c.tilt_max_deg))
    G[kn.G_MASS] = params.mass_kg
    G[kn.G_GRAVITY] = params.gravity_m_s2
    G[kn.G_VEL_MAX_XY] = c.vel_max_xy_m_s
    G[kn.G_VEL_MAX_Z] = c.vel_max_z_m_s
    G[kn.G_ACC_XY] = c.acc_xy_max_m_s2
    G[kn.G_ACC_DOWN] = c.acc_down_max_m_s2
    G[kn.G_ACC_UP] = c.acc_up_max_m_s2
    G[kn.G_ATT_RP] = c.att_p_rp
    G[kn.G_ATT_YAW] = c.att_p_yaw
    G[kn.G_YAW_W] = c.yaw_weight
    G[kn.G_RATE_INT_LIM] = c.rate_int_lim_rad_s2
    G[kn.G_U_MIN] = mixer.u_min
    G[kn.G_U_MAX] = mixer.u_max
    G[kn.G_TOL : kn.G_TOL + 4] = mixer.tol
    return G


class CascadedController:
    """PX4-like cascaded controller for N vehicles with the same parameters.

    ``update(p_W, v_W, q_WB, omega_B, v_ref_W, yaw_ref, dt)`` returns rotor speed
    commands ``(N, n_rotors)`` in rad/s within ``[omega_min, omega_max]``.

    The velocity-loop P and I gains are per row (``row_gains``, (N, ``kernels.N_ROW_GAINS``),
    initially the config's; :meth:`scale_velocity_loop` changes them), everything else is
    the airframe's. State (integrators, filters, last inputs, saturation flags) lives in ``state``
    (N, ``kernels.N_STATE``) and ``flags`` (N, ``kernels.N_FLAGS``); ``vel_int``,
    ``rate_int``, ``v_prev``, ``acc_f``, ``omega_prev``, ``alpha_f``, ``fresh``,
    ``sat_pos`` and ``sat_neg`` are views into them (modify in place).
    """

    def __init__(self, params: VehicleParams, cfg: FlightControlConfig, n: int) -> None:
        self.params = params
        self.cfg = cfg
        self.n = int(n)
        self.mixer = Mixer(params)
        self.J = np.array(params.inertia_B_kg_m2)
        self.mass_kg = params.mass_kg
        self.g = params.gravity_m_s2
        self.gains = controller_gains(params, cfg, self.mixer)
        n, nr = self.n, params.n_rotors
        self.row_gains = np.tile(nominal_row_gains(cfg), (n, 1))
        # state
        self.state = np.zeros((n, kn.N_STATE))
        self.flags = np.zeros((n, kn.N_FLAGS), dtype=bool)
        self.vel_int = self.state[:, kn.S_VEL_INT : kn.S_VEL_INT + 3]
        self.rate_int = self.state[:, kn.S_RATE_INT : kn.S_RATE_INT + 3]
        self.v_prev = self.state[:, kn.S_V_PREV : kn.S_V_PREV + 3]
        self.acc_f = self.state[:, kn.S_ACC_F : kn.S_ACC_F + 3]
        self.omega_prev = self.state[:, kn.S_W_PREV : kn.S_W_PREV + 3]
        self.alpha_f = self.state[:, kn.S_ALPHA_F : kn.S_ALPHA_F + 3]
        self.fresh = self.flags[:, kn.F_FRESH]
        self.sat_pos = self.flags[:, kn.F_SAT_POS : kn.F_SAT_POS + 4]  # mixer could not give more of [T, τx, τy, τz]
        self.sat_neg = self.flags[:, kn.F_SAT_NEG : kn.F_SAT_NEG + 4]
        self.fresh[:] = True
        # outputs of the last update
        self._debug = np.zeros((n, kn.N_DEBUG))
        self._omega = np.zeros((n, nr))
        self._wrench = np.zeros((n, 4))
        self._miss = np.zeros((n, 4))
        self._sat = np.zeros((n, 4), dtype=bool)
        self._zeros3 = np.zeros((n, 3))
        self._zeros2 = np.zeros((n, 2))
        self.updates = 0  # number of updates so far (the world's fused kernel counts its own)

    @property
    def n_rotors(self) -> int:
        return self.params.n_rotors

    def reset(self, idx: np.ndarray | slice | None = None) -> None:
        """Clear integrators, filters and saturation flags of rows ``idx`` (all if None; index or bool mask)."""
        sel = slice(None) if idx is None else idx
        self.state[sel] = 0.0
        self.flags[sel] = False
        self.fresh[sel] = True

    def scale_velocity_loop(self, idx: np.ndarray | slice, k_xy: np.ndarray | float, k_z: np.ndarray | float) -> None:
        """Velocity loop of rows ``idx`` time-scaled by ``k`` per axis group: P = k P_nominal, I = k^2 I_nominal.

        Scaling P by k and I by k^2 keeps the PI loop's damping (``P / (2 sqrt(I))`` around an
        ideal inner loop) and makes its step response about k times faster. A horizontal loop
        made faster than nominal (``k_xy > 1``) also gets its roll/pitch attitude P scaled by
        ``k_xy``: the attitude loop must stay ~2.5x faster than the velocity loop, else the
        horizontal response overshoots (24 % at k = 1.9 with the nominal attitude gain).
        """
        nom = nominal_row_gains(self.cfg)
        kx = np.asarray(k_xy, dtype=np.float64).reshape(-1, 1)
        kz = np.asarray(k_z, dtype=np.float64).reshape(-1)
        g = self.row_gains
        g[idx, kn.R_VEL_P : kn.R_VEL_P + 2] = kx * nom[kn.R_VEL_P : kn.R_VEL_P + 2]
        g[idx, kn.R_VEL_P + 2] = kz * nom[kn.R_VEL_P + 2]
        g[idx, kn.R_VEL_I : kn.R_VEL_I + 2] = kx * kx * nom[kn.R_VEL_I : kn.R_VEL_I + 2]
        g[idx, kn.R_VEL_I + 2] = kz * kz * nom[kn.R_VEL_I + 2]
        g[idx, kn.R_ATT_RP] = np.maximum(kx[:, 0], 1.0) * nom[kn.R_ATT_RP]

    def hover_omega(self) -> np.ndarray:
        """Rotor speeds (N, n_rotors) of exact hover."""
        return np.full((self.n, self.n_rotors), self.params.omega_hover_rad_s)

    def kernel_args(self, dt: float, rows: slice | None = None) -> tuple[object, ...]:
        """The controller's arguments of the kernels (gains, inertia, mixer, state, outputs, filter constants).

        ``rows``: the per-row arrays as views of those rows only (a shard of a world).
        """
        c = self.cfg
        r = slice(None) if rows is None else rows
        return (
            self.gains,
            self.row_gains[r],
            self.J,
            self.mixer.A_k,
            self.mixer.B_k,
            self.state[r],
            self.flags[r],
            self._debug[r],
            self._omega[r],
            self._wrench[r],
            self._miss[r],
            self._sat[r],
            _lpf_alpha(c.vel_d_cutoff_hz, dt),
            _lpf_alpha(c.rate_d_cutoff_hz, dt),
        )

    def update(
        self,
        p_W: np.ndarray,
        v_W: np.ndarray,
        q_WB: np.ndarray,
        omega_B: np.ndarray,
        v_ref_W: np.ndarray,
        yaw_ref: np.ndarray | float,
        dt: float,
        *,
        p_ref_W: np.ndarray | None = None,
        a_ff_W: np.ndarray | None = None,
        att_offset: np.ndarray | None = None,
    ) -> np.ndarray:
        """One control step; returns rotor speed commands (N, n_rotors), rad/s.

        ``p_ref_W`` (N, 3) switches on position hold: the position P term is added to
        ``v_ref_W`` (which then acts as a velocity feed-forward). ``a_ff_W`` is an
        optional acceleration feed-forward (m/s^2). ``att_offset`` (N, 2) adds roll and
        pitch (ZYX, rad) to the attitude setpoint (the thrust-vector direction it came from
        is overridden; the collective still projects the thrust vector on the current body z).
        """
        n = self.n
        dt = float(dt)
        G, RG, J, A, B, st, fl, dbg, om, wr, mi, sa, a_v, a_w = self.kernel_args(dt)
        kn.controller_kernel(
            kn.rows(p_W, n, 3),
            kn.rows(v_W, n, 3),
            kn.rows(q_WB, n, 4),
            kn.rows(omega_B, n, 3),
            kn.rows(v_ref_W, n, 3),
            kn.rows(yaw_ref, n),
            self._zeros3 if p_ref_W is None else kn.rows(p_ref_W, n, 3),
            self._zeros3 if a_ff_W is None else kn.rows(a_ff_W, n, 3),
            self._zeros2 if att_offset is None else kn.rows(att_offset, n, 2),
            p_ref_W is not None,
            a_ff_W is not None,
            att_offset is not None,
            dt,
            a_v,
            a_w,
            G,
            RG,
            J,
            A,
            B,
            st,
            fl,
            dbg,
            om,
            wr,
            mi,
            sa,
        )
        self.updates += 1
        return self._omega.copy()

    @property
    def debug(self) -> ControlDebug | None:
        """Intermediate signals of the last update (copies), None before the first."""
        if self.updates == 0:
            return None
        d = self._debug

        def cols(k: int, m: int) -> np.ndarray:
            return d[:, k : k + m].copy()

        return ControlDebug(
            v_ref_W=cols(kn.D_V_REF, 3),
            a_sp_W=cols(kn.D_A_SP, 3),
            thrust_sp_W=cols(kn.D_F_SP, 3),
            thrust_N=d[:, kn.D_THRUST].copy(),
            q_sp_WB=cols(kn.D_Q_SP, 4),
            rate_sp_B=cols(kn.D_RATE_SP, 3),
            alpha_sp_B=cols(kn.D_ALPHA_SP, 3),
            torque_sp_B=cols(kn.D_TORQUE, 3),
            allocation=Allocation(
                omega_rad_s=self._omega.copy(),
                wrench=self._wrench.copy(),
                unachieved=self._miss.copy(),
                saturated=self._sat.copy(),
            ),
        )
