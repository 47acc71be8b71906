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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skydock.sim.rigid.config import FlightControlConfig
from skydock.sim.rigid.mixer import Allocation, Mixer
from skydock.sim.rigid.rigid_body import cross3, quat_conj, quat_mul, quat_z_axis
from skydock.sim.rigid.vehicles import VehicleParams

__all__ = ["CascadedController", "ControlDebug", "attitude_from_thrust", "attitude_rate_setpoint"]


def _lpf_alpha(cutoff_hz: float, dt_s: float) -> float:
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def attitude_from_thrust(body_z_W: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Attitude ``q_WB`` (N, 4) whose z axis is ``body_z_W`` (unit, (N, 3)) and whose heading is ``yaw_rad``.

    PX4's ``bodyzToAttitude`` in ENU/FLU: ``x_B = y_C x z_B`` (normalised) with
    ``y_C = (-sin ψ, cos ψ, 0)``, ``y_B = z_B x x_B``. In closed form this is
    ``q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)`` where ``(a, b, c) = R_z(-ψ) z_B`` and
    ``θ = atan2(a, c)``, ``φ = atan2(-b, sqrt(a² + c²))``.
    """
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    cy, sy = np.cos(yaw), np.sin(yaw)
    zx, zy, zz = body_z_W[:, 0], body_z_W[:, 1], body_z_W[:, 2]
    a = cy * zx + sy * zy
    b = -sy * zx + cy * zy
    c = zz
    theta = np.arctan2(a, c)
    phi = np.arctan2(-b, np.sqrt(a * a + c * c))
    ch, sh = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    ct, st = np.cos(0.5 * theta), np.sin(0.5 * theta)
    cp, sp = np.cos(0.5 * phi), np.sin(0.5 * phi)
    r0, r1, r2, r3 = ct * cp, ct * sp, st * cp, -st * sp  # q_y(θ) ⊗ q_x(φ)
    return np.stack([ch * r0 - sh * r3, ch * r1 - sh * r2, ch * r2 + sh * r1, ch * r3 + sh * r0], axis=-1)


def _quat_between(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Shortest rotation (N, 4) taking unit vectors ``src`` to ``dst`` (PX4 ``Quaternion(src, dst)``)."""
    cr = cross3(src, dst)
    dt = np.sum(src * dst, axis=-1)
    w = dt + np.sqrt(np.sum(src * src, axis=-1) * np.sum(dst * dst, axis=-1))
    anti = (np.linalg.norm(cr, axis=-1) < 1e-6) & (dt < 0.0)
    if np.any(anti):
        # 180 deg: rotate about any axis orthogonal to src
        a = np.abs(src)
        pick = np.argmin(a, axis=-1)
        axis = np.eye(3)[pick]
        cr = np.where(anti[:, None], cross3(src, axis), cr)
        w = np.where(anti, 0.0, w)
    q = np.concatenate([w[:, None], cr], axis=-1)
    out: np.ndarray = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


def _canonical(q: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.where(q[:, :1] < 0.0, -q, q)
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

    ``body_z_W`` / ``body_z_sp_W`` are the z axes of ``q_WB`` / ``q_sp_WB`` if already known.
    """
    e_z = quat_z_axis(q_WB) if body_z_W is None else body_z_W
    e_z_d = quat_z_axis(q_sp_WB) if body_z_sp_W is None else body_z_sp_W
    qd_red = _quat_between(e_z, e_z_d)
    degenerate = (np.abs(qd_red[:, 1]) > 1.0 - 1e-5) | (np.abs(qd_red[:, 2]) > 1.0 - 1e-5)
    qd_red = np.where(degenerate[:, None], q_sp_WB, quat_mul(qd_red, q_WB))
    q_mix = _canonical(quat_mul(quat_conj(qd_red), q_sp_WB))
    w_mix = np.clip(q_mix[:, 0], -1.0, 1.0)
    z_mix = np.clip(q_mix[:, 3], -1.0, 1.0)
    yw = min(max(yaw_weight, 0.0), 1.0)
    zeros = np.zeros_like(w_mix)
    q_yaw = np.stack([np.cos(yw * np.arccos(w_mix)), zeros, zeros, np.sin(yw * np.arcsin(z_mix))], axis=-1)
    qd = quat_mul(qd_red, q_yaw)
    qe = _canonical(quat_mul(quat_conj(q_WB), qd))
    eq = 2.0 * qe[:, 1:]
    k_yaw = gain_yaw / yw if yw > 1e-4 else gain_yaw
    out: np.ndarray = eq * np.array([gain_rp, gain_rp, k_yaw])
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


class CascadedController:
    """PX4-like cascaded controller for N vehicles with the same parameters.

    ``update(p_W, v_W, q_WB, omega_B, v_ref_W, yaw_ref, dt)`` returns rotor speed
    commands ``(N, n_rotors)`` in rad/s within ``[omega_min, omega_max]``.
    """

    def __init__(self, params: VehicleParams, cfg: FlightControlConfig, n: int) -> None:
        self.params = params
        self.cfg = cfg
        self.n = int(n)
        self.mixer = Mixer(params)
        self.J = np.array(params.inertia_B_kg_m2)
        self.mass_kg = params.mass_kg
        self.g = params.gravity_m_s2
        c = cfg
        self.k_vel_p = np.array([c.vel_p_xy, c.vel_p_xy, c.vel_p_z])
        self.k_vel_i = np.array([c.vel_i_xy, c.vel_i_xy, c.vel_i_z])
        self.k_vel_d = np.array([c.vel_d_xy, c.vel_d_xy, c.vel_d_z])
        self.vel_int_lim = np.array([c.vel_int_lim_xy_m_s2, c.vel_int_lim_xy_m_s2, c.vel_int_lim_z_m_s2])
        self.k_pos_p = np.array([c.pos_p_xy, c.pos_p_xy, c.pos_p_z])
        self.k_rate_p = np.array([c.rate_p_rp, c.rate_p_rp, c.rate_p_yaw])
        self.k_rate_i = np.array([c.rate_i_rp, c.rate_i_rp, c.rate_i_yaw])
        self.k_rate_d = np.array([c.rate_d_rp, c.rate_d_rp, c.rate_d_yaw])
        self.rate_max = np.deg2rad([c.rate_max_rp_deg_s, c.rate_max_rp_deg_s, c.rate_max_yaw_deg_s])
        self.tan_tilt_max = math.tan(math.radians(c.tilt_max_deg))
        # state
        self.vel_int = np.zeros((self.n, 3))
        self.rate_int = np.zeros((self.n, 3))
        self.v_prev = np.zeros((self.n, 3))
        self.acc_f = np.zeros((self.n, 3))
        self.omega_prev = np.zeros((self.n, 3))
        self.alpha_f = np.zeros((self.n, 3))
        self.fresh = np.ones(self.n, dtype=bool)
        self.sat_pos = np.zeros((self.n, 4), dtype=bool)  # mixer could not give more of [T, τx, τy, τz]
        self.sat_neg = np.zeros((self.n, 4), dtype=bool)
        self.debug: ControlDebug | None = None

    @property
    def n_rotors(self) -> int:
        return self.params.n_rotors

    def reset(self, idx: np.ndarray | slice | None = None) -> None:
        """Clear integrators, filters and saturation flags of rows ``idx`` (all if None; index or bool mask)."""
        sel = slice(None) if idx is None else idx
        for a in (self.vel_int, self.rate_int, self.v_prev, self.acc_f, self.omega_prev, self.alpha_f):
            a[sel] = 0.0
        self.sat_pos[sel] = False
        self.sat_neg[sel] = False
        self.fresh[sel] = True

    def hover_omega(self) -> np.ndarray:
        """Rotor speeds (N, n_rotors) of exact hover."""
        return np.full((self.n, self.n_rotors), self.params.omega_hover_rad_s)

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
    ) -> np.ndarray:
        """One control step; returns rotor speed commands (N, n_rotors), rad/s.

        ``p_ref_W`` (N, 3) switches on position hold: the position P term is added to
        ``v_ref_W`` (which then acts as a velocity feed-forward). ``a_ff_W`` is an
        optional acceleration feed-forward (m/s^2).
        """
        c = self.cfg
        n = self.n
        dt = float(dt)
        p_W = np.asarray(p_W, dtype=np.float64).reshape(n, 3)
        v_W = np.asarray(v_W, dtype=np.float64).reshape(n, 3)
        q_WB = np.asarray(q_WB, dtype=np.float64).reshape(n, 4)
        omega_B = np.asarray(omega_B, dtype=np.float64).reshape(n, 3)
        v_ref = np.asarray(v_ref_W, dtype=np.float64).reshape(n, 3)
        yaw = np.broadcast_to(np.asarray(yaw_ref, dtype=np.float64), (n,))

        # Measured derivatives (zero on the first step after a reset), low-passed.
        fresh = self.fresh[:, None]
        self.v_prev = np.where(fresh, v_W, self.v_prev)
        self.omega_prev = np.where(fresh, omega_B, self.omega_prev)
        self.acc_f += _lpf_alpha(c.vel_d_cutoff_hz, dt) * ((v_W - self.v_prev) / dt - self.acc_f)
        self.alpha_f += _lpf_alpha(c.rate_d_cutoff_hz, dt) * ((omega_B - self.omega_prev) / dt - self.alpha_f)
        self.v_prev = v_W.copy()
        self.omega_prev = omega_B.copy()
        self.fresh[:] = False

        # 1. position hold
        if p_ref_W is not None:
            v_pos = self.k_pos_p * (np.asarray(p_ref_W, dtype=np.float64).reshape(n, 3) - p_W)
            v_xy = np.linalg.norm(v_pos[:, :2], axis=1, keepdims=True)
            v_pos[:, :2] *= np.minimum(1.0, c.vel_max_xy_m_s / np.maximum(v_xy, 1e-12))
            v_pos[:, 2] = np.clip(v_pos[:, 2], -c.vel_max_z_m_s, c.vel_max_z_m_s)
            v_ref = v_ref + v_pos

        # 2. velocity PID (world)
        e_v = v_ref - v_W
        a_raw = self.k_vel_p * e_v + self.vel_int - self.k_vel_d * self.acc_f
        if a_ff_W is not None:
            a_raw = a_raw + np.asarray(a_ff_W, dtype=np.float64).reshape(n, 3)
        a_sp = a_raw.copy()
        a_xy = np.linalg.norm(a_sp[:, :2], axis=1, keepdims=True)
        a_sp[:, :2] *= np.minimum(1.0, c.acc_xy_max_m_s2 / np.maximum(a_xy, 1e-12))
        a_sp[:, 2] = np.clip(a_sp[:, 2], -c.acc_down_max_m_s2, c.acc_up_max_m_s2)

        # 3. thrust vector, tilt limit, attitude setpoint, collective thrust
        F = self.mass_kg * (a_sp + np.array([0.0, 0.0, self.g]))
        F_xy = np.linalg.norm(F[:, :2], axis=1, keepdims=True)
        F[:, :2] *= np.minimum(1.0, F[:, 2:3] * self.tan_tilt_max / np.maximum(F_xy, 1e-12))
        a_prod = F / self.mass_kg - np.array([0.0, 0.0, self.g])
        body_z_sp = F / np.linalg.norm(F, axis=1, keepdims=True)
        q_sp = attitude_from_thrust(body_z_sp, yaw)
        body_z = quat_z_axis(q_WB)
        thrust = np.maximum(np.einsum("ni,ni->n", F, body_z), 0.0)

        # velocity integrator with anti-windup (uses the limits of this step)
        e_int = e_v.copy()
        kp_xy = max(c.vel_p_xy, 1e-6)
        e_int[:, :2] -= (2.0 / kp_xy) * (a_raw[:, :2] - a_prod[:, :2])
        up_sat = (a_raw[:, 2] > c.acc_up_max_m_s2) | self.sat_pos[:, 0]
        down_sat = (a_raw[:, 2] < -c.acc_down_max_m_s2) | self.sat_neg[:, 0]
        e_int[:, 2] = np.where((up_sat & (e_v[:, 2] > 0.0)) | (down_sat & (e_v[:, 2] < 0.0)), 0.0, e_v[:, 2])
        self.vel_int = np.clip(self.vel_int + self.k_vel_i * e_int * dt, -self.vel_int_lim, self.vel_int_lim)

        # 4. attitude -> body-rate setpoint
        rate_sp = attitude_rate_setpoint(
            q_WB, q_sp, c.att_p_rp, c.att_p_yaw, c.yaw_weight, body_z_W=body_z, body_z_sp_W=body_z_sp
        )
        rate_sp = np.clip(rate_sp, -self.rate_max, self.rate_max)

        # 5. rate PID -> torque
        e_w = rate_sp - omega_B
        alpha_sp = self.k_rate_p * e_w + self.rate_int - self.k_rate_d * self.alpha_f
        Jw = omega_B @ self.J.T
        torque = alpha_sp @ self.J.T + cross3(omega_B, Jw)

        # 6. mixer
        alloc = self.mixer.allocate(thrust, torque)

        # rate integrator (PX4): no growth in the direction the mixer saturated; I factor; clamp
        self.sat_pos = alloc.saturated & (alloc.unachieved > 0.0)
        self.sat_neg = alloc.saturated & (alloc.unachieved < 0.0)
        e_i = np.where(self.sat_pos[:, 1:], np.minimum(e_w, 0.0), e_w)
        e_i = np.where(self.sat_neg[:, 1:], np.maximum(e_i, 0.0), e_i)
        i_factor = np.maximum(0.0, 1.0 - (e_i / math.radians(400.0)) ** 2)
        lim = c.rate_int_lim_rad_s2
        self.rate_int = np.clip(self.rate_int + i_factor * self.k_rate_i * e_i * dt, -lim, lim)

        self.debug = ControlDebug(
            v_ref_W=v_ref,
            a_sp_W=a_prod,
            thrust_sp_W=F,
            thrust_N=thrust,
            q_sp_WB=q_sp,
            rate_sp_B=rate_sp,
            alpha_sp_B=alpha_sp,
            torque_sp_B=torque,
            allocation=alloc,
        )
        return alloc.omega_rad_s
