"""The full mission in the MuJoCo rigid-body world: N independent missions, each in its own model.

Each mission starts with the carrier resting on the ground on its landing gear and the
child seated and latched on the deck. Every control step (50 ms) the world

1. senses what the vehicles would: each vehicle's own RTK fix, the carrier -> child
   broadcast and the child -> carrier state over the telemetry links (rate, latency,
   loss, scripted outages), the child's downward and the carrier's upward range sensors
   (ray casts against the deck disc, the child's underside disc and the ground plane,
   with the range-sensor noise/dropout model);
2. hands these measurements to the :class:`~skydock.autonomy.mission.MissionSupervisor`
   (the autonomy stack; it never sees the true state);
3. runs the terminal policy through the same :class:`~skydock.sim.recovery_loop.RecoveryLoop`
   the policy was trained and evaluated in (estimator, observation, 85/15 blend, safety
   gate) for the rows in the terminal phase, and the supervisor's velocity references for
   the others;
4. steps the PX4-like cascades of both vehicles and MuJoCo (12-13 physics steps of 4 ms),
   the carrier tracking the supervisor's position reference, with wake, gusts and a
   steady wind force;
5. operates the deck latch: closed (weld on) while the supervisor allows a capture and
   the child's true state is inside the capture envelope; opened on command;
6. records a :class:`~skydock.mission.trace.MissionTrace` row per mission.

Frames: each mission's frame is world ENU with its origin on the ground below the
carrier's start (the origin of its model).

In the terminal phase the loop's estimator takes the carrier's deck position and velocity
from the telemetry link (the newest packet, extrapolated over its age), as the child would;
in training and ``skydock evaluate`` it uses the carrier's RTK fix directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from skydock.autonomy.mission import (
    CHILD_IDLE,
    CHILD_POLICY,
    MissionCommands,
    MissionGeometry,
    MissionInputs,
    MissionSupervisor,
    Phase,
)
from skydock.config import SkydockConfig
from skydock.controllers.base import Controller
from skydock.mission.trace import MissionTrace, PhaseTransition, VehicleTrace
from skydock.rng import SEED_SPACE_EVAL, NoiseBlock
from skydock.sensors import RangeSensor, RTKReceiver
from skydock.sensors.telemetry import TelemetryLink
from skydock.sim.recovery_loop import capture_envelope, sample_scenarios
from skydock.sim.rigid.world import RigidRecoveryWorld, _ray_plane

FLAG_NAMES = ("gate_open", "q_child", "q_carrier", "q_dock", "link_up")
TRIAL_UTC_SPACING_S = 600.0


class MissionWorld(RigidRecoveryWorld):
    """Batched missions of one scenario; :meth:`run` simulates them to the end and returns their traces."""

    def __init__(
        self,
        n_missions: int,
        cfg: SkydockConfig,
        scenario: str,
        controller: Controller,
        seed: int = 0,
        seed_space: int = SEED_SPACE_EVAL,
        first_trial: int = 0,
        trials: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        self.mission = cfg.mission
        self.mission.scenario(scenario)  # validates the name
        self.scenario = scenario
        self.controller = controller
        ids = first_trial + np.arange(n_missions) if trials is None else np.asarray(trials, dtype=np.int64)
        if ids.shape != (n_missions,) or (ids.size and int(ids.min()) < 0):
            raise ValueError("trials: one non-negative trial index per mission")
        self.trial_ids = ids
        self.first_trial = int(ids[0]) if ids.size else first_trial
        super().__init__(
            n_missions, cfg, seed=seed, seed_space=seed_space, difficulty=1.0, auto_reset=False, track_stats=True
        )

    # ------------------------------------------------------------------ layout

    def _mjcf_options(self) -> dict[str, Any]:
        return {"ground_contact": True, "spacing_m": self.mission.spacing_m, "altitude_m": self._rest_height()}

    def _rest_height(self) -> float:
        """Carrier CoM height above the ground when resting on its gear (gear feet are 2 cm spheres)."""
        return self.mission.ground_altitude_m + self.world.carrier_gear_height_m + 0.02

    def _shard_pairs(self) -> int:
        """One MuJoCo model per mission.

        MuJoCo's constraint solver scales its termination tests by the whole model's size, so a
        mission sharing a model with others differs from itself alone in the last bits (~1e-19 m
        after the first touchdown) and may drift further: with a model of its own, trial ``k`` is
        the same, bit for bit, in a campaign of any size and when re-run alone. The models are
        stepped on ``rigid_world.threads`` worker threads.
        """
        return 1

    def _grid_origin(self) -> np.ndarray:
        """Every mission at the origin of its own model (the frame origin on the ground below the carrier)."""
        o = super()._grid_origin()
        o[:] = 0.0
        return o

    def seed(self, seed: int, episodes: np.ndarray | None = None) -> None:
        """Re-seed; the rows' episodes are their trials (``trial_ids``) unless ``episodes`` is given."""
        super().seed(seed, self.trial_ids if episodes is None else episodes)

    def _extra_noise_plan(self) -> list[NoiseBlock]:
        """Per-step noise of the mission's own sensors: both vehicles' navigation RTK, both range sensors, both links."""
        n = self.n
        return [
            NoiseBlock("mission/rtk_carrier", "normal", (2, n, 3), 1),
            NoiseBlock("mission/rtk_child", "normal", (2, n, 3), 1),
            NoiseBlock("mission/range_child", "normal", (n,), 0),
            NoiseBlock("mission/range_child", "uniform", (n,), 0),
            NoiseBlock("mission/range_carrier", "normal", (n,), 0),
            NoiseBlock("mission/range_carrier", "uniform", (n,), 0),
            NoiseBlock("mission/link_mc", "uniform", (n,), 0),
            NoiseBlock("mission/link_cm", "uniform", (n,), 0),
        ]

    def _extra_reset_streams(self) -> tuple[str, ...]:
        return ("mission/route", "mission/range/reset")

    # ------------------------------------------------------------------ missions

    def _reset_state(self, idx: np.ndarray) -> None:
        """Start missions in rows ``idx``: on the ground, the child seated and latched."""
        if idx.shape[0] != self.n:
            raise ValueError("missions start together: reset all rows")
        n, cfg, m = self.n, self.cfg, self.mission
        # wake gain, gust levels, steady wind (trim tilt) and the child's response time constant per mission;
        # the carrier's 2-5 Hz attitude wobble is a terminal-episode model and is not flown through a mission
        sc = sample_scenarios(self.rng, n, cfg, 1.0)
        self.k_dw[:] = sc.k_dw_n
        self.v_M0[:] = 0.0
        self.set_carrier_trim(idx, sc.tilt_static_rad)
        self.set_child_response(idx, sc.tau_s)
        self.gust_C.reset(idx, sc.gust_sigma_n, sc.gust_w0_child)
        self.gust_M.reset(idx, sc.gust_sigma_n, sc.gust_w0_carrier)
        self.contacts.reset(idx)
        self.release(idx)
        self.qpos[:, 0, :3] = self.origin + np.array([0.0, 0.0, self._rest_height()])
        self.qpos[:, 0, 3:] = np.array([1.0, 0.0, 0.0, 0.0])
        self.qvel[:] = 0.0
        self.seat_child(idx)
        self._weld(idx)
        self.omega_M[:] = self.pM.omega_min_rad_s
        self.omega_C[:] = self.pC.omega_min_rad_s
        self.ctrl_M.reset(idx)
        self.ctrl_C.reset(idx)
        self.child_armed[:] = False
        st = self._true_state()
        if self.loop.rendered_marker:
            self._set_camera_poses(st, idx)
        self.loop.reset_rows(idx, st["p_C"], st["v_C"], st["p_M"], st["v_M"], st["tilt"])
        self.loop.ended[:] = True

        # autonomy-side randomness of each mission: the route's bearing and scale
        route = self.noise["mission/route"]
        sc_cfg = m.scenario(self.scenario)
        bearing = np.radians(sc_cfg.bearing_jitter_deg) * (2.0 * route.random(n) - 1.0)
        scale = 1.0 + sc_cfg.scale_jitter * (2.0 * route.random(n) - 1.0)
        # the mission's own sensors: their per-step noise is drawn from the trial's streams (mission_step)
        s = self.cfg.sensors
        self.nav_rtk_M = RTKReceiver(s.rtk, route)
        self.nav_rtk_C = RTKReceiver(s.rtk, route)
        rng_cfg = s.range
        self.range_C = RangeSensor(rng_cfg, route)
        self.range_M = RangeSensor(rng_cfg, route)
        L = m.link
        self.link_MC = TelemetryLink(n, 6, L.rate_hz, L.latency_s, L.loss_prob, self.dt, route)
        self.link_CM = TelemetryLink(n, 6, L.child_state_rate_hz, L.latency_s, L.loss_prob, self.dt, route)
        seated_range = self.seated_range_C
        self.geometry = MissionGeometry(
            seated_range_child_m=seated_range,
            seated_range_carrier_m=seated_range,
            deck_agl_landed_m=self._rest_height() - m.ground_altitude_m + float(self.pM.deck_height_m),
            deck_height_m=float(self.pM.deck_height_m),
        )
        self.sup = MissionSupervisor(
            n, m, self.scenario, self.geometry, self.dt, bearing, scale, start_deck_W=st["p_M"].copy()
        )
        self.route_bearing_rad, self.route_scale = bearing, scale
        self._ranges = self._sense_ranges(st)
        self.control_steps = 0
        self.physics_steps = 0
        self._rec: dict[str, list[np.ndarray]] = {}
        self.end_step = np.full(n, -1, dtype=np.int64)
        self.aborted_attempts: list[list[dict[str, Any]]] = [[] for _ in range(n)]

    # ------------------------------------------------------------------ sensing

    def _sense_ranges(
        self, st: dict[str, np.ndarray], noise: list[np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Both range sensors' readings now: (child value, valid, carrier value, valid), m.

        ``noise``: this step's mission noise blocks (:meth:`_extra_noise_plan`); at the start of the
        missions, the trials' ``mission/range/reset`` streams.
        """
        rC_true, rM_true = self._range_truth(st)
        if noise is None:
            r = self.noise["mission/range/reset"]
            w, u = r.standard_normal((self.n, 2)), r.random((self.n, 2))
            wC, uC, wM, uM = w[:, 0], u[:, 0], w[:, 1], u[:, 1]
        else:
            wC, uC, wM, uM = noise[2:6]
        rC, rC_ok = self.range_C.measure(np.nan_to_num(rC_true, nan=np.inf), wC, uC)
        rM, rM_ok = self.range_M.measure(np.nan_to_num(rM_true, nan=np.inf), wM, uM)
        return rC, rC_ok, rM, rM_ok

    def _ground_z(self) -> np.ndarray:
        return np.full(self.n, self.mission.ground_altitude_m)

    def _range_max_m(self) -> float:
        return float(self.mission.range_max_m)

    def _range_truth(self, st: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """True readings of the child's downward and the carrier's upward range sensors (m; NaN: no return).

        The child's is the terminal world's ray cast; the carrier's beam, up from the deck centre
        along the deck normal, hits the child's underside disc.
        """
        r_child = self._child_range_truth(st)
        z_C, z_M = st["R_C"][:, :, 2], st["R_M"][:, :, 2]
        o_C = self.qpos[:, 1, :3] - self.origin + self.hub_bottom * z_C
        t_child = _ray_plane(st["p_M"], z_M, o_C, z_C, self.mission.child_disc_radius_m)
        r_carrier = np.where(t_child <= self._range_max_m(), t_child, np.nan)
        return r_child, r_carrier

    # ------------------------------------------------------------------ step

    def _carrier_nav(self, ahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The carrier's deck position and velocity as the child knows them: the newest broadcast packet,
        extrapolated with its velocity over its age (capped at the link timeout) plus ``ahead_s``."""
        rx, age = self.link_MC.payload, self.link_MC.age_s()
        horizon = np.minimum(age, self.mission.link.timeout_s) + ahead_s
        return rx[:, :3] + rx[:, 3:] * horizon[:, None], rx[:, 3:].copy()

    def mission_step(self) -> None:
        """One control step of every mission (see the module docstring)."""
        m, dt = self.mission, self.dt
        t = self.control_steps * dt
        blocks = self.noise.take()  # this step's noise of every trial, from the trials' own streams
        mission_noise = blocks[len(blocks) - self._n_extra_noise :]
        st = self._true_state()
        pM, vM = self.nav_rtk_M.measure(st["p_M"], st["v_M"], mission_noise[0])
        pC, vC = self.nav_rtk_C.measure(st["p_C"], st["v_C"], mission_noise[1])
        since_release = t - self.sup.t_release
        L = m.link
        outage = (
            (L.outage_duration_s > 0.0)
            & (since_release >= L.outage_start_s)
            & (since_release < L.outage_start_s + L.outage_duration_s)
        )
        self.link_MC.step(np.concatenate([pM, vM], axis=1), blocked=outage, u=mission_noise[6])
        self.link_CM.step(np.concatenate([pC, vC], axis=1), blocked=outage, u=mission_noise[7])
        rC, rC_ok, rM, rM_ok = self._ranges  # sensed at the end of the previous step
        terminal_rows = np.isin(self.sup.phase_C, (Phase.TERMINAL, Phase.VERIFY))
        inp = MissionInputs(
            t_s=t,
            p_M=pM,
            v_M=vM,
            p_C=pC,
            v_C=vC,
            rx_M=self.link_MC.payload,
            rx_M_age_s=self.link_MC.age_s(),
            rx_C=self.link_CM.payload,
            rx_C_age_s=self.link_CM.age_s(),
            range_C_m=rC,
            range_C_ok=rC_ok,
            range_M_m=rM,
            range_M_ok=rM_ok,
            e_hat_m=np.where(terminal_rows[:, None], self.loop.e_hat, np.inf),
            gate_open=self.loop.gate.authorized & terminal_rows,
        )
        before = self.sup.phase_C.copy()
        n_tr = len(self.sup.transitions)
        cmd = self.sup.step(inp)
        self._note_aborts(before, n_tr)
        starts = np.flatnonzero(cmd.terminal_start)
        nav_p, nav_v = self._carrier_nav(0.0)
        if starts.size:
            self.noise.bind(starts)  # a new attempt draws from its trial's reset streams
            if self.loop.rendered_marker:
                self._set_camera_poses(st, starts)
            self.loop.reset_rows(
                starts,
                st["p_C"][starts],
                st["v_C"][starts],
                st["p_M"][starts],
                st["v_M"][starts],
                st["tilt"][starts],
                carrier_nav=(nav_p[starts], nav_v[starts]),
            )
        policy = cmd.child_mode == CHILD_POLICY
        action = self.controller.act(self.loop.obs)
        a, v_ref_loop = self.loop.command(action)
        v_ref = np.where(policy[:, None], v_ref_loop, cmd.v_ref_C)
        self.child_armed = cmd.child_mode != CHILD_IDLE
        self.p_ref_M = cmd.p_ref_M - np.array([0.0, 0.0, self.geometry.deck_height_m]) + self.origin
        self.v_M0 = cmd.v_ff_M
        opened = np.flatnonzero(cmd.latch_open & self.captured())
        if opened.size:
            self.release(opened)

        sensor_noise = self._advance(v_ref, blocks)
        st2 = self._true_state()
        self._ranges = self._sense_ranges(
            st2, mission_noise
        )  # one sensor per vehicle: the estimator's and the supervisor's
        if self.loop.rendered_marker:
            self._set_camera_poses(st2)
        self.loop.observe(
            a,
            st2["p_C"],
            st2["v_C"],
            st2["p_M"],
            st2["v_M"],
            st2["tilt"],
            sensor_noise,
            st2["cam_axis"],
            carrier_nav=self._carrier_nav(dt),
            range_gap=(self._ranges[0] - self.geometry.seated_range_child_m, self._ranges[1]),
        )
        e = st2["p_M"] - st2["p_C"]
        v_rel = st2["v_C"] - st2["v_M"]
        capture = (
            cmd.capture_enabled
            & ~cmd.latch_open
            & ~self.captured()
            & self.contacts.in_contact  # the latch closes on the feet touching the deck
            & capture_envelope(
                np.hypot(e[:, 0], e[:, 1]), -e[:, 2], np.hypot(v_rel[:, 0], v_rel[:, 1]), v_rel[:, 2], cfg=self.cfg
            )
        )
        if capture.any():
            self._weld(np.flatnonzero(capture), seat=True)
        self._record(t + dt, cmd, inp, *self._ranges, pM, pC, st2)

    def _note_aborts(self, before: np.ndarray, n_transitions: int) -> None:
        """Keep the terminal loop's log signatures of every attempt the supervisor just ended without docking.

        They go with the trace (``meta["aborted_attempts"]``) so that the campaign can label each
        failed attempt with the paper's failure classes, exactly as held-out episodes are labelled.
        """
        after = self.sup.phase_C
        ended = np.isin(before, (Phase.TERMINAL, Phase.VERIFY)) & np.isin(
            after, (Phase.ABORT_CLIMB, Phase.LINK_HOLD, Phase.SAFE_HOLD)
        )
        if not ended.any():
            return
        reasons = {tr.row: tr.reason for tr in self.sup.transitions[n_transitions:] if tr.vehicle == "child"}
        st = self.loop.stats
        for i in np.flatnonzero(ended):
            rec: dict[str, Any] = {k: float(v[i]) for k, v in st.items() if k != "outcome"}
            rec["attempt"] = int(self.sup.attempts[i])
            rec["t_s"] = self.control_steps * self.dt
            rec["length_s"] = float(self.loop.steps[i] * self.dt)
            rec["reason"] = reasons.get(int(i), "")
            self.aborted_attempts[i].append(rec)

    def _record(
        self,
        t: float,
        cmd: MissionCommands,
        inp: MissionInputs,
        rC: np.ndarray,
        rC_ok: np.ndarray,
        rM: np.ndarray,
        rM_ok: np.ndarray,
        pM: np.ndarray,
        pC: np.ndarray,
        st: dict[str, np.ndarray],
    ) -> None:
        """Append this step's samples of every mission to the trace buffers."""
        q = self.qpos.copy()
        q[:, :, :3] -= self.origin[:, None, :]
        link_up = inp.rx_M_age_s <= self.mission.link.timeout_s + 1e-9
        row = {
            "t": np.full(1, t),
            "qpos": q.reshape(self.n, 14),
            "qvel": self.qvel.reshape(self.n, 12).copy(),
            "thrust_M": (self.omega_M / self.pM.omega_max_rad_s) ** 2,
            "thrust_C": (self.omega_C / self.pC.omega_max_rad_s) ** 2,
            "armed_C": self.child_armed.copy(),
            "range_C": rC,
            "range_C_ok": rC_ok,
            "range_M": rM,
            "range_M_ok": rM_ok,
            "phase_M": self.sup.phase_M.copy(),
            "phase_C": self.sup.phase_C.copy(),
            "rtk_err_M": pM - st["p_M"],
            "rtk_err_C": pC - st["p_C"],
            "gate_open": self.loop.gate.authorized & (self.sup.phase_C == Phase.TERMINAL),
            "q_child": cmd.q_child,
            "q_carrier": cmd.q_carrier,
            "q_dock": cmd.q_dock,
            "link_up": link_up,
            "attempt": self.sup.attempts.copy(),
            "gap_true": -(st["p_M"] - st["p_C"])[:, 2],
            "captured": self.captured(),
        }
        for k, v in row.items():
            self._rec.setdefault(k, []).append(np.asarray(v))

    # ------------------------------------------------------------------ campaign

    def run(
        self, tail_s: float = 2.0, progress: Any = None, on_trace: Callable[[MissionTrace], None] | None = None
    ) -> list[MissionTrace]:
        """Simulate until every mission has ended (plus ``tail_s``) or the time limit; one trace per mission.

        ``on_trace``: called with each mission's trace in turn instead of returning them (the list is
        then empty), so that only one trace is held at a time besides the batch's recorded samples.
        """
        m = self.mission
        max_steps = math.ceil(m.time_limit_s / self.dt)
        tail = math.ceil(tail_s / self.dt)
        while self.control_steps < max_steps:
            self.mission_step()
            done = self.sup.done()
            newly = done & (self.end_step < 0)
            self.end_step[newly] = self.control_steps + tail
            if progress is not None:
                progress(self.control_steps * self.dt)
            if done.all() and self.control_steps >= int(self.end_step.max()):
                break
        self.end_step[self.end_step < 0] = self.control_steps
        # the recorded samples as (steps, missions, ...) arrays, once for the batch; the per-step lists go
        T = int(min(int(self.end_step.max()), self.control_steps))
        self._stacked = {k: np.stack(v[:T]) for k, v in self._rec.items()}
        self._rec = {}
        out: list[MissionTrace] = []
        try:
            for i in range(self.n):
                tr = self._trace(i)
                if on_trace is None:
                    out.append(tr)
                else:
                    on_trace(tr)
                del tr
        finally:
            self._stacked = {}
        return out

    def _trace(self, i: int) -> MissionTrace:
        m = self.mission
        T = int(min(self.end_step[i], self.control_steps))
        R = {k: v[:T] for k, v in self._stacked.items()}
        t = R["t"][:, 0]
        qpos = R["qpos"][:, i]
        qvel = R["qvel"][:, i]
        phase_M = R["phase_M"][:, i].astype(np.uint8)
        phase_C = R["phase_C"][:, i].astype(np.uint8)
        armed_M = ~np.isin(phase_M, (Phase.GROUND, Phase.LANDED))
        deck_h = float(self.pM.deck_height_m)
        carrier = VehicleTrace(
            p_W_m=qpos[:, 0:3],
            v_W_m_s=qvel[:, 0:3],
            quat_wxyz=qpos[:, 3:7],
            omega_B_rad_s=qvel[:, 3:6],
            motor_thrust_frac=R["thrust_M"][:, i],
            armed=armed_M,
            range_m=R["range_M"][:, i],
            range_valid=R["range_M_ok"][:, i],
            phase=phase_M,
            range_orientation="up",
            rtk_p_W_m=qpos[:, 0:3] + R["rtk_err_M"][:, i],
        )
        child = VehicleTrace(
            p_W_m=qpos[:, 7:10],
            v_W_m_s=qvel[:, 6:9],
            quat_wxyz=qpos[:, 10:14],
            omega_B_rad_s=qvel[:, 9:12],
            motor_thrust_frac=R["thrust_C"][:, i],
            armed=R["armed_C"][:, i],
            range_m=R["range_C"][:, i],
            range_valid=R["range_C_ok"][:, i],
            phase=phase_C,
            range_orientation="down",
            rtk_p_W_m=qpos[:, 7:10] + R["rtk_err_C"][:, i],
        )
        flags = {k: R[k][:, i].astype(bool) for k in (*FLAG_NAMES, "captured")}
        flags["attempt"] = R["attempt"][:, i].astype(np.int64)
        flags["gap_true_m"] = R["gap_true"][:, i]
        trial = int(self.trial_ids[i])
        transitions = [
            PhaseTransition(tr.t_s, tr.vehicle, tr.src.name.lower(), tr.dst.name.lower(), tr.reason)
            for tr in self.sup.transitions
            if tr.row == i and tr.t_s <= t[-1] + 1e-9
        ]
        meta = {
            "scenario": self.scenario,
            "seed": self._seed,
            "trial": trial,
            "origin_lat_deg": m.origin_lat_deg,
            "origin_lon_deg": m.origin_lon_deg,
            "origin_alt_m": m.origin_alt_m,
            "utc_start_us": round((m.utc_start_s + TRIAL_UTC_SPACING_S * trial) * 1e6),
            "dt_s": self.dt,
            "deck_height_m": deck_h,
            "seated_com_height_m": float(self.seat),
            "gate_height_m": self.cfg.autonomy.gate.gate_height_m,
            "route_bearing_deg": float(np.degrees(self.route_bearing_rad[i])),
            "route_scale": float(self.route_scale[i]),
            "wake_gain_n": float(self.k_dw[i]),
            "gust_sigma_n": float(self.gust_C.sigma[i, 0]),
            "controller": getattr(self.controller, "name", "?"),
            "aborted_attempts": [
                {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in rec.items()}
                for rec in self.aborted_attempts[i]
            ],
        }
        return MissionTrace(
            t_s=t, carrier=carrier, child=child, transitions=transitions, flags=flags, qpos=qpos, meta=meta
        )
