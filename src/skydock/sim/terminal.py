"""Batched terminal-recovery simulator (numpy), the training world.

One row per environment. Every control step (``timing.control_dt_s``):

1. the normalised action becomes a carrier-relative velocity command (optionally
   blended with a visual servo), the safety gate supervises its vertical part, and the
   broadcast carrier velocity is added as feed-forward;
2. the child's velocity follows its reference with a first-order response (the PX4
   stand-in, time constant sampled per episode), disturbed by the carrier-wake
   surrogate and an OU gust force. The response is integrated *exactly* over the
   control interval (zero-order hold on the reference and the forces), which equals
   stepping it at the 4 ms physics rate with the inputs held;
3. the carrier drifts with its sampled deck velocity, an OU acceleration and its own
   gust, and its attitude follows a static trim plus an oscillation;
4. capture, touchdown and region checks set the outcome; all sensors are sampled;
   the estimator, the gate and the observation are updated; the reward is computed
   from the true state, each term reported separately.

Frames: world ENU, z up. ``e = p_M - p_C`` is the child-to-deck vector (the paper's
e_RTK), where p_M is the deck centre and p_C the child's landing-gear reference point,
so a seated child has e = 0 and the landing-gear gap is ``-e_z``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skydock.autonomy.action import action_to_relative_velocity, blend_lateral, velocity_reference
from skydock.autonomy.estimator import RelativeStateEstimator
from skydock.autonomy.observation import OBS_DIM, build_observation
from skydock.autonomy.safety_gate import SafetyGate, gate_conditions, supervise_vertical
from skydock.config import SkydockConfig
from skydock.disturbances import OUProcess, wake_force_n
from skydock.rng import SEED_SPACE_TRAIN, NoisePrefetcher, component_rng
from skydock.sensors import MarkerDetector, RangeSensor, RelativeStateBias, RTKReceiver
from skydock.sim.outcomes import Outcome

REWARD_TERMS: tuple[str, ...] = (
    "planar_error",
    "planar_speed",
    "height_error",
    "action_effort",
    "closing_rate",
    "visibility",
    "success",
)

# Random components. Each has a per-step stream (drawn only by the noise prefetcher)
# and a "/reset" stream for what is drawn when an episode starts.
COMPONENTS = (
    "rtk_child",
    "rtk_carrier",
    "relative_bias",
    "marker",
    "range",
    "telemetry",
    "gust",
    "carrier",
)

# Per-episode statistics reported when an episode ends (for metrics and failure classes).
EPISODE_FIELDS: tuple[str, ...] = (
    "outcome",
    "length_s",
    "time_to_dock_s",
    "planar_error_m",
    "final_planar_speed_m_s",
    "final_vertical_speed_m_s",
    "return",
    "gate_pauses",
    "gate_open_s",
    "initial_radius_m",
    "initial_height_m",
    "first_marker_s",
    "sv0_run_inside_max_s",
    "tau_exceeded_inside",
    "max_vxy_over_deck_m_s",
    "tilt_max_deg",
    "tilt_fail_s",
    "boundary_hold_max_s",
    "estimate_error_max_m",
)


@dataclass
class StepResult:
    """Output of one batched step (arrays over rows)."""

    obs: np.ndarray  # (N, 12) observation after the step (after auto-reset for done rows)
    reward: np.ndarray  # (N,)
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool (time limit)
    outcome: np.ndarray  # (N,) int Outcome of rows that ended this step, RUNNING otherwise
    reward_terms: dict[str, np.ndarray]  # each (N,), summing to reward
    final_obs: np.ndarray  # (N, 12) observation at the end of the episode (valid where done)
    episodes: dict[str, np.ndarray] = field(default_factory=dict)  # EPISODE_FIELDS for rows that ended
    done_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


class TerminalRecoverySim:
    """N terminal-recovery environments stepped together.

    ``auto_reset``: rows that end are reset in the same step (their last observation is
    in ``final_obs``). Without it, ended rows stay frozen (reward 0) until :meth:`reset`,
    which is what the held-out evaluation uses so that every controller sees exactly
    the same episodes.
    """

    def __init__(
        self,
        n_envs: int,
        cfg: SkydockConfig | None = None,
        seed: int = 0,
        seed_space: int = SEED_SPACE_TRAIN,
        difficulty: float = 1.0,
        auto_reset: bool = True,
        track_stats: bool = True,
    ) -> None:
        if n_envs < 1:
            raise ValueError("n_envs must be >= 1")
        self.n = n_envs
        self.cfg = cfg if cfg is not None else SkydockConfig()
        self.dt = self.cfg.timing.control_dt_s
        self.auto_reset = auto_reset
        self.track_stats = track_stats
        self.seed_space = seed_space
        self.difficulty = float(np.clip(difficulty, 0.0, 1.0))
        self.max_steps = math.ceil(self.cfg.episode.time_limit_s / self.dt - 1e-9)
        # float32 state: positions stay at micrometre resolution over an episode, and the
        # batched arithmetic runs about twice as fast as in float64.
        self.dtype: Any = np.float32
        self._allocate()
        self.seed(seed)

    # ------------------------------------------------------------------ set-up

    def _allocate(self) -> None:
        n, c, F = self.n, self.cfg, self.dtype
        self.p_C = np.zeros((n, 3), dtype=F)
        self.v_C = np.zeros((n, 3), dtype=F)
        self.p_M = np.zeros((n, 3), dtype=F)
        self.v_M = np.zeros((n, 3), dtype=F)
        self.v_M0 = np.zeros((n, 3), dtype=F)
        self.dv_M = np.zeros((n, 3), dtype=F)
        self.tau = np.full(n, 0.25, dtype=F)
        self.k_dw = np.zeros(n, dtype=F)
        self.tilt_static = np.zeros((n, 2), dtype=F)
        self.tilt_amp = np.zeros((n, 2), dtype=F)
        self.tilt_freq = np.zeros(n, dtype=F)
        self.tilt_phase = np.zeros((n, 2), dtype=F)
        self.tilt = np.zeros((n, 2), dtype=F)
        self.steps = np.zeros(n, dtype=np.int64)
        self.a_z_prev = np.zeros(n, dtype=F)
        self.r_prev = np.zeros(n, dtype=F)
        self.ended = np.zeros(n, dtype=bool)
        self.ep_return = np.zeros(n)
        self.v_M_meas = np.zeros((n, 3), dtype=F)
        self.tilt_meas = np.zeros((n, 2), dtype=F)
        self.gap_hat = np.zeros(n, dtype=F)
        self.e_hat = np.zeros((n, 3), dtype=F)
        self.obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        self._stats = {k: np.zeros(n) for k in EPISODE_FIELDS}
        self._run_sv0 = np.zeros(n)
        self._run_boundary = np.zeros(n)
        self._err_avg = np.zeros(n)
        self._was_authorized = np.zeros(n, dtype=bool)
        gust = c.disturbances.gust
        self.gust_C = OUProcess(n, 3, gust.correlation_time_s, self.dt, F)
        self.gust_M = OUProcess(n, 3, gust.correlation_time_s, self.dt, F)
        self.accel_M = OUProcess(n, 3, c.carrier.accel_correlation_time_s, self.dt, F)
        self._leak = math.exp(-self.dt / c.carrier.velocity_hold_time_s)
        self.gate = SafetyGate(n, c.autonomy.gate, self.dt)
        self.estimator = RelativeStateEstimator(
            n, c.autonomy.estimator, self.dt, c.sensors.marker.latency_max_steps, c.episode.tau_v_cap_s, F
        )

    def seed(self, seed: int) -> None:
        """Re-seed every component (one generator per component) and reset all rows."""
        self._seed = int(seed)
        names = ("initial", *COMPONENTS, *tuple(f"{c}/reset" for c in COMPONENTS))
        rng = {name: component_rng(self._seed, name, self.seed_space) for name in names}
        s, n = self.cfg.sensors, self.n
        self.rng = rng
        F = self.dtype
        self.rtk_C = RTKReceiver(s.rtk, rng["rtk_child/reset"], F)
        self.rtk_M = RTKReceiver(s.rtk, rng["rtk_carrier/reset"], F)
        self.rel_bias = RelativeStateBias(n, s.relative_bias, self.dt, rng["relative_bias/reset"], F)
        self.marker = MarkerDetector(n, s.marker, self.dt, rng["marker/reset"], F)
        self.range = RangeSensor(s.range, rng["range/reset"], F)
        plan = [
            (rng["gust"], "normal", (2, n, 3)),
            (rng["carrier"], "normal", (n, 3)),
            (rng["rtk_child"], "normal", (2, n, 3)),
            (rng["rtk_carrier"], "normal", (n, 3)),
            (rng["relative_bias"], "normal", (n, 2)),
            (rng["telemetry"], "normal", (n, 5)),
            (rng["marker"], "normal", (2, n, 2)),
            (rng["marker"], "uniform", (n,)),
            (rng["range"], "normal", (n,)),
            (rng["range"], "uniform", (n,)),
        ]
        old: NoisePrefetcher | None = getattr(self, "noise", None)
        if old is not None:
            old.close()
        self.noise: NoisePrefetcher = NoisePrefetcher(plan, F, threaded=n >= self.cfg.terminal.prefetch_min_envs)
        self._reset_rows(np.arange(n))

    def close(self) -> None:
        """Stop the noise worker thread (also done at interpreter exit)."""
        self.noise.close()

    def set_difficulty(self, difficulty: float) -> None:
        """Curriculum difficulty in [0, 1], applied to episodes that start from now on."""
        self.difficulty = float(np.clip(difficulty, 0.0, 1.0))

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every row (re-seeding first if ``seed`` is given); returns the observation (N, 12)."""
        if seed is not None:
            self.seed(seed)
        else:
            self._reset_rows(np.arange(self.n))
        return self.obs.copy()

    # ------------------------------------------------------------------ episodes

    def _reset_rows(self, idx: np.ndarray) -> None:
        c, d, k = self.cfg, self.difficulty, idx.shape[0]
        if k == 0:
            return
        g = self.rng["initial"]
        ic, cm = c.initial, c.carrier
        u = g.random((k, 12))
        w = g.standard_normal((k, 8))
        r0 = ic.planar_radius_min_m + u[:, 0] * d * (ic.planar_radius_max_m - ic.planar_radius_min_m)
        ang = 2.0 * math.pi * u[:, 1]
        h0 = ic.height_min_m + u[:, 2] * d * (ic.height_max_m - ic.height_min_m)
        self.tau[idx] = ic.time_constant_min_s + u[:, 3] * (ic.time_constant_max_s - ic.time_constant_min_s)
        wk = c.disturbances.wake
        self.k_dw[idx] = d * (wk.k_dw_min_n + u[:, 4] * (wk.k_dw_max_n - wk.k_dw_min_n))
        vmax = d * cm.deck_velocity_max_m_s
        self.v_M0[idx, 0] = vmax * (2.0 * u[:, 5] - 1.0)
        self.v_M0[idx, 1] = vmax * (2.0 * u[:, 6] - 1.0)
        self.v_M0[idx, 2] = 0.0
        self.dv_M[idx] = 0.0
        self.p_M[idx] = 0.0
        self.v_M[idx] = self.v_M0[idx]
        self.p_C[idx, 0] = -r0 * np.cos(ang)
        self.p_C[idx, 1] = -r0 * np.sin(ang)
        self.p_C[idx, 2] = h0
        self.v_C[idx] = self.v_M0[idx] + d * ic.velocity_sigma_m_s * w[:, 0:3]
        deg = math.pi / 180.0
        self.tilt_static[idx] = d * cm.tilt_static_sigma_deg * deg * w[:, 3:5]
        self.tilt_amp[idx] = d * cm.tilt_osc_amplitude_max_deg * deg * u[:, 7:9]
        self.tilt_freq[idx] = cm.tilt_osc_freq_min_hz + u[:, 9] * (cm.tilt_osc_freq_max_hz - cm.tilt_osc_freq_min_hz)
        self.tilt_phase[idx] = 2.0 * math.pi * u[:, 10:12]
        self.tilt[idx] = self.tilt_static[idx] + self.tilt_amp[idx] * np.sin(self.tilt_phase[idx])
        gust = c.disturbances.gust
        gr = self.rng["gust/reset"]
        sig = np.asarray(d * gust.sigma_max_n * gr.random(k))
        frac = np.array([1.0, 1.0, gust.vertical_fraction])
        self.gust_C.reset(idx, sig[:, None] * frac, gr.standard_normal((k, 3)))
        self.gust_M.reset(idx, sig[:, None] * frac, gr.standard_normal((k, 3)))
        acc = d * cm.accel_sigma_m_s2 * np.array([1.0, 1.0, 0.0])
        self.accel_M.reset(idx, np.broadcast_to(acc, (k, 3)).copy(), self.rng["carrier/reset"].standard_normal((k, 3)))

        self.rel_bias.reset(idx)
        self.marker.reset(idx)
        self.gate.reset(idx)
        self.steps[idx] = 0
        self.a_z_prev[idx] = 0.0
        self.ended[idx] = False
        self.ep_return[idx] = 0.0
        self._was_authorized[idx] = False
        self._run_sv0[idx] = 0.0
        self._run_boundary[idx] = 0.0
        self._err_avg[idx] = 0.0
        for arr in self._stats.values():
            arr[idx] = 0.0
        e = self.p_M[idx] - self.p_C[idx]
        self.r_prev[idx] = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        st = self._stats
        st["initial_radius_m"][idx] = self.r_prev[idx]
        st["initial_height_m"][idx] = -e[:, 2]
        st["first_marker_s"][idx] = np.nan
        st["time_to_dock_s"][idx] = np.nan

        # first navigation sample: RTK and telemetry only (no marker frame delivered yet)
        pc, vc = self.rtk_C.measure(self.p_C[idx], self.v_C[idx])
        pm = self.rtk_M.measure_position(self.p_M[idx])
        tel = self.rng["telemetry/reset"].standard_normal((k, 5))
        self.v_M_meas[idx] = self.v_M[idx] + c.sensors.telemetry.carrier_velocity_sigma_m_s * tel[:, :3]
        self.tilt_meas[idx] = self.tilt[idx] + c.sensors.telemetry.carrier_tilt_sigma_deg * deg * tel[:, 3:5]
        e_rtk = pm - pc + self.rel_bias.b[idx]
        self.estimator.reset(idx, e_rtk)
        self.e_hat[idx] = e_rtk
        self.gap_hat[idx] = -e_rtk[:, 2]
        obs = build_observation(
            e_rtk,
            vc,
            self.estimator.tau_v[idx],
            self.estimator.s_v[idx],
            self.v_M_meas[idx, :2],
            np.zeros(k),
            np.zeros(k),
        )
        self.obs[idx] = obs

    # ------------------------------------------------------------------ step

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every row by one control step with normalised actions (N, 3)."""
        c, dt, n = self.cfg, self.dt, self.n
        F = self.dtype
        a = np.clip(np.asarray(action, dtype=F).reshape(n, 3), -1.0, 1.0)
        a = np.nan_to_num(a)
        v_cmd = action_to_relative_velocity(a, c.autonomy.action)
        if c.terminal.use_blend:
            v_cmd[:, :2] = blend_lateral(v_cmd[:, :2], self.e_hat[:, :2], c.autonomy.blend)
        if c.terminal.gate_enabled:
            v_cmd[:, 2] = supervise_vertical(v_cmd[:, 2], self.gap_hat, self.gate.authorized, c.autonomy.gate)
        v_ref = velocity_reference(v_cmd, self.v_M_meas, c.autonomy.action)

        # child: exact first-order response over dt with the forces held
        e = self.p_M - self.p_C
        f = wake_force_n(e[:, :2], -e[:, 2], self.k_dw, c.disturbances.wake)
        w_gust, w_carrier, w_rtk_c, w_rtk_m, w_bias, w_tel, w_mk, u_mk, w_rng, u_rng = self.noise.take()
        f += self.gust_C.step(w_gust[0])
        tau = self.tau[:, None]
        alpha = np.exp(-dt / tau)
        v_ss = v_ref + tau * (f / c.vehicles.child_mass_kg)
        dv = self.v_C - v_ss
        self.p_C += v_ss * dt + dv * (tau * (1.0 - alpha))
        self.v_C = v_ss + dv * alpha

        # carrier: deck velocity + OU acceleration and gust, pulled back by position hold
        acc = self.accel_M.step(w_carrier)
        acc = acc + self.gust_M.step(w_gust[1]) / c.vehicles.carrier_mass_kg
        self.dv_M *= self._leak
        self.dv_M += acc * dt
        v_M_new = self.v_M0 + self.dv_M
        self.p_M += 0.5 * (self.v_M + v_M_new) * dt
        self.v_M = v_M_new
        self.steps += 1
        t_s = (self.steps * dt).astype(F)
        self.tilt = self.tilt_static + self.tilt_amp * np.sin(
            (2.0 * math.pi * self.tilt_freq * t_s)[:, None] + self.tilt_phase
        )

        # geometry and outcomes
        e = self.p_M - self.p_C
        gap = -e[:, 2]
        r = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        v_rel = self.v_C - self.v_M
        vxy = np.sqrt(v_rel[:, 0] ** 2 + v_rel[:, 1] ** 2)
        vz = v_rel[:, 2]
        sc = c.success
        running = ~self.ended
        on_deck = r < 0.5 * c.vehicles.deck_diameter_m
        envelope = (
            (r < sc.planar_radius_max_m) & (vxy < sc.planar_speed_max_m_s) & (np.abs(vz) < sc.vertical_speed_max_m_s)
        )
        success = running & (gap <= sc.seated_corridor_m) & on_deck & envelope
        crash = running & ~success & (gap <= 0.0) & on_deck
        left = running & ~success & (((gap < 0.0) & ~on_deck) | (r > sc.abort_radius_m) | (gap > sc.abort_height_m))
        finite = np.isfinite(r + gap + vxy + vz)  # NaN/inf in any child state propagate here
        fault = running & ~finite
        outcome = np.zeros(n, dtype=np.int64)
        outcome[left] = Outcome.LEFT_DECK
        outcome[crash] = Outcome.CRASH
        outcome[success] = Outcome.SUCCESS
        outcome[fault] = Outcome.NUMERICAL_FAULT
        terminated = outcome != Outcome.RUNNING
        truncated = running & ~terminated & (self.steps >= self.max_steps)
        outcome[truncated] = Outcome.GATE_TIMEOUT

        # sensors
        pc, vc = self.rtk_C.measure(self.p_C, self.v_C, w_rtk_c)
        pm = self.rtk_M.measure_position(self.p_M, w_rtk_m)
        e_rtk = pm - pc + self.rel_bias.step(w_bias)
        self.v_M_meas = self.v_M + c.sensors.telemetry.carrier_velocity_sigma_m_s * w_tel[:, :3]
        self.tilt_meas = self.tilt + math.radians(c.sensors.telemetry.carrier_tilt_sigma_deg) * w_tel[:, 3:5]
        mk = self.marker.step(e, None, w_mk, u_mk)
        true_range = np.where(on_deck, np.maximum(gap, 0.0), gap + c.terminal.carrier_agl_m)
        rng_val, rng_ok = self.range.measure(true_range, w_rng, u_rng)
        est = self.estimator.update(e_rtk, self.v_M_meas - vc, mk.e_xy_m, mk.valid, mk.age_steps, rng_val, rng_ok)
        self.e_hat = est.e_hat_m
        self.gap_hat = -est.e_hat_m[:, 2]

        # gate for the next command
        v_rel_meas = vc - self.v_M_meas
        r_hat = np.sqrt(est.e_hat_m[:, 0] ** 2 + est.e_hat_m[:, 1] ** 2)
        cond = gate_conditions(
            r_hat,
            est.tau_v_s,
            self.tilt_meas,
            v_rel_meas[:, 2],
            np.sqrt(v_rel_meas[:, 0] ** 2 + v_rel_meas[:, 1] ** 2),
            c.autonomy.gate,
        )
        status = self.gate.update(cond)

        # reward (true state), each term separately
        w = c.reward
        rho = (self.r_prev - r) / dt
        terms = {
            "planar_error": -w.planar_error * r,
            "planar_speed": -w.planar_speed * vxy,
            "height_error": -w.height_error * np.abs(gap),
            "action_effort": -w.action_effort * (a[:, 0] ** 2 + a[:, 1] ** 2 + a[:, 2] ** 2),
            "closing_rate": w.closing_rate * np.clip(rho, -1.0, 1.0),
            "visibility": w.visibility * est.s_v,
            "success": w.success_bonus * success.astype(F),
        }
        reward = terms["planar_error"].copy()
        for name in REWARD_TERMS[1:]:
            reward += terms[name]
        if not self.auto_reset:
            frozen = self.ended
            reward[frozen] = 0.0
            for arr in terms.values():
                arr[frozen] = 0.0
        if fault.any():
            reward[fault] = 0.0
        self.r_prev = r
        self.a_z_prev = a[:, 2]
        self.ep_return += reward

        obs = build_observation(
            est.e_hat_m, vc, est.tau_v_s, est.s_v, self.v_M_meas[:, :2], t_s / c.episode.time_limit_s, a[:, 2]
        )
        if fault.any():
            np.nan_to_num(obs, copy=False, nan=0.0, posinf=0.0, neginf=0.0)

        if self.track_stats:
            self._update_stats(r, vxy, on_deck, est.s_v, est.tau_v_s, est.e_hat_m, e, status.authorized, running)
        st = self._stats
        st["gate_pauses"] += (
            running & self._was_authorized & ~status.authorized & (self.gap_hat < c.autonomy.gate.gate_height_m)
        )
        self._was_authorized = status.authorized

        done = terminated | truncated
        done_rows = np.flatnonzero(done)
        episodes: dict[str, np.ndarray] = {}
        final_obs = obs
        if done_rows.size:
            st["outcome"][done_rows] = outcome[done_rows]
            st["length_s"][done_rows] = t_s[done_rows]
            st["time_to_dock_s"][done_rows] = np.where(success[done_rows], t_s[done_rows], np.nan)
            st["planar_error_m"][done_rows] = r[done_rows]
            st["final_planar_speed_m_s"][done_rows] = vxy[done_rows]
            st["final_vertical_speed_m_s"][done_rows] = vz[done_rows]
            st["return"][done_rows] = self.ep_return[done_rows]
            episodes = {k: v[done_rows].copy() for k, v in st.items()}
            final_obs = obs.copy()
            if self.auto_reset:
                self._reset_rows(done_rows)
                obs[done_rows] = self.obs[done_rows]
            else:
                self.ended[done_rows] = True
        self.obs = obs
        return StepResult(
            obs=obs,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            outcome=outcome,
            reward_terms=terms,
            final_obs=final_obs,
            episodes=episodes,
            done_rows=done_rows,
        )

    def _update_stats(
        self,
        r: np.ndarray,
        vxy: np.ndarray,
        on_deck: np.ndarray,
        s_v: np.ndarray,
        tau_v: np.ndarray,
        e_hat: np.ndarray,
        e: np.ndarray,
        authorized: np.ndarray,
        running: np.ndarray,
    ) -> None:
        """Per-episode log signatures used by the failure-class labelling."""
        st, dt, g = self._stats, self.dt, self.cfg.autonomy.gate
        t_s = self.steps * dt
        seen = s_v > 0.5
        first = np.isnan(st["first_marker_s"]) & seen
        st["first_marker_s"][first] = t_s[first]
        inside = r < 0.5
        self._run_sv0 = np.where(inside & ~seen, self._run_sv0 + dt, 0.0)
        np.maximum(st["sv0_run_inside_max_s"], self._run_sv0, out=st["sv0_run_inside_max_s"])
        # the marker, once acquired, went stale again inside the terminal region
        relost = inside & self.estimator.ever_seen & (tau_v >= g.tau_max_s)
        st["tau_exceeded_inside"] = np.maximum(st["tau_exceeded_inside"], relost)
        # lateral speed while over the deck and below the gate height ("arrives over the deck")
        near = on_deck & (-e[:, 2] < g.gate_height_m)
        np.maximum(st["max_vxy_over_deck_m_s"], np.where(near, vxy, 0.0), out=st["max_vxy_over_deck_m_s"])
        tilt_deg = np.degrees(np.abs(self.tilt).max(axis=1))
        np.maximum(st["tilt_max_deg"], tilt_deg, out=st["tilt_max_deg"])
        st["tilt_fail_s"] += dt * (tilt_deg >= g.tilt_max_deg)
        near_gate = (r > 0.6 * g.r_gate_m) & (r < 1.4 * g.r_gate_m) & (vxy < 0.1) & (tau_v < g.tau_max_s)
        self._run_boundary = np.where(near_gate, self._run_boundary + dt, 0.0)
        np.maximum(st["boundary_hold_max_s"], self._run_boundary, out=st["boundary_hold_max_s"])
        # estimate error in the terminal region with a fresh marker: a sustained offset there is
        # the relative-state bias the policy cannot see (class 3), not the RTK-only approach
        err = np.sqrt((e_hat[:, 0] - e[:, 0]) ** 2 + (e_hat[:, 1] - e[:, 1]) ** 2)
        # (sustained: the 1 s moving average, so the transient after acquisition does not count)
        fresh_inside = inside & (tau_v < g.tau_max_s)
        a = dt / 1.0
        self._err_avg = np.where(fresh_inside, (1.0 - a) * self._err_avg + a * err, 0.0)
        np.maximum(st["estimate_error_max_m"], self._err_avg, out=st["estimate_error_max_m"])
        st["gate_open_s"] += dt * (authorized & running)

    # ------------------------------------------------------------------ helpers

    def true_state(self) -> dict[str, np.ndarray]:
        """Privileged true state (for tests, logging and figures)."""
        e = self.p_M - self.p_C
        return {
            "e_rel_W_m": e.copy(),
            "v_C_W_m_s": self.v_C.copy(),
            "v_M_W_m_s": self.v_M.copy(),
            "tilt_rad": self.tilt.copy(),
        }
