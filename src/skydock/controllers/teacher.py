"""Stabilising velocity-feedback teacher: the expert the policy is warm-started from.

Lateral: relative velocity command k_p * e_hat_xy - k_d * v_rel_xy, saturated.
Vertical: a height schedule (fast above the gate height, slowing towards it, slow
below it), switched on smoothly (logistic in the radius) only inside an approach funnel
that narrows to ``descend_radius`` at the gate height, with feedback on the child's
measured vertical speed so that the steady carrier-wake pull is largely rejected.
Misaligned below the gate height, it climbs back towards the gate height (retry).
Every piece is continuous so that a small MLP can imitate it. It reads only the
observation.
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

    def __init__(self, cfg: AutonomyConfig) -> None:
        self.cfg = cfg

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
        allowed_r = t.descend_radius_m + t.funnel_slope * np.maximum(above, 0.0)
        align = 0.5 * (1.0 + np.tanh((allowed_r - r) / (2.0 * t.align_softness_m)))  # logistic
        schedule = np.where(
            above > 0.0,
            -np.minimum(t.approach_descent_m_s, t.height_gain_1_s * above + t.final_descent_m_s),
            -t.final_descent_m_s,
        )
        climb = t.climb_gain_1_s * np.maximum(-above, 0.0)  # back up towards the gate height
        target_vz = align * schedule + (1.0 - align) * climb
        cmd_z = target_vz + t.vertical_feedback * (target_vz - v_c[:, 2])

        out = np.empty((o.shape[0], 3))
        out[:, 0] = cmd_xy[:, 0] / a.scale_xy_m_s
        out[:, 1] = cmd_xy[:, 1] / a.scale_xy_m_s
        out[:, 2] = cmd_z / a.scale_z_m_s
        return np.clip(out, -1.0, 1.0)
