"""Terminal recovery in the MuJoCo rigid-body world (the paper's transfer model).

``n_envs`` carrier/child pairs live in shards: ``MjModel`` / ``MjData`` of up to
``rigid_world.shard_pairs`` consecutive pairs each (see :mod:`model`); one ``mj_step`` per
shard advances its pairs. The shards' physics (fused control/force kernel, ``mj_step``,
contact bookkeeping; both release the GIL) runs in a thread pool of
``rigid_world.threads`` workers; the layout depends on ``n_envs`` and ``shard_pairs`` only,
so results are bit-identical for any thread count. Everything at the control rate (the
recovery loop, sensing, resets) is one batched call over all rows. Per control step (50 ms) the shared
:class:`~skydock.sim.recovery_loop.RecoveryLoop` turns the policy's action into the
child's velocity reference (85/15 lateral blend with a visual servo, vertical descent
supervised by the safety gate); then, at every 4 ms physics step, the PX4-like cascades
of both vehicles compute rotor-speed commands, the first-order motor lag and the
quadratic rotor model give each body's wrench, to which drag, the carrier-wake
surrogate and OU gusts are added, and MuJoCo integrates the rigid bodies with deck
contact. After the step the loop senses, estimates, gates, scores and observes exactly
as in the terminal simulator. A capture switches the weld equality of that pair on.

The 50 ms control period is not a whole number of 4 ms physics steps (12.5): control
runs at the first physics step at or after each control instant (12 or 13 steps).

Per episode the child's velocity loop is tuned to the sampled response time constant
``tau_s`` (the paper's 0.16-0.32 s): gain scales from the calibrated
:func:`~skydock.sim.rigid.response.child_velocity_response` table (the mission world keeps
the child's nominal tuning: one vehicle, one tune). The carrier's roll and pitch oscillate
as sampled (``tilt_amp_rad`` sin(2 pi ``tilt_freq_hz`` t + ``tilt_phase_rad``), t from the
episode start, on top of the static trim): its attitude setpoint is offset by that
oscillation divided by the carrier's measured attitude frequency response
(:func:`~skydock.sim.rigid.response.carrier_tilt_response`), so the achieved tilt, which the
loop senses, oscillates with the sampled amplitude and phase (not in the mission world).

Frames: world ENU z up, body FLU; the autonomy sees each pair in its own frame, whose
origin is the pair's grid cell. ``p_M`` is the deck centre (carrier CoM + R_M (0, 0,
deck height)); ``p_C`` the child's landing-gear reference point (CoM minus the seated
height), so e = p_M - p_C is 0 when seated, as in the terminal simulator.
"""

from __future__ import annotations

import math
import os
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from skydock.config import SkydockConfig
from skydock.disturbances import OUProcess
from skydock.errors import ConfigError
from skydock.rng import SEED_SPACE_TRAIN, EpisodeStreams, NoiseBlock
from skydock.sim.recovery_loop import (
    SENSOR_COMPONENTS,
    EpisodeRows,
    LoopViews,
    RecoveryLoop,
    StepResult,
    episode_streams,
    sample_scenarios,
)
from skydock.sim.rigid import kernels as kn
from skydock.sim.rigid.contacts import ContactMonitor
from skydock.sim.rigid.flight_control import CascadedController
from skydock.sim.rigid.model import build_mjcf
from skydock.sim.rigid.response import TiltResponseTable, carrier_tilt_response, child_velocity_response
from skydock.sim.rigid.rigid_body import quat_to_rotmat
from skydock.sim.rigid.vehicles import VehicleParams, carrier_params, child_params

__all__ = ["COMPONENTS", "RigidRecoveryWorld", "quat_to_rotmat"]

COMPONENTS = (*SENSOR_COMPONENTS, "gust", "carrier")


def _vehicle_vector(p: VehicleParams, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotor, motor and drag constants of one vehicle for :func:`kernels.world_physics_step`: (V, rotor_pos, spin)."""
    V = np.zeros(kn.N_VEHICLE)
    V[kn.V_K_F] = p.k_f_N_per_rad2_s2
    V[kn.V_K_M] = p.k_m_Nm_per_rad2_s2
    V[kn.V_OMEGA_MIN] = p.omega_min_rad_s
    V[kn.V_OMEGA_MAX] = p.omega_max_rad_s
    V[kn.V_LAG_ALPHA] = 1.0 - math.exp(-dt_s / p.motor_time_constant_s)
    V[kn.V_DRAG_LIN : kn.V_DRAG_LIN + 3] = p.drag_lin_B_n_s_m
    V[kn.V_DRAG_QUAD : kn.V_DRAG_QUAD + 3] = p.drag_quad_B_n_s2_m2
    return V, np.array(p.rotor_pos_B_m), np.array(p.rotor_spin)


def _ray_plane(
    origin: np.ndarray, direction: np.ndarray, centre: np.ndarray, normal: np.ndarray, radius: float | None
) -> np.ndarray:
    """Distance along unit rays (N, 3) to discs/planes (N, 3) through ``centre`` with ``normal``; NaN on a miss."""
    denom = np.einsum("ij,ij->i", direction, normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", centre - origin, normal) / denom
    ok = (np.abs(denom) > 1e-6) & (t >= 0.0)
    if radius is not None:
        hit = origin + t[:, None] * direction - centre
        ok &= np.einsum("ij,ij->i", hit, hit) <= radius * radius
    return np.where(ok, t, np.nan)


# MuJoCo warnings after which it has reset the data of a model (every episode of that shard is lost)
_RESET_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)


@dataclass
class Shard:
    """One MuJoCo model holding the world's pairs ``rows`` (a slice of its rows, in order)."""

    index: int
    rows: slice
    model: mujoco.MjModel
    data: mujoco.MjData
    qpos: np.ndarray  # (k, 2, 7) view into data.qpos: [pos(3), quat wxyz(4)] of carrier (0) and child (1)
    qvel: np.ndarray  # (k, 2, 6) view into data.qvel: [lin vel world(3), ang vel body(3)]
    qfrc: np.ndarray  # (k, 2, 6) view into data.qfrc_applied
    eq_ids: np.ndarray  # (k,) the pairs' capture welds
    resets: int = 0  # MuJoCo data resets (bad qpos / qvel / qacc warnings) seen so far

    def reset_warnings(self) -> int:
        return sum(int(self.data.warning[w].number) for w in _RESET_WARNINGS)


class RigidRecoveryWorld(LoopViews, EpisodeRows):
    """Batched terminal recovery in MuJoCo; same interface as :class:`TerminalRecoverySim`.

    ``qpos`` (N, 2, 7), ``qvel`` (N, 2, 6) and ``qfrc`` (N, 2, 6) are the pairs' free-joint
    states and generalized forces (carrier 0, child 1; model coordinates), the world's own
    arrays: written into the shards before the physics runs and read back after it, so they
    may be modified in place between steps. ``model`` / ``data`` are the single shard's
    (worlds of up to ``shard_pairs`` pairs); ``shards`` lists them all.
    """

    def __init__(
        self,
        n_envs: int,
        cfg: SkydockConfig | None = None,
        seed: int = 0,
        seed_space: int = SEED_SPACE_TRAIN,
        difficulty: float = 1.0,
        auto_reset: bool = False,
        track_stats: bool = True,
    ) -> None:
        if n_envs < 1:
            raise ValueError("n_envs must be >= 1")
        self.n = n_envs
        self.cfg = cfg if cfg is not None else SkydockConfig()
        self.rigid, self.world = self.cfg.rigid, self.cfg.rigid_world
        self.dt = self.cfg.timing.control_dt_s
        self.physics_dt = self.cfg.timing.physics_dt_s
        self.auto_reset = auto_reset
        self.seed_space = seed_space
        self.difficulty = float(np.clip(difficulty, 0.0, 1.0))
        self.dtype: Any = np.float64
        self.pM, self.pC = carrier_params(self.rigid), child_params(self.rigid)
        self.origin = self._grid_origin()
        self.shards = self._build_shards()
        self._views()
        self._pool: ThreadPoolExecutor | None = None
        self._threads = 1
        self.threads = self.world.threads
        w = self.world
        self.loop = RecoveryLoop(n_envs, self.cfg, self.dtype, auto_reset, track_stats, w.use_blend, w.gate_enabled)
        self.max_steps = self.loop.max_steps
        rc = self.rigid
        self.ctrl_M = CascadedController(self.pM, rc.control_carrier, n_envs)
        self.ctrl_C = CascadedController(self.pC, rc.control_child, n_envs)
        self.response_C = child_velocity_response(rc, self.physics_dt)
        self.tau_C = np.full(n_envs, np.nan)  # target velocity-response time constant of each row's child, s
        # carrier tilt oscillation: the sampled (achieved) one and the attitude-setpoint offset that realises it
        self.tilt_osc_amp = np.zeros((n_envs, 2))  # roll, pitch amplitude, rad
        self.tilt_osc_freq_hz = np.zeros(n_envs)
        self.tilt_osc_phase = np.zeros((n_envs, 2))  # rad, at the episode start
        self.osc_amp_cmd = np.zeros((n_envs, 2))  # setpoint offset amplitude, rad
        self.osc_w = np.zeros(n_envs)  # rad/s
        self.osc_phase_cmd = np.zeros((n_envs, 2))
        self.osc_t = np.zeros(n_envs)  # time since the episode start, s (advanced by the physics kernel)
        self._tilt_response: TiltResponseTable | None = None
        self._check_response_range()
        self.omega_M = np.zeros((n_envs, self.pM.n_rotors))
        self.omega_C = np.zeros((n_envs, self.pC.n_rotors))
        gust = self.cfg.disturbances.gust
        self.gust_C = OUProcess(n_envs, 3, gust.correlation_time_s, self.dt)
        self.gust_M = OUProcess(n_envs, 3, gust.correlation_time_s, self.dt)
        self.k_dw = np.zeros(n_envs)
        self.v_M0 = np.zeros((n_envs, 3))
        self.p_ref_M = np.zeros((n_envs, 3))
        self.trim_force_M = np.zeros((n_envs, 3))
        self.child_armed = np.ones(n_envs, dtype=bool)  # disarmed: rotors at idle (carried, powered down)
        self.extra_force_C = np.zeros((n_envs, 3))  # external test/scenario force on the child, world, N
        self.range_gap_C = (np.full(n_envs, np.nan), np.zeros(n_envs, dtype=bool))  # last range sample (gap, valid)
        self.contacts = ContactMonitor(
            [sh.model for sh in self.shards], [sh.rows for sh in self.shards], self.cfg.success.vertical_speed_max_m_s
        )
        self.physics_steps = 0
        self.control_steps = 0
        # constant arguments of the fused physics-step kernel
        h = self.physics_dt
        wake = self.cfg.disturbances.wake
        self._vehicle_M = _vehicle_vector(self.pM, h)
        self._vehicle_C = _vehicle_vector(self.pC, h)
        self._kernel_geometry = (
            float(self.pM.deck_height_m),
            float(self.seat),
            2.0 * wake.sigma_r_m**2,
            float(wake.h0_m),
            float(wake.lateral_fraction),
            wake.direction == "down",
        )
        self.seed(seed)

    def _check_response_range(self) -> None:
        lo, hi = self.response_C.tau_range_s
        ic = self.cfg.initial
        for key, v in (
            ("time_constant_min_s", ic.time_constant_min_s),
            ("time_constant_max_s", ic.time_constant_max_s),
        ):
            if not lo <= v <= hi:
                raise ConfigError(
                    f"initial.{key} = {v}: the rigid world's child realises velocity-response time constants "
                    f"of {lo:.3f}-{hi:.3f} s only"
                )

    # ------------------------------------------------------------------ MuJoCo views

    def _mjcf_options(self) -> dict[str, Any]:
        """Extra :func:`build_mjcf` keywords of a derived world (layout, ground contact)."""
        return {}

    def _grid_origin(self) -> np.ndarray:
        """(N, 3) origin of each pair's frame in its model (where its carrier starts).

        The cell depends on the pair's slot in its shard (row % shard_pairs) only, never on the
        number of pairs, so an episode stepped in the same slot sits at the same coordinates in a
        world of any size (what makes rigid-world episodes batch-invariant, ``docs/runs.md``).
        """
        n = self.n
        per = max(1, self._shard_pairs())
        side = int(np.ceil(np.sqrt(per)))
        i = np.arange(n) % per
        s = self.world.spacing_m
        return np.stack([s * (i % side), s * (i // side), np.full(n, self.world.altitude_m)], axis=1)

    def _shard_pairs(self) -> int:
        """Pairs per MuJoCo model (``rigid_world.shard_pairs``; a derived world may choose otherwise)."""
        return int(self.world.shard_pairs)

    def _build_shards(self) -> list[Shard]:
        """The MuJoCo models of ``shard_pairs`` consecutive pairs each (the last may hold fewer), at their cells."""
        out = []
        per = self._shard_pairs()
        for s, lo in enumerate(range(0, self.n, per)):
            hi = min(lo + per, self.n)
            k = hi - lo
            xml = build_mjcf(
                k,
                self.pM,
                self.pC,
                self.world,
                self.physics_dt,
                visuals=self.world.visual_geoms,
                cells_xy=self.origin[lo:hi, :2],
                **self._mjcf_options(),
            )
            m = mujoco.MjModel.from_xml_string(xml)
            d = mujoco.MjData(m)
            assert m.nq == 14 * k and m.nv == 12 * k, "one free carrier and one free child per environment"
            # Rotor, drag, wake and external wrenches go in as the free joints' generalized forces
            # [force world(3) at the CoM, torque body(3)]: the same as xfrc_applied for these bodies (CoM at the
            # origin, free-joint angular DOFs in the body frame), without MuJoCo's per-body Jacobian products.
            out.append(
                Shard(
                    index=s,
                    rows=slice(lo, hi),
                    model=m,
                    data=d,
                    qpos=d.qpos.reshape(k, 2, 7),
                    qvel=d.qvel.reshape(k, 2, 6),
                    qfrc=d.qfrc_applied.reshape(k, 2, 6),
                    eq_ids=np.array([m.equality(f"capture{i}").id for i in range(k)]),
                )
            )
        return out

    def _views(self) -> None:
        n = self.n
        self.qpos = np.empty((n, 2, 7))
        self.qvel = np.empty((n, 2, 6))
        self.qfrc = np.empty((n, 2, 6))
        self._pull()
        self.shard_of = np.concatenate([np.full(sh.rows.stop - sh.rows.start, sh.index) for sh in self.shards])
        self.eq_ids = np.concatenate([sh.eq_ids for sh in self.shards])  # each row's weld id in its shard
        self.deck_B = np.array([0.0, 0.0, self.pM.deck_height_m])
        self.seat = self.world.seated_com_height_m
        self.hub_bottom = float(self.pC.body_center_B_m[2] - 0.5 * self.pC.body_size_m[2])  # below the child's CoM
        self.seated_range_C = self.seat + self.hub_bottom  # child range reading when seated on a level deck, m

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model of a one-shard world (``shards[s].model`` in general)."""
        return self._single().model

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo data of a one-shard world (``shards[s].data`` in general)."""
        return self._single().data

    def _single(self) -> Shard:
        if len(self.shards) != 1:
            raise AttributeError(f"this world has {len(self.shards)} MuJoCo shards: use world.shards[s].model / .data")
        return self.shards[0]

    def _push(self) -> None:
        """World state arrays -> the shards' MuJoCo data."""
        for sh in self.shards:
            sh.qpos[:] = self.qpos[sh.rows]
            sh.qvel[:] = self.qvel[sh.rows]

    def _pull(self) -> None:
        """The shards' MuJoCo state and applied forces -> the world arrays."""
        for sh in self.shards:
            self.qpos[sh.rows] = sh.qpos
            self.qvel[sh.rows] = sh.qvel
            self.qfrc[sh.rows] = sh.qfrc

    def _shards_of(self, rows: np.ndarray) -> list[Shard]:
        return [self.shards[s] for s in np.unique(self.shard_of[rows])]

    def _clear_warmstart(self, rows: np.ndarray) -> None:
        """Zero the solver's warm start of the DOFs of ``rows`` (12 per pair), so a new episode does not
        start from the accelerations of whatever episode its row ran before (batch invariance)."""
        rows = np.asarray(rows, dtype=np.int64)
        for sh in self._shards_of(rows):
            local = rows[self.shard_of[rows] == sh.index] - sh.rows.start
            sh.data.qacc_warmstart[(12 * local[:, None] + np.arange(12)).ravel()] = 0.0

    def _forward(self, rows: np.ndarray) -> None:
        """``mj_forward`` of the shards holding ``rows`` after the world state changed."""
        self._push()
        for sh in self._shards_of(rows):
            mujoco.mj_forward(sh.model, sh.data)

    @property
    def threads(self) -> int:
        """Worker threads stepping the shards (1: serial in the caller's thread)."""
        return self._threads

    @threads.setter
    def threads(self, value: int) -> None:
        """``0``: ``os.cpu_count()``; capped at the number of shards. Results do not depend on it."""
        k = int(value) if int(value) > 0 else (os.cpu_count() or 1)
        k = max(1, min(k, len(self.shards)))
        if self._pool is not None and k != self._threads:
            self._pool.shutdown(wait=True)
            self._pool = None
        self._threads = k
        if k > 1 and self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=k, thread_name_prefix="skydock-physics")
            weakref.finalize(self, self._pool.shutdown, wait=False)

    # ------------------------------------------------------------------ seeding and episodes

    def seed(self, seed: int, episodes: np.ndarray | None = None) -> None:
        """Re-seed with campaign seed ``seed`` and start episodes ``episodes`` (default 0..N-1) in the rows.

        As the terminal world: every random number of an episode comes from streams keyed by
        (seed, seed space, episode index) (:class:`~skydock.rng.EpisodeStreams`).
        """
        self._seed = int(seed)
        n = self.n
        eps = np.arange(n, dtype=np.int64) if episodes is None else np.asarray(episodes, dtype=np.int64).reshape(n)
        old: EpisodeStreams | None = getattr(self, "noise", None)
        if old is not None:
            old.close()
        extra = self._extra_noise_plan()
        self._n_extra_noise = len(extra)
        plan = [NoiseBlock("gust", "normal", (2, n, 3), 1), *self.loop.noise_plan(), *extra]
        self.noise: EpisodeStreams = episode_streams(
            n, self._seed, self.seed_space, plan, self.dtype, extra_reset=self._extra_reset_streams()
        )
        self.rng = self.noise
        self.loop.attach_streams(self.noise)
        self._next_episode = int(eps.max()) + 1 if eps.size else 0
        self._start(np.arange(n), eps)

    def _extra_noise_plan(self) -> list[NoiseBlock]:
        """Per-step noise blocks of a derived world, drawn after the loop's (see :meth:`_advance`)."""
        return []

    def _extra_reset_streams(self) -> tuple[str, ...]:
        """Reset streams of a derived world."""
        return ()

    def close(self) -> None:
        self.noise.close()
        if self.loop.rendered_marker and hasattr(self.loop, "marker"):
            self.loop.rendered.close()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
            self._threads = 1

    def set_difficulty(self, difficulty: float) -> None:
        self.difficulty = float(np.clip(difficulty, 0.0, 1.0))

    def reset(self, seed: int | None = None, episodes: np.ndarray | None = None) -> np.ndarray:
        """Reset every row (see :meth:`TerminalRecoverySim.reset <skydock.sim.terminal.TerminalRecoverySim.reset>`)."""
        if seed is not None:
            self.seed(seed, episodes)
        else:
            if episodes is None:
                episodes = self._next_episode + np.arange(self.n)
            self._next_episode = max(self._next_episode, int(np.max(episodes)) + 1)
            self._start(np.arange(self.n), np.asarray(episodes))
        return self.loop.obs.copy()

    @property
    def p_M(self) -> np.ndarray:
        """(N, 3) deck centre in each pair's frame (true)."""
        return self._true_state()["p_M"]

    @property
    def p_C(self) -> np.ndarray:
        """(N, 3) child landing-gear point in each pair's frame (true)."""
        return self._true_state()["p_C"]

    def _reset_state(self, idx: np.ndarray) -> None:
        """The batched reset of rows ``idx`` (their episodes' streams already started and bound)."""
        k = idx.shape[0]
        if k == 0:
            return
        sc = sample_scenarios(self.rng, k, self.cfg, self.difficulty)
        self.contacts.reset(idx)
        # carrier: hovering at its grid cell, moving with the deck velocity, leaning into a steady force
        self.k_dw[idx] = sc.k_dw_n
        self.v_M0[idx] = sc.v_M0_m_s
        self.set_carrier_trim(idx, sc.tilt_static_rad)
        self.p_ref_M[idx] = self.origin[idx]
        self.release(idx)
        q_level = np.array([1.0, 0.0, 0.0, 0.0])
        self.qpos[idx, 0, :3] = self.origin[idx]
        self.qpos[idx, 0, 3:] = q_level
        self.qvel[idx, 0, :3] = sc.v_M0_m_s
        self.qvel[idx, 0, 3:] = 0.0
        deck_W = self.origin[idx] + self.deck_B
        p_C = deck_W - sc.e0_m  # landing-gear point
        self.qpos[idx, 1, :3] = p_C + np.array([0.0, 0.0, self.seat])
        self.qpos[idx, 1, 3:] = q_level
        self.qvel[idx, 1, :3] = sc.v_M0_m_s + sc.v_rel0_m_s
        self.qvel[idx, 1, 3:] = 0.0
        self.omega_M[idx] = self.pM.omega_hover_rad_s
        self.omega_C[idx] = self.pC.omega_hover_rad_s
        self.ctrl_M.reset(idx)
        self.ctrl_C.reset(idx)
        self.set_child_response(idx, sc.tau_s)
        self.set_carrier_oscillation(idx, sc.tilt_amp_rad, sc.tilt_freq_hz, sc.tilt_phase_rad)
        self.gust_C.reset(idx, sc.gust_sigma_n, sc.gust_w0_child)
        self.gust_M.reset(idx, sc.gust_sigma_n, sc.gust_w0_carrier)
        self._clear_warmstart(idx)
        self._forward(idx)
        st = self._true_state()
        if self.loop.rendered_marker:
            self._set_camera_poses(st, idx)
        self.loop.reset_rows(idx, st["p_C"][idx], st["v_C"][idx], st["p_M"][idx], st["v_M"][idx], st["tilt"][idx])

    def _set_camera_poses(self, st: dict[str, np.ndarray], rows: np.ndarray | None = None) -> None:
        """Hand the true vehicle poses to the rendered marker model (``sensors.marker.model = rendered``)."""
        p_com = st["p_C"] + np.array([0.0, 0.0, self.seat])
        self.loop.rendered.set_poses(st["R_C"], p_com, st["R_M"], st["p_M"], rows)

    def set_child_response(self, rows: np.ndarray, tau_s: np.ndarray) -> None:
        """Tune the velocity loop of the children of ``rows`` to the step-response time constants ``tau_s`` (s).

        ``tau_s`` is the 63 % rise time of a small velocity step from hover, horizontal and
        vertical alike (the paper's first-order response time constant).
        """
        k_xy, k_z = self.response_C.scales_for(tau_s)
        self.ctrl_C.scale_velocity_loop(rows, k_xy, k_z)
        self.tau_C[rows] = tau_s

    def set_carrier_trim(self, rows: np.ndarray, tilt_rad: np.ndarray) -> None:
        """Static roll/pitch (k, 2) (ZYX, rad) of the carriers of ``rows``: a steady world-frame force (wind on the
        large airframe) that the position-holding carrier leans into, ``m g tan(tilt)`` per axis.

        FLU: +roll tilts the thrust towards -y, so it holds a force along +y; +pitch tilts it towards +x
        and holds a force along -x.
        """
        trim = np.tan(np.asarray(tilt_rad, dtype=np.float64)) * self.pM.mass_kg * self.pM.gravity_m_s2
        self.trim_force_M[rows, 0] = -trim[:, 1]
        self.trim_force_M[rows, 1] = trim[:, 0]
        self.trim_force_M[rows, 2] = 0.0

    def set_carrier_oscillation(
        self, rows: np.ndarray, amp_rad: np.ndarray, freq_hz: np.ndarray, phase_rad: np.ndarray
    ) -> None:
        """Carrier roll/pitch of ``rows`` to oscillate by ``amp sin(2 pi f t + phase)`` from now (t = 0).

        ``amp_rad`` and ``phase_rad`` (k, 2) roll and pitch (ZYX, rad), ``freq_hz`` (k,). The
        attitude setpoint offset is this divided by the carrier's measured frequency response.
        """
        amp = np.asarray(amp_rad, dtype=np.float64)
        freq = np.asarray(freq_hz, dtype=np.float64)
        phase = np.asarray(phase_rad, dtype=np.float64)
        self.tilt_osc_amp[rows] = amp
        self.tilt_osc_freq_hz[rows] = freq
        self.tilt_osc_phase[rows] = phase
        self.osc_w[rows] = 2.0 * math.pi * freq
        self.osc_t[rows] = 0.0
        if np.any(amp != 0.0):
            self.osc_amp_cmd[rows], self.osc_phase_cmd[rows] = self.tilt_response.command_for(freq, amp, phase)
        else:
            self.osc_amp_cmd[rows] = 0.0
            self.osc_phase_cmd[rows] = phase

    @property
    def tilt_response(self) -> TiltResponseTable:
        """The carrier's attitude frequency response over the configured oscillation band (measured on first use)."""
        if self._tilt_response is None:
            cm = self.cfg.carrier
            self._tilt_response = carrier_tilt_response(
                self.rigid, self.physics_dt, cm.tilt_osc_freq_min_hz, cm.tilt_osc_freq_max_hz
            )
        return self._tilt_response

    # ------------------------------------------------------------------ state

    def _true_state(self) -> dict[str, np.ndarray]:
        """Per-pair states in the pair's own frame (deck centre and landing-gear point), see ``kernels.true_state_kernel``.

        ``tilt`` is the carrier's (roll, pitch) (ZYX), ``cam_axis`` the child's body -z axis.
        """
        n = self.n
        out = {k: np.empty((n, 3)) for k in ("p_M", "v_M", "p_C", "v_C", "cam_axis")}
        out["tilt"] = np.empty((n, 2))
        out["R_M"] = np.empty((n, 3, 3))
        out["R_C"] = np.empty((n, 3, 3))
        kn.true_state_kernel(
            self.qpos,
            self.qvel,
            self.origin,
            float(self.pM.deck_height_m),
            float(self.seat),
            out["p_M"],
            out["v_M"],
            out["p_C"],
            out["v_C"],
            out["tilt"],
            out["cam_axis"],
            out["R_M"],
            out["R_C"],
        )
        return out

    # ------------------------------------------------------------------ range sensor

    def _ground_z(self) -> np.ndarray:
        """(N,) height of the ground (MuJoCo's plane at z = 0) in each pair's frame, m."""
        return -self.origin[:, 2]

    def _range_max_m(self) -> float:
        """Farthest return of the child's range sensor, m."""
        return float(self.cfg.sensors.range.max_range_m)

    def _child_range_truth(self, st: dict[str, np.ndarray]) -> np.ndarray:
        """(N,) true reading of the child's downward range sensor, m (NaN: no return within range).

        The beam leaves the hub underside along the child's body -z axis and reads the nearer of
        the deck's top disc (its own carrier's) and the ground plane (the carrier's rotors and
        arms below the deck are not modelled as targets).
        """
        z_C, z_M = st["R_C"][:, :, 2], st["R_M"][:, :, 2]
        o_C = self.qpos[:, 1, :3] - self.origin + self.hub_bottom * z_C
        deck_r = 0.5 * float(self.pM.deck_diameter_m)
        t_deck = _ray_plane(o_C, -z_C, st["p_M"], z_M, deck_r)
        ground = np.zeros_like(o_C)
        ground[:, 2] = self._ground_z()
        up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), o_C.shape)
        t_ground = _ray_plane(o_C, -z_C, ground, up, None)
        r = np.fmin(t_deck, t_ground)
        return np.where(r <= self._range_max_m(), r, np.nan)

    def _sense_child_range(self, st: dict[str, np.ndarray], noise: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The child's range sample as the loop's landing-gear gap: (gap_m, valid), (N,) each.

        The ray-cast truth with the loop's range noise and dropout (its blocks of this step's
        ``noise``), minus the seated reading.
        """
        _, _, _, _, _, _, w_rng, u_rng = noise
        value, valid = self.loop.range.measure(np.nan_to_num(self._child_range_truth(st), nan=np.inf), w_rng, u_rng)
        return value - self.seated_range_C, valid

    # ------------------------------------------------------------------ step

    def _substeps(self) -> int:
        """Physics steps until the next control instant (12 or 13 for 50 ms / 4 ms)."""
        target = round((self.control_steps + 1) * self.dt / self.physics_dt)
        return max(1, target - self.physics_steps)

    def step(self, action: np.ndarray) -> StepResult:
        """One control step of every pair with normalised actions (N, 3)."""
        a, v_ref_C = self.loop.command(action)
        sensor_noise = self._advance(v_ref_C)
        st = self._true_state()
        for sh in self.shards:
            resets = sh.reset_warnings()
            if resets != sh.resets:  # MuJoCo reset this shard's data: its running episodes are lost
                sh.resets = resets
                st["p_C"][sh.rows] = np.nan
        self.range_gap_C = self._sense_child_range(st, sensor_noise)
        if self.loop.rendered_marker:
            self._set_camera_poses(st)
        res, success = self.loop.observe(
            a,
            st["p_C"],
            st["v_C"],
            st["p_M"],
            st["v_M"],
            st["tilt"],
            sensor_noise,
            st["cam_axis"],
            range_gap=self.range_gap_C,
        )
        if res.done_rows.size:
            res.episodes.update(self.contacts.episode_fields(res.done_rows))
            if self.loop.rendered_marker:
                res.episodes.update(self.loop.rendered.episode_fields(res.done_rows))
        if self.world.weld_on_capture and success.any():
            self._weld(np.flatnonzero(success))
        if res.done_rows.size and self.auto_reset:
            self._reset_rows(res.done_rows)
            res.obs[res.done_rows] = self.loop.obs[res.done_rows]
        self.loop.obs = res.obs
        return res

    def _advance(self, v_ref_C: np.ndarray, blocks: list[np.ndarray] | None = None) -> list[np.ndarray]:
        """Physics up to the next control instant with the child tracking ``v_ref_C``; returns the sensor noise.

        ``blocks``: this step's noise (``self.noise.take()``) when the caller took it already.
        """
        w_gust, *noise = self.noise.take() if blocks is None else blocks
        sensor_noise = noise[: len(noise) - self._n_extra_noise]
        f_gust_C = self.gust_C.step(w_gust[0])
        f_gust_M = self.gust_M.step(w_gust[1])
        self._physics(v_ref_C, f_gust_C, f_gust_M, self._substeps())
        self.control_steps += 1
        return sensor_noise

    def _physics_step(self, v_ref_C: np.ndarray, f_gust_C: np.ndarray, f_gust_M: np.ndarray) -> None:
        """One physics step of every pair (see :meth:`_physics`)."""
        self._physics(v_ref_C, f_gust_C, f_gust_M, 1)

    def _physics(self, v_ref_C: np.ndarray, f_gust_C: np.ndarray, f_gust_M: np.ndarray, steps: int) -> None:
        """``steps`` physics steps of every pair, the shards in parallel: per step the controllers, motors, rotor
        wrench, drag, wake and external forces (one kernel call per shard), then ``mj_step`` and the contacts.

        The carrier holds ``p_ref_M`` (advanced with the deck velocity ``v_M0``), the child
        tracks ``v_ref_C``; see :func:`skydock.sim.rigid.kernels.world_physics_step`. Held
        inputs (N, ...) are converted once; each shard's kernel gets row views of them.
        """
        n = self.n
        self._push()
        self.p_ref_M = kn.rows(self.p_ref_M, n, 3)  # advanced in place by the kernel
        held = (
            kn.rows(self.v_M0, n, 3),
            self.p_ref_M,
            kn.rows(v_ref_C, n, 3),
            np.ascontiguousarray(self.child_armed, dtype=bool),
            kn.rows(f_gust_M, n, 3),
            kn.rows(self.trim_force_M, n, 3),
            kn.rows(f_gust_C, n, 3),
            kn.rows(self.extra_force_C, n, 3),
            kn.rows(self.k_dw, n),
            self.osc_amp_cmd,
            self.osc_w,
            self.osc_phase_cmd,
            self.osc_t,
        )
        h = self.physics_dt
        jobs = []
        for sh in self.shards:
            r = sh.rows
            args = (
                sh.qpos,
                sh.qvel,
                sh.qfrc,
                h,
                *self.ctrl_M.kernel_args(h, r),
                *self._vehicle_M,
                self.omega_M[r],
                *self.ctrl_C.kernel_args(h, r),
                *self._vehicle_C,
                self.omega_C[r],
                *(a[r] for a in held),
                *self._kernel_geometry,
            )
            jobs.append((sh, args))
        if self._pool is None:
            for sh, args in jobs:
                self._run_shard(sh, args, steps)
        else:
            for f in [self._pool.submit(self._run_shard, sh, args, steps) for sh, args in jobs]:
                f.result()
        self._pull()
        self.ctrl_M.updates += steps
        self.ctrl_C.updates += steps
        self.physics_steps += steps

    def _run_shard(self, sh: Shard, args: tuple[Any, ...], steps: int) -> None:
        """The physics steps of one shard (a worker thread's job: touches only the shard and its rows)."""
        h = self.physics_dt
        for _ in range(steps):
            kn.world_physics_step(*args)
            mujoco.mj_step(sh.model, sh.data)
            if self.contacts.active(sh.index, sh.data):  # contacts happen only near touchdown
                self.contacts.update(sh.index, sh.data, sh.qpos, sh.qvel, sh.eq_ids, h)

    def seat_child(self, rows: np.ndarray) -> None:
        """Place the child of ``rows`` seated on the centre of its deck, at rest relative to the carrier."""
        self._forward(rows)
        R_M = quat_to_rotmat(self.qpos[rows, 0, 3:])
        deck = self.qpos[rows, 0, :3] + R_M @ self.deck_B
        self.qpos[rows, 1, :3] = deck + R_M @ np.array([0.0, 0.0, self.seat])
        self.qpos[rows, 1, 3:] = self.qpos[rows, 0, 3:]
        self.qvel[rows, 1, :3] = self.qvel[rows, 0, :3]
        self.qvel[rows, 1, 3:] = self.qvel[rows, 0, 3:]
        self._forward(rows)

    def release(self, rows: np.ndarray) -> None:
        """Switch the capture weld of ``rows`` (indices or a mask) off."""
        rows = np.asarray(rows)
        rows = np.flatnonzero(rows) if rows.dtype == bool else rows.astype(np.int64)
        for sh in self._shards_of(rows):
            sh.data.eq_active[self.eq_ids[rows[self.shard_of[rows] == sh.index]]] = 0

    def _weld(self, rows: np.ndarray, seat: bool = False) -> None:
        """Switch the capture weld of ``rows`` on, holding their current relative pose.

        ``seat``: hold the child level at the seated height instead (its planar offset kept), as a
        latch that pulls a child touching down on one foot onto the deck.
        """
        for i in rows:
            sh = self.shards[self.shard_of[i]]
            m, d = sh.model, sh.data
            eq = self.eq_ids[i]
            if d.eq_active[eq]:
                continue
            p1, q1 = self.qpos[i, 0, :3], self.qpos[i, 0, 3:]
            p2, q2 = self.qpos[i, 1, :3], self.qpos[i, 1, 3:]
            R1 = quat_to_rotmat(q1[None])[0]
            q1_inv = np.array([q1[0], -q1[1], -q1[2], -q1[3]])
            rel_q = np.empty(4)
            mujoco.mju_mulQuat(rel_q, q1_inv, q2)
            m.eq_data[eq, 0:3] = 0.0  # anchor at body2's origin
            rel_p = R1.T @ (p2 - p1)
            if seat:
                rel_p[2] = self.deck_B[2] + self.seat
                rel_q = np.array([1.0, 0.0, 0.0, 0.0])
            m.eq_data[eq, 3:6] = rel_p
            m.eq_data[eq, 6:10] = rel_q
            m.eq_data[eq, 10] = 1.0
            d.eq_active[eq] = 1

    def captured(self) -> np.ndarray:
        """(N,) bool: the capture weld of each pair is on."""
        out = np.empty(self.n, dtype=bool)
        for sh in self.shards:
            out[sh.rows] = sh.data.eq_active[sh.eq_ids].astype(bool)
        return out
