"""The terminal phase's autonomy from measurements: estimator, safety gate, observation and command mapping.

One implementation for every world: the simulators' :class:`~skydock.sim.recovery_loop.RecoveryLoop`
feeds it the measurements its sensor models produce, the companion node
(:mod:`skydock.deploy.companion`) the ones its autopilot, link and camera deliver. Per control step:

1. :meth:`TerminalAutonomy.observe` with the step's measurements: the relative-state estimator
   (RTK offset fused with the marker), the safety gate's conditions and state, the 12-d observation;
2. the policy maps the observation to a normalised action;
3. :meth:`TerminalAutonomy.command` maps it to the child's velocity reference (world ENU): the
   action scale, the 85/15 lateral blend, the gate's vertical supervision, plus the carrier's velocity.

Frames: world ENU; ``e`` is deck centre minus the child's landing-gear point (the paper's e_RTK).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skydock.autonomy.action import blend_lateral, velocity_reference
from skydock.autonomy.estimator import EstimatorOutput, RelativeStateEstimator
from skydock.autonomy.observation import OBS_DIM, build_observation
from skydock.autonomy.safety_gate import GateStatus, SafetyGate, gate_conditions


class TerminalAutonomy:
    """Batched terminal autonomy for N rows (``cfg``: the root config; ``dtype`` of the state arrays)."""

    def __init__(self, n: int, cfg: Any, dtype: Any = np.float64, use_blend: bool = True, gate_enabled: bool = True):
        self.n, self.cfg, self.dtype = n, cfg, dtype
        self.dt = cfg.timing.control_dt_s
        self.use_blend, self.gate_enabled = use_blend, gate_enabled
        F = dtype
        self.v_M_meas = np.zeros((n, 3), dtype=F)  # carrier velocity as the child knows it
        self.v_rel_z_meas = np.zeros(n, dtype=F)  # measured child-minus-carrier vertical velocity (gate governor)
        self.tilt_meas = np.zeros((n, 2), dtype=F)
        self.gap_hat = np.zeros(n, dtype=F)
        self.e_hat = np.zeros((n, 3), dtype=F)
        self.obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        act = cfg.autonomy.action
        self._action_scale = np.array([act.scale_xy_m_s, act.scale_xy_m_s, act.scale_z_m_s], dtype=F)
        self.gate = SafetyGate(n, cfg.autonomy.gate, self.dt)
        self.estimator = RelativeStateEstimator(
            n, cfg.autonomy.estimator, self.dt, cfg.sensors.marker.latency_max_steps, cfg.episode.tau_v_cap_s, F
        )

    def reset(self, idx: np.ndarray, e_rtk_m: np.ndarray, v_C_meas: np.ndarray, v_M_meas: np.ndarray) -> None:
        """Start attempts in rows ``idx`` from their first navigation sample (RTK and link only, no marker yet).

        ``e_rtk_m`` (k, 3) deck minus gear from RTK; ``v_C_meas``, ``v_M_meas`` (k, 3) m/s. The carrier's tilt
        (:attr:`tilt_meas`) is set by the caller.
        """
        k = idx.shape[0]
        self.v_M_meas[idx] = v_M_meas
        self.v_rel_z_meas[idx] = v_C_meas[:, 2] - self.v_M_meas[idx, 2]
        self.estimator.reset(idx, e_rtk_m)
        self.e_hat[idx] = e_rtk_m
        self.gap_hat[idx] = -e_rtk_m[:, 2]
        self.gate.reset(idx, self.gap_hat[idx])
        self.obs[idx] = build_observation(
            e_rtk_m,
            v_C_meas,
            self.estimator.tau_v[idx],
            self.estimator.s_v[idx],
            self.v_M_meas[idx, :2],
            np.zeros(k),
            np.zeros(k),
        )

    def observe(
        self,
        e_rtk_m: np.ndarray,
        v_C_meas: np.ndarray,
        v_M_meas: np.ndarray,
        tilt_meas: np.ndarray,
        marker_e_xy_m: np.ndarray,
        marker_valid: np.ndarray,
        marker_age_s: np.ndarray,
        range_m: np.ndarray,
        range_ok: np.ndarray,
        t_frac: np.ndarray,
        a_z_prev: np.ndarray,
    ) -> tuple[EstimatorOutput, GateStatus, np.ndarray]:
        """One step's measurements (N rows) -> (estimate, gate status, observation (N, 12)).

        ``tilt_meas`` (N, 2) rad: the carrier's roll and pitch; ``marker_*``: the newest marker measurement
        delivered this step (planar offset, validity, age at delivery); ``range_*``: the gear-to-deck range
        sample; ``t_frac``: attempt time over the episode time limit; ``a_z_prev``: the last normalised
        vertical action.
        """
        self.v_M_meas = v_M_meas
        self.tilt_meas = tilt_meas
        est = self.estimator.update(
            e_rtk_m, self.v_M_meas - v_C_meas, marker_e_xy_m, marker_valid, marker_age_s, range_m, range_ok
        )
        self.e_hat = est.e_hat_m
        self.gap_hat = -est.e_hat_m[:, 2]
        v_rel_meas = v_C_meas - self.v_M_meas
        self.v_rel_z_meas = v_rel_meas[:, 2]
        r_hat = np.sqrt(est.e_hat_m[:, 0] ** 2 + est.e_hat_m[:, 1] ** 2)
        cond = gate_conditions(
            r_hat,
            est.tau_v_s,
            self.tilt_meas,
            v_rel_meas[:, 2],
            np.sqrt(v_rel_meas[:, 0] ** 2 + v_rel_meas[:, 1] ** 2),
            self.cfg.autonomy.gate,
            self.gap_hat,
        )
        status = self.gate.update(cond, self.gap_hat)
        obs = build_observation(est.e_hat_m, v_C_meas, est.tau_v_s, est.s_v, self.v_M_meas[:, :2], t_frac, a_z_prev)
        self.obs = obs
        return est, status, obs

    def command(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised action (N, 3) -> (clipped action, child velocity reference (N, 3) world ENU, m/s)."""
        c, n = self.cfg, self.n
        a = np.clip(np.asarray(action, dtype=self.dtype).reshape(n, 3), -1.0, 1.0)
        if not np.isfinite(a.sum()):  # rare: only then pay for the cleaning pass
            a = np.nan_to_num(a, nan=0.0)
        v_cmd = a * self._action_scale  # autonomy.action.action_to_relative_velocity, without its second clip
        if self.use_blend:
            v_cmd[:, :2] = blend_lateral(v_cmd[:, :2], self.e_hat[:, :2], c.autonomy.blend)
        if self.gate_enabled:
            v_cmd[:, 2] = self.gate.supervise(v_cmd[:, 2], self.gap_hat, self.v_rel_z_meas)
        return a, velocity_reference(v_cmd, self.v_M_meas, c.autonomy.action)


__all__ = ["TerminalAutonomy"]
