"""The terminal-recovery loop shared by every simulated world (one implementation).

A world (the batched terminal simulator, the MuJoCo rigid-body world) owns the physics;
this module owns everything around it, identically for all worlds:

* :func:`sample_scenarios`: the per-episode randomisation (initial radius, height and
  velocity, response time constant, wake gain, deck velocity, carrier tilt, gust levels),
  drawn from the same streams in the same order, so two worlds given the same seed start
  the same episodes;
* :class:`RecoveryLoop`: the sensors (RTK, relative-state bias, marker camera, range,
  telemetry), the estimator, the safety gate, the action mapping (and blend), the capture
  and touchdown outcomes, the reward with its terms, the observation and the
  per-episode statistics.

Per control step a world calls ``loop.command(action)`` for the child's velocity
reference, advances its physics, then ``loop.observe(...)`` with the true state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from skydock.autonomy.terminal import TerminalAutonomy
from skydock.config import SkydockConfig
from skydock.rng import EpisodeStreams, NoiseBlock
from skydock.sensors import MarkerDetector, RangeSensor, RelativeStateBias, RTKReceiver
from skydock.sensors.marker import frames_per_interval
from skydock.sim.outcomes import Outcome

if TYPE_CHECKING:
    from skydock.vision.in_loop import RenderedMarkerDetector

REWARD_TERMS: tuple[str, ...] = (
    "planar_error",
    "planar_speed",
    "height_error",
    "action_effort",
    "closing_rate",
    "visibility",
    "success",
)

# Sensor components of the loop. Each has a per-step stream (drawn only by the world's
# noise prefetcher) and a "/reset" stream for what is drawn when an episode starts.
SENSOR_COMPONENTS = ("rtk_child", "rtk_carrier", "relative_bias", "marker", "range", "telemetry")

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
    "marker_wait_inside_s",
    "sv0_run_inside_max_s",
    "tau_exceeded_inside",
    "max_vxy_over_deck_m_s",
    "tilt_max_deg",
    "tilt_fail_s",
    "boundary_hold_max_s",
    "estimate_error_max_m",
    "unsafe_contact",
)


def capture_envelope(
    r_m: np.ndarray, gap_m: np.ndarray, v_xy_m_s: np.ndarray, v_z_m_s: np.ndarray, *, cfg: SkydockConfig
) -> np.ndarray:
    """(N,) bool: a capture (the paper's success): seated corridor reached on the deck inside the envelope.

    ``r_m`` planar offset from the deck centre, ``gap_m`` height of the landing gear above the
    deck, ``v_*`` the child's velocity relative to the deck (true state).
    """
    sc = cfg.success
    return (
        (gap_m <= sc.seated_corridor_m)
        & (r_m < 0.5 * cfg.vehicles.deck_diameter_m)
        & (r_m < sc.planar_radius_max_m)
        & (v_xy_m_s < sc.planar_speed_max_m_s)
        & (np.abs(v_z_m_s) < sc.vertical_speed_max_m_s)
    )


# What an episode draws when it starts (besides the per-step noise): the scenario streams and each
# sensor component's "/reset" stream.
SCENARIO_STREAMS = ("initial", "gust/reset", "carrier/reset")


def reset_stream_names(extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Names of the streams an episode of the loop draws from when it starts (plus ``extra``)."""
    return (*SCENARIO_STREAMS, *(f"{c}/reset" for c in SENSOR_COMPONENTS), *extra)


def episode_streams(
    n: int,
    seed: int,
    seed_space: int,
    plan: list[NoiseBlock],
    dtype: Any,
    threaded: bool = False,
    extra_reset: tuple[str, ...] = (),
) -> EpisodeStreams:
    """The per-episode streams of a world of ``n`` rows: the loop's reset streams (plus ``extra_reset``) and ``plan``."""
    return EpisodeStreams(n, seed, seed_space, reset_stream_names(extra_reset), plan, dtype, threaded)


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


@dataclass
class Scenarios:
    """Per-episode randomisation of ``k`` rows (world ENU; e = p_M - p_C)."""

    e0_m: np.ndarray  # (k, 3) initial child-to-deck vector (deck at the origin)
    v_rel0_m_s: np.ndarray  # (k, 3) initial child velocity relative to the deck
    tau_s: np.ndarray  # (k,) velocity-response time constant (terminal world)
    k_dw_n: np.ndarray  # (k,) wake gain
    v_M0_m_s: np.ndarray  # (k, 3) deck (carrier) velocity
    tilt_static_rad: np.ndarray  # (k, 2) carrier roll/pitch trim
    tilt_amp_rad: np.ndarray  # (k, 2) carrier attitude oscillation amplitude
    tilt_freq_hz: np.ndarray  # (k,)
    tilt_phase_rad: np.ndarray  # (k, 2)
    gust_sigma_n: np.ndarray  # (k, 3) OU gust std per axis (both vehicles)
    gust_w0_child: np.ndarray  # (k, 3) standard normals for the stationary start of the child's gust
    gust_w0_carrier: np.ndarray  # (k, 3)
    accel_sigma_m_s2: np.ndarray  # (k, 3) carrier OU acceleration std
    accel_w0: np.ndarray  # (k, 3)

    def tilt_at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Carrier roll/pitch (k, 2) at time ``t_s`` since the episode start."""
        t = np.asarray(t_s)
        return self.tilt_static_rad + self.tilt_amp_rad * np.sin(
            (2.0 * math.pi * self.tilt_freq_hz * t)[..., None] + self.tilt_phase_rad
        )


def sample_scenarios(rng: Any, k: int, cfg: SkydockConfig, difficulty: float) -> Scenarios:
    """Draw ``k`` episodes at curriculum ``difficulty`` from the ``initial``, ``gust/reset`` and ``carrier/reset`` streams.

    ``rng`` maps those names to generators (``numpy.random.Generator`` or the rows' per-episode
    :class:`~skydock.rng.RowStream`), each drawing row-first shapes ``(k, ...)``.

    Per episode: initial radius, bearing, height and velocity; response time constant; wake gain;
    deck velocity; carrier tilt trim and oscillation; gust level (``level_min_fraction``: the
    paper's reading puts every episode at the full level times the difficulty); carrier
    acceleration level (uniform in [0, ``accel_sigma_m_s2``] times the difficulty). The camera's
    per-episode randomisation (frame rate, latency, dropout, noise) is drawn by the marker model.
    """
    d = difficulty
    g = rng["initial"]
    ic, cm = cfg.initial, cfg.carrier
    u = g.random((k, 12))
    w = g.standard_normal((k, 8))
    r0 = ic.planar_radius_min_m + u[:, 0] * d * (ic.planar_radius_max_m - ic.planar_radius_min_m)
    ang = 2.0 * math.pi * u[:, 1]
    h0 = ic.height_min_m + u[:, 2] * d * (ic.height_max_m - ic.height_min_m)
    tau = ic.time_constant_min_s + u[:, 3] * (ic.time_constant_max_s - ic.time_constant_min_s)
    wk = cfg.disturbances.wake
    k_dw = d * (wk.k_dw_min_n + u[:, 4] * (wk.k_dw_max_n - wk.k_dw_min_n))
    vmax = d * cm.deck_velocity_max_m_s
    v_M0 = np.zeros((k, 3))
    v_M0[:, 0] = vmax * (2.0 * u[:, 5] - 1.0)
    v_M0[:, 1] = vmax * (2.0 * u[:, 6] - 1.0)
    e0 = np.stack([r0 * np.cos(ang), r0 * np.sin(ang), -h0], axis=1)
    deg = math.pi / 180.0
    gust = cfg.disturbances.gust
    gr = rng["gust/reset"]
    f_lo = gust.level_min_fraction
    sig = np.asarray(d * gust.sigma_max_n * (f_lo + (1.0 - f_lo) * gr.random(k)))
    frac = np.array([1.0, 1.0, gust.vertical_fraction])
    w_child = gr.standard_normal((k, 3))
    w_carrier = gr.standard_normal((k, 3))
    cr = rng["carrier/reset"]
    accel_w0 = cr.standard_normal((k, 3))
    acc = (d * cm.accel_sigma_m_s2 * cr.random(k))[:, None] * np.array([1.0, 1.0, 0.0])
    return Scenarios(
        e0_m=e0,
        v_rel0_m_s=d * ic.velocity_sigma_m_s * w[:, 0:3],
        tau_s=tau,
        k_dw_n=k_dw,
        v_M0_m_s=v_M0,
        tilt_static_rad=d * cm.tilt_static_sigma_deg * deg * w[:, 3:5],
        tilt_amp_rad=d * cm.tilt_osc_amplitude_max_deg * deg * u[:, 7:9],
        tilt_freq_hz=cm.tilt_osc_freq_min_hz + u[:, 9] * (cm.tilt_osc_freq_max_hz - cm.tilt_osc_freq_min_hz),
        tilt_phase_rad=2.0 * math.pi * u[:, 10:12],
        gust_sigma_n=sig[:, None] * frac,
        gust_w0_child=w_child,
        gust_w0_carrier=w_carrier,
        accel_sigma_m_s2=acc,
        accel_w0=accel_w0,
    )


class EpisodeRows:
    """Which campaign episode each row of a world runs, shared by every world.

    A world provides ``noise`` (its per-episode streams), ``_next_episode`` (the next unused
    index) and ``_reset_state(rows)`` (its batched reset of those rows).
    """

    noise: Any
    _next_episode: int

    def _reset_state(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def _start(self, rows: np.ndarray, episodes: np.ndarray) -> None:
        """Begin episodes ``episodes`` in ``rows``: their streams from the start, then the batched reset."""
        self.noise.start(rows, episodes)
        self._reset_state(rows)

    def _reset_rows(self, idx: np.ndarray) -> None:
        """Start the campaign's next episodes (in row order) in rows ``idx``."""
        k = int(np.asarray(idx).shape[0])
        self._start(np.asarray(idx), self._next_episode + np.arange(k))
        self._next_episode += k

    def episode_of(self) -> np.ndarray:
        """(N,) index of the episode each row runs (or last ran)."""
        return self.noise.episode.copy()


class LoopViews:
    """Read-only views of a world's :class:`RecoveryLoop` (``self.loop``), shared by every world."""

    loop: RecoveryLoop

    @property
    def obs(self) -> np.ndarray:
        return self.loop.obs

    @property
    def ended(self) -> np.ndarray:
        return self.loop.ended

    @property
    def estimator(self) -> Any:
        return self.loop.estimator

    @property
    def gate(self) -> Any:
        return self.loop.gate

    @property
    def _stats(self) -> dict[str, np.ndarray]:
        return self.loop.stats


class RecoveryLoop:
    """Sensors, estimator, gate, command mapping, outcomes, reward and observation for N rows."""

    def __init__(
        self,
        n: int,
        cfg: SkydockConfig,
        dtype: Any,
        auto_reset: bool,
        track_stats: bool,
        use_blend: bool,
        gate_enabled: bool,
    ) -> None:
        self.n, self.cfg, self.dtype = n, cfg, dtype
        self.dt = cfg.timing.control_dt_s
        self.auto_reset, self.track_stats = auto_reset, track_stats
        self.use_blend, self.gate_enabled = use_blend, gate_enabled
        # camera frames rendered from the world's poses and read by the detector (rigid worlds, docs/vision.md)
        self.rendered_marker = cfg.sensors.marker.model == "rendered"
        self.max_steps = math.ceil(cfg.episode.time_limit_s / self.dt - 1e-9)
        F = dtype
        self.steps = np.zeros(n, dtype=np.int64)
        self.a_z_prev = np.zeros(n, dtype=F)
        self.r_prev = np.zeros(n, dtype=F)
        self.ended = np.zeros(n, dtype=bool)
        self.ep_return = np.zeros(n)
        # the autonomy side (estimator, gate, observation, command mapping): the companion node runs the same
        self.autonomy = TerminalAutonomy(n, cfg, F, use_blend=use_blend, gate_enabled=gate_enabled)
        self.stats = {k: np.zeros(n) for k in EPISODE_FIELDS}
        self._run_sv0 = np.zeros(n)
        self._run_boundary = np.zeros(n)
        self._err_avg = np.zeros(n)
        self._was_authorized = np.zeros(n, dtype=bool)

    # the autonomy's state, as the worlds and the failure-class statistics read it
    @property
    def gate(self) -> Any:
        return self.autonomy.gate

    @property
    def estimator(self) -> Any:
        return self.autonomy.estimator

    @property
    def e_hat(self) -> np.ndarray:
        return self.autonomy.e_hat

    @property
    def gap_hat(self) -> np.ndarray:
        return self.autonomy.gap_hat

    @property
    def v_M_meas(self) -> np.ndarray:
        return self.autonomy.v_M_meas

    @property
    def tilt_meas(self) -> np.ndarray:
        return self.autonomy.tilt_meas

    @property
    def obs(self) -> np.ndarray:
        return self.autonomy.obs

    @obs.setter
    def obs(self, value: np.ndarray) -> None:
        self.autonomy.obs = value

    @property
    def rendered(self) -> RenderedMarkerDetector:
        """The marker model as the rendered one (only with ``sensors.marker.model = rendered``)."""
        if not self.rendered_marker:
            raise RuntimeError("the loop's marker model is not the rendered one")
        return cast("RenderedMarkerDetector", self.marker)

    def noise_plan(self) -> list[NoiseBlock]:
        """The loop's per-step noise blocks (one stream each, rows on the block's ``row_axis``)."""
        n, slots = self.n, frames_per_interval(self.cfg.sensors.marker, self.dt)
        return [
            NoiseBlock("rtk_child", "normal", (2, n, 3), 1),
            NoiseBlock("rtk_carrier", "normal", (n, 3), 0),
            NoiseBlock("relative_bias", "normal", (n, 2), 0),
            NoiseBlock("telemetry", "normal", (n, 5), 0),
            NoiseBlock("marker", "normal", (slots + 1, n, 2), 1),
            NoiseBlock("marker", "uniform", (slots, n), 1),
            NoiseBlock("range", "normal", (n,), 0),
            NoiseBlock("range", "uniform", (n,), 0),
        ]

    def attach_streams(self, rng: EpisodeStreams) -> None:
        """Build the sensors on the episodes' reset streams (per-step noise comes from :meth:`noise_plan`)."""
        s, n, F = self.cfg.sensors, self.n, self.dtype
        self.rng = rng
        self.rtk_C = RTKReceiver(s.rtk, rng["rtk_child/reset"], F)
        self.rtk_M = RTKReceiver(s.rtk, rng["rtk_carrier/reset"], F)
        self.rel_bias = RelativeStateBias(n, s.relative_bias, self.dt, rng["relative_bias/reset"], F)
        if s.marker.model == "rendered":
            from skydock.vision.in_loop import RenderedMarkerDetector

            self.marker: MarkerDetector = RenderedMarkerDetector(n, self.cfg, self.dt, rng["marker/reset"], F)
        else:
            self.marker = MarkerDetector(
                n, s.marker, self.dt, rng["marker/reset"], F, family=self.cfg.vision.fiducial.family
            )
        self.range = RangeSensor(s.range, rng["range/reset"], F)
        if self.marker.slots != frames_per_interval(s.marker, self.dt):  # pragma: no cover - one definition
            raise RuntimeError("marker frame slots differ from the noise plan")

    # ------------------------------------------------------------------ episodes

    def reset_rows(
        self,
        idx: np.ndarray,
        p_C: np.ndarray,
        v_C: np.ndarray,
        p_M: np.ndarray,
        v_M: np.ndarray,
        tilt: np.ndarray,
        carrier_nav: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Start episodes in rows ``idx`` from the given true states (k, ...).

        ``carrier_nav``: the carrier's deck position and velocity as the child knows them (k, 3)
        each, e.g. from the telemetry link; by default the carrier's RTK fix and the telemetry
        velocity model.
        """
        c, k = self.cfg, idx.shape[0]
        self.rel_bias.reset(idx)
        self.marker.reset(idx, p_M - p_C)
        self.gate.reset(idx)
        self.steps[idx] = 0
        self.a_z_prev[idx] = 0.0
        self.ended[idx] = False
        self.ep_return[idx] = 0.0
        self._was_authorized[idx] = False
        self._run_sv0[idx] = 0.0
        self._run_boundary[idx] = 0.0
        self._err_avg[idx] = 0.0
        for arr in self.stats.values():
            arr[idx] = 0.0
        e = p_M - p_C
        self.r_prev[idx] = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        st = self.stats
        st["initial_radius_m"][idx] = self.r_prev[idx]
        st["initial_height_m"][idx] = -e[:, 2]
        st["first_marker_s"][idx] = np.nan
        st["time_to_dock_s"][idx] = np.nan

        # first navigation sample: RTK and telemetry only (no marker frame delivered yet)
        w_rtk = self.rng["rtk_child/reset"].standard_normal((k, 2, 3), dtype=self.dtype)
        pc, vc = self.rtk_C.measure(p_C, v_C, np.moveaxis(w_rtk, 1, 0))
        pm = self.rtk_M.measure_position(p_M)
        tel = self.rng["telemetry/reset"].standard_normal((k, 5))
        v_M_meas = v_M + c.sensors.telemetry.carrier_velocity_sigma_m_s * tel[:, :3]
        self.autonomy.tilt_meas[idx] = (
            tilt + c.sensors.telemetry.carrier_tilt_sigma_deg * (math.pi / 180.0) * tel[:, 3:5]
        )
        if carrier_nav is not None:
            pm = carrier_nav[0]
            v_M_meas = carrier_nav[1]
        self.autonomy.reset(idx, pm - pc + self.rel_bias.b[idx], vc, v_M_meas)

    # ------------------------------------------------------------------ per step

    def command(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised action (N, 3) -> (clipped action, child velocity reference (N, 3) world, m/s)."""
        return self.autonomy.command(action)

    def observe(
        self,
        a: np.ndarray,
        p_C: np.ndarray,
        v_C: np.ndarray,
        p_M: np.ndarray,
        v_M: np.ndarray,
        tilt: np.ndarray,
        noise: list[np.ndarray],
        cam_axis_W: np.ndarray | None = None,
        carrier_nav: tuple[np.ndarray, np.ndarray] | None = None,
        range_gap: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[StepResult, np.ndarray]:
        """After the physics step: outcomes, sensing, estimation, gate, reward, observation.

        Inputs are the true states (world ENU) at the end of the step; ``noise`` is this
        step's blocks of the plan from :meth:`attach_streams`; ``carrier_nav`` optionally
        replaces the carrier's RTK deck position and telemetry velocity (N, 3) each by what the
        child received (the mission world's link); ``range_gap`` optionally replaces the range
        sample (landing-gear gap to what the beam hits, m, and its validity, (N,) each) by the
        world's own sensor. Returns the step result
        (without auto-reset: the world resets its own physics for ``done_rows``) and the
        success mask (for capture).
        """
        c, dt, n, F = self.cfg, self.dt, self.n, self.dtype
        w_rtk_c, w_rtk_m, w_bias, w_tel, w_mk, u_mk, w_rng, u_rng = noise
        self.steps += 1
        t_s = (self.steps * dt).astype(F)

        e = p_M - p_C
        gap = -e[:, 2]
        r = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
        v_rel = v_C - v_M
        vxy = np.sqrt(v_rel[:, 0] ** 2 + v_rel[:, 1] ** 2)
        vz = v_rel[:, 2]
        sc = c.success
        running = ~self.ended
        on_deck = r < 0.5 * c.vehicles.deck_diameter_m
        success = running & capture_envelope(r, gap, vxy, vz, cfg=c)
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
        pc, vc = self.rtk_C.measure(p_C, v_C, w_rtk_c)
        pm = self.rtk_M.measure_position(p_M, w_rtk_m)
        e_rtk = pm - pc + self.rel_bias.step(w_bias)
        v_M_meas = v_M + c.sensors.telemetry.carrier_velocity_sigma_m_s * w_tel[:, :3]
        if carrier_nav is not None:
            pm, v_M_meas = carrier_nav
        tilt_meas = tilt + math.radians(c.sensors.telemetry.carrier_tilt_sigma_deg) * w_tel[:, 3:5]
        if self.rendered_marker:
            mk = self.rendered.step(e, cam_axis_W, w_mk, u_mk, active=running)
        else:
            mk = self.marker.step(e, cam_axis_W, w_mk, u_mk)
        true_range = np.where(on_deck, np.maximum(gap, 0.0), gap + c.terminal.carrier_agl_m)
        rng_val, rng_ok = self.range.measure(true_range, w_rng, u_rng)
        if range_gap is not None:  # the world's own range sensor (same noise model, its geometry)
            rng_val, rng_ok = range_gap
        # estimator, gate for the next command, observation: the autonomy, from the measurements alone
        est, status, obs = self.autonomy.observe(
            e_rtk,
            vc,
            v_M_meas,
            tilt_meas,
            mk.e_xy_m,
            mk.valid,
            mk.age_s,
            rng_val,
            rng_ok,
            t_s / c.episode.time_limit_s,
            a[:, 2],
        )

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

        if fault.any():
            np.nan_to_num(obs, copy=False, nan=0.0, posinf=0.0, neginf=0.0)

        if self.track_stats:
            self._update_stats(r, vxy, on_deck, est.s_v, est.tau_v_s, est.e_hat_m, e, tilt, status.authorized, running)
        st = self.stats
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
            # a touchdown on the deck outside the capture envelope (the worlds may add their contact checks)
            st["unsafe_contact"][done_rows] = crash[done_rows]
            episodes = {k: v[done_rows].copy() for k, v in st.items()}
            final_obs = obs.copy()
            if not self.auto_reset:
                self.ended[done_rows] = True
        self.obs = obs
        result = StepResult(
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
        return result, success

    def _update_stats(
        self,
        r: np.ndarray,
        vxy: np.ndarray,
        on_deck: np.ndarray,
        s_v: np.ndarray,
        tau_v: np.ndarray,
        e_hat: np.ndarray,
        e: np.ndarray,
        tilt: np.ndarray,
        authorized: np.ndarray,
        running: np.ndarray,
    ) -> None:
        """Per-episode log signatures used by the failure-class labelling."""
        st, dt, g = self.stats, self.dt, self.cfg.autonomy.gate
        t_s = self.steps * dt
        seen = s_v > 0.5
        first = np.isnan(st["first_marker_s"]) & seen
        st["first_marker_s"][first] = t_s[first]
        inside = r < 0.5
        # waiting inside the terminal region for the first marker observation (class 1's signature)
        st["marker_wait_inside_s"] += dt * (inside & ~self.estimator.ever_seen)
        self._run_sv0 = np.where(inside & ~seen, self._run_sv0 + dt, 0.0)
        np.maximum(st["sv0_run_inside_max_s"], self._run_sv0, out=st["sv0_run_inside_max_s"])
        # the marker, once acquired, went stale again inside the terminal region
        relost = inside & self.estimator.ever_seen & (tau_v >= g.tau_max_s)
        st["tau_exceeded_inside"] = np.maximum(st["tau_exceeded_inside"], relost)
        # lateral speed while over the deck and below the gate height ("arrives over the deck")
        near = on_deck & (-e[:, 2] < g.gate_height_m)
        np.maximum(st["max_vxy_over_deck_m_s"], np.where(near, vxy, 0.0), out=st["max_vxy_over_deck_m_s"])
        tilt_deg = np.degrees(np.abs(tilt).max(axis=1))
        np.maximum(st["tilt_max_deg"], tilt_deg, out=st["tilt_max_deg"])
        st["tilt_fail_s"] += dt * (tilt_deg >= g.tilt_max_deg)
        near_gate = (r > 0.6 * g.r_gate_m) & (r < 1.4 * g.r_gate_m) & (vxy < 0.1) & (tau_v < g.tau_max_s)
        self._run_boundary = np.where(near_gate, self._run_boundary + dt, 0.0)
        np.maximum(st["boundary_hold_max_s"], self._run_boundary, out=st["boundary_hold_max_s"])
        # estimate error in the terminal region with a fresh marker: a sustained offset there is
        # the relative-state bias the policy cannot see (class 3), not the RTK-only approach
        # (sustained: the 1 s moving average, so the transient after acquisition does not count)
        err = np.sqrt((e_hat[:, 0] - e[:, 0]) ** 2 + (e_hat[:, 1] - e[:, 1]) ** 2)
        fresh_inside = inside & (tau_v < g.tau_max_s)
        a = dt / 1.0
        self._err_avg = np.where(fresh_inside, (1.0 - a) * self._err_avg + a * err, 0.0)
        np.maximum(st["estimate_error_max_m"], self._err_avg, out=st["estimate_error_max_m"])
        st["gate_open_s"] += dt * (authorized & running)
