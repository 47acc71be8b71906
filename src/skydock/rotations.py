"""Quaternion and frame helpers shared by the simulators, the mission logs and the field-log analysis.

Neither side owns this module: :mod:`skydock.sim` integrates attitudes with it,
:mod:`skydock.mission.ulog_export` converts simulated attitudes to PX4's convention with it,
and :mod:`skydock.fieldlog` may read logged attitudes with it, without any of them
importing another.

Conventions: Hamilton quaternions, scalar first ``(w, x, y, z)`` (MuJoCo's and PX4's order),
batched over leading axes ``(..., 4)``; ``q_AB`` rotates vectors of frame B into frame A,
``v_A = R(q_AB) v_B``. Frames: world ENU (z up, simulation) and NED (PX4, MAVLink, ULog);
bodies FLU (x forward, y left, z up, simulation) and FRD (PX4).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "Q_FLU_FRD",
    "Q_NED_ENU",
    "enu_to_ned",
    "quat_conj",
    "quat_flu_enu_to_frd_ned",
    "quat_from_rotmat",
    "quat_from_yaw",
    "quat_mul",
    "quat_normalize",
    "quat_to_rotmat",
    "quat_to_rpy",
    "quat_z_axis",
    "yaw_ned_rad",
]

# q_NED_ENU (180 deg about (1, 1, 0)/sqrt 2) and q_FLU_FRD (180 deg about x), wxyz
Q_NED_ENU = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of (..., 4) quaternions."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_z_axis(q: np.ndarray) -> np.ndarray:
    """Third column of ``R(q)``: the body z axis in the parent frame, (..., 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)], axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    out: np.ndarray = q * np.array([1.0, -1.0, -1.0, -1.0])
    return out


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions."""
    out: np.ndarray = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - w * z)
    R[..., 0, 2] = 2.0 * (x * z + w * y)
    R[..., 1, 0] = 2.0 * (x * y + w * z)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - w * x)
    R[..., 2, 0] = 2.0 * (x * z - w * y)
    R[..., 2, 1] = 2.0 * (y * z + w * x)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def quat_from_rotmat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), ``w >= 0``, of rotation matrices (..., 3, 3) (Shepperd's method, branch-free)."""
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    # The four candidate squared magnitudes; pick the largest per row for stability.
    cand = np.stack([1.0 + tr, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], axis=-1)[..., 0], 1e-300))
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s21, s02, s10 = R[..., 2, 1] + R[..., 1, 2], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 0] + R[..., 0, 1]
    q0 = np.stack([0.25 * s, d21 / s, d02 / s, d10 / s], axis=-1)
    q1 = np.stack([d21 / s, 0.25 * s, s10 / s, s02 / s], axis=-1)
    q2 = np.stack([d02 / s, s10 / s, 0.25 * s, s21 / s], axis=-1)
    q3 = np.stack([d10 / s, s02 / s, s21 / s, 0.25 * s], axis=-1)
    q = np.choose(k[..., None], [q0, q1, q2, q3])
    q = q * np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return quat_normalize(q)


def quat_from_yaw(yaw_rad: np.ndarray) -> np.ndarray:
    """Level attitude with heading ``yaw_rad`` (ENU: counter-clockwise from east about +z), (..., 4)."""
    h = 0.5 * np.asarray(yaw_rad, dtype=np.float64)
    z = np.zeros_like(h)
    return np.stack([np.cos(h), z, z, np.sin(h)], axis=-1)


def quat_to_rpy(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll about x_B, pitch about y_B, yaw about z of the parent), (..., 3) rad.

    In FLU bodies +pitch is nose down; in FRD bodies +pitch is nose up.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


# --------------------------------------------------------------------------- ENU/FLU <-> NED/FRD


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) ENU -> NED: (north, east, down) = (y, x, -z)."""
    v = np.asarray(v_enu, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def quat_flu_enu_to_frd_ned(q_enu_flu_wxyz: np.ndarray) -> np.ndarray:
    """Attitude body FLU -> world ENU (wxyz, (..., 4)) to PX4's body FRD -> world NED, unit norm, w >= 0.

    ``q_NED_FRD = q_NED_ENU ⊗ q_ENU_FLU ⊗ q_FLU_FRD``: nose north level is PX4 yaw 0, nose east +90 deg.
    """
    q = np.asarray(q_enu_flu_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    out = quat_mul(quat_mul(Q_NED_ENU, q), Q_FLU_FRD)
    return np.where(out[..., :1] < 0.0, -out, out)


def quat_flu_enu_to_frd_ned_one(q_enu_flu_wxyz: np.ndarray | tuple[float, float, float, float]) -> np.ndarray:
    """:func:`quat_flu_enu_to_frd_ned` of one quaternion (4,), on plain floats (a MAVLink message's conversion,
    ~20x faster than the batched numpy path at batch size one); equal to it to rounding.

    ``Q_NED_ENU ⊗ (w, x, y, z) ⊗ Q_FLU_FRD = -(w + z, x + y, x - y, w - z) / sqrt(2)``; like the batched
    path it is an involution (the same function converts back).
    """
    w, x, y, z = (float(v) for v in q_enu_flu_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    k = math.sqrt(0.5) / n
    a, b, c, d = k * (w + z), k * (x + y), k * (x - y), k * (w - z)
    if a > 0.0:  # the result is -(a, b, c, d); keep w >= 0
        a, b, c, d = -a, -b, -c, -d
    return np.array([-a, -b, -c, -d])


def yaw_ned_rad(q_ned_frd_wxyz: np.ndarray) -> np.ndarray:
    """PX4 heading (rad, clockwise from north) of FRD -> NED quaternions."""
    w, x, y, z = np.moveaxis(np.asarray(q_ned_frd_wxyz, dtype=np.float64), -1, 0)
    return np.asarray(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
