"""Mission supervisor state machines driven by scripted measurements (no simulator).

A kinematic stand-in world: the carrier tracks its position reference exactly, the child
integrates its velocity reference (or a scripted terminal behaviour), contact with the deck
stops a descending child, and the range readings, links and terminal estimate are computed
from these positions, or overridden by the test to script faults.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from skydock.autonomy.mission import (
    CHILD_IDLE,
    CHILD_POLICY,
    MissionGeometry,
    MissionInputs,
    MissionSupervisor,
    Phase,
)
from skydock.config import load_config

DT = 0.05
GEO = MissionGeometry(
    seated_range_child_m=0.09, seated_range_carrier_m=0.09, deck_agl_landed_m=0.62, deck_height_m=0.25
)
OVERRIDES = [
    "mission.settle_s=0.5",
    "mission.spool_up_s=0.5",
    "mission.near.sortie_waypoints_enu_m=6,0,1; 6,6,1",
    "mission.near.loiter_s=0.5",
    "mission.near.bearing_jitter_deg=0",
    "mission.near.scale_jitter=0",
    "mission.translating.sortie_waypoints_enu_m=15,0,1",
    "mission.translating.loiter_s=5",
    "mission.translating.bearing_jitter_deg=0",
    "mission.translating.scale_jitter=0",
    "mission.translating.carrier_path_delay_s=0",
    "mission.terminal_timeout_s=8",
    "mission.max_retries=1",
]


@dataclass
class Script:
    """Per-step overrides of the measurements (called with the step's time)."""

    link_down: Callable[[float], bool] = lambda t: False
    carrier_range_ok: Callable[[float], bool] = lambda t: True
    terminal_descent_m_s: float = 0.4  # the scripted terminal policy descends at this speed (0: hovers)


@dataclass
class KinematicWorld:
    scenario: str = "near"
    script: Script = field(default_factory=Script)
    overrides: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.cfg = load_config(None, OVERRIDES + self.overrides)
        start = np.array([[0.0, 0.0, GEO.deck_agl_landed_m]])
        self.sup = MissionSupervisor(
            1, self.cfg.mission, self.scenario, GEO, DT, np.zeros(1), np.ones(1), start_deck_W=start
        )
        self.p_M, self.v_M = start.copy(), np.zeros((1, 3))
        self.p_C, self.v_C = start.copy(), np.zeros((1, 3))  # landing-gear point: seated = deck centre
        self.t = 0.0
        self.last_rx = np.zeros((1, 6))
        self.rx_age = 0.0
        self.log: list[tuple[float, int, int, int]] = []  # t, carrier phase, child phase, child mode

    def inputs(self) -> MissionInputs:
        """This step's measurements (the link's newest sample, the range readings from the geometry)."""
        s, t = self.script, self.t
        if s.link_down(t):
            self.rx_age += DT
        else:
            self.last_rx = np.concatenate([self.p_M, self.v_M], axis=1)
            self.rx_age = 0.0
        gap = float(self.p_C[0, 2] - self.p_M[0, 2])
        over = np.hypot(*(self.p_C[0, :2] - self.p_M[0, :2])) < 0.45
        rng = gap + GEO.seated_range_child_m if over else self.p_C[0, 2] + GEO.seated_range_child_m
        return MissionInputs(
            t_s=t,
            p_M=self.p_M.copy(),
            v_M=self.v_M.copy(),
            p_C=self.p_C.copy(),
            v_C=self.v_C.copy(),
            rx_M=self.last_rx.copy(),
            rx_M_age_s=np.array([self.rx_age]),
            rx_C=np.concatenate([self.p_C, self.v_C], axis=1),
            rx_C_age_s=np.zeros(1),
            range_C_m=np.array([rng]),
            range_C_ok=np.array([True]),
            range_M_m=np.array([gap + GEO.seated_range_carrier_m if over else np.nan]),
            range_M_ok=np.array([bool(over and s.carrier_range_ok(t))]),
            e_hat_m=self.p_M - self.p_C,
            gate_open=np.array([True]),
        )

    def move(self, p_ref_M: np.ndarray, mode: int, v_ref_C: np.ndarray, latch_open: bool, phase_C: int) -> None:
        """Advance the stand-in world one step under the commands (carrier exact, child integrated)."""
        s = self.script
        gap = float(self.p_C[0, 2] - self.p_M[0, 2])
        over = np.hypot(*(self.p_C[0, :2] - self.p_M[0, :2])) < 0.45
        new_M = p_ref_M.copy()
        self.v_M = (new_M - self.p_M) / DT
        self.p_M = new_M
        latched = not latch_open and phase_C in (Phase.GROUND, Phase.TAKEOFF, Phase.RELEASE)
        seated = gap <= 1e-9 and over
        if mode == CHILD_IDLE or (latched and seated):
            self.p_C, self.v_C = self.p_M.copy(), self.v_M.copy()
        else:
            if mode == CHILD_POLICY:  # scripted terminal policy: null the offset, descend
                v = self.v_M + 1.0 * (self.p_M - self.p_C)
                v[0, 2] = self.v_M[0, 2] - s.terminal_descent_m_s
            else:
                v = v_ref_C.copy()
            self.p_C = self.p_C + v * DT
            self.v_C = v
            if over and self.p_C[0, 2] < self.p_M[0, 2]:  # the deck stops the child
                self.p_C[0, 2] = self.p_M[0, 2]
                self.v_C[0, 2] = self.v_M[0, 2]
        self.t += DT

    def step(self) -> None:
        cmd = self.sup.step(self.inputs())
        mode = int(cmd.child_mode[0])
        self.log.append((self.t, int(self.sup.phase_M[0]), int(self.sup.phase_C[0]), mode))
        self.move(cmd.p_ref_M, mode, cmd.v_ref_C, bool(cmd.latch_open[0]), int(self.sup.phase_C[0]))

    def run(self, until: Callable[[], bool], max_s: float = 400.0) -> None:
        while self.t < max_s and not until():
            self.step()

    def child_path(self) -> list[Phase]:
        return _dedupe(Phase(p) for _, _, p, _ in self.log)

    def carrier_path(self) -> list[Phase]:
        return _dedupe(Phase(p) for _, p, _, _ in self.log)

    def reasons(self, vehicle: str) -> list[str]:
        return [tr.reason for tr in self.sup.transitions if tr.vehicle == vehicle]


def _dedupe(seq: object) -> list[Phase]:
    out: list[Phase] = []
    for p in seq:  # type: ignore[attr-defined]
        if not out or out[-1] != p:
            out.append(p)
    return out


def test_nominal_mission_visits_the_seven_phases_in_order() -> None:
    w = KinematicWorld()
    w.run(lambda: bool(w.sup.done()[0]))
    assert w.child_path() == [
        Phase.GROUND,
        Phase.TAKEOFF,
        Phase.RELEASE,
        Phase.SORTIE,
        Phase.RETURN,
        Phase.TERMINAL,
        Phase.VERIFY,
        Phase.DESCENT,
        Phase.LANDED,
    ]
    assert w.carrier_path() == [
        Phase.GROUND,
        Phase.TAKEOFF,
        Phase.RELEASE,
        Phase.SORTIE,
        Phase.TERMINAL,
        Phase.VERIFY,
        Phase.DESCENT,
        Phase.LANDED,
    ]
    # every transition is logged with a reason; the child flew the terminal phase on the policy
    assert all(tr.reason for tr in w.sup.transitions)
    assert any(mode == CHILD_POLICY for _, _, p, mode in w.log if p == Phase.TERMINAL)
    assert int(w.sup.attempts[0]) == 1


def test_descent_starts_only_after_q_dock_held_the_dwell() -> None:
    w = KinematicWorld()
    w.run(lambda: bool(w.sup.phase_M[0] == Phase.DESCENT))
    verify = [t for t, pm, _, _ in w.log if pm == Phase.VERIFY]
    assert verify, "the carrier verified before descending"
    # q_C and q_M hold from the first verify sample in this clean script: the dwell is 0.5 s
    assert w.t - verify[0] >= w.cfg.mission.docking.dwell_s - 1e-9
    assert "q_dock" in w.reasons("carrier")[-1]


def test_release_opens_the_latch_only_after_spool_up_and_climbs_clear() -> None:
    w = KinematicWorld()
    w.run(lambda: bool(w.sup.phase_C[0] == Phase.SORTIE))
    rel = [(t, mode) for t, _, pc, mode in w.log if pc == Phase.RELEASE]
    assert rel and all(mode != CHILD_IDLE for _, mode in rel)  # armed for the whole release phase
    assert rel[-1][0] - rel[0][0] >= w.cfg.mission.spool_up_s
    assert w.p_C[0, 2] - w.p_M[0, 2] >= w.cfg.mission.clear_height_m - 1e-6


def test_return_targets_the_carriers_current_position_not_the_release_point() -> None:
    w = KinematicWorld(scenario="translating")
    w.run(lambda: bool(w.sup.phase_C[0] == Phase.TERMINAL))
    release = w.sup.release_deck_W[0]
    moved = np.linalg.norm(w.p_M[0, :2] - release[:2])
    assert moved > 10.0, "the carrier translated while the child was away"
    # the child starts its terminal attempt over the carrier's *current* deck
    assert np.linalg.norm(w.p_C[0, :2] - w.p_M[0, :2]) < w.cfg.mission.terminal_entry_radius_m + 0.1
    assert np.linalg.norm(w.p_C[0, :2] - release[:2]) > 5.0


def test_timed_out_attempts_retry_then_end_in_a_safe_hold() -> None:
    w = KinematicWorld(script=Script(terminal_descent_m_s=0.0))  # the policy never descends
    w.run(lambda: bool(w.sup.done()[0]))
    path = w.child_path()
    i = path.index(Phase.TERMINAL)
    assert path[i:] == [Phase.TERMINAL, Phase.ABORT_CLIMB, Phase.TERMINAL, Phase.ABORT_CLIMB, Phase.SAFE_HOLD]
    assert int(w.sup.attempts[0]) == 1 + w.cfg.mission.max_retries
    assert w.sup.phase_M[0] == Phase.SAFE_HOLD
    assert sum("no touchdown within" in r for r in w.reasons("child")) == 2
    assert Phase.DESCENT not in w.carrier_path()


def test_unconfirmed_docking_aborts_and_retries() -> None:
    # the carrier's range sensor sees nothing during the first touchdown: q_M fails, the attempt is aborted
    w = KinematicWorld(script=Script(carrier_range_ok=lambda t: False))
    w.run(lambda: bool(w.sup.phase_C[0] == Phase.ABORT_CLIMB))
    assert "docking not confirmed" in w.reasons("child")[-1]
    assert w.sup.phase_M[0] == Phase.TERMINAL  # the carrier holds and waits for the retry
    w.script.carrier_range_ok = lambda t: True
    w.run(lambda: bool(w.sup.done()[0]))
    assert w.sup.phase_M[0] == Phase.LANDED
    assert int(w.sup.attempts[0]) == 2


def test_link_loss_holds_at_a_standoff_and_resumes() -> None:
    w0 = KinematicWorld()
    w0.run(lambda: bool(w0.sup.phase_C[0] == Phase.RETURN))
    t_return = w0.t
    lost_from, lost_to = t_return + 0.5, t_return + 8.0
    w = KinematicWorld(script=Script(link_down=lambda t: lost_from <= t < lost_to))
    w.run(lambda: bool(w.sup.phase_C[0] == Phase.LINK_HOLD))
    last_known = w.last_rx[0, :3].copy()
    # the hold point is at least the stand-off radius from the last known carrier position, and above it
    target = w.sup.hold_target_C[0]
    assert np.linalg.norm(target[:2] - last_known[:2]) >= w.cfg.mission.link_standoff_radius_m - 1e-6
    assert target[2] >= last_known[2] + w.cfg.mission.standoff_height_m - 1e-6
    w.run(lambda: bool(w.sup.done()[0]))
    path = w.child_path()
    assert path[path.index(Phase.RETURN) :][:3] == [Phase.RETURN, Phase.LINK_HOLD, Phase.RETURN]
    hold = [t for t, _, pc, _ in w.log if pc == Phase.LINK_HOLD]
    timeout = w.cfg.mission.link.timeout_s
    assert hold[0] >= lost_from + timeout - 1e-9  # not before the timeout
    assert hold[-1] < lost_to + 2 * DT  # resumes as soon as packets arrive
    assert w.sup.phase_M[0] == Phase.LANDED  # and the mission still completes


def test_link_loss_in_the_terminal_phase_leaves_the_deck_area() -> None:
    w0 = KinematicWorld(script=Script(terminal_descent_m_s=0.05))
    w0.run(lambda: bool(w0.sup.phase_C[0] == Phase.TERMINAL))
    t_term = w0.t
    w = KinematicWorld(script=Script(terminal_descent_m_s=0.05, link_down=lambda t: t_term + 0.2 <= t < t_term + 6))
    w.run(lambda: bool(w.sup.phase_C[0] == Phase.LINK_HOLD))
    assert "terminal" in w.reasons("child")[-1]
    target = w.sup.hold_target_C[0]
    assert target[2] >= w.p_M[0, 2] + w.cfg.mission.standoff_height_m - 1e-6


def test_batched_rows_are_independent() -> None:
    """Two rows, one with a scripted outage: the other row's phases are unaffected."""
    cfg = load_config(None, OVERRIDES)
    start = np.array([[0.0, 0.0, GEO.deck_agl_landed_m]] * 2)
    sup = MissionSupervisor(2, cfg.mission, "near", GEO, DT, np.zeros(2), np.ones(2), start_deck_W=start)
    p = start.copy()
    for k in range(400):
        t = k * DT
        inp = MissionInputs(
            t_s=t,
            p_M=p,
            v_M=np.zeros((2, 3)),
            p_C=p,
            v_C=np.zeros((2, 3)),
            rx_M=np.concatenate([p, np.zeros((2, 3))], axis=1),
            rx_M_age_s=np.array([0.0, 0.0 if t < 5 else 100.0]),
            rx_C=np.concatenate([p, np.zeros((2, 3))], axis=1),
            rx_C_age_s=np.zeros(2),
            range_C_m=np.full(2, 0.09),
            range_C_ok=np.ones(2, dtype=bool),
            range_M_m=np.full(2, 0.09),
            range_M_ok=np.ones(2, dtype=bool),
            e_hat_m=np.zeros((2, 3)),
            gate_open=np.ones(2, dtype=bool),
        )
        cmd = sup.step(inp)
        p = cmd.p_ref_M.copy()
    assert sup.phase_M[0] == sup.phase_M[1]  # the link is not used before the release


def test_link_holds_do_not_reset_the_attempt_limit() -> None:
    """Attempts interrupted by link losses count towards the limit: never more than 1 + max_retries."""
    w0 = KinematicWorld(script=Script(terminal_descent_m_s=0.0))
    w0.run(lambda: bool(w0.sup.phase_C[0] == Phase.TERMINAL))
    t0 = w0.t
    # the link drops for 3 s every 6 s once the terminal phase has begun, and the policy never lands
    w = KinematicWorld(script=Script(terminal_descent_m_s=0.0, link_down=lambda t: t > t0 and (t - t0) % 6.0 < 3.0))
    w.run(lambda: bool(w.sup.done()[0]), max_s=600.0)
    assert w.sup.phase_C[0] == Phase.SAFE_HOLD
    assert int(w.sup.attempts[0]) <= 1 + w.cfg.mission.max_retries
    assert Phase.LINK_HOLD in w.child_path()
