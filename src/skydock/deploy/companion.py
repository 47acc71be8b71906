"""The onboard companion node: one vehicle's autonomy flying a PX4 autopilot over MAVLink 2.

``skydock companion --role child|carrier --autopilot URL [--peer URL --key FILE] [--camera SPEC]`` runs,
once per autopilot control tick (a new LOCAL_POSITION_NED), the same autonomy code as the simulated
worlds, fed by what the vehicle measures:

* the mission supervisor (:class:`~skydock.autonomy.mission.MissionSupervisor`) in this vehicle's role:
  it decides its own vehicle's transitions and follows the other vehicle's phase, which arrives over
  the signed carrier-child link (:mod:`skydock.deploy.link`) with its docking confirmation;
* child: in the terminal phase, the relative-state estimator, safety gate, observation and command
  mapping (:class:`~skydock.autonomy.terminal.TerminalAutonomy`) with the terminal policy (numpy or
  ONNX Runtime), the marker from the camera through the fiducial detector
  (:class:`~skydock.autonomy.vision.detector.FiducialDetector`); otherwise the supervisor's velocity;
  out as offboard velocity setpoints (world ENU -> local NED);
* carrier: the supervisor's deck-centre position reference with velocity feed-forward, out as offboard
  position setpoints in its local frame; the deck latch (MAV_CMD_DO_GRIPPER) as the child asks.

Setpoints stream every tick from the start, so that PX4 accepts the switch to offboard, and each is
stamped with the autopilot time it answers (a lockstep SITL advances on it). Only states the link
*accepted* are ever used: a rejected (unsigned, wrongly signed, replayed, stale, implausible) state
never reaches the supervisor or the estimator, so no setpoint is computed from one; with no accepted
state for ``mission.link.timeout_s`` the supervisor holds the child at a safe stand-off (link hold).

Frames: the shared mission frame is world ENU about ``mission.origin_lat/lon/alt``
(:mod:`skydock.deploy.autopilot`); the carrier's state is its deck centre, the child's its
landing-gear point (:mod:`skydock.deploy.geometry`).
"""

from __future__ import annotations

import json
import math
import select
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skydock.autonomy.mission import (
    CHILD_IDLE,
    CHILD_POLICY,
    PREFLIGHT_S,
    MissionGeometry,
    MissionInputs,
    MissionSupervisor,
    Phase,
)
from skydock.autonomy.terminal import TerminalAutonomy
from skydock.config import SkydockConfig
from skydock.deploy.autopilot import Autopilot
from skydock.deploy.geometry import body_from_deck_centre, deck_centre_from_body, gear_from_body
from skydock.deploy.link import FLAG_DOCK_Q, FLAG_LATCH_ARMED, FLAG_LATCH_OPEN, LinkEndpoint, LinkState
from skydock.rotations import quat_to_rotmat

ROLES = ("carrier", "child")


def _link_fileno(link: LinkEndpoint | None) -> int | None:
    """The link socket's descriptor (to wait on with the autopilot's), None without a link."""
    if link is None:
        return None
    port = getattr(getattr(link, "_conn", None), "port", None)
    return int(port.fileno()) if port is not None and hasattr(port, "fileno") else None


def tilt_of(R_W_B: np.ndarray) -> np.ndarray:
    """(roll, pitch) rad, ZYX, of a body FLU -> ENU rotation (the simulators' carrier tilt)."""
    return np.array([math.atan2(R_W_B[2, 1], R_W_B[2, 2]), math.asin(float(np.clip(-R_W_B[2, 0], -1.0, 1.0)))])


def mission_geometry(cfg: SkydockConfig) -> MissionGeometry:
    """The supervisor's vehicle constants, derived as :class:`~skydock.sim.rigid.mission_world.MissionWorld`
    derives them (from the vehicle parameters; no simulator is built)."""
    from skydock.sim.rigid.vehicles import carrier_params, child_params

    g = cfg.rigid_world
    pM, pC = carrier_params(cfg.rigid), child_params(cfg.rigid)
    hub_bottom = float(pC.body_center_B_m[2] - 0.5 * pC.body_size_m[2])  # below the child's CoM
    seated_range = g.seated_com_height_m + hub_bottom  # the child's range reading seated on a level deck
    rest_com_agl = g.carrier_gear_height_m + 0.02  # carrier CoM above the ground on its gear (2 cm feet)
    return MissionGeometry(
        seated_range_child_m=seated_range,
        seated_range_carrier_m=seated_range,
        deck_agl_landed_m=rest_com_agl + float(pM.deck_height_m),
        deck_height_m=float(pM.deck_height_m),
    )


@dataclass
class CompanionStats:
    """What the node did, for ``companion.json`` and the end-to-end checks."""

    ticks: int = 0
    setpoints: int = 0
    policy_steps: int = 0
    frames_read: int = 0
    marker_detections: int = 0
    setpoint_wall_gaps_s: list[float] = field(default_factory=list)
    step_wall_s: list[float] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        gaps = np.asarray(self.setpoint_wall_gaps_s)
        steps = np.asarray(self.step_wall_s) * 1e3
        return {
            "ticks": self.ticks,
            "setpoints": self.setpoints,
            "policy_steps": self.policy_steps,
            "frames_read": self.frames_read,
            "marker_detections": self.marker_detections,
            "setpoint_gap_max_s": float(gaps.max()) if gaps.size else None,
            "step_ms_median": float(np.median(steps)) if steps.size else None,
            "step_ms_p99": float(np.percentile(steps, 99)) if steps.size else None,
            "commands": self.commands,
        }


class MarkerWorker:
    """The child camera's frames through the fiducial detector on a thread of its own (30 fps of detection
    would not fit in the control step); the control loop takes the newest measurement it has not used.
    Built and started with the node; it reads (detects in) frames only while :attr:`active` is set (the
    terminal loop), and drains them otherwise.

    ``attitudes``: (R_W_B child, R_W_D deck) as the control loop last knew them; a frame is converted
    with the attitudes current when it is read (the camera's exposure is a few ms before).
    """

    def __init__(self, cfg: SkydockConfig, camera: Any) -> None:
        from skydock.autonomy.vision.camera import CameraModel, CameraMount
        from skydock.autonomy.vision.detector import FiducialDetector

        v = cfg.vision
        self.camera = camera
        self.detector = FiducialDetector(v, CameraModel.from_config(v.camera))
        self.mount = CameraMount.from_config(v.camera, cfg.rigid_world.seated_com_height_m)
        self.attitudes: tuple[np.ndarray, np.ndarray] = (np.eye(3), np.eye(3))
        self.frames = 0
        self.detections = 0
        self._newest: tuple[np.ndarray, float, float] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="skydock-marker", daemon=True)
        self._started = False
        self.active = threading.Event()  # set by the control loop while the terminal loop runs

    def start(self) -> None:
        """Start reading frames (once; later calls do nothing)."""
        if not self._started:
            self._started = True
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            frame = self.camera.read(0.05)
            if frame is None:
                if not self.camera.alive:
                    return
                continue
            if not self.active.is_set():  # outside the terminal phase the frames are drained, not read
                continue
            self.frames += 1
            R_W_B, R_W_D = self.attitudes
            m = self.detector.measure(frame.image, frame.capture_time_us * 1e-6, R_W_B, self.mount, R_W_D)
            if m.valid:
                self.detections += 1
                with self._lock:
                    self._newest = (np.asarray(m.e_rel_W_m[:2], dtype=np.float64), m.t_capture_s, m.processing_s)

    def take(self) -> tuple[np.ndarray, float, float] | None:
        """(e_xy (2,) m, capture time s, processing s) of the newest detection not taken yet, or None."""
        with self._lock:
            m, self._newest = self._newest, None
        return m

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)


class Companion:
    """One vehicle's companion: :meth:`tick` reads the autopilot and the link, and steps on a new control tick.

    ``policy``: the terminal policy (``act(obs (1, 12)) -> (1, 3)``; child only); ``camera``: a
    :class:`~skydock.deploy.camera_stream.FrameSource` of the child's downward camera (child only; None:
    no marker, the gate then never authorises the final descent above ``final_approach_height_m``).
    """

    def __init__(
        self,
        role: str,
        cfg: SkydockConfig,
        autopilot: Autopilot,
        link: LinkEndpoint | None,
        scenario: str = "near",
        policy: Any = None,
        camera: Any = None,
        route_bearing_deg: float = 0.0,
        route_scale: float = 1.0,
    ) -> None:
        if role not in ROLES:
            raise ValueError(f"role {role!r} is not one of {', '.join(ROLES)}")
        if role == "child" and policy is None:
            raise ValueError("the child's companion needs a terminal policy")
        self.role, self.cfg, self.ap, self.link = role, cfg, autopilot, link
        self.policy, self.camera = policy, camera
        self.dt = cfg.timing.control_dt_s
        self.geometry = mission_geometry(cfg)
        self.scenario = scenario
        self._bearing = math.radians(route_bearing_deg)
        self._scale = route_scale
        self.sup: MissionSupervisor | None = None  # built on the first tick with a position
        self.term = TerminalAutonomy(1, cfg, np.float64)
        self.term_active = False
        self.term_steps = 0
        self.a_z_prev = np.zeros(1)
        self.t0_ms: int | None = None
        self.last_tick_ms = -(10**9)
        self.stats = CompanionStats()
        self._last_setpoint_wall: float | None = None
        self._requested: dict[str, float] = {}  # request name -> wall time last sent
        self._latch: str | None = None  # the last latch command sent: "grab" / "release"
        self._marker: tuple[np.ndarray, float] | None = None  # newest detection (e_rel_W, capture boot s)
        # the detector is built with the node, not in its first terminal step (a step of its own, measured 50+ ms)
        self._vision: MarkerWorker | None = MarkerWorker(cfg, camera) if camera is not None else None
        if self._vision is not None:
            self._vision.start()
        self.phase_log: list[tuple[float, str, str]] = []
        self.terminal_log: list[list[float]] = []  # one row per policy step (terminal.csv)
        self.stop_reason = ""
        self._reported: dict[str, tuple[int, int]] = {}
        self._setpoint: Any = None  # this step's setpoint, sent at the end of the step
        # every state this node sent and every peer state it used (t_us -> p, v): link_states.json, so that a
        # test can prove that no state the peer did not send (a forged one) was ever used
        self.sent_states: dict[int, list[float]] = {}
        self.used_states: dict[int, list[float]] = {}

    # ------------------------------------------------------------------ loop

    def tick(self) -> bool:
        """Read what arrived; run one control step when the autopilot has a new tick. True if it stepped."""
        self.ap.heartbeat()
        self.ap.poll()
        if self.link is not None:
            self.link.poll()
        st = self.ap.state
        if st.time_boot_ms < 0 or st.time_boot_ms < self.last_tick_ms + 0.5e3 * self.dt:
            return False
        if self.ap.offset_W is None or not st.attitude_ok:
            self.last_tick_ms = st.time_boot_ms
            self._hold_stream()  # setpoints stream from the first tick (PX4 needs them before offboard)
            return True
        start = time.perf_counter()
        self.stats.ticks += 1
        self.last_tick_ms = st.time_boot_ms
        if self.t0_ms is None:
            self.t0_ms = st.time_boot_ms
        with self.ap.batch():  # the step's commands, reports and setpoint in one datagram
            self.step()
        self.stats.step_wall_s.append(time.perf_counter() - start)
        return True

    def run(self, duration_s: float | None = None, stop: Any = None) -> str:
        """Tick until ``duration_s`` of autopilot time, ``stop.is_set()``, the mission's end plus 2 s, the
        autopilot's POWEROFF HEARTBEAT, or the autopilot falls silent for ``deploy.companion.autopilot_timeout_s``;
        returns why it stopped."""
        self.stop_reason = self._run(duration_s, stop)
        return self.stop_reason

    def _run(self, duration_s: float | None, stop: Any) -> str:
        end_ms: int | None = None
        timeout = self.cfg.deploy.companion.autopilot_timeout_s
        fds = [fd for fd in (self.ap.fileno(), _link_fileno(self.link)) if fd is not None]
        while stop is None or not stop.is_set():
            if not self.tick():
                if self.ap.state.powered_off:
                    return "autopilot powered off"
                if time.monotonic() - self.ap.last_message_wall_s > timeout:
                    return f"autopilot silent for {timeout:g} s"
                if fds:  # sleep until a datagram arrives (a lockstep SITL waits for this node's answer)
                    select.select(fds, [], [], 0.05)
                else:
                    time.sleep(0.001)
                continue
            t = self.mission_time_s()
            if duration_s is not None and t >= duration_s:
                return "duration"
            if self.sup is not None and bool(self.sup.done()[0]):
                if end_ms is None:
                    end_ms = self.ap.state.time_boot_ms
                elif self.ap.state.time_boot_ms - end_ms >= 2000:
                    return "mission ended"
        return "stopped"

    def mission_time_s(self) -> float:
        return 0.0 if self.t0_ms is None else (self.ap.state.time_boot_ms - self.t0_ms) * 1e-3

    # ------------------------------------------------------------------ one step

    def _own_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(reference point (3,), velocity (3,), R_W_B) in the shared frame: deck centre or landing gear."""
        st = self.ap.state
        p_body = self.ap.p_shared_W
        if self.role == "carrier":
            return deck_centre_from_body(p_body, st.R_W_B, self.cfg), st.v_W.copy(), st.R_W_B
        return gear_from_body(p_body, st.R_W_B, self.cfg), st.v_W.copy(), st.R_W_B

    def _build_supervisor(self, p_own: np.ndarray) -> MissionSupervisor:
        """The supervisor of this vehicle's role; the start deck position is the own reference point (the
        seated child's landing gear is on the deck centre)."""
        return MissionSupervisor(
            1,
            self.cfg.mission,
            self.scenario,
            self.geometry,
            self.dt,
            np.array([self._bearing]),
            np.array([self._scale]),
            start_deck_W=p_own[None, :].copy(),
            role=self.role,
        )

    def step(self) -> None:
        st = self.ap.state
        t = self.mission_time_s()
        p_own, v_own, R_own = self._own_state()
        if self.sup is None:
            self.sup = self._build_supervisor(p_own)
        sup = self.sup
        now_us = self.ap.utc_us()
        peer = self.link.latest() if self.link is not None else None
        age = self.link.age_s(now_us) if (self.link is not None and peer is not None) else math.inf
        if peer is not None:
            sup.set_peer(np.array([peer.phase]), np.array([bool(peer.flags & FLAG_DOCK_Q)]), t)
            self.used_states.setdefault(int(peer.t_us), [*map(float, peer.p_W), *map(float, peer.v_W)])
        own6 = np.concatenate([p_own, v_own])[None, :]
        peer6 = np.concatenate([peer.p_W, peer.v_W])[None, :] if peer is not None else np.zeros((1, 6))
        age_arr = np.array([age if math.isfinite(age) else 1e9])
        carrier = self.role == "carrier"
        rx_M, rx_M_age = (own6, np.zeros(1)) if carrier else (peer6, age_arr)
        rx_C, rx_C_age = (peer6, age_arr) if carrier else (own6, np.zeros(1))
        r_down = np.array([st.range_down_m if st.range_down_ok else np.inf])
        r_up = np.array([st.range_up_m if st.range_up_ok else np.nan])
        # child: the terminal loop observes this tick's measurements before the supervisor reads its estimate
        if not carrier and self.term_active:
            self._observe(peer, age, p_own, v_own, R_own)
        in_terminal = sup.phase_C[0] in (Phase.TERMINAL, Phase.VERIFY)
        inp = MissionInputs(
            t_s=t,
            p_M=rx_M[:, :3].copy(),
            v_M=rx_M[:, 3:].copy(),
            p_C=rx_C[:, :3].copy() if carrier else own6[:, :3].copy(),
            v_C=rx_C[:, 3:].copy() if carrier else own6[:, 3:].copy(),
            rx_M=rx_M,
            rx_M_age_s=rx_M_age,
            rx_C=rx_C,
            rx_C_age_s=rx_C_age,
            range_C_m=r_down,
            range_C_ok=np.array([bool(st.range_down_ok)]),
            range_M_m=r_up,
            range_M_ok=np.array([bool(st.range_up_ok)]),
            e_hat_m=self.term.e_hat.copy() if (in_terminal and self.term_active) else np.full((1, 3), np.inf),
            gate_open=self.term.gate.authorized & np.array([bool(in_terminal and self.term_active)]),
        )
        n_tr = len(sup.transitions)
        cmd = sup.step(inp)
        for tr in sup.transitions[n_tr:]:
            self.phase_log.append((tr.t_s, tr.vehicle, f"{tr.src.name}->{tr.dst.name}: {tr.reason}"))
        if carrier:
            self._fly_carrier(cmd, R_own, peer)
            own_phase, q = int(sup.phase_M[0]), bool(cmd.q_carrier[0])
            flags = FLAG_DOCK_Q if q else 0
        else:
            self._fly_child(cmd, peer, age, p_own, v_own, R_own)
            own_phase, q = int(sup.phase_C[0]), bool(cmd.q_child[0])
            flags = (FLAG_DOCK_Q if q else 0) | (FLAG_LATCH_OPEN if cmd.latch_open[0] else 0)
            flags |= FLAG_LATCH_ARMED if cmd.capture_enabled[0] else 0
        if self.link is not None and now_us > 0:
            self.sent_states[int(now_us)] = [*map(float, p_own), *map(float, v_own)]
            self.link.send(
                LinkState(
                    t_us=now_us,
                    p_W=p_own,
                    v_W=v_own,
                    phase=own_phase,
                    flags=flags,
                    attempt=int(sup.attempts[0]),
                    q_W_B=st.q_W_B.copy(),
                )
            )
        self._report({"SKD_PHASE": own_phase})
        link_up = bool(age <= self.cfg.mission.link.timeout_s)
        if carrier:  # the carrier's q_dock (its q_M and the child's q_C) is what starts the coupled descent
            self._report({"SKD_QM": q, "SKD_QDOCK": bool(cmd.q_dock[0]), "SKD_LINK": link_up})
        else:
            gate = bool(self.term.gate.authorized[0]) and in_terminal and self.term_active
            self._report({"SKD_QC": q, "SKD_GATE": gate, "SKD_LINK": link_up})
        # the setpoint last: a lockstep SITL advances on it, so the step's reports above reach it first
        if self._setpoint is not None:
            self._setpoint()
            self._setpoint = None
            self._note_setpoint()

    def _report(self, flags: dict[str, bool] | dict[str, int]) -> None:
        """Values for the autopilot's log (NAMED_VALUE_INT: the phase, 0/1 flags): sent when they change and
        once a second."""
        t_ms = self.ap.state.time_boot_ms
        for name, value in flags.items():
            last = self._reported.get(name)
            if last is None or last[0] != value or t_ms - last[1] >= 1000:
                self.ap.named_int(name, int(value), t_ms)
                self._reported[name] = (int(value), t_ms)

    # ------------------------------------------------------------------ child

    def _carrier_nav(self, peer: LinkState, age_s: float, ahead_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The carrier's deck state now (+ ``ahead_s``): the newest accepted state extrapolated over its age."""
        horizon = min(age_s, self.cfg.mission.link.timeout_s) + ahead_s
        return peer.p_W + peer.v_W * horizon, np.asarray(peer.v_W, dtype=np.float64).copy()

    def _peer_R(self, peer: LinkState | None) -> np.ndarray:
        if peer is None or peer.q_W_B is None:
            return np.eye(3)
        return np.asarray(quat_to_rotmat(np.asarray(peer.q_W_B, dtype=np.float64)))

    def _read_marker(self, R_own: np.ndarray, peer: LinkState | None) -> tuple[np.ndarray, bool, float]:
        """The newest marker measurement not yet used: (e_xy (2,), valid, age s at this tick)."""
        if self.camera is None:
            return np.zeros(2), False, 0.0
        if self._vision is None:  # pragma: no cover - built with the node whenever there is a camera
            return np.zeros(2), False, 0.0
        self._vision.active.set()
        self._vision.attitudes = (R_own.copy(), self._peer_R(peer))
        m = self._vision.take()
        if m is None:
            return np.zeros(2), False, 0.0
        e_xy, capture_s, processing_s = m
        now_s = self.ap.state.time_boot_ms * 1e-3
        return e_xy, True, max(0.0, now_s - capture_s) + processing_s

    def _observe(
        self, peer: LinkState | None, age_s: float, p_C: np.ndarray, v_C: np.ndarray, R_own: np.ndarray
    ) -> None:
        """The terminal loop's measurements of this tick into the estimator, gate and observation."""
        if peer is None:
            return
        pm, vm = self._carrier_nav(peer, age_s, 0.0)
        e_xy, valid, m_age = self._read_marker(R_own, peer)
        st = self.ap.state
        gap = st.range_down_m - self.geometry.seated_range_child_m
        self.term_steps += 1
        self.term.observe(
            (pm - p_C)[None, :],
            v_C[None, :],
            vm[None, :],
            tilt_of(self._peer_R(peer))[None, :],
            e_xy[None, :],
            np.array([valid]),
            np.array([m_age]),
            np.array([gap if st.range_down_ok else np.nan]),
            np.array([bool(st.range_down_ok)]),
            np.array([self.term_steps * self.dt / self.cfg.episode.time_limit_s]),
            self.a_z_prev,
        )

    def _fly_child(
        self, cmd: Any, peer: LinkState | None, age_s: float, p_C: np.ndarray, v_C: np.ndarray, R_own: np.ndarray
    ) -> None:
        mode = int(cmd.child_mode[0])
        if cmd.terminal_start[0] and peer is not None:
            pm, vm = self._carrier_nav(peer, age_s, 0.0)
            self.term.tilt_meas[0] = tilt_of(self._peer_R(peer))
            self.term.reset(np.array([0]), (pm - p_C)[None, :], v_C[None, :], vm[None, :])
            self.term_active, self.term_steps = True, 0
            self.a_z_prev = np.zeros(1)
        if mode == CHILD_POLICY and self.term_active:
            action = np.asarray(self.policy.act(self.term.obs), dtype=np.float64).reshape(1, 3)
            a, v_ref = self.term.command(action)
            self.a_z_prev = a[:, 2].copy()
            self.stats.policy_steps += 1
            v = v_ref[0]
            est = self.term.estimator
            self.terminal_log.append(
                [
                    self.mission_time_s(),
                    int(self.sup.attempts[0]) if self.sup is not None else 0,
                    *self.term.e_hat[0],
                    float(est.tau_v[0]),
                    float(est.s_v[0]),
                    int(self.term.gate.authorized[0]),
                    *a[0],
                    *v,
                ]
            )
        else:
            if (
                mode != CHILD_POLICY
                and self.sup is not None
                and self.sup.phase_C[0]
                not in (
                    Phase.TERMINAL,
                    Phase.VERIFY,
                )
            ):
                self.term_active = False
                if self._vision is not None:
                    self._vision.active.clear()
            v = cmd.v_ref_C[0] if mode != CHILD_IDLE else np.zeros(3)
        self._send_velocity(v)
        st = self.ap.state
        if mode == CHILD_IDLE:
            if st.armed and self.sup is not None and self.sup.phase_C[0] in (Phase.VERIFY, Phase.DESCENT, Phase.LANDED):
                self._request("disarm", lambda: self.ap.arm(False, force=True))
        else:
            self._arm_offboard()

    # ------------------------------------------------------------------ carrier

    def _fly_carrier(self, cmd: Any, R_own: np.ndarray, peer: LinkState | None) -> None:
        assert self.sup is not None
        phase = int(self.sup.phase_M[0])
        p_body = body_from_deck_centre(cmd.p_ref_M[0], R_own, self.cfg)
        p_local, v_ff, t_ms = self.ap.to_local(p_body), cmd.v_ff_M[0].copy(), self.ap.state.time_boot_ms
        self._setpoint = lambda: self.ap.position_setpoint(p_local, v_ff, t_ms)
        if phase == Phase.LANDED:
            if self.ap.state.armed:
                self._request("disarm", lambda: self.ap.arm(False))
        elif phase != Phase.GROUND or self.mission_time_s() >= PREFLIGHT_S - self.dt:
            self._arm_offboard()
        # the deck latch, as the child asks (its flags in the newest accepted state)
        if peer is not None:
            want = None
            if peer.flags & FLAG_LATCH_OPEN:
                want = "release"
            elif peer.flags & FLAG_LATCH_ARMED:
                want = "grab"
            if want is not None and want != self._latch:
                self._latch = want
                self.ap.gripper(want == "grab")
                self.stats.commands.append({"t_s": self.mission_time_s(), "command": f"gripper {want}"})

    # ------------------------------------------------------------------ PX4 requests

    def _send_velocity(self, v_W: np.ndarray) -> None:
        v, t_ms = np.asarray(v_W, dtype=np.float64).copy(), self.ap.state.time_boot_ms
        self._setpoint = lambda: self.ap.velocity_setpoint(v, t_ms)

    def _hold_stream(self) -> None:
        """Before the vehicle's state is known: a setpoint that asks for nothing (zero velocity)."""
        self.ap.velocity_setpoint(np.zeros(3), self.ap.state.time_boot_ms)
        self._note_setpoint()

    def _note_setpoint(self) -> None:
        now = time.monotonic()
        if self._last_setpoint_wall is not None:
            self.stats.setpoint_wall_gaps_s.append(now - self._last_setpoint_wall)
        self._last_setpoint_wall = now
        self.stats.setpoints += 1

    def _request(self, name: str, send: Any) -> None:
        """Send a request to the autopilot at most once per ``deploy.companion.request_retry_s``."""
        now = time.monotonic()
        if now - self._requested.get(name, -math.inf) < self.cfg.deploy.companion.request_retry_s:
            return
        self._requested[name] = now
        send()
        self.stats.commands.append({"t_s": self.mission_time_s(), "command": name})

    def _arm_offboard(self) -> None:
        st = self.ap.state
        if not st.armed:
            self._request("arm", lambda: self.ap.arm(True))
        elif st.mode != "OFFBOARD" and self.stats.setpoints >= self.cfg.deploy.companion.offboard_min_setpoints:
            self._request("offboard", lambda: self.ap.set_mode("OFFBOARD"))

    # ------------------------------------------------------------------ results

    def summary(self) -> dict[str, Any]:
        if self._vision is not None:
            self.stats.frames_read, self.stats.marker_detections = self._vision.frames, self._vision.detections
        out: dict[str, Any] = {"role": self.role, "scenario": self.scenario, **self.stats.summary()}
        if self.sup is not None:
            own = self.sup.phase_M if self.role == "carrier" else self.sup.phase_C
            out["final_phase"] = Phase(int(own[0])).name
            out["attempts"] = int(self.sup.attempts[0])
        out["transitions"] = [{"t_s": t, "vehicle": v, "what": w} for t, v, w in self.phase_log]
        if self.link is not None:
            out["link"] = self.link.counters()
        out["mode"] = self.ap.state.mode
        out["stopped"] = self.stop_reason
        out["statustext"] = self.ap.statustext[-20:]
        return out

    def close(self) -> None:
        """Stop the marker thread (the caller closes the autopilot, link and camera it gave)."""
        if self._vision is not None:
            self._vision.stop()

    def write_summary(self, path: Path) -> None:
        """``companion.json`` at ``path``; beside it ``link_states.json`` (the states sent and the peer states used)
        and, for the child, ``terminal.csv`` (one row per policy step: time, attempt, estimate, marker age and
        visibility, gate, action, velocity reference)."""
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.summary(), indent=2, default=float) + "\n")
        tmp.replace(path)
        states = {"sent": {str(k): v for k, v in self.sent_states.items()}}
        states["used"] = {str(k): v for k, v in self.used_states.items()}
        tmp = path.with_name("link_states.json.tmp")
        tmp.write_text(json.dumps(states) + "\n")
        tmp.replace(path.with_name("link_states.json"))
        if self.terminal_log:
            cols = "t_s,attempt,e_hat_x_m,e_hat_y_m,e_hat_z_m,tau_v_s,s_v,gate_authorized,a_x,a_y,a_z,v_x_m_s,v_y_m_s,v_z_m_s"
            csv_path = path.with_name("terminal.csv")
            tmp = csv_path.with_suffix(".tmp")
            rows = "\n".join(",".join(f"{x:.6g}" for x in r) for r in self.terminal_log)
            tmp.write_text(cols + "\n" + rows + "\n")
            tmp.replace(csv_path)


__all__ = ["ROLES", "Companion", "CompanionStats", "MarkerWorker", "mission_geometry", "tilt_of"]
