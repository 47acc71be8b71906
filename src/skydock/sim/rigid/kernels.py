"""Numba kernels of the rigid-body vehicles: flight control, mixer, rotor/drag wrench, world physics step.

The single implementation of the per-physics-step algorithms of :mod:`flight_control`,
:mod:`mixer`, :mod:`vehicles` and the MuJoCo world. Each kernel loops over the rows
(vehicles) with scalar code inside, so one call costs microseconds where the batched
numpy version paid ~1 us per array operation. The public Python API
(:class:`~skydock.sim.rigid.flight_control.CascadedController`,
:class:`~skydock.sim.rigid.mixer.Mixer`, :func:`~skydock.sim.rigid.vehicles.motor_lag_step`,
...) packs its parameters once and calls these; :func:`world_physics_step` does the whole
control and force computation of one world physics step (both vehicle types) in one call.

Typing is kept simple so that there is one compiled version of each function:
writable float64 C-contiguous arrays (:func:`rows`), float64 scalars and booleans.
Controller gains and limits travel in a float64 vector (``G_*`` indices), controller
state in an ``(N, N_STATE)`` float array plus an ``(N, N_FLAGS)`` bool array,
intermediate signals in an ``(N, N_DEBUG)`` array. The large steps (controller, mixer)
are batch functions that loop over the rows themselves: a jitted call with array
arguments that LLVM does not inline costs atomic reference-count updates per array, so
per-row calls of large functions would dominate. The controller runs in passes over the
rows (velocity loop and thrust, attitude setpoint, rate setpoint, rate PID, mixer, rate
integrator): the short loop bodies of independent rows overlap in the CPU. Jitted
callees get no literal constants as arguments (numba would compile one version per
constant value): offsets are derived from array shapes and flags are computed.
``cache=True``: compiled code is stored next to this file (``__pycache__``) and reused
by later processes.

Floating-point order follows the numpy code these kernels replaced (left-to-right
sums); matrix products that numpy sent to BLAS may differ in the last bit.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

__all__ = [
    "N_DEBUG",
    "N_FLAGS",
    "N_GAINS",
    "N_STATE",
    "N_VEHICLE",
    "attitude_from_thrust_kernel",
    "attitude_rate_setpoint_kernel",
    "contact_update_kernel",
    "controller_kernel",
    "drag_kernel",
    "mixer_kernel",
    "motor_lag_kernel",
    "rotor_wrench_kernel",
    "rows",
    "true_state_kernel",
    "world_physics_step",
]

_EPS = 1e-12  # mixer: smallest |d| that counts as a desaturation direction
_RATE_I_REF = math.radians(400.0)  # PX4's I-factor reference rate

# controller gains and limits, a float64 vector
G_VEL_P = 0  # 3: nominal velocity P (x, y, z); the kernels use the per-row gains (R_VEL_P)
G_VEL_I = 3  # 3: nominal velocity I (R_VEL_I)
G_VEL_D = 6  # 3
G_VEL_INT_LIM = 9  # 3
G_POS_P = 12  # 3
G_RATE_P = 15  # 3
G_RATE_I = 18  # 3
G_RATE_D = 21  # 3
G_RATE_MAX = 24  # 3, rad/s
G_TAN_TILT = 27
G_MASS = 28
G_GRAVITY = 29
G_VEL_MAX_XY = 30
G_VEL_MAX_Z = 31
G_ACC_XY = 32
G_ACC_DOWN = 33
G_ACC_UP = 34
G_ATT_RP = 35  # nominal roll/pitch attitude P; the kernels use R_ATT_RP
G_ATT_YAW = 36
G_YAW_W = 37
G_RATE_INT_LIM = 38
G_U_MIN = 39  # mixer bounds on omega^2
G_U_MAX = 40
G_TOL = 41  # 4: saturation-flag tolerance per wrench axis
N_GAINS = 45

# per-row gains, (N, N_ROW_GAINS) float64: the world sets them per episode (velocity-response time constant)
R_VEL_P = 0  # 3: velocity P (x, y, z), 1/s
R_VEL_I = 3  # 3: velocity I (x, y, z), 1/s^2
R_ATT_RP = 6  # roll/pitch attitude P, 1/s
N_ROW_GAINS = 7

# controller state, (N, N_STATE) float64
S_VEL_INT = 0
S_RATE_INT = 3
S_V_PREV = 6
S_ACC_F = 9
S_W_PREV = 12
S_ALPHA_F = 15
N_STATE = 18

# controller flags, (N, N_FLAGS) bool
F_FRESH = 0
F_SAT_POS = 1  # 4: the mixer could not give more of [T, tau_x, tau_y, tau_z]
F_SAT_NEG = 5  # 4: ... could not give less
N_FLAGS = 9

# intermediate signals of the last update, (N, N_DEBUG) float64
D_V_REF = 0
D_A_SP = 3
D_F_SP = 6
D_Q_SP = 9
D_RATE_SP = 13
D_ALPHA_SP = 16
D_THRUST = 19  # D_THRUST .. D_TORQUE + 2: the wrench request [T, tau_x, tau_y, tau_z] of the mixer
D_TORQUE = 20
N_DEBUG = 23

# one row of controller inputs (a scratch vector)
X_P = 0
X_V = 3
X_Q = 6
X_W = 10
X_V_REF = 13
X_YAW = 16
X_P_REF = 17
X_A_FF = 20
X_Z_SP = 23  # 3: desired body z axis (world), filled by the controller
X_Z = 26  # 3: current body z axis (world), filled by the controller
X_ATT_OFF = 29  # 2: roll, pitch offset of the attitude setpoint (ZYX), rad
N_X = 31

# vehicle physics constants of the world step, a float64 vector
V_K_F = 0
V_K_M = 1
V_OMEGA_MIN = 2
V_OMEGA_MAX = 3
V_LAG_ALPHA = 4  # 1 - exp(-dt / tau_motor) for the world's physics step
V_DRAG_LIN = 5  # 3
V_DRAG_QUAD = 8  # 3
N_VEHICLE = 11

# nogil: the world steps its shards in threads (the kernels touch only their arguments)
_jit: Any = numba.njit(cache=True, nogil=True)  # the kernels are plain (untyped) callables for mypy


def rows(x: object, n: int, k: int | None = None) -> np.ndarray:
    """``x`` as a writable C-contiguous float64 array (n, k), or (n,) without ``k``: the kernels' argument form.

    Reshaped when the size fits, else broadcast (a scalar yaw, one row for all); ``n = -1``
    with ``k`` infers the rows. Copies only when needed.
    """
    a = np.asarray(x, dtype=np.float64)
    if n < 0 and k is not None:
        a = a.reshape(-1, k)
        n = a.shape[0]
    shape = (n,) if k is None else (n, k)
    if a.shape != shape:
        a = a.reshape(shape) if a.size == n * (k or 1) else np.broadcast_to(a, shape)
    if not (a.flags.c_contiguous and a.flags.writeable):
        a = np.array(a, order="C")
    return a


# --------------------------------------------------------------------------- scalar helpers


@_jit
def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of a scalar: ``min(max(x, lo), hi)``."""
    y = lo if x < lo else x
    return hi if y > hi else y


@_jit
def _quat_mul(aw, ax, ay, az, bw, bx, by, bz):
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@_jit
def _quat_z_axis(w, x, y, z):
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)


@_jit
def _attitude_from_thrust(zx, zy, zz, yaw, offset, d_roll, d_pitch):
    """PX4 ``bodyzToAttitude`` in closed form: ``q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ)`` (see flight_control).

    With ``offset``, ``d_pitch`` is added to θ and ``d_roll`` to φ (ZYX angles, rad).
    """
    cy, sy = math.cos(yaw), math.sin(yaw)
    a = cy * zx + sy * zy
    b = -sy * zx + cy * zy
    c = zz
    theta = math.atan2(a, c)
    phi = math.atan2(-b, math.sqrt(a * a + c * c))
    if offset:
        theta += d_pitch
        phi += d_roll
    ch, sh = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * phi), math.sin(0.5 * phi)
    r0, r1, r2, r3 = ct * cp, ct * sp, st * cp, -st * sp  # q_y(θ) ⊗ q_x(φ)
    return ch * r0 - sh * r3, ch * r1 - sh * r2, ch * r2 + sh * r1, ch * r3 + sh * r0


@_jit
def _quat_between(sx, sy, sz, dx, dy, dz):
    """Shortest rotation taking unit vector ``s`` to ``d`` (PX4 ``Quaternion(src, dst)``)."""
    cx = sy * dz - sz * dy
    cy = sz * dx - sx * dz
    cz = sx * dy - sy * dx
    dot = sx * dx + sy * dy + sz * dz
    w = dot + math.sqrt((sx * sx + sy * sy + sz * sz) * (dx * dx + dy * dy + dz * dz))
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-6 and dot < 0.0:
        # 180 deg: rotate about the coordinate axis least aligned with s (the first of ties, as np.argmin)
        ax, ay, az = abs(sx), abs(sy), abs(sz)
        if ax <= ay and ax <= az:
            bx, by, bz = 1.0, 0.0, 0.0
        elif ay <= az:
            bx, by, bz = 0.0, 1.0, 0.0
        else:
            bx, by, bz = 0.0, 0.0, 1.0
        cx = sy * bz - sz * by
        cy = sz * bx - sx * bz
        cz = sx * by - sy * bx
        w = 0.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return w / n, cx / n, cy / n, cz / n


@_jit
def _attitude_rate(qw, qx, qy, qz, sw, sx, sy, sz, ezx, ezy, ezz, edx, edy, edz, gain_rp, gain_yaw, yaw_weight):
    """PX4 ``AttitudeControl::update``: body-rate setpoint from the attitude ``q`` and setpoint ``s``, before limits.

    ``ez`` / ``ed`` are the body z axes of ``q`` / ``s`` in the world.
    """
    rw, rx, ry, rz = _quat_between(ezx, ezy, ezz, edx, edy, edz)
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        rw, rx, ry, rz = sw, sx, sy, sz
    else:
        rw, rx, ry, rz = _quat_mul(rw, rx, ry, rz, qw, qx, qy, qz)
    mw, mx, my, mz = _quat_mul(rw, -rx, -ry, -rz, sw, sx, sy, sz)
    if mw < 0.0:
        mw, mx, my, mz = -mw, -mx, -my, -mz
    w_mix = _clip(mw, -1.0, 1.0)
    z_mix = _clip(mz, -1.0, 1.0)
    yw = min(max(yaw_weight, 0.0), 1.0)
    yaw_w, yaw_z = math.cos(yw * math.acos(w_mix)), math.sin(yw * math.asin(z_mix))
    dw, dx, dy, dz = _quat_mul(rw, rx, ry, rz, yaw_w, 0.0, 0.0, yaw_z)
    ew, ex, ey, ez = _quat_mul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
    if ew < 0.0:
        ex, ey, ez = -ex, -ey, -ez
    k_yaw = gain_yaw / yw if yw > 1e-4 else gain_yaw
    return 2.0 * ex * gain_rp, 2.0 * ey * gain_rp, 2.0 * ez * k_yaw


@_jit
def _rotor_wrench(omega, i, k_f, k_m, pos, spin):
    """Body-frame rotor thrust (along z) and torque about the CoM of row ``i`` (see vehicles.rotor_wrench_B)."""
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for k in range(omega.shape[1]):
        w2 = omega[i, k] * omega[i, k]
        t = k_f * w2
        fz += t
        tx += t * pos[k, 1]
        ty += t * pos[k, 0]
        tz += w2 * spin[k]
    return fz, tx, -ty, -k_m * tz


@_jit
def _drag(vx, vy, vz, c):
    """``-(c_lin v + c_quad |v| v)`` per body axis; ``c`` ends with ``c_lin`` (3), ``c_quad`` (3)."""
    jl = c.shape[0] - 6
    jq = jl + 3
    return (
        -(c[jl] * vx + c[jq] * abs(vx) * vx),
        -(c[jl + 1] * vy + c[jq + 1] * abs(vy) * vy),
        -(c[jl + 2] * vz + c[jq + 2] * abs(vz) * vz),
    )


@_jit
def _rotmat(R, i, w, x, y, z):
    """Body-to-world rotation matrix of the unit quaternion ``(w, x, y, z)`` into ``R[i]`` ((N, 3, 3))."""
    R[i, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[i, 0, 1] = 2.0 * (x * y - w * z)
    R[i, 0, 2] = 2.0 * (x * z + w * y)
    R[i, 1, 0] = 2.0 * (x * y + w * z)
    R[i, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[i, 1, 2] = 2.0 * (y * z - w * x)
    R[i, 2, 0] = 2.0 * (x * z - w * y)
    R[i, 2, 1] = 2.0 * (y * z + w * x)
    R[i, 2, 2] = 1.0 - 2.0 * (x * x + y * y)


@_jit
def _wake(ex, ey, gap, k_dw, two_sigma_r2, h0, lateral_fraction, down):
    """Carrier-wake force on the child, world frame (the formula of ``skydock.disturbances.wake_force_n``)."""
    r = math.sqrt(ex * ex + ey * ey)
    h = max(gap, 0.0)
    s = k_dw * math.exp(-(r * r) / two_sigma_r2 - h / h0)
    scale = -lateral_fraction * s / max(r, 1e-6)
    return scale * ex, scale * ey, (-s if down else s)


# --------------------------------------------------------------------------- mixer


@_jit
def _desat_gain(u, i, d, lo, hi):
    """PX4's desaturation gain: shift of ``u[i]`` along ``d`` that brings the saturated actuators to their bounds."""
    k_min = 0.0
    k_max = 0.0
    for k in range(u.shape[1]):
        dk = d[k]
        if abs(dk) > _EPS:
            if u[i, k] < lo:
                g = (lo - u[i, k]) / dk
                k_min = min(k_min, g)
                k_max = max(k_max, g)
            if u[i, k] > hi:
                g = (hi - u[i, k]) / dk
                k_min = min(k_min, g)
                k_max = max(k_max, g)
    return k_min + k_max


@_jit
def _desaturate(u, i, d, lo, hi, g_lo, g_hi):
    """Shift ``u[i]`` along ``d`` in place (full gain, then half of the residual gain); returns the total gain."""
    g1 = _clip(_desat_gain(u, i, d, lo, hi), g_lo, g_hi)
    for k in range(u.shape[1]):
        u[i, k] = u[i, k] + g1 * d[k]
    g2 = _clip(0.5 * _desat_gain(u, i, d, lo, hi), g_lo - g1, g_hi - g1)
    for k in range(u.shape[1]):
        u[i, k] = u[i, k] + g2 * d[k]
    return g1 + g2


@_jit
def _mix_batch(W, A, B, lo, hi, tol, omega, wrench, miss, sat):
    """Allocate the wrench requests ``[T, τx, τy, τz]``, the last four columns of ``W`` (sequential desaturation).

    Writes rotor speeds to ``omega`` (N, n), achieved wrench and its miss to ``wrench`` /
    ``miss`` (N, 4), the saturation flags (``|miss| >`` the last four entries of ``tol``) to
    ``sat``. ``omega[i]`` holds ``u = ω²`` until the end of its row.
    """
    n_r = B.shape[0]
    jw = W.shape[1] - 4
    jt = tol.shape[0] - 4
    d_T, d_rp, d_y = np.empty(n_r), np.empty(n_r), np.empty(n_r)  # directions: thrust, roll/pitch, yaw
    inf = math.inf
    for k in range(n_r):
        d_T[k] = B[k, 0]
    for i in range(W.shape[0]):
        T, tx, ty, tz = W[i, jw], W[i, jw + 1], W[i, jw + 2], W[i, jw + 3]
        out = False
        for k in range(n_r):
            d_rp[k] = tx * B[k, 1] + ty * B[k, 2]
            d_y[k] = tz * B[k, 3]
            uk = T * B[k, 0] + d_rp[k]
            omega[i, k] = uk
            out = out or uk < lo or uk > hi
        # 1. roll/pitch/thrust: shift the collective (not below zero thrust), scale roll/pitch, shift again
        if out:
            g_T = _desaturate(omega, i, d_T, lo, hi, -T, inf)
            _desaturate(omega, i, d_rp, lo, hi, -1.0, 0.0)
            _desaturate(omega, i, d_T, lo, hi, -(T + g_T), inf)
        # 2. yaw last: scaled down (never reversed) to fit
        out = False
        for k in range(n_r):
            uk = omega[i, k] + d_y[k]
            omega[i, k] = uk
            out = out or uk < lo or uk > hi
        if out:
            _desaturate(omega, i, d_y, lo, hi, -1.0, 0.0)
        # 3. round-off; achieved wrench and saturation flags
        w0 = 0.0
        w1 = 0.0
        w2 = 0.0
        w3 = 0.0
        for k in range(n_r):
            uk = _clip(omega[i, k], lo, hi)
            w0 += uk * A[0, k]
            w1 += uk * A[1, k]
            w2 += uk * A[2, k]
            w3 += uk * A[3, k]
            omega[i, k] = math.sqrt(uk)
        wrench[i, 0], wrench[i, 1], wrench[i, 2], wrench[i, 3] = w0, w1, w2, w3
        miss[i, 0], miss[i, 1], miss[i, 2], miss[i, 3] = T - w0, tx - w1, ty - w2, tz - w3
        for j in range(4):
            sat[i, j] = abs(miss[i, j]) > tol[jt + j]


@_jit
def mixer_kernel(W, A, B, lo, hi, tol, omega, wrench, miss, sat):
    """Allocation of the wrench requests ``W`` (N, 4) = [T, τx, τy, τz] (see :func:`_mix_batch`)."""
    _mix_batch(W, A, B, lo, hi, tol, omega, wrench, miss, sat)


# --------------------------------------------------------------------------- cascaded controller


@_jit
def _control_batch(X, has_pos, has_ff, has_off, dt, a_v, a_w, G, RG, J, A, B, st, fl, dbg, omega, wrench, miss, sat):
    """One update of the cascaded controller (see flight_control) for every row of the inputs ``X`` (N, N_X).

    ``has_off``: the attitude setpoint's roll and pitch are offset by ``X[:, X_ATT_OFF:]`` (rad).

    ``G`` holds the airframe's gains and limits, ``RG`` (N, N_ROW_GAINS) each row's velocity-loop and
    roll/pitch attitude gains.

    Writes the rotor speed commands to ``omega`` (N, n), the mixer result to ``wrench``,
    ``miss``, ``sat``, the intermediate signals to ``dbg`` and updates the state ``st``, ``fl``.
    """
    for i in range(X.shape[0]):
        # measured derivatives (zero on the first step after a reset), low-passed
        if fl[i, F_FRESH]:
            for j in range(3):
                st[i, S_V_PREV + j] = X[i, X_V + j]
                st[i, S_W_PREV + j] = X[i, X_W + j]
        for j in range(3):
            v_j, w_j = X[i, X_V + j], X[i, X_W + j]
            acc = st[i, S_ACC_F + j]
            st[i, S_ACC_F + j] = acc + a_v * ((v_j - st[i, S_V_PREV + j]) / dt - acc)
            alp = st[i, S_ALPHA_F + j]
            st[i, S_ALPHA_F + j] = alp + a_w * ((w_j - st[i, S_W_PREV + j]) / dt - alp)
            st[i, S_V_PREV + j] = v_j
            st[i, S_W_PREV + j] = w_j
        fl[i, F_FRESH] = False

        vr0, vr1, vr2 = X[i, X_V_REF], X[i, X_V_REF + 1], X[i, X_V_REF + 2]
        # 1. position hold
        if has_pos:
            p0 = G[G_POS_P] * (X[i, X_P_REF] - X[i, X_P])
            p1 = G[G_POS_P + 1] * (X[i, X_P_REF + 1] - X[i, X_P + 1])
            p2 = G[G_POS_P + 2] * (X[i, X_P_REF + 2] - X[i, X_P + 2])
            s = min(1.0, G[G_VEL_MAX_XY] / max(math.sqrt(p0 * p0 + p1 * p1), 1e-12))
            p0 *= s
            p1 *= s
            p2 = _clip(p2, -G[G_VEL_MAX_Z], G[G_VEL_MAX_Z])
            vr0, vr1, vr2 = vr0 + p0, vr1 + p1, vr2 + p2

        # 2. velocity PID (world)
        e0, e1, e2 = vr0 - X[i, X_V], vr1 - X[i, X_V + 1], vr2 - X[i, X_V + 2]
        r0 = RG[i, R_VEL_P] * e0 + st[i, S_VEL_INT] - G[G_VEL_D] * st[i, S_ACC_F]
        r1 = RG[i, R_VEL_P + 1] * e1 + st[i, S_VEL_INT + 1] - G[G_VEL_D + 1] * st[i, S_ACC_F + 1]
        r2 = RG[i, R_VEL_P + 2] * e2 + st[i, S_VEL_INT + 2] - G[G_VEL_D + 2] * st[i, S_ACC_F + 2]
        if has_ff:
            r0, r1, r2 = r0 + X[i, X_A_FF], r1 + X[i, X_A_FF + 1], r2 + X[i, X_A_FF + 2]
        s = min(1.0, G[G_ACC_XY] / max(math.sqrt(r0 * r0 + r1 * r1), 1e-12))
        a0, a1 = r0 * s, r1 * s
        a2 = _clip(r2, -G[G_ACC_DOWN], G[G_ACC_UP])

        # 3. thrust vector, tilt limit, attitude setpoint, collective thrust
        m, g = G[G_MASS], G[G_GRAVITY]
        F0, F1, F2 = m * (a0 + 0.0), m * (a1 + 0.0), m * (a2 + g)
        s = min(1.0, F2 * G[G_TAN_TILT] / max(math.sqrt(F0 * F0 + F1 * F1), 1e-12))
        F0 *= s
        F1 *= s
        ap0, ap1, ap2 = F0 / m - 0.0, F1 / m - 0.0, F2 / m - g
        nF = math.sqrt(F0 * F0 + F1 * F1 + F2 * F2)
        zd0, zd1, zd2 = F0 / nF, F1 / nF, F2 / nF
        qw, qx, qy, qz = X[i, X_Q], X[i, X_Q + 1], X[i, X_Q + 2], X[i, X_Q + 3]
        z0, z1, z2 = _quat_z_axis(qw, qx, qy, qz)
        thrust = max(F0 * z0 + F1 * z1 + F2 * z2, 0.0)
        X[i, X_Z_SP], X[i, X_Z_SP + 1], X[i, X_Z_SP + 2] = zd0, zd1, zd2
        X[i, X_Z], X[i, X_Z + 1], X[i, X_Z + 2] = z0, z1, z2

        # velocity integrator with anti-windup (uses the limits of this step)
        k_aw = 2.0 / max(RG[i, R_VEL_P], 1e-6)
        ei0 = e0 - k_aw * (r0 - ap0)
        ei1 = e1 - k_aw * (r1 - ap1)
        up_sat = (r2 > G[G_ACC_UP]) or fl[i, F_SAT_POS]
        down_sat = (r2 < -G[G_ACC_DOWN]) or fl[i, F_SAT_NEG]
        ei2 = 0.0 if ((up_sat and e2 > 0.0) or (down_sat and e2 < 0.0)) else e2
        for j in range(3):
            ej = ei0 if j == 0 else (ei1 if j == 1 else ei2)
            lim = G[G_VEL_INT_LIM + j]
            st[i, S_VEL_INT + j] = _clip(st[i, S_VEL_INT + j] + RG[i, R_VEL_I + j] * ej * dt, -lim, lim)

        d = dbg
        d[i, D_V_REF], d[i, D_V_REF + 1], d[i, D_V_REF + 2] = vr0, vr1, vr2
        d[i, D_A_SP], d[i, D_A_SP + 1], d[i, D_A_SP + 2] = ap0, ap1, ap2
        d[i, D_F_SP], d[i, D_F_SP + 1], d[i, D_F_SP + 2] = F0, F1, F2
        d[i, D_THRUST] = thrust

    # 4. attitude setpoint -> body-rate setpoint (separate passes: independent rows overlap in the CPU)
    for i in range(X.shape[0]):
        sw, sx, sy, sz = _attitude_from_thrust(
            X[i, X_Z_SP], X[i, X_Z_SP + 1], X[i, X_Z_SP + 2], X[i, X_YAW], has_off, X[i, X_ATT_OFF], X[i, X_ATT_OFF + 1]
        )
        dbg[i, D_Q_SP], dbg[i, D_Q_SP + 1], dbg[i, D_Q_SP + 2], dbg[i, D_Q_SP + 3] = sw, sx, sy, sz
        if has_off:  # the offset setpoint's body z axis
            X[i, X_Z_SP], X[i, X_Z_SP + 1], X[i, X_Z_SP + 2] = _quat_z_axis(sw, sx, sy, sz)
    for i in range(X.shape[0]):
        rs0, rs1, rs2 = _attitude_rate(
            X[i, X_Q], X[i, X_Q + 1], X[i, X_Q + 2], X[i, X_Q + 3],
            dbg[i, D_Q_SP], dbg[i, D_Q_SP + 1], dbg[i, D_Q_SP + 2], dbg[i, D_Q_SP + 3],
            X[i, X_Z], X[i, X_Z + 1], X[i, X_Z + 2], X[i, X_Z_SP], X[i, X_Z_SP + 1], X[i, X_Z_SP + 2],
            RG[i, R_ATT_RP], G[G_ATT_YAW], G[G_YAW_W],
        )  # fmt: skip
        dbg[i, D_RATE_SP] = _clip(rs0, -G[G_RATE_MAX], G[G_RATE_MAX])
        dbg[i, D_RATE_SP + 1] = _clip(rs1, -G[G_RATE_MAX + 1], G[G_RATE_MAX + 1])
        dbg[i, D_RATE_SP + 2] = _clip(rs2, -G[G_RATE_MAX + 2], G[G_RATE_MAX + 2])

    # 5. rate PID -> torque (J alpha + omega x J omega)
    for i in range(X.shape[0]):
        rs0, rs1, rs2 = dbg[i, D_RATE_SP], dbg[i, D_RATE_SP + 1], dbg[i, D_RATE_SP + 2]
        w0, w1, w2 = X[i, X_W], X[i, X_W + 1], X[i, X_W + 2]
        ew0, ew1, ew2 = rs0 - w0, rs1 - w1, rs2 - w2
        al0 = G[G_RATE_P] * ew0 + st[i, S_RATE_INT] - G[G_RATE_D] * st[i, S_ALPHA_F]
        al1 = G[G_RATE_P + 1] * ew1 + st[i, S_RATE_INT + 1] - G[G_RATE_D + 1] * st[i, S_ALPHA_F + 1]
        al2 = G[G_RATE_P + 2] * ew2 + st[i, S_RATE_INT + 2] - G[G_RATE_D + 2] * st[i, S_ALPHA_F + 2]
        Jw0 = w0 * J[0, 0] + w1 * J[0, 1] + w2 * J[0, 2]
        Jw1 = w0 * J[1, 0] + w1 * J[1, 1] + w2 * J[1, 2]
        Jw2 = w0 * J[2, 0] + w1 * J[2, 1] + w2 * J[2, 2]
        t0 = al0 * J[0, 0] + al1 * J[0, 1] + al2 * J[0, 2] + (w1 * Jw2 - w2 * Jw1)
        t1 = al0 * J[1, 0] + al1 * J[1, 1] + al2 * J[1, 2] + (w2 * Jw0 - w0 * Jw2)
        t2 = al0 * J[2, 0] + al1 * J[2, 1] + al2 * J[2, 2] + (w0 * Jw1 - w1 * Jw0)

        d = dbg
        d[i, D_ALPHA_SP], d[i, D_ALPHA_SP + 1], d[i, D_ALPHA_SP + 2] = al0, al1, al2
        d[i, D_TORQUE], d[i, D_TORQUE + 1], d[i, D_TORQUE + 2] = t0, t1, t2

    # 6. mixer
    _mix_batch(dbg, A, B, G[G_U_MIN], G[G_U_MAX], G, omega, wrench, miss, sat)  # request, tolerances: last 4

    # rate integrator (PX4): no growth in the direction the mixer saturated; I factor; clamp
    lim = G[G_RATE_INT_LIM]
    for i in range(X.shape[0]):
        for j in range(4):
            fl[i, F_SAT_POS + j] = sat[i, j] and miss[i, j] > 0.0
            fl[i, F_SAT_NEG + j] = sat[i, j] and miss[i, j] < 0.0
        for j in range(3):
            ej = dbg[i, D_RATE_SP + j] - X[i, X_W + j]
            if fl[i, F_SAT_POS + 1 + j]:
                ej = min(ej, 0.0)
            if fl[i, F_SAT_NEG + 1 + j]:
                ej = max(ej, 0.0)
            q = ej / _RATE_I_REF
            i_factor = max(0.0, 1.0 - q * q)
            st[i, S_RATE_INT + j] = _clip(st[i, S_RATE_INT + j] + i_factor * G[G_RATE_I + j] * ej * dt, -lim, lim)


@_jit
def controller_kernel(
    p, v, q, w, v_ref, yaw, p_ref, a_ff, att_off, has_pos, has_ff, has_off, dt, a_v, a_w, G, RG, J, A, B, st, fl, dbg,
    omega, wrench, miss, sat,
):  # fmt: skip
    """:func:`_control_batch` with the inputs given as (N, ·) arrays (``att_off`` (N, 2): roll, pitch offsets)."""
    X = np.empty((p.shape[0], N_X))
    for i in range(p.shape[0]):
        for j in range(3):
            X[i, X_P + j] = p[i, j]
            X[i, X_V + j] = v[i, j]
            X[i, X_W + j] = w[i, j]
            X[i, X_V_REF + j] = v_ref[i, j]
            X[i, X_P_REF + j] = p_ref[i, j]
            X[i, X_A_FF + j] = a_ff[i, j]
        for j in range(4):
            X[i, X_Q + j] = q[i, j]
        X[i, X_YAW] = yaw[i]
        X[i, X_ATT_OFF] = att_off[i, 0]
        X[i, X_ATT_OFF + 1] = att_off[i, 1]
    _control_batch(X, has_pos, has_ff, has_off, dt, a_v, a_w, G, RG, J, A, B, st, fl, dbg, omega, wrench, miss, sat)


@_jit
def attitude_from_thrust_kernel(z, yaw, out):
    """Batched :func:`_attitude_from_thrust` (no offset): z (N, 3), yaw (N,) -> out (N, 4)."""
    no = z.shape[0] < 0
    for i in range(z.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = _attitude_from_thrust(
            z[i, 0], z[i, 1], z[i, 2], yaw[i], no, 0.0, 0.0
        )


@_jit
def attitude_rate_setpoint_kernel(q, q_sp, e_z, e_z_sp, given_z, given_z_sp, gain_rp, gain_yaw, yaw_weight, out):
    """Batched :func:`_attitude_rate`; the body z axes come from ``e_z`` / ``e_z_sp`` if given, else from the quaternions."""
    for i in range(q.shape[0]):
        qw, qx, qy, qz = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        sw, sx, sy, sz = q_sp[i, 0], q_sp[i, 1], q_sp[i, 2], q_sp[i, 3]
        if given_z:
            a0, a1, a2 = e_z[i, 0], e_z[i, 1], e_z[i, 2]
        else:
            a0, a1, a2 = _quat_z_axis(qw, qx, qy, qz)
        if given_z_sp:
            b0, b1, b2 = e_z_sp[i, 0], e_z_sp[i, 1], e_z_sp[i, 2]
        else:
            b0, b1, b2 = _quat_z_axis(sw, sx, sy, sz)
        out[i, 0], out[i, 1], out[i, 2] = _attitude_rate(
            qw, qx, qy, qz, sw, sx, sy, sz, a0, a1, a2, b0, b1, b2, gain_rp, gain_yaw, yaw_weight
        )


# --------------------------------------------------------------------------- vehicle physics


@_jit
def _lag(o, c, lo, hi, alpha):
    """First-order rotor-speed lag over one step, exact for a held command clipped to [lo, hi]."""
    return o + alpha * (_clip(c, lo, hi) - o)


@_jit
def motor_lag_kernel(omega, cmd, lo, hi, alpha, out):
    """:func:`_lag` of (N, n) rotor speeds and commands into ``out``."""
    for i in range(omega.shape[0]):
        for k in range(omega.shape[1]):
            out[i, k] = _lag(omega[i, k], cmd[i, k], lo, hi, alpha)


@_jit
def rotor_wrench_kernel(omega, k_f, k_m, pos, spin, force, torque):
    """Body-frame rotor force and torque (N, 3) of rotor speeds (N, n)."""
    for i in range(omega.shape[0]):
        fz, tx, ty, tz = _rotor_wrench(omega, i, k_f, k_m, pos, spin)
        force[i, 0], force[i, 1], force[i, 2] = 0.0, 0.0, fz
        torque[i, 0], torque[i, 1], torque[i, 2] = tx, ty, tz


@_jit
def drag_kernel(v, c, out):
    """Body drag (N, 3) of air-relative body velocities (N, 3); ``c`` = (c_lin (3), c_quad (3))."""
    for i in range(v.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _drag(v[i, 0], v[i, 1], v[i, 2], c)


# --------------------------------------------------------------------------- the world's physics step


@_jit
def _wrench_batch(qfrc, b, qpos, qvel, omega, V, pos, spin):
    """Rotor wrench + drag of body ``b`` of every pair as free-joint generalized forces into ``qfrc[:, b]`` (N, 2, 6).

    The free joint's linear DOFs take the world-frame force (at the CoM, the body origin),
    its angular DOFs (body frame, as ``qvel[3:6]``) the body-frame torque.
    """
    R = np.empty((qpos.shape[0], 3, 3))
    for i in range(qpos.shape[0]):
        _rotmat(R, i, qpos[i, b, 3], qpos[i, b, 4], qpos[i, b, 5], qpos[i, b, 6])
        fz, tx, ty, tz = _rotor_wrench(omega, i, V[V_K_F], V[V_K_M], pos, spin)
        vx, vy, vz = qvel[i, b, 0], qvel[i, b, 1], qvel[i, b, 2]
        d0, d1, d2 = _drag(
            R[i, 0, 0] * vx + R[i, 1, 0] * vy + R[i, 2, 0] * vz,
            R[i, 0, 1] * vx + R[i, 1, 1] * vy + R[i, 2, 1] * vz,
            R[i, 0, 2] * vx + R[i, 1, 2] * vy + R[i, 2, 2] * vz,
            V,
        )
        f0, f1, f2 = 0.0 + d0, 0.0 + d1, fz + d2
        for j in range(3):
            qfrc[i, b, j] = R[i, j, 0] * f0 + R[i, j, 1] * f1 + R[i, j, 2] * f2
        qfrc[i, b, 3], qfrc[i, b, 4], qfrc[i, b, 5] = tx, ty, tz


@_jit
def _lag_batch(omega, cmd, armed, use_armed, V):
    """Motor lag of every row; rows with ``use_armed and not armed[i]`` are commanded to zero (clipped to idle)."""
    lo, hi, alpha = V[V_OMEGA_MIN], V[V_OMEGA_MAX], V[V_LAG_ALPHA]
    for i in range(omega.shape[0]):
        on = armed[i] or not use_armed
        for k in range(omega.shape[1]):
            omega[i, k] = _lag(omega[i, k], cmd[i, k] if on else 0.0, lo, hi, alpha)


@_jit
def world_physics_step(
    qpos,
    qvel,
    qfrc,
    dt,
    # carrier: controller (gains, inertia, mixer, state, flags, debug, mixer outputs), vehicle, motor state
    GM, RGM, JM, AM, BM, stM, flM, dbgM, cmdM, wrM, miM, saM, a_vM, a_wM, VM, posM, spinM, omegaM,
    # child
    GC, RGC, JC, AC, BC, stC, flC, dbgC, cmdC, wrC, miC, saC, a_vC, a_wC, VC, posC, spinC, omegaC,
    # references and external forces
    v_M0, p_ref_M, v_ref_C, armed_C, f_gust_M, f_trim_M, f_gust_C, f_extra_C, k_dw,
    # carrier attitude-setpoint oscillation: amplitude (N, 2), rad/s (N,), phase (N, 2), time since episode start (N,)
    osc_amp_M, osc_w_M, osc_phase_M, osc_t_M,
    deck_height, seat_height, two_sigma_r2, h0, lateral_fraction, wake_down,
):  # fmt: skip
    """Control and forces of one physics step of every pair; writes ``qfrc`` (N, 2, 6) for ``mj_step``.

    ``qfrc`` is the pairs' free-joint generalized force (``qfrc_applied``): per body the
    world-frame force at the CoM, then the body-frame torque (the wrench ``xfrc_applied``
    would give, for a free body whose CoM is its origin, without MuJoCo's per-body
    Jacobian products).

    ``qpos`` (N, 2, 7) and ``qvel`` (N, 2, 6) are the pairs' free-joint states (carrier 0, child 1):
    the carrier holds position ``p_ref_M`` (advanced by ``v_M0 dt`` first) with feed-forward
    ``v_M0``, the child tracks ``v_ref_C``; both at zero heading. The carrier's attitude setpoint
    roll and pitch are offset by ``osc_amp_M sin(osc_w_M t + osc_phase_M)`` with ``t = osc_t_M``
    (advanced by ``dt`` afterwards). A disarmed child's rotors are commanded to idle. The carrier's world-frame force gets ``f_gust_M + f_trim_M``, the
    child's ``f_gust_C +`` the carrier wake ``+ f_extra_C`` (all (N, 3)).
    """
    n = qpos.shape[0]
    XM = np.empty((n, N_X))
    XC = np.empty((n, N_X))
    for i in range(n):
        for j in range(3):
            # carrier: position hold (reference advanced with the deck velocity) with velocity feed-forward
            p_ref_M[i, j] = p_ref_M[i, j] + v_M0[i, j] * dt
            XM[i, X_P + j] = qpos[i, 0, j]
            XM[i, X_V + j] = qvel[i, 0, j]
            XM[i, X_W + j] = qvel[i, 0, 3 + j]
            XM[i, X_V_REF + j] = v_M0[i, j]
            XM[i, X_P_REF + j] = p_ref_M[i, j]
            XM[i, X_A_FF + j] = 0.0
            # child: velocity tracking
            XC[i, X_P + j] = qpos[i, 1, j]
            XC[i, X_V + j] = qvel[i, 1, j]
            XC[i, X_W + j] = qvel[i, 1, 3 + j]
            XC[i, X_V_REF + j] = v_ref_C[i, j]
            XC[i, X_P_REF + j] = 0.0
            XC[i, X_A_FF + j] = 0.0
        for j in range(4):
            XM[i, X_Q + j] = qpos[i, 0, 3 + j]
            XC[i, X_Q + j] = qpos[i, 1, 3 + j]
        XM[i, X_YAW] = 0.0
        XC[i, X_YAW] = 0.0
        t = osc_t_M[i]
        XM[i, X_ATT_OFF] = osc_amp_M[i, 0] * math.sin(osc_w_M[i] * t + osc_phase_M[i, 0])
        XM[i, X_ATT_OFF + 1] = osc_amp_M[i, 1] * math.sin(osc_w_M[i] * t + osc_phase_M[i, 1])
        osc_t_M[i] = t + dt
        XC[i, X_ATT_OFF] = 0.0
        XC[i, X_ATT_OFF + 1] = 0.0
    yes, no = n >= 0, n < 0  # flags as values, not literals (one compiled callee)
    _control_batch(XM, yes, no, yes, dt, a_vM, a_wM, GM, RGM, JM, AM, BM, stM, flM, dbgM, cmdM, wrM, miM, saM)
    _control_batch(XC, no, no, no, dt, a_vC, a_wC, GC, RGC, JC, AC, BC, stC, flC, dbgC, cmdC, wrC, miC, saC)
    # motors, rotor wrench and drag
    _lag_batch(omegaM, cmdM, armed_C, no, VM)
    _lag_batch(omegaC, cmdC, armed_C, yes, VC)
    for b in range(2):
        if b == 0:
            _wrench_batch(qfrc, b, qpos, qvel, omegaM, VM, posM, spinM)
        else:
            _wrench_batch(qfrc, b, qpos, qvel, omegaC, VC, posC, spinC)
    # external forces: gust and trim on the carrier; gust, carrier wake and extra force on the child
    for i in range(n):
        for j in range(3):
            qfrc[i, 0, j] = qfrc[i, 0, j] + f_gust_M[i, j] + f_trim_M[i, j]
        # wake from the deck centre minus the landing-gear point (R_M (0, 0, deck_height) = deck_height z_B)
        zx, zy, zz = _quat_z_axis(qpos[i, 0, 3], qpos[i, 0, 4], qpos[i, 0, 5], qpos[i, 0, 6])
        e0 = qpos[i, 0, 0] + zx * deck_height - (qpos[i, 1, 0] - 0.0)
        e1 = qpos[i, 0, 1] + zy * deck_height - (qpos[i, 1, 1] - 0.0)
        e2 = qpos[i, 0, 2] + zz * deck_height - (qpos[i, 1, 2] - seat_height)
        fw = _wake(e0, e1, -e2, k_dw[i], two_sigma_r2, h0, lateral_fraction, wake_down)
        for j in range(3):
            qfrc[i, 1, j] = qfrc[i, 1, j] + f_gust_C[i, j] + fw[j] + f_extra_C[i, j]


@_jit
def true_state_kernel(qpos, qvel, origin, deck_height, seat_height, p_M, v_M, p_C, v_C, tilt, cam_axis, R_M, R_C):
    """The world's per-pair true state in each pair's frame (see ``RigidRecoveryWorld._true_state``).

    Deck centre ``p_M`` = carrier CoM + R_M (0, 0, deck_height) - origin, landing-gear point
    ``p_C`` = child CoM - origin - (0, 0, seat_height); ``tilt`` = carrier (roll, pitch), ZYX;
    ``cam_axis`` = the child's body -z axis in the world; ``R_M``, ``R_C`` (N, 3, 3).
    """
    for i in range(qpos.shape[0]):
        _rotmat(R_M, i, qpos[i, 0, 3], qpos[i, 0, 4], qpos[i, 0, 5], qpos[i, 0, 6])
        _rotmat(R_C, i, qpos[i, 1, 3], qpos[i, 1, 4], qpos[i, 1, 5], qpos[i, 1, 6])
        for j in range(3):
            p_M[i, j] = qpos[i, 0, j] + R_M[i, j, 2] * deck_height - origin[i, j]
            p_C[i, j] = qpos[i, 1, j] - origin[i, j] - (seat_height if j == 2 else 0.0)
            v_M[i, j] = qvel[i, 0, j]
            v_C[i, j] = qvel[i, 1, j]
            cam_axis[i, j] = -R_C[i, j, 2]
        tilt[i, 0] = math.atan2(R_M[i, 2, 1], R_M[i, 2, 2])
        tilt[i, 1] = -math.asin(_clip(R_M[i, 2, 0], -1.0, 1.0))


@_jit
def contact_update_kernel(
    geom1, geom2, foot_row, qpos, qvel, eq_active, eq_ids, hard_speed, cos_tip, bounce_s, dt,
    touched, in_contact, air, hard, impact, tip, bounce,
):  # fmt: skip
    """Contact bookkeeping of one shard after an ``mj_step`` (see :class:`~skydock.sim.rigid.contacts.ContactMonitor`).

    ``geom1`` / ``geom2`` (ncon,) the contacts' geoms, ``foot_row`` geom id -> the shard's pair (-1: not a
    foot); ``qpos`` (k, 2, 7), ``qvel`` (k, 2, 6) the shard's pairs, ``eq_active[eq_ids]`` their welds.
    Updates the pairs' ``touched``, ``in_contact``, ``air`` (s off the deck since touching),
    ``hard``, ``impact`` (m/s), ``tip``, ``bounce`` (k,) in place; returns whether any pair has touched.
    """
    k = qpos.shape[0]
    now = np.zeros(k, dtype=np.bool_)
    for c in range(geom1.shape[0]):
        pair = max(foot_row[geom1[c]], foot_row[geom2[c]])
        if pair >= 0:
            now[pair] = True
    any_touched = False
    for i in range(k):
        if now[i] and not touched[i]:  # first contact: the impact speed
            speed = abs(qvel[i, 1, 2] - qvel[i, 0, 2])
            impact[i] = speed
            hard[i] = 1.0 if speed > hard_speed else 0.0
        t = touched[i] or now[i]
        touched[i] = t
        cx, cy, cz = _quat_z_axis(qpos[i, 1, 3], qpos[i, 1, 4], qpos[i, 1, 5], qpos[i, 1, 6])
        mx, my, mz = _quat_z_axis(qpos[i, 0, 3], qpos[i, 0, 4], qpos[i, 0, 5], qpos[i, 0, 6])
        if now[i] and cx * mx + cy * my + cz * mz < cos_tip:  # tilted over while a foot is on the deck
            tip[i] = 1.0
        captured = eq_active[eq_ids[i]] != 0
        air[i] = air[i] + dt if (t and not now[i] and not captured) else 0.0
        if air[i] > bounce_s:
            bounce[i] = 1.0
        in_contact[i] = now[i]
        any_touched = any_touched or t
    return any_touched
