"""Mission supervisor: the paper's seven-phase deploy–sortie–return–recover–descend sequence.

(1) carrier takeoff with the child seated, (2) airborne child release, (3) independent
child sortie, (4) RTK-guided return, (5) RTK–vision terminal recovery, (6) docking
verification, (7) recovered-stack descent ("Autonomous mission and docking verification").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from skydock.autonomy.docking import DockingVerifier, carrier_confirmation, child_confirmation
from skydock.mission.config import MissionConfig, ScenarioConfig, parse_points


class Phase(IntEnum):
    """Phase of one vehicle's state machine (logged as ``skydock_mission_phase.phase``)."""

    GROUND = 0  # on the ground before takeoff (the child seated on the deck)
    TAKEOFF = 1  # (1) carrier takeoff and climb to the deployment altitude, child seated and latched
    RELEASE = 2  # (2) airborne release: latch open, the child climbs clear of the deck
    SORTIE = 3  # (3) the child's independent mission; the carrier holds or translates
    RETURN = 4  # (4) the child returns to the carrier's current broadcast RTK state
    TERMINAL = 5  # (5) RTK–vision terminal recovery (policy + safety gate); the carrier holds
    VERIFY = 6  # (6) docking verification: q_C and q_M must hold together for the dwell
    DESCENT = 7  # (7) recovered-stack descent
    LANDED = 8  # the stack is on the ground: mission complete
    LINK_HOLD = 9  # child: telemetry lost beyond the timeout, holding at a safe stand-off
    ABORT_CLIMB = 10  # child: failed or timed-out terminal attempt, climbing back to the stand-off point
    SAFE_HOLD = 11  # retries exhausted: holding safely, mission failed


PHASE_NAMES: tuple[str, ...] = tuple(p.name.lower() for p in Phase)


# ---------------------------------------------------------------------------------------------- supervisor

CHILD_IDLE, CHILD_VELOCITY, CHILD_POLICY = 0, 1, 2
PREFLIGHT_S = 1.0  # on the ground before the takeoff command
LANDED_AGL_M = 0.2  # deck height above its resting height below which a still carrier counts as landed
_TERMINAL_SIDE = (Phase.TERMINAL, Phase.VERIFY)
# "both": one supervisor decides for both vehicles (the simulators); "carrier" / "child": one per vehicle's
# companion, each deciding its own vehicle's transitions and following the other's phase from the link
ROLES = ("both", "carrier", "child")


@dataclass
class MissionGeometry:
    """Vehicle constants the supervisor needs (m)."""

    seated_range_child_m: float  # child's downward range reading when seated on the deck
    seated_range_carrier_m: float  # carrier's upward range reading with the child seated
    deck_agl_landed_m: float  # deck centre above the ground with the carrier resting on its gear
    deck_height_m: float  # deck centre above the carrier's centre of mass


@dataclass
class MissionInputs:
    """One control step's measurements (world ENU, m, m/s); N rows."""

    t_s: float  # mission time
    p_M: np.ndarray  # (N, 3) carrier's own RTK deck-centre position
    v_M: np.ndarray  # (N, 3)
    p_C: np.ndarray  # (N, 3) child's own RTK landing-gear position
    v_C: np.ndarray  # (N, 3)
    rx_M: np.ndarray  # (N, 6) newest carrier broadcast received by the child: deck position, velocity
    rx_M_age_s: np.ndarray  # (N,)
    rx_C: np.ndarray  # (N, 6) newest child state received by the carrier
    rx_C_age_s: np.ndarray  # (N,)
    range_C_m: np.ndarray  # (N,) child downward range
    range_C_ok: np.ndarray  # (N,) bool
    range_M_m: np.ndarray  # (N,) carrier upward range
    range_M_ok: np.ndarray  # (N,) bool
    e_hat_m: np.ndarray  # (N, 3) terminal relative-state estimate (deck minus child)
    gate_open: np.ndarray  # (N,) bool: safety-gate authorisation


@dataclass
class MissionCommands:
    """What the supervisor asks of the vehicles for the next control step."""

    p_ref_M: np.ndarray  # (N, 3) carrier deck-centre position reference, ENU
    v_ff_M: np.ndarray  # (N, 3) carrier velocity feed-forward
    child_mode: np.ndarray  # (N,) CHILD_IDLE (disarmed, carried) / CHILD_VELOCITY / CHILD_POLICY (terminal)
    v_ref_C: np.ndarray  # (N, 3) child velocity reference (CHILD_VELOCITY rows)
    latch_open: np.ndarray  # (N,) bool: the deck latch is commanded open (no weld)
    capture_enabled: np.ndarray  # (N,) bool: the latch may close on a touchdown
    terminal_start: np.ndarray  # (N,) bool: a terminal attempt starts now (reset the terminal loop)
    q_child: np.ndarray  # (N,) bool
    q_carrier: np.ndarray  # (N,) bool
    q_dock: np.ndarray  # (N,) bool


@dataclass
class Transition:
    t_s: float
    row: int
    vehicle: str
    src: Phase
    dst: Phase
    reason: str


def _rot2(bearing_rad: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Rotate (N, K, 2) offsets by per-row bearings (N,) (counter-clockwise, ENU)."""
    c, s = np.cos(bearing_rad)[:, None], np.sin(bearing_rad)[:, None]
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def _limit(v: np.ndarray, vxy_max: float, vz_max: float) -> np.ndarray:
    out = v.copy()
    h = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)
    scale = np.where(h > vxy_max, vxy_max / np.maximum(h, 1e-12), 1.0)
    out[:, :2] *= scale[:, None]
    out[:, 2] = np.clip(v[:, 2], -vz_max, vz_max)
    return out


@dataclass
class _Route:
    """Per-row waypoint lists, padded: points (N, K, 3), count (N,), index (N,)."""

    points: np.ndarray
    count: np.ndarray
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


class MissionSupervisor:
    """Batched state machines of the carrier and the child for N missions.

    Pure decision logic: measurements in (:class:`MissionInputs`), commands out
    (:class:`MissionCommands`); every transition is logged with its reason in
    :attr:`transitions`. The terminal phase's velocity comes from the terminal policy and the
    safety gate (the world's terminal loop), selected by ``child_mode == CHILD_POLICY``.
    """

    def __init__(
        self,
        n: int,
        cfg: MissionConfig,
        scenario: str,
        geometry: MissionGeometry,
        dt_s: float,
        bearing_rad: np.ndarray,
        scale: np.ndarray,
        start_deck_W: np.ndarray,
        role: str = "both",
    ) -> None:
        if role not in ROLES:
            raise ValueError(f"role {role!r} is not one of {', '.join(ROLES)}")
        self.role = role
        self.n, self.cfg, self.geo, self.dt = n, cfg, geometry, dt_s
        self.scenario_name = scenario
        self.sc: ScenarioConfig = cfg.scenario(scenario)
        self.bearing = np.asarray(bearing_rad, dtype=float)
        self.scale = np.asarray(scale, dtype=float)
        self.phase_M = np.full(n, Phase.GROUND, dtype=np.int64)
        self.phase_C = np.full(n, Phase.GROUND, dtype=np.int64)
        self.t_enter_M = np.zeros(n)
        self.t_enter_C = np.zeros(n)
        self.attempts = np.zeros(n, dtype=np.int64)
        self.start_deck_W = np.array(start_deck_W, dtype=float, copy=True)
        self.p_ref_M = self.start_deck_W.copy()
        self.v_ff_M = np.zeros((n, 3))
        self.release_deck_W = np.full((n, 3), np.nan)
        self.t_release = np.full(n, np.nan)
        self.t_at_altitude = np.full(n, np.nan)
        self.t_still_ground = np.full(n, np.nan)
        self.loiter_left = np.zeros(n)
        self.hold_target_C = np.zeros((n, 3))
        self.verifier = DockingVerifier(n, cfg.docking, dt_s)
        self.transitions: list[Transition] = []
        self.sortie = self._route(self.sc.sortie_waypoints_enu_m, f"mission.{scenario}.sortie_waypoints_enu_m", True)
        self.path = self._route(self.sc.carrier_path_enu_m, f"mission.{scenario}.carrier_path_enu_m", False)
        self.q_child = np.zeros(n, dtype=bool)
        self.q_carrier = np.zeros(n, dtype=bool)
        self.q_dock = np.zeros(n, dtype=bool)
        self.peer_q = np.zeros(n, dtype=bool)  # the other vehicle's docking confirmation (one-role supervisors)

    # ------------------------------------------------------------------ one vehicle's role

    def set_peer(self, phase: np.ndarray, q: np.ndarray, t_s: float) -> None:
        """The other vehicle's phase and docking confirmation as its newest accepted link state reports them.

        Only for a one-role supervisor (``role`` carrier or child, one per vehicle's companion): the other
        vehicle decides its own transitions; this one follows them (:meth:`_follow_carrier`,
        :meth:`_follow_child`). A phase change is logged as the peer's transition at ``t_s``.
        """
        if self.role == "both":
            raise ValueError("set_peer: a supervisor of both vehicles has no peer")
        peer, vehicle = (self.phase_C, "child") if self.role == "carrier" else (self.phase_M, "carrier")
        enter = self.t_enter_C if self.role == "carrier" else self.t_enter_M
        new = np.asarray(phase, dtype=np.int64)
        for i in np.flatnonzero(new != peer):
            self.transitions.append(Transition(t_s, int(i), vehicle, Phase(int(peer[i])), Phase(int(new[i])), "link"))
            peer[i] = new[i]
            enter[i] = t_s
        self.peer_q = np.asarray(q, dtype=bool).copy()

    def _follow_carrier(self, pM_hat: np.ndarray, t: float) -> None:
        """Child role: the transitions the carrier decides for both vehicles (takeoff, release, landed)."""
        PM, PC = self.phase_M, self.phase_C
        # a child node started late (the carrier already climbing or releasing) joins as carried, then releases
        carried = (PC == Phase.GROUND) & np.isin(PM, (Phase.TAKEOFF, Phase.RELEASE))
        self._go(carried, "child", Phase.TAKEOFF, "carried: stack takeoff", t)
        release = (PC == Phase.TAKEOFF) & (PM == Phase.RELEASE) & ~carried
        if release.any():
            self.release_deck_W[release] = pM_hat[release]
            self.t_release[release] = t
            self._go(release, "child", Phase.RELEASE, "release commanded: arm and spool up", t)
        accepted = (PC == Phase.VERIFY) & (PM == Phase.DESCENT)
        self._go(accepted, "child", Phase.DESCENT, "the carrier accepted the recovery: disarm", t)
        self._go((PC == Phase.DESCENT) & (PM == Phase.LANDED), "child", Phase.LANDED, "stack landed", t)

    def _follow_child(self, t: float) -> None:
        """Carrier role: the transitions the child decides for both vehicles."""
        PM, PC = self.phase_M, self.phase_C
        clear = (PM == Phase.RELEASE) & (PC == Phase.SORTIE)
        self._go(clear, "carrier", Phase.SORTIE, "child clear: carrier path", t)
        self._go((PM == Phase.TERMINAL) & (PC == Phase.VERIFY), "carrier", Phase.VERIFY, "child reports touchdown", t)
        self._go((PM == Phase.VERIFY) & (PC == Phase.ABORT_CLIMB), "carrier", Phase.TERMINAL, "child aborted: hold", t)
        self._go(PC == Phase.SAFE_HOLD, "carrier", Phase.SAFE_HOLD, "child in safe hold: mission failed", t)

    # ------------------------------------------------------------------ helpers

    def _route(self, text: str, key: str, scaled: bool) -> _Route:
        pts = np.array(parse_points(text, key), dtype=float).reshape(-1, 3)
        k = pts.shape[0]
        offsets = np.broadcast_to(pts, (self.n, k, 3)).copy()
        if scaled:
            offsets[..., :2] *= self.scale[:, None, None]
        offsets[..., :2] = _rot2(self.bearing, offsets[..., :2])
        return _Route(points=offsets, count=np.full(self.n, k), index=np.zeros(self.n, dtype=np.int64))

    def _go(self, rows: np.ndarray, vehicle: str, dst: Phase, reason: str, t: float) -> None:
        """Move ``rows`` (bool mask) of ``vehicle`` to ``dst``, logging each transition.

        A one-role supervisor moves only its own vehicle: the other's phase is its own decision and
        arrives over the link (:meth:`set_peer`).
        """
        if self.role != "both" and vehicle != self.role:
            return
        phase = self.phase_M if vehicle == "carrier" else self.phase_C
        enter = self.t_enter_M if vehicle == "carrier" else self.t_enter_C
        for i in np.flatnonzero(rows):
            if phase[i] != dst:
                self.transitions.append(Transition(t, int(i), vehicle, Phase(int(phase[i])), dst, reason))
                phase[i] = dst
                enter[i] = t

    def _goto(self, p: np.ndarray, target: np.ndarray, v_ff: np.ndarray) -> np.ndarray:
        c = self.cfg
        return _limit(v_ff + c.position_gain_1_s * (target - p), c.cruise_speed_m_s, c.vertical_speed_m_s)

    def _at(self, p: np.ndarray, target: np.ndarray, radius: float) -> np.ndarray:
        return np.linalg.norm(target - p, axis=1) < radius

    def child_phase_names(self) -> list[str]:
        return [Phase(int(p)).name for p in self.phase_C]

    # ------------------------------------------------------------------ step

    def step(self, inp: MissionInputs) -> MissionCommands:
        c, n, t, dt, geo = self.cfg, self.n, inp.t_s, self.dt, self.geo
        L, D = c.link, c.docking
        link_C = inp.rx_M_age_s <= L.timeout_s + 1e-9
        age = np.minimum(inp.rx_M_age_s, L.timeout_s)[:, None]
        pM_hat = inp.rx_M[:, :3] + inp.rx_M[:, 3:] * age  # the carrier's *current* state, latency-compensated
        vM_hat = inp.rx_M[:, 3:]
        standoff = pM_hat + np.array([0.0, 0.0, c.standoff_height_m])
        v_rel_z_C = inp.v_C[:, 2] - vM_hat[:, 2]

        if self.role == "child":
            self._follow_carrier(pM_hat, t)
        elif self.role == "carrier":
            self._follow_child(t)

        # ---------------------------------------------------------------- carrier
        PM = self.phase_M
        if self.role != "child":
            start = (PM == Phase.GROUND) & (t >= PREFLIGHT_S)
            self._go(start, "carrier", Phase.TAKEOFF, "preflight complete: takeoff with the child seated", t)
            self._go(start & (self.phase_C == Phase.GROUND), "child", Phase.TAKEOFF, "carried: stack takeoff", t)
            self.v_ff_M[:] = 0.0
            climbing = PM == Phase.TAKEOFF
            if climbing.any():
                target_z = self.start_deck_W[:, 2] + c.deploy_altitude_m  # AGL from the take-off level, as logged
                dz = np.clip(target_z - self.p_ref_M[:, 2], 0.0, c.takeoff_speed_m_s * dt)
                self.p_ref_M[climbing, 2] += dz[climbing]
                self.v_ff_M[climbing, 2] = dz[climbing] / dt
                reached = climbing & (dz <= 1e-9) & np.isnan(self.t_at_altitude)
                self.t_at_altitude[reached] = t
                ready = (
                    climbing
                    & (t - np.nan_to_num(self.t_at_altitude, nan=np.inf) >= c.settle_s)
                    & (np.abs(inp.p_M[:, 2] - target_z) < 0.25)
                    & (np.linalg.norm(inp.v_M, axis=1) < 0.3)
                )
                if ready.any():
                    self.release_deck_W[ready] = inp.p_M[ready]
                    self.t_release[ready] = t
                    self._go(ready, "carrier", Phase.RELEASE, "at the deployment altitude, hover settled", t)
                    self._go(ready, "child", Phase.RELEASE, "release commanded: arm and spool up", t)
            moving = PM == Phase.SORTIE
            if moving.any():
                go_rows = moving & (t - self.t_release >= self.sc.carrier_path_delay_s)
                self._follow_path(go_rows)
            descending = PM == Phase.DESCENT
            if descending.any():
                agl = inp.p_M[:, 2] - c.ground_altitude_m - geo.deck_agl_landed_m
                rate = np.where(agl < 0.6, 0.25 * c.descent_speed_m_s, c.descent_speed_m_s)
                floor = c.ground_altitude_m + geo.deck_agl_landed_m - 0.1
                new_z = np.maximum(self.p_ref_M[:, 2] - rate * dt, floor)
                self.v_ff_M[descending, 2] = (new_z[descending] - self.p_ref_M[descending, 2]) / dt
                self.p_ref_M[descending, 2] = new_z[descending]
                # land detector: near the ground (RTK noise, a gear foot lifted by the wind lean) and not moving
                still = descending & (agl < LANDED_AGL_M) & (np.abs(inp.v_M[:, 2]) < 0.15)
                self.t_still_ground[descending & ~still] = np.nan
                first = still & np.isnan(self.t_still_ground)
                self.t_still_ground[first] = t
                landed = still & (t - self.t_still_ground >= 1.0)
                self._go(landed, "carrier", Phase.LANDED, "touchdown: on the ground and still for 1 s", t)
                self._go(landed & (self.phase_C == Phase.DESCENT), "child", Phase.LANDED, "stack landed", t)

        # ---------------------------------------------------------------- child
        # masks from the phases at the start of the child's turn: one transition per row and step
        PC = self.phase_C.copy()
        mode = np.full(n, CHILD_IDLE, dtype=np.int64)
        v_ref = np.zeros((n, 3))
        latch_open = np.zeros(n, dtype=bool)
        capture = np.zeros(n, dtype=bool)
        terminal_start = np.zeros(n, dtype=bool)
        t_in = t - self.t_enter_C

        if self.role != "carrier":
            rel = PC == Phase.RELEASE
            if rel.any():
                spool = rel & (t_in < c.spool_up_s)
                climb = rel & ~spool
                mode[rel] = CHILD_VELOCITY
                v_ref[rel] = vM_hat[rel]
                v_ref[climb, 2] += c.clear_speed_m_s
                latch_open[climb] = True
                clear = climb & (inp.p_C[:, 2] - pM_hat[:, 2] >= c.clear_height_m)
                if clear.any():
                    self._go(clear, "child", Phase.SORTIE, f"clear of the deck by {c.clear_height_m:g} m", t)
                    self._go(clear & (PM == Phase.RELEASE), "carrier", Phase.SORTIE, "child clear: carrier path", t)
                    self.loiter_left[clear] = self.sc.loiter_s
            sortie = PC == Phase.SORTIE
            if sortie.any():
                rows = np.flatnonzero(sortie)
                k = self.sortie.index[rows]
                target = self.release_deck_W[rows] + self.sortie.points[rows, k]
                v_ref[rows] = self._goto(inp.p_C[rows], target, np.zeros((rows.size, 3)))
                mode[rows] = CHILD_VELOCITY
                latch_open[rows] = True
                there = self._at(inp.p_C[rows], target, c.waypoint_radius_m)
                self.loiter_left[rows[there]] -= dt
                done_wp = rows[there & (self.loiter_left[rows] <= 0.0)]
                self.sortie.index[done_wp] += 1
                self.loiter_left[done_wp] = self.sc.loiter_s
                finished = np.zeros(n, dtype=bool)
                finished[done_wp[self.sortie.index[done_wp] >= self.sortie.count[done_wp]]] = True
                self.sortie.index[finished] = self.sortie.count[finished] - 1
                self._go(finished, "child", Phase.RETURN, "sortie complete: return to the carrier's broadcast state", t)

            ret = PC == Phase.RETURN
            lost = ret & ~link_C
            self._enter_link_hold(lost, inp, t, "telemetry lost during the return")
            ret &= ~lost
            if ret.any():
                mode[ret] = CHILD_VELOCITY
                latch_open[ret] = True
                v_ref[ret] = self._goto(inp.p_C[ret], standoff[ret], vM_hat[ret])
                ready = ret & self._ready_for_terminal(inp, pM_hat, vM_hat, standoff)
                # a return after a link hold resumes the attempts already made: the limit counts them all
                exhausted = ready & (self.attempts > c.max_retries)
                self._go(
                    exhausted,
                    "child",
                    Phase.SAFE_HOLD,
                    f"{int(c.max_retries) + 1} attempt{'s' if c.max_retries else ''} failed: safe hold",
                    t,
                )
                self._go(exhausted, "carrier", Phase.SAFE_HOLD, "child in safe hold: mission failed", t)
                arrive = ready & ~exhausted
                terminal_start |= arrive
                self.attempts[arrive] += 1
                self._start_terminal(arrive, t, "at the stand-off point over the carrier")

            term = PC == Phase.TERMINAL
            if term.any():
                lost = term & ~link_C
                self._enter_link_hold(lost, inp, t, "telemetry lost in the terminal phase")
                term &= ~lost
                # touchdown (the land detector): range at the seated value and no longer moving vertically
                r_hat = np.sqrt(inp.e_hat_m[:, 0] ** 2 + inp.e_hat_m[:, 1] ** 2)
                contact = (
                    term
                    & inp.range_C_ok
                    & (inp.range_C_m <= geo.seated_range_child_m + D.range_tolerance_m)
                    & (np.abs(v_rel_z_C) < D.vz_max_m_s)
                )
                off_centre = contact & (r_hat >= D.planar_max_m)
                touchdown = contact & ~off_centre
                self._go(touchdown, "child", Phase.VERIFY, "touchdown: range at the seated value, motors to idle", t)
                self._go(touchdown, "carrier", Phase.VERIFY, "child reports touchdown", t)
                self._go(off_centre, "child", Phase.ABORT_CLIMB, "abort: touchdown off the deck centre", t)
                self.verifier.reset(np.flatnonzero(touchdown))
                left = term & ~contact & ((r_hat > c.abort_radius_m) | (-inp.e_hat_m[:, 2] > c.abort_height_m))
                timeout = term & ~contact & ~left & (t - self.t_enter_C >= c.terminal_timeout_s)
                self._go(left, "child", Phase.ABORT_CLIMB, "abort: left the terminal region", t)
                self._go(
                    timeout, "child", Phase.ABORT_CLIMB, f"abort: no touchdown within {c.terminal_timeout_s:g} s", t
                )
                still = term & ~contact & ~left & ~timeout
                mode[still] = CHILD_POLICY
                capture[still | touchdown] = True
                latch_open[off_centre] = True

            ver = PC == Phase.VERIFY
            if ver.any():  # landed: rotors idle, the latch may close; re-armed only by an abort
                mode[ver] = CHILD_IDLE
                capture[ver] = True
        # docking verification (child side q_C, carrier side q_M, then the dwell); a vehicle running one role
        # computes its own confirmation and takes the other's from the link (set_peer)
        if self.role == "carrier":
            self.q_child = self.peer_q.copy()
        else:
            self.q_child = child_confirmation(
                inp.range_C_m, inp.range_C_ok, inp.e_hat_m[:, :2], v_rel_z_C, geo.seated_range_child_m, D
            )
        if self.role == "child":
            self.q_carrier = self.peer_q.copy()
        else:
            self.q_carrier = carrier_confirmation(
                inp.range_M_m,
                inp.range_M_ok,
                inp.rx_C[:, :3],
                inp.rx_C[:, 3:],
                inp.rx_C_age_s,
                inp.p_M,
                inp.v_M,
                geo.seated_range_carrier_m,
                D,
            )
        verifying = (PM == Phase.VERIFY) & (PC == Phase.VERIFY)
        self.q_dock, verified = self.verifier.update(self.q_child, self.q_carrier, verifying)
        verified &= verifying
        if self.role == "child":
            # one vehicle accepts the recovery: the carrier, whose descent moves the stack, on its own q_M and
            # the child's q_C held for the dwell; the child disarms when it sees the carrier's descent
            verified[:] = False
        if verified.any():
            msg = f"q_dock = q_C and q_M held {c.docking.dwell_s:g} s: recovery accepted"
            self._go(verified, "carrier", Phase.DESCENT, msg + ", coupled descent", t)
            self._go(verified, "child", Phase.DESCENT, msg + ", disarm", t)
            mode[verified] = CHILD_IDLE
        if self.role != "carrier":
            not_confirmed = ver & ~verified & (t - self.t_enter_C >= D.verify_timeout_s)
            if not_confirmed.any():
                self._go(not_confirmed, "child", Phase.ABORT_CLIMB, "abort: docking not confirmed in time", t)
                self._go(not_confirmed & (PM == Phase.VERIFY), "carrier", Phase.TERMINAL, "child aborted: hold", t)
        if self.role != "carrier":
            ab = PC == Phase.ABORT_CLIMB
            if ab.any():
                lost = ab & ~link_C
                self._enter_link_hold(lost, inp, t, "telemetry lost while climbing back")
                ab &= ~lost
                mode[ab] = CHILD_VELOCITY
                latch_open[ab] = True
                v_ref[ab] = self._goto(inp.p_C[ab], standoff[ab], vM_hat[ab])
                back = ab & self._ready_for_terminal(inp, pM_hat, vM_hat, standoff)
                exhausted = back & (self.attempts > c.max_retries)
                retry = back & ~exhausted
                self._go(
                    exhausted,
                    "child",
                    Phase.SAFE_HOLD,
                    f"{int(c.max_retries) + 1} attempt{'s' if c.max_retries else ''} failed: safe hold",
                    t,
                )
                self._go(exhausted, "carrier", Phase.SAFE_HOLD, "child in safe hold: mission failed", t)
                self.attempts[retry] += 1
                terminal_start |= retry
                self._start_terminal(retry, t, "retry from the stand-off point")

            hold = PC == Phase.LINK_HOLD
            if hold.any():
                mode[hold] = CHILD_VELOCITY
                latch_open[hold] = True
                v_ref[hold] = self._goto(inp.p_C[hold], self.hold_target_C[hold], np.zeros((int(hold.sum()), 3)))
                back = hold & link_C
                self._go(back, "child", Phase.RETURN, "telemetry restored: resume the return", t)

            safe = PC == Phase.SAFE_HOLD
            if safe.any():
                mode[safe] = CHILD_VELOCITY
                latch_open[safe] = True
                tgt = np.where(link_C[:, None], standoff, inp.p_C)
                v_ref[safe] = self._goto(inp.p_C[safe], tgt[safe], np.where(link_C[:, None], vM_hat, 0.0)[safe])

        # the carrier holds still while the child is in its terminal approach
        if self.role != "child":
            entering = np.isin(PC, _TERMINAL_SIDE) & (PM == Phase.SORTIE)
            self._go(entering, "carrier", Phase.TERMINAL, "child in terminal recovery: hold position", t)
        cmd = MissionCommands(
            p_ref_M=self.p_ref_M.copy(),
            v_ff_M=self.v_ff_M.copy(),
            child_mode=mode,
            v_ref_C=v_ref,
            latch_open=latch_open,
            capture_enabled=capture,
            terminal_start=terminal_start,
            q_child=self.q_child.copy(),
            q_carrier=self.q_carrier.copy(),
            q_dock=self.q_dock.copy(),
        )
        return cmd

    def _ready_for_terminal(
        self, inp: MissionInputs, pM_hat: np.ndarray, vM_hat: np.ndarray, standoff: np.ndarray
    ) -> np.ndarray:
        c = self.cfg
        d = standoff - inp.p_C
        r = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        dv = np.linalg.norm(inp.v_C - vM_hat, axis=1)
        return (r < c.terminal_entry_radius_m) & (np.abs(d[:, 2]) < 0.3) & (dv < c.terminal_entry_speed_m_s)

    def _start_terminal(self, rows: np.ndarray, t: float, reason: str) -> None:
        for i in np.flatnonzero(rows):
            self._go(_mask(self.n, int(i)), "child", Phase.TERMINAL, f"{reason} (attempt {int(self.attempts[i])})", t)

    def _enter_link_hold(self, rows: np.ndarray, inp: MissionInputs, t: float, reason: str) -> None:
        if not rows.any():
            return
        c = self.cfg
        pM = inp.rx_M[:, :3]
        d = inp.p_C[:, :2] - pM[:, :2]
        r = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        unit = np.where(r[:, None] > 1e-6, d / np.maximum(r, 1e-6)[:, None], np.array([1.0, 0.0]))
        out = np.maximum(r, c.link_standoff_radius_m)
        target = np.empty((self.n, 3))
        target[:, :2] = pM[:, :2] + unit * out[:, None]
        target[:, 2] = np.maximum(inp.p_C[:, 2], pM[:, 2] + c.standoff_height_m)
        self.hold_target_C[rows] = target[rows]
        self._go(rows, "child", Phase.LINK_HOLD, f"{reason}: hold at a safe stand-off", t)

    def _follow_path(self, rows: np.ndarray) -> None:
        """Advance the carrier's reference along its path at the scenario speed (rows: bool mask)."""
        speed, dt = self.sc.carrier_speed_m_s, self.dt
        idx = np.flatnonzero(rows)
        idx = idx[self.path.index[idx] < self.path.count[idx]]
        if idx.size == 0:
            return
        target = self.release_deck_W[idx] + self.path.points[idx, self.path.index[idx]]
        d = target - self.p_ref_M[idx]
        dist = np.linalg.norm(d, axis=1)
        step = np.minimum(speed * dt, dist)
        unit = d / np.maximum(dist, 1e-12)[:, None]
        moving = dist > 1e-9
        self.p_ref_M[idx] += np.where(moving[:, None], unit * step[:, None], 0.0)
        self.v_ff_M[idx] = np.where(moving[:, None], unit * (step / dt)[:, None], self.v_ff_M[idx])
        self.path.index[idx[dist - step <= 1e-9]] += 1

    def done(self) -> np.ndarray:
        """(N,) bool: the mission has ended (landed, or failed into a safe hold)."""
        return (self.phase_M == Phase.LANDED) | (self.phase_C == Phase.SAFE_HOLD)


def _mask(n: int, i: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    m[i] = True
    return m


__all__ = [
    "CHILD_IDLE",
    "CHILD_POLICY",
    "CHILD_VELOCITY",
    "PHASE_NAMES",
    "ROLES",
    "MissionCommands",
    "MissionGeometry",
    "MissionInputs",
    "MissionSupervisor",
    "Phase",
    "Transition",
]
