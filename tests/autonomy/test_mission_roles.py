"""One supervisor per vehicle (roles carrier and child) exchanging phases over a link, against the one
supervisor of both vehicles that the simulators run: the same mission, decided apart.

The kinematic stand-in world of ``test_mission_supervisor`` moves the vehicles; each vehicle's
supervisor sees its own measurements and learns the other's phase and docking confirmation one
control step late (the link), as the companions do over MAVLink.
"""

from __future__ import annotations

import numpy as np
import pytest
from tests.autonomy.test_mission_supervisor import DT, GEO, KinematicWorld, Script

from skydock.autonomy.mission import MissionInputs, MissionSupervisor, Phase


class SplitWorld(KinematicWorld):
    """The kinematic world with a carrier-role and a child-role supervisor, ``delay_steps`` apart on the link."""

    delay_steps = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        start = self.p_M.copy()
        args = (1, self.cfg.mission, self.scenario, GEO, DT, np.zeros(1), np.ones(1))
        self.sup_M = MissionSupervisor(*args, start_deck_W=start, role="carrier")
        self.sup_C = MissionSupervisor(*args, start_deck_W=start, role="child")
        self.sup = self.sup_C  # done() and the log read the child's view
        self.sent: list[tuple[int, bool, int, bool]] = []  # per step: carrier phase, q_M, child phase, q_C
        self.q_dock_M: list[bool] = []  # the carrier's own q_dock per step

    def step(self) -> None:
        t = self.t
        if len(self.sent) >= self.delay_steps and not self.script.link_down(t):
            pm, qm, pc, qc = self.sent[-self.delay_steps]
            self.sup_M.set_peer(np.array([pc]), np.array([qc]), t)
            self.sup_C.set_peer(np.array([pm]), np.array([qm]), t)
        inp = self.inputs()
        cmd_M = self.sup_M.step(inp)
        cmd_C = self.sup_C.step(inp)
        self.sent.append(
            (int(self.sup_M.phase_M[0]), bool(cmd_M.q_carrier[0]), int(self.sup_C.phase_C[0]), bool(cmd_C.q_child[0]))
        )
        self.q_dock_M.append(bool(cmd_M.q_dock[0]))
        mode = int(cmd_C.child_mode[0])
        self.log.append((t, int(self.sup_M.phase_M[0]), int(self.sup_C.phase_C[0]), mode))
        self.move(cmd_M.p_ref_M, mode, cmd_C.v_ref_C, bool(cmd_C.latch_open[0]), int(self.sup_C.phase_C[0]))

    def carrier_done(self) -> bool:
        return bool(self.sup_M.done()[0])


@pytest.mark.parametrize("scenario", ["near", "translating"])
def test_two_role_supervisors_fly_the_mission_of_the_one_supervisor(scenario: str) -> None:
    one = KinematicWorld(scenario=scenario)
    one.run(lambda: bool(one.sup.done()[0]))
    two = SplitWorld(scenario=scenario)
    two.run(lambda: two.carrier_done() and bool(two.sup_C.done()[0]))
    assert two.child_path() == one.child_path()
    assert two.carrier_path() == one.carrier_path()
    assert two.child_path()[-1] == Phase.LANDED and two.carrier_path()[-1] == Phase.LANDED
    # the link delays a follower's transition by its latency, no more
    assert abs(two.t - one.t) <= 0.5
    # the carrier, whose descent moves the stack, starts it only on its own q_dock held for the dwell
    k = next(i for i, (_, pm, _, _) in enumerate(two.log) if pm == Phase.DESCENT)
    held = 0
    while held < k and two.q_dock_M[k - 1 - held]:
        held += 1
    assert held * DT >= two.cfg.mission.docking.dwell_s - 1e-9
    # each supervisor logged only its own vehicle's decisions; the other's phase came as "link"
    assert all(tr.vehicle == "carrier" or tr.reason == "link" for tr in two.sup_M.transitions)
    assert all(tr.vehicle == "child" or tr.reason == "link" for tr in two.sup_C.transitions)


def test_retries_exhausted_end_both_vehicles_in_safe_hold() -> None:
    two = SplitWorld(script=Script(terminal_descent_m_s=0.0))
    two.run(lambda: bool(two.sup_C.done()[0]) and two.carrier_done(), max_s=300.0)
    assert two.child_path()[-1] == Phase.SAFE_HOLD
    assert two.carrier_path()[-1] == Phase.SAFE_HOLD
    assert int(two.sup_C.attempts[0]) == two.cfg.mission.max_retries + 1


def test_the_carrier_role_never_moves_the_child_and_the_child_role_never_the_carrier() -> None:
    two = SplitWorld()
    two.run(lambda: bool(two.sup_C.phase_C[0] == Phase.SORTIE))
    # without a peer update the carrier's view of the child stays where the link left it
    seen = int(two.sup_M.phase_C[0])
    two.sup_M.step(
        MissionInputs(
            t_s=two.t,
            p_M=two.p_M,
            v_M=two.v_M,
            p_C=two.p_C,
            v_C=two.v_C,
            rx_M=np.concatenate([two.p_M, two.v_M], axis=1),
            rx_M_age_s=np.zeros(1),
            rx_C=np.concatenate([two.p_C, two.v_C], axis=1),
            rx_C_age_s=np.zeros(1),
            range_C_m=np.array([5.0]),
            range_C_ok=np.array([True]),
            range_M_m=np.array([np.nan]),
            range_M_ok=np.array([False]),
            e_hat_m=two.p_M - two.p_C,
            gate_open=np.array([True]),
        )
    )
    assert int(two.sup_M.phase_C[0]) == seen
    with pytest.raises(ValueError, match="role"):
        MissionSupervisor(1, two.cfg.mission, "near", GEO, DT, np.zeros(1), np.ones(1), two.p_M, role="wing")
    with pytest.raises(ValueError, match="no peer"):
        two_one = KinematicWorld()
        two_one.sup.set_peer(np.zeros(1, dtype=np.int64), np.zeros(1, dtype=bool), 0.0)
