"""Stabilising velocity-feedback teacher: the expert the policy is warm-started from.

Lateral: relative velocity command k_p * e_hat_xy (saturated), with damping on the
measured relative velocity. Vertical: a height schedule, descending inside an approach
funnel above the gate height and slowly below it, with velocity feedback on the child's
measured vertical speed so that a steady disturbance (the carrier wake) is largely
rejected. It reads only the observation.
"""

from __future__ import annotations

import numpy as np

from skydock.autonomy.observation import E_HAT, V_C, V_M_XY
from skydock.config import AutonomyConfig


def _saturate(v: np.ndarray, vmax: float) -> np.ndarray:
    n = np.sqrt((v * v).sum(axis=1, keepdims=True))
    return v * np.minimum(1.0, vmax / np.maximum(n, 1e-9))


class TeacherController:
    name = "teacher"

    def __init__(self, cfg: AutonomyConfig, vertical_feedback: float = 2.0) -> None:
        self.cfg = cfg
        self.kv_z = vertical_feedback

    def act(self, obs: np.ndarray) -> np.ndarray:
        t, a, g = self.cfg.teacher, self.cfg.action, self.cfg.gate
        o = obs.astype(np.float64)
        e = o[:, E_HAT]
        v_c = o[:, V_C]
        v_rel_xy = v_c[:, :2] - o[:, V_M_XY]  # child relative to carrier
        r = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        gap = -e[:, 2]
        cmd_xy = _saturate(t.kp_xy_1_s * e[:, :2] - t.kd_xy * v_rel_xy, t.vxy_max_m_s)

        above = gap - g.gate_height_m
        funnel = t.descend_radius_m + 0.5 * np.maximum(above, 0.0)
        approach = -np.minimum(t.approach_descent_m_s, t.height_gain_1_s * above + t.final_descent_m_s)
        target_vz = np.where(above > 0.0, approach, -t.final_descent_m_s)
        target_vz = np.where(r < funnel, target_vz, 0.0)
        cmd_z = target_vz + self.kv_z * (target_vz - v_c[:, 2])

        out = np.empty((o.shape[0], 3))
        out[:, 0] = cmd_xy[:, 0] / a.scale_xy_m_s
        out[:, 1] = cmd_xy[:, 1] / a.scale_xy_m_s
        out[:, 2] = cmd_z / a.scale_z_m_s
        return np.clip(out, -1.0, 1.0)
