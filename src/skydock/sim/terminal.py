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
from typing import Any

import numpy as np

from skydock.config import SkydockConfig
from skydock.disturbances import OUProcess, wake_force_n
from skydock.errors import SkydockError
from skydock.rng import SEED_SPACE_TRAIN, EpisodeStreams, NoiseBlock
from skydock.sim.recovery_loop import (
    EPISODE_FIELDS,
    REWARD_TERMS,
    SENSOR_COMPONENTS,
    EpisodeRows,
    LoopViews,
    RecoveryLoop,
    StepResult,
    episode_streams,
    sample_scenarios,
)

__all__ = ["EPISODE_FIELDS", "REWARD_TERMS", "StepResult", "TerminalRecoverySim"]

# Random components: the loop's sensors plus this world's physics noise. Each has a
# per-step stream (drawn only by the noise prefetcher) and a "/reset" stream.
COMPONENTS = (*SENSOR_COMPONENTS, "gust", "carrier")


class TerminalRecoverySim(LoopViews, EpisodeRows):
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
        if self.cfg.sensors.marker.model == "rendered":
            raise SkydockError(
                "sensors.marker.model = rendered needs camera poses, which the first-order terminal world does not "
                "have: use the MuJoCo world (--world rigid)"
            )
        self.dt = self.cfg.timing.control_dt_s
        self.auto_reset = auto_reset
        self.track_stats = track_stats
        self.seed_space = seed_space
        self.difficulty = float(np.clip(difficulty, 0.0, 1.0))
        # float32 state: positions stay at micrometre resolution over an episode, and the
        # batched arithmetic runs about twice as fast as in float64.
        self.dtype: Any = np.float32
        t = self.cfg.terminal
        self.loop = RecoveryLoop(n_envs, self.cfg, self.dtype, auto_reset, track_stats, t.use_blend, t.gate_enabled)
        self.max_steps = self.loop.max_steps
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
        gust = c.disturbances.gust
        self.gust_C = OUProcess(n, 3, gust.correlation_time_s, self.dt, F)
        self.gust_M = OUProcess(n, 3, gust.correlation_time_s, self.dt, F)
        self.accel_M = OUProcess(n, 3, c.carrier.accel_correlation_time_s, self.dt, F)
        self._leak = math.exp(-self.dt / c.carrier.velocity_hold_time_s)

    def seed(self, seed: int, episodes: np.ndarray | None = None) -> None:
        """Re-seed with campaign seed ``seed`` and start episodes ``episodes`` (default 0..N-1) in the rows.

        Every random number of an episode comes from streams keyed by (seed, seed space, episode
        index) (:class:`~skydock.rng.EpisodeStreams`): an episode is the same in any batch and row.
        Rows that end under ``auto_reset`` start the next indices in row order.
        """
        self._seed = int(seed)
        n = self.n
        eps = np.arange(n, dtype=np.int64) if episodes is None else np.asarray(episodes, dtype=np.int64).reshape(n)
        plan = [
            NoiseBlock("gust", "normal", (2, n, 3), 1),
            NoiseBlock("carrier", "normal", (n, 3), 0),
            *self.loop.noise_plan(),
        ]
        old: EpisodeStreams | None = getattr(self, "noise", None)
        if old is not None:
            old.close()
        self.noise: EpisodeStreams = episode_streams(
            n, self._seed, self.seed_space, plan, self.dtype, threaded=n >= self.cfg.terminal.prefetch_min_envs
        )
        self.rng = self.noise
        self.loop.attach_streams(self.noise)
        self._next_episode = int(eps.max()) + 1 if eps.size else 0
        self._start(np.arange(n), eps)

    def close(self) -> None:
        """Stop the noise worker thread (also done at interpreter exit)."""
        self.noise.close()

    def set_difficulty(self, difficulty: float) -> None:
        """Curriculum difficulty in [0, 1], applied to episodes that start from now on."""
        self.difficulty = float(np.clip(difficulty, 0.0, 1.0))

    def reset(self, seed: int | None = None, episodes: np.ndarray | None = None) -> np.ndarray:
        """Reset every row; returns the observation (N, 12).

        With ``seed``: re-seed and start ``episodes`` (default 0..N-1). Without: the rows start the
        campaign's next episode indices.
        """
        if seed is not None:
            self.seed(seed, episodes)
        else:
            if episodes is None:
                episodes = self._next_episode + np.arange(self.n)
            self._next_episode = max(self._next_episode, int(np.max(episodes)) + 1)
            self._start(np.arange(self.n), np.asarray(episodes))
        return self.obs.copy()

    # ------------------------------------------------------------------ episodes

    def _reset_state(self, idx: np.ndarray) -> None:
        """The batched reset of rows ``idx`` (their episodes' streams already started and bound)."""
        k = idx.shape[0]
        if k == 0:
            return
        sc = sample_scenarios(self.rng, k, self.cfg, self.difficulty)
        self.tau[idx] = sc.tau_s
        self.k_dw[idx] = sc.k_dw_n
        self.v_M0[idx] = sc.v_M0_m_s
        self.dv_M[idx] = 0.0
        self.p_M[idx] = 0.0
        self.v_M[idx] = self.v_M0[idx]
        self.p_C[idx] = self.p_M[idx] - sc.e0_m
        self.v_C[idx] = self.v_M0[idx] + sc.v_rel0_m_s
        self.tilt_static[idx] = sc.tilt_static_rad
        self.tilt_amp[idx] = sc.tilt_amp_rad
        self.tilt_freq[idx] = sc.tilt_freq_hz
        self.tilt_phase[idx] = sc.tilt_phase_rad
        self.tilt[idx] = self.tilt_static[idx] + self.tilt_amp[idx] * np.sin(self.tilt_phase[idx])
        self.gust_C.reset(idx, sc.gust_sigma_n, sc.gust_w0_child)
        self.gust_M.reset(idx, sc.gust_sigma_n, sc.gust_w0_carrier)
        self.accel_M.reset(idx, sc.accel_sigma_m_s2, sc.accel_w0)
        self.loop.reset_rows(idx, self.p_C[idx], self.v_C[idx], self.p_M[idx], self.v_M[idx], self.tilt[idx])

    # ------------------------------------------------------------------ step

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every row by one control step with normalised actions (N, 3)."""
        c, dt, F = self.cfg, self.dt, self.dtype
        a, v_ref = self.loop.command(action)

        # child: exact first-order response over dt with the forces held
        e = self.p_M - self.p_C
        f = wake_force_n(e[:, :2], -e[:, 2], self.k_dw, c.disturbances.wake)
        w_gust, w_carrier, *sensor_noise = self.noise.take()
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
        t_s = ((self.loop.steps + 1) * dt).astype(F)
        self.tilt = self.tilt_static + self.tilt_amp * np.sin(
            (2.0 * math.pi * self.tilt_freq * t_s)[:, None] + self.tilt_phase
        )

        res, _ = self.loop.observe(a, self.p_C, self.v_C, self.p_M, self.v_M, self.tilt, sensor_noise)
        if res.done_rows.size and self.auto_reset:
            self._reset_rows(res.done_rows)
            res.obs[res.done_rows] = self.loop.obs[res.done_rows]
        self.loop.obs = res.obs
        return res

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
