"""The MuJoCo mission world flown by two PX4-like autopilots instead of the mission supervisor.

:class:`SitlWorld` is a :class:`~skydock.sim.rigid.mission_world.MissionWorld` of one mission
(the scenario's start: carrier resting on the ground, child seated and latched on the deck).
Its :meth:`~SitlWorld.sitl_step` replaces the supervisor's ``mission_step``: the references
come from the vehicles' PX4-like mode logic (:mod:`skydock.deploy.sitl_vehicle`); everything
else is the mission world's: physics, wake, gusts, the steady wind, RTK and range sensor
models (with their per-step noise from the trial's streams), the deck latch (weld) and the
trace recording.

Per step: the carrier holds a body-origin position reference (advanced with its velocity
feed-forward inside the step, as the mission world flies it; a velocity-only axis holds the
current position plus the feed-forward, i.e. it tracks the velocity), the child tracks a
velocity reference; then both RTK receivers and both range sensors are sampled on the new
state, and the latch closes when it is armed (MAV_CMD_DO_GRIPPER grab) and the child's feet
touch the deck inside the capture envelope, as :meth:`MissionWorld.mission_step` closes it.

Frames: world ENU with its origin on the ground below the carrier's start (the mission frame);
the carrier's body origin is its centre of mass, the child's too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from skydock.autonomy.mission import Phase
from skydock.config import SkydockConfig
from skydock.mission.trace import MissionTrace
from skydock.rng import SEED_SPACE_MISSION
from skydock.sim.recovery_loop import capture_envelope
from skydock.sim.rigid.mission_world import TRIAL_UTC_SPACING_S, MissionWorld

__all__ = ["SensedState", "SitlWorld"]

LANDED_AGL_M = 0.15  # carrier: body origin this close to its resting height counts as on the ground
STILL_SPEED_M_S = 0.3  # the land detector's "still": speed (relative to the support) below this
GROUND_GEAR_M = 0.05  # child: landing-gear point this close to the ground counts as on the ground


class _Companion:
    """The terminal "controller" slot of the mission world: the companion flies the policy, not the world."""

    name = "companion"

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((obs.shape[0], 3))


@dataclass
class SensedState:
    """Both vehicles' measurements after a step (world ENU; body origins; m, m/s, rad/s)."""

    t_s: float
    p_body_W: np.ndarray  # (2, 3) RTK position of each body origin (carrier 0, child 1)
    v_body_W: np.ndarray  # (2, 3) RTK velocity
    p_true_W: np.ndarray  # (2, 3) true body origins
    v_true_W: np.ndarray  # (2, 3)
    quat_wxyz: np.ndarray  # (2, 4) body FLU -> world ENU
    omega_B: np.ndarray  # (2, 3) body rates, FLU
    range_m: np.ndarray  # (2,) carrier upward, child downward reading
    range_ok: np.ndarray  # (2,) bool
    on_support: np.ndarray  # (2,) bool: the land detector's condition
    captured: bool


class SitlWorld(MissionWorld):
    """One mission of ``scenario`` (trial ``trial`` of campaign ``seed``, mission seed space) for the SITL bridge."""

    def __init__(self, cfg: SkydockConfig, scenario: str, seed: int = 0, trial: int = 0) -> None:
        super().__init__(1, cfg, scenario, _Companion(), seed=seed, seed_space=SEED_SPACE_MISSION, trials=[trial])
        self.threads = 1
        st = self._true_state()
        self.deck_h = float(self.pM.deck_height_m)
        self.rest_z_M = float(self.qpos[0, 0, 2] - self.origin[0, 2])
        self.start_body_W = np.stack([self.qpos[0, 0, :3], self.qpos[0, 1, :3]]) - self.origin[0]
        self.phase = np.array([Phase.GROUND, Phase.GROUND], dtype=np.int64)
        self.armed = np.zeros(2, dtype=bool)
        self.flags_in: dict[str, bool] = {}  # companion-reported flags (SKD_GATE / SKD_QDOCK) for the trace
        self.latch_armed = False
        self.captures: list[float] = []
        self.releases: list[float] = []
        self._rec = {}
        self.sensed = self._sense(st, self.noise.take())

    @property
    def t_s(self) -> float:
        return float(self.control_steps * self.dt)

    @property
    def utc_start_us(self) -> int:
        m = self.mission
        return round((m.utc_start_s + TRIAL_UTC_SPACING_S * int(self.trial_ids[0])) * 1e6)

    # ------------------------------------------------------------------ step

    def sitl_step(
        self, p_ref_M_W: np.ndarray, v_ff_M_W: np.ndarray, v_ref_C_W: np.ndarray, child_armed: bool
    ) -> SensedState:
        """One control step: the carrier's body-origin reference (NaN axes: velocity only) and velocity
        feed-forward, the child's velocity reference and arming; returns the new measurements."""
        blocks = self.noise.take()
        body_M = self.qpos[0, 0, :3] - self.origin[0]
        p_ref = np.where(np.isfinite(p_ref_M_W), p_ref_M_W, body_M)
        self.p_ref_M = (p_ref + self.origin[0])[None].copy()
        self.v_M0 = np.asarray(v_ff_M_W, dtype=np.float64)[None].copy()
        self.child_armed = np.array([bool(child_armed)])
        self._advance(np.asarray(v_ref_C_W, dtype=np.float64)[None], blocks)
        st = self._true_state()
        if self.latch_armed and not bool(self.captured()[0]):
            e = st["p_M"] - st["p_C"]
            v_rel = st["v_C"] - st["v_M"]
            ok = capture_envelope(
                np.hypot(e[:, 0], e[:, 1]), -e[:, 2], np.hypot(v_rel[:, 0], v_rel[:, 1]), v_rel[:, 2], cfg=self.cfg
            )
            if bool(self.contacts.in_contact[0] and ok[0]):
                self._weld(np.array([0]), seat=True)
                self.latch_armed = False
                self.captures.append(self.t_s)
        self.sensed = self._sense(st, blocks)
        return self.sensed

    def release_latch(self) -> bool:
        """Open the deck latch (MAV_CMD_DO_GRIPPER release); returns whether it held the child."""
        was = bool(self.captured()[0])
        if was:
            self.release(np.array([0]))
            self.releases.append(self.t_s)
        return was

    def reset_control(self, vehicle: int) -> None:
        """Reset a vehicle's controller integrators, as PX4 does while landed.

        The carrier's vertical integrator starts at the latched child's weight share
        (``g m_child / m_carrier``): PX4 flies with a hover thrust (MPC_THR_HOVER and its hover-thrust
        estimator) that includes the payload, where this model's controller knows the carrier's own
        mass only.
        """
        ctrl = self.ctrl_M if vehicle == 0 else self.ctrl_C
        ctrl.reset(np.array([0]))
        if vehicle == 0 and bool(self.captured()[0]):
            ctrl.vel_int[0, 2] = self.pM.gravity_m_s2 * self.pC.mass_kg / self.pM.mass_kg

    def _sense(self, st: dict[str, np.ndarray], blocks: list[np.ndarray]) -> SensedState:
        noise = blocks[len(blocks) - self._n_extra_noise :]
        pM, vM = self.nav_rtk_M.measure(st["p_M"], st["v_M"], noise[0])
        pC, vC = self.nav_rtk_C.measure(st["p_C"], st["v_C"], noise[1])
        self._ranges = self._sense_ranges(st, noise)
        rC, rC_ok, rM, rM_ok = self._ranges
        body_true = self.qpos[0, :2, :3] - self.origin[0]  # (2, 3): carrier, child
        err = np.stack([pM[0] - st["p_M"][0], pC[0] - st["p_C"][0]])
        self._rtk_err = err
        v_true = self.qvel[0, :2, :3].copy()
        captured = bool(self.captured()[0])
        # land detector's conditions (truth): the carrier resting on the ground; the child on the deck
        # (feet in contact, or latched) or on the ground, still relative to what it stands on
        (vMx, vMy, vMz), (vCx, vCy, vCz) = v_true.tolist()
        on_ground_M = (
            float(body_true[0, 2]) - self.rest_z_M < LANDED_AGL_M and math.hypot(vMx, vMy, vMz) < STILL_SPEED_M_S
        )
        still_rel = math.hypot(vCx - vMx, vCy - vMy, vCz - vMz) < STILL_SPEED_M_S
        on_deck = (captured or bool(self.contacts.in_contact[0])) and still_rel
        gear_z = float(st["p_C"][0, 2]) - self.mission.ground_altitude_m
        on_ground_C = gear_z < GROUND_GEAR_M and math.hypot(vCx, vCy, vCz) < STILL_SPEED_M_S
        return SensedState(
            t_s=self.t_s,
            p_body_W=body_true + err,
            v_body_W=np.stack([vM[0], vC[0]]),
            p_true_W=body_true,
            v_true_W=v_true,
            quat_wxyz=self.qpos[0, :2, 3:].copy(),
            omega_B=self.qvel[0, :2, 3:].copy(),
            range_m=np.array([rM[0], rC[0]]),
            range_ok=np.array([bool(rM_ok[0]), bool(rC_ok[0])]),
            on_support=np.array([on_ground_M, on_deck or on_ground_C]),
            captured=captured,
        )

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(R_W_B, p_W_com, R_W_D, p_W_D): the child's attitude and CoM, the deck frame's attitude and centre (true)."""
        st = self._true_state()
        p_com = st["p_C"][0] + np.array([0.0, 0.0, self.seat])
        return st["R_C"][0], p_com, st["R_M"][0], st["p_M"][0]

    # ------------------------------------------------------------------ trace

    def record(self, attempt: int) -> None:
        """Append this step's row (the mission trace's fields; phases are the companions' SKD_PHASE)."""
        st = self._true_state()
        rC, rC_ok, rM, rM_ok = self._ranges
        q = self.qpos.copy()
        q[:, :, :3] -= self.origin[:, None, :]
        fl = self.flags_in
        row = {
            "t": np.full(1, self.t_s),
            "qpos": q.reshape(1, 14),
            "qvel": self.qvel.reshape(1, 12).copy(),
            "thrust_M": (self.omega_M / self.pM.omega_max_rad_s) ** 2,
            "thrust_C": (self.omega_C / self.pC.omega_max_rad_s) ** 2,
            "armed_C": np.array([self.armed[1]]),
            "armed_M": np.array([self.armed[0]]),
            "range_C": rC,
            "range_C_ok": rC_ok,
            "range_M": rM,
            "range_M_ok": rM_ok,
            "phase_M": np.array([self.phase[0]]),
            "phase_C": np.array([self.phase[1]]),
            "rtk_err_M": self._rtk_err[0][None].copy(),
            "rtk_err_C": self._rtk_err[1][None].copy(),
            "gate_open": np.array([fl.get("gate_open", False)]),
            "q_child": np.array([fl.get("q_child", False)]),
            "q_carrier": np.array([fl.get("q_carrier", False)]),
            "q_dock": np.array([fl.get("q_dock", False)]),
            "link_up": np.array([fl.get("link_up", True)]),
            "attempt": np.array([attempt]),
            "gap_true": -(st["p_M"] - st["p_C"])[:, 2],
            "captured": self.captured(),
        }
        for k, v in row.items():
            self._rec.setdefault(k, []).append(np.asarray(v))

    def trace(self, transitions: list[Any], meta: dict[str, Any]) -> MissionTrace | None:
        """The mission trace of the steps recorded so far (None with fewer than two), as the mission world
        builds it; the carrier's ``armed`` is its autopilot's (not derived from the phase), ``transitions``
        the companions' phase changes."""
        T = len(self._rec.get("t", []))
        if T < 2:
            return None
        self.end_step[:] = T
        self._stacked = {k: np.stack(v[:T]) for k, v in self._rec.items()}
        steps = self.control_steps
        try:
            self.control_steps = T
            tr = self._trace(0)
            tr.carrier.armed = self._stacked["armed_M"][:, 0].astype(bool)
        finally:
            self.control_steps = steps
            self._stacked = {}
        tr.transitions = list(transitions)
        tr.meta.update(meta)
        return tr
