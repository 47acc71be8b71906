"""Action mapping (Eq. action) and the lateral policy/visual-servo blend.

The policy's normalised action a in [-1, 1]^3 is a carrier-relative velocity command
v_r^d = diag(1.5, 1.5, 1.0) a (m/s, world axes, z up): the child's velocity relative to
the carrier. The child's velocity reference is v_hat_M + v_r^d when feed-forward of the
broadcast carrier velocity is on (the default), else v_r^d alone.
"""

from __future__ import annotations

import numpy as np

from skydock.config import ActionConfig, BlendConfig


def action_to_relative_velocity(action: np.ndarray, cfg: ActionConfig) -> np.ndarray:
    """Clip to [-1, 1] and scale: (N, 3) carrier-relative velocity command, m/s."""
    scale = np.array([cfg.scale_xy_m_s, cfg.scale_xy_m_s, cfg.scale_z_m_s], dtype=action.dtype)
    return np.clip(action, -1.0, 1.0) * scale


def relative_to_action(v_rel_m_s: np.ndarray, cfg: ActionConfig) -> np.ndarray:
    """Inverse of :func:`action_to_relative_velocity` (clipped to [-1, 1])."""
    scale = np.array([cfg.scale_xy_m_s, cfg.scale_xy_m_s, cfg.scale_z_m_s], dtype=v_rel_m_s.dtype)
    return np.clip(v_rel_m_s / scale, -1.0, 1.0)


def blend_lateral(v_rel_xy_policy_m_s: np.ndarray, e_hat_xy_m: np.ndarray, cfg: BlendConfig) -> np.ndarray:
    """w * policy + (1 - w) * visual servo (k * e_hat_xy), lateral only (N, 2)."""
    w = cfg.policy_weight
    return w * v_rel_xy_policy_m_s + (1.0 - w) * cfg.servo_gain_1_s * e_hat_xy_m


def velocity_reference(v_rel_cmd_m_s: np.ndarray, v_M_hat_m_s: np.ndarray, cfg: ActionConfig) -> np.ndarray:
    """Child velocity reference (N, 3), world ENU, m/s."""
    return v_rel_cmd_m_s + v_M_hat_m_s if cfg.feedforward_carrier_velocity else v_rel_cmd_m_s
