"""PD baseline with the same interface as a policy.

Lateral: v_rel_cmd = k_p e_hat_xy + k_d d/dt(e_hat_xy), with d/dt e = v_hat_M - v_C
(from the observation). Vertical: descend at k_pz * gap (limited to vz_max) while the
estimated radius is inside ``descend_radius``, else hold. Gains come from the config
(tuned by `skydock tune`).
"""

from __future__ import annotations

import numpy as np

from skydock.autonomy.observation import E_HAT, V_C, V_M_XY
from skydock.config import AutonomyConfig


class PDController:
    name = "pd"

    def __init__(self, cfg: AutonomyConfig) -> None:
        self.cfg = cfg

    def act(self, obs: np.ndarray) -> np.ndarray:
        p, a = self.cfg.pd, self.cfg.action
        o = obs.astype(np.float64)
        e = o[:, E_HAT]
        e_dot_xy = o[:, V_M_XY] - o[:, V_C][:, :2]
        r = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        gap = np.maximum(-e[:, 2], 0.0)
        out = np.empty((o.shape[0], 3))
        out[:, :2] = (p.kp_xy_1_s * e[:, :2] + p.kd_xy * e_dot_xy) / a.scale_xy_m_s
        out[:, 2] = (
            np.where(r < p.descend_radius_m, -np.minimum(p.vz_max_m_s, p.kp_z_1_s * gap + p.vz_min_m_s), 0.0)
            / a.scale_z_m_s
        )
        return np.clip(out, -1.0, 1.0)
