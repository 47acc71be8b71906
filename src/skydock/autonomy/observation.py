"""The paper's 12-d observation (Eq. obs):

    o_t = [e_hat (3), v_C (3), tau_V, s_V, v_hat_M,x, v_hat_M,y, t_n, a_z,t-1]

e_hat: estimated child-to-deck vector (world ENU, m); v_C: child velocity (world, m/s);
tau_V: marker staleness (s); s_V: marker visibility flag; v_hat_M,xy: broadcast carrier
velocity (m/s); t_n: time since the terminal phase started over the time limit;
a_z,t-1: previous normalised vertical action.
"""

from __future__ import annotations

import numpy as np

OBS_NAMES: tuple[str, ...] = (
    "e_hat_x_m",
    "e_hat_y_m",
    "e_hat_z_m",
    "v_C_x_m_s",
    "v_C_y_m_s",
    "v_C_z_m_s",
    "tau_V_s",
    "s_V",
    "v_M_x_m_s",
    "v_M_y_m_s",
    "t_n",
    "a_z_prev",
)
OBS_DIM = len(OBS_NAMES)

# Slices into the observation, for controllers that read it.
E_HAT = slice(0, 3)
V_C = slice(3, 6)
TAU_V = 6
S_V = 7
V_M_XY = slice(8, 10)
T_N = 10
A_Z_PREV = 11


def build_observation(
    e_hat_m: np.ndarray,
    v_C_m_s: np.ndarray,
    tau_v_s: np.ndarray,
    s_v: np.ndarray,
    v_M_xy_m_s: np.ndarray,
    t_n: np.ndarray,
    a_z_prev: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Stack the observation into ``out`` (N, 12) float32 (allocated if None)."""
    n = e_hat_m.shape[0]
    if out is None:
        out = np.empty((n, OBS_DIM), dtype=np.float32)
    out[:, E_HAT] = e_hat_m
    out[:, V_C] = v_C_m_s
    out[:, TAU_V] = tau_v_s
    out[:, S_V] = s_v
    out[:, V_M_XY] = v_M_xy_m_s
    out[:, T_N] = t_n
    out[:, A_Z_PREV] = a_z_prev
    return out
