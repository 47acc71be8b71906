"""``skydock sitl``: the MuJoCo mission world as two PX4-like vehicles speaking MAVLink 2 as PX4 SITL does.

:class:`SitlBridge` runs one :class:`~skydock.deploy.sitl_world.SitlWorld` (the scenario's start:
carrier on the ground, child latched on its deck) and two
:class:`~skydock.deploy.sitl_vehicle.SitlVehicle` autopilots: instance 0 the carrier (system 1,
HEXAROTOR), instance 1 the child (system 2, QUADROTOR), component 1, MAV_AUTOPILOT_PX4. As PX4
SITL, instance ``i`` has a UDP socket bound on ``127.0.0.1:(base_port + 40 + i)`` that sends to
``127.0.0.1:(base_port + i)`` and then to whichever address last sent to it; so
``udpin://0.0.0.0:14540`` (MAVSDK) or ``udpin:0.0.0.0:14540`` (pymavlink) reaches the carrier.
Every message is encoded and parsed by pymavlink (PX4's common dialect, MAVLink 2).

Per control step (50 ms of simulated time): messages received since the last step are handled
(commands are acknowledged at once), the vehicles' references drive the world one step, the
vehicles' land detectors, auto-disarm and failsafes run on the new state, and each vehicle sends
the streams due at this step in one datagram per vehicle (their ``time_boot_ms`` is the step's
simulated time; the batch ends with LOCAL_POSITION_NED). Pacing: a real-time clock
(``deploy.sitl.realtime_factor``), or with ``lockstep`` the step waits until every vehicle that has a
companion (a HEARTBEAT arrived on its port) has answered the step's telemetry with a
SET_POSITION_TARGET_LOCAL_NED of ``time_boot_ms`` at least the step's, at most
``deploy.sitl.lockstep_timeout_s`` of wall time (before any companion is seen, and once every companion
has been silent for ``deploy.sitl.companion_timeout_s``, the clock paces the steps).
When :meth:`SitlBridge.run` returns, each vehicle sends a last HEARTBEAT with MAV_STATE_POWEROFF.

At the end (the duration, a stop request or SIGINT/SIGTERM in the command, or both vehicles
landed and disarmed after flying) :meth:`SitlBridge.write_outputs` writes the mission trace,
one ULog per vehicle, ``sitl.json`` and the mission campaign's safety-invariant check. The
protocol, the rates and what is PX4's and what is skydock's are in ``docs/sitl.md``.
"""

from __future__ import annotations

import contextlib
import json
import math
import select
import shutil
import socket
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d

from skydock.autonomy.mission import Phase
from skydock.config import SkydockConfig, to_toml
from skydock.deploy import px4
from skydock.deploy.px4 import MAV
from skydock.deploy.sitl_vehicle import CARRIER, CHILD, NavState, SitlVehicle, VehicleSpec
from skydock.deploy.sitl_world import SitlWorld
from skydock.errors import SkydockError
from skydock.mission.trace import MissionTrace, PhaseTransition
from skydock.runio import write_text_atomic

__all__ = [
    "DEFAULT_RATES_HZ",
    "OUTPUTS",
    "SitlBridge",
    "SitlError",
    "parse_outages",
    "prepare_out_dir",
]

SITL_PORT_OFFSET = 40  # PX4 SITL instance i binds 14580 + i = 14540 + 40 + i
HOST = "127.0.0.1"
OUTPUTS = ("sitl.json", "trace.npz", "logs", "config.toml")
MISSION_END_TAIL_S = 1.0  # after both vehicles landed and disarmed, this much more is simulated
PHASE_NAME = "SKD_PHASE"
# optional companion flags recorded in the trace (NAMED_VALUE_INT value 0 / 1)
FLAG_NAMES = {"SKD_GATE": "gate_open", "SKD_QDOCK": "q_dock", "SKD_QC": "q_child", "SKD_QM": "q_carrier",
              "SKD_LINK": "link_up"}  # fmt: skip
FIRMWARE_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255  # reported as PX4 v1.14.0 (official)
# A step's messages to one vehicle go out in one datagram (as PX4's mavlink module sends its network buffer once per
# loop iteration); skydock's cap, below an Ethernet MTU: a batch beyond it is split at message boundaries.
MAX_DATAGRAM_BYTES = 1400

# Streams of the bridge (Hz; capped by the 20 Hz control step), in the order sent within a step.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYSTEM_TIME": 1.0,
    "EXTENDED_SYS_STATE": 5.0,
    "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 10.0,
    "GLOBAL_POSITION_INT": 20.0,
    "ATTITUDE_QUATERNION": 20.0,
    "DISTANCE_SENSOR": 20.0,
    "LOCAL_POSITION_NED": 20.0,
}
_ONCE_ONLY = {"AUTOPILOT_VERSION": MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION}  # sent on request only
_MSG_IDS = {name: int(getattr(MAV, f"MAVLINK_MSG_ID_{name}")) for name in DEFAULT_RATES_HZ} | _ONCE_ONLY
_MSG_NAMES = {v: k for k, v in _MSG_IDS.items()}


class SitlError(SkydockError):
    """The bridge cannot start (a port in use, a bad option)."""


class EnuToGeodetic:
    """``pymap3d.enu2geodetic`` (WGS-84) about one fixed origin, for one point in plain floats.

    The same formulas in the same order as pymap3d 3.x (ENU -> ECEF with the origin's rotation, then You (2000)'s
    closed-form ECEF -> geodetic, eqs. 4a-4c, 7 and 13), without numpy's per-call cost on two-element arrays (the
    bridge converts both RTK fixes every step); results agree with pymap3d to a few ulps. Points on the polar axis
    (pymap3d's special case) go to pymap3d itself.
    """

    def __init__(self, lat0_deg: float, lon0_deg: float, h0_m: float) -> None:
        ell = pymap3d.Ellipsoid.from_name("wgs84")
        self.origin = (float(lat0_deg), float(lon0_deg), float(h0_m))
        self.a, self.b = float(ell.semimajor_axis), float(ell.semiminor_axis)
        self.E = math.sqrt(self.a**2 - self.b**2)
        x0, y0, z0 = pymap3d.geodetic2ecef(lat0_deg, lon0_deg, h0_m)
        self.x0, self.y0, self.z0 = float(x0), float(y0), float(z0)
        lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
        self.sin_lat0, self.cos_lat0 = math.sin(lat0), math.cos(lat0)
        self.sin_lon0, self.cos_lon0 = math.sin(lon0), math.cos(lon0)

    def __call__(self, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        """(latitude deg, longitude deg, ellipsoidal height m) of an ENU point (m) about the origin."""
        t = self.cos_lat0 * up_m - self.sin_lat0 * north_m
        w = self.sin_lat0 * up_m + self.cos_lat0 * north_m
        u = self.cos_lon0 * t - self.sin_lon0 * east_m
        v = self.sin_lon0 * t + self.cos_lon0 * east_m
        x, y, z = self.x0 + u, self.y0 + v, self.z0 + w
        a, b, E = self.a, self.b, self.E
        r = math.sqrt(x**2 + y**2 + z**2)
        uu = math.sqrt(0.5 * (r**2 - E**2) + 0.5 * math.hypot(r**2 - E**2, 2 * E * z))  # eqn. 4a
        hxy = math.hypot(x, y)
        huE = math.hypot(uu, E)
        if abs(uu) <= 1e-8 or abs(hxy) <= 1e-8:  # pymap3d's isclose(u, 0) | isclose(hxy, 0)
            lat, lon, h = pymap3d.enu2geodetic(east_m, north_m, up_m, *self.origin)
            return float(lat), float(lon), float(h)
        beta = math.atan(huE / uu * z / hxy)  # eqn. 4b
        beta += ((b * uu - a * huE + E**2) * math.sin(beta)) / (
            a * huE * 1 / math.cos(beta) - E**2 * math.cos(beta)
        )  # eqn. 13
        lat = math.atan(a / b * math.tan(beta))  # eqn. 4c
        lon = math.atan2(y, x)
        alt = math.hypot(z - b * math.sin(beta), hxy - a * math.cos(beta))  # eqn. 7
        if x**2 / a**2 + y**2 / a**2 + z**2 / b**2 < 1:  # inside the ellipsoid
            alt = -alt
        return math.degrees(lat), math.degrees(lon), alt


_S = math.sqrt(0.5)
_Q_NED_ENU = (0.0, _S, _S, 0.0)  # rotations.Q_NED_ENU
_Q_FLU_FRD = (0.0, 1.0, 0.0, 0.0)  # rotations.Q_FLU_FRD


def _qmul(p: tuple[float, ...], q: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product of two wxyz quaternions (:func:`skydock.rotations.quat_mul` on plain floats)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def quat_frd_ned(q_enu_flu_wxyz: list[float]) -> tuple[float, float, float, float]:
    """:func:`skydock.rotations.quat_flu_enu_to_frd_ned` of one quaternion on plain floats (the same operations:
    equal results), for the two attitudes the bridge converts every step."""
    w, x, y, z = q_enu_flu_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    out = _qmul(_qmul(_Q_NED_ENU, (w / n, x / n, y / n, z / n)), _Q_FLU_FRD)
    return (-out[0], -out[1], -out[2], -out[3]) if out[0] < 0.0 else out


@dataclass
class _Telemetry:
    """One vehicle's telemetry values of one step, in PX4's frames: local NED about the vehicle's start, FRD."""

    p_W: list[float]  # RTK position of the body origin, world ENU, m
    v_W: list[float]  # RTK velocity, world ENU, m/s
    lat_e7: int  # degE7
    lon_e7: int  # degE7
    alt_mm: int  # ellipsoidal height, mm
    p_ned: tuple[float, float, float]  # local NED, m
    v_ned: tuple[float, float, float]  # m/s
    q_frd_ned: tuple[float, float, float, float]  # wxyz, body FRD -> NED
    rates_frd: tuple[float, float, float]  # body rates, FRD, rad/s
    hdg_cdeg: int  # heading, cdeg
    range_m: float
    range_ok: bool


def parse_outages(text: str, key: str = "deploy.sitl.radio_outages") -> list[tuple[float, float]]:
    """``'60:5,90:2'`` -> ``[(60.0, 65.0), (90.0, 92.0)]`` (start, end) windows in simulated seconds."""
    out: list[tuple[float, float]] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            a, d = (float(x) for x in part.split(":"))
        except ValueError:
            raise SitlError(f"{key} = {text!r}: each outage is 'start:duration' in seconds (e.g. '60:5')") from None
        if not (math.isfinite(a) and math.isfinite(d) and a >= 0.0 and d > 0.0):
            raise SitlError(f"{key} = {text!r}: outage {part!r} needs start >= 0 and duration > 0")
        out.append((a, a + d))
    return out


def prepare_out_dir(out: Path, force: bool) -> Path:
    """Check ``out`` before anything starts: an existing, non-empty folder needs ``force`` (then the bridge's
    earlier outputs in it are removed)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SitlError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise SitlError(f"--out {out} exists and is not empty; give --force to replace the results there")
        for name in OUTPUTS:
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    return out


class Endpoint:
    """One vehicle's UDP socket with its pymavlink encoder and parser (PX4 SITL's port pair)."""

    def __init__(self, spec: VehicleSpec, base_port: int, host: str = HOST) -> None:
        self.spec = spec
        self.bind_port = base_port + SITL_PORT_OFFSET + spec.instance
        self.remote: tuple[str, int] = (host, base_port + spec.instance)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, self.bind_port))
        except OSError as exc:
            self.sock.close()
            reason = exc.strerror or str(exc)
            raise SitlError(
                f"{spec.name} (instance {spec.instance}): cannot bind udp {host}:{self.bind_port} ({reason}); "
                "another SITL running? choose --base-port"
            ) from None
        self.sock.setblocking(False)
        self.mav = MAV.MAVLink(self, srcSystem=spec.sysid, srcComponent=MAV.MAV_COMP_ID_AUTOPILOT1)
        self.parser = MAV.MAVLink(None)
        self.parser.robust_parsing = True
        self.sent = 0  # messages
        self.datagrams = 0
        self.send_errors = 0  # messages whose datagram could not be sent
        self._batch: list[bytes] | None = None
        self._batch_bytes = 0
        self.received: Counter[str] = Counter()
        self.heartbeat_seen = False  # a HEARTBEAT arrived on this port
        self.streaming = False  # a SET_POSITION_TARGET_LOCAL_NED addressed to us has arrived
        self.last_rx_wall = -math.inf  # host monotonic time of the newest message
        self.companion_timeout_s = math.inf
        self.answered_ms = -1  # newest time_boot_ms of a SET_POSITION_TARGET_LOCAL_NED addressed to us
        self.intervals: dict[str, int] = {}

    @property
    def companion(self) -> bool:
        """A companion is present: it sent a HEARTBEAT and has not been silent for ``companion_timeout_s``."""
        return self.heartbeat_seen and time.monotonic() - self.last_rx_wall <= self.companion_timeout_s

    def write(self, buf: bytes) -> None:
        """pymavlink's ``file.write``: inside :meth:`batch` the message joins the pending datagram, else it is
        sent at once as a datagram of its own (to the current remote address)."""
        if self._batch is None:
            self._sendto(bytes(buf), 1)
            return
        if self._batch_bytes + len(buf) > MAX_DATAGRAM_BYTES and self._batch:
            self._flush()
        self._batch.append(bytes(buf))
        self._batch_bytes += len(buf)

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Collect the messages written meanwhile into as few datagrams as fit :data:`MAX_DATAGRAM_BYTES` (as
        PX4's mavlink module fills its network buffer and sends it once per loop iteration)."""
        if self._batch is not None:  # nested: the outer batch sends
            yield
            return
        self._batch, self._batch_bytes = [], 0
        try:
            yield
        finally:
            self._flush()
            self._batch = None

    def _flush(self) -> None:
        if self._batch:
            self._sendto(b"".join(self._batch), len(self._batch))
        self._batch, self._batch_bytes = [], 0

    def _sendto(self, data: bytes, messages: int) -> None:
        try:
            self.sock.sendto(data, self.remote)
            self.sent += messages
            self.datagrams += 1
        except OSError:
            self.send_errors += messages

    def receive(self) -> list[Any]:
        """Every message waiting on the socket (the sender becomes the remote address)."""
        out: list[Any] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable left by an earlier send
                continue
            self.remote = (str(addr[0]), int(addr[1]))
            self.last_rx_wall = time.monotonic()
            msgs = self.parser.parse_buffer(data) or []
            out.extend(m for m in msgs if m.get_type() != "BAD_DATA")

    def close(self) -> None:
        self.sock.close()


@dataclass
class _Stats:
    lockstep_timeouts: int = 0
    lockstep_timeout_t_s: list[float] = field(default_factory=list)  # simulated times of the first 50
    wall_start: float = field(default_factory=time.monotonic)
    wall_end: float = math.nan
    end_reason: str = ""
    ignored: Counter[str] = field(default_factory=Counter)


class SitlBridge:
    """The SITL bridge (module docstring). Build, then :meth:`run` (or :meth:`start` and :meth:`step` / :meth:`poll`
    under the caller's control), then :meth:`write_outputs` and :meth:`close`.

    ``duration_s``: simulated seconds to run (None: until the mission ends or a stop request).
    ``camera_port`` / ``radio_port``: start the child-camera stream / the carrier-child radio relay.
    """

    def __init__(
        self,
        cfg: SkydockConfig,
        scenario: str,
        *,
        lockstep: bool = False,
        base_port: int = px4.OFFBOARD_PORT_BASE,
        trial: int = 0,
        seed: int = 0,
        duration_s: float | None = None,
        camera_port: int | None = None,
        radio_port: int | None = None,
        radio_inject: Any = None,
    ) -> None:
        cfg.mission.scenario(scenario)
        if not 1 <= base_port <= 65535 - SITL_PORT_OFFSET - 1:
            raise SitlError(f"--base-port {base_port}: needs 1..{65535 - SITL_PORT_OFFSET - 1}")
        self.cfg, self.scfg = cfg, cfg.deploy.sitl
        self.outages = parse_outages(self.scfg.radio_outages)
        self.scenario, self.trial, self.seed = scenario, int(trial), int(seed)
        self.lockstep = bool(lockstep)
        self.base_port = int(base_port)
        self.duration_s = duration_s
        self.stop_event = threading.Event()
        self.stats = _Stats()
        self.endpoints: list[Endpoint] = []
        self.camera: Any = None
        self.radio: Any = None
        self.camera_frames = 0  # published
        self.camera_rendered = 0  # of those, rendered (the others blank: the marker cannot be in view)
        self.camera_unwatched = 0  # frames due while no client was connected (neither rendered nor published)
        self.camera_port, self.radio_port = camera_port, radio_port
        # attacker / faulty-sender packets the relay injects (skydock.deploy.radio.InjectionPlan); its forged
        # states carry the simulated UTC the companions' link checks them against
        self.radio_inject = radio_inject
        try:
            self.endpoints = [Endpoint(CARRIER, self.base_port), Endpoint(CHILD, self.base_port)]
            if camera_port is not None:  # listening before the world is built: the child's companion may connect
                self._listen_camera(camera_port)
            self.world = SitlWorld(cfg, scenario, seed=seed, trial=trial)
        except BaseException:
            self.close()
            raise
        w = self.world
        m = cfg.mission
        self.origin = (float(m.origin_lat_deg), float(m.origin_lon_deg), float(m.origin_alt_m))
        rc = cfg.rigid
        limits = [(rc.control_carrier.vel_max_xy_m_s, rc.control_carrier.vel_max_z_m_s),
                  (rc.control_child.vel_max_xy_m_s, rc.control_child.vel_max_z_m_s)]  # fmt: skip
        self.vehicles = [
            SitlVehicle(spec, self.scfg, w.start_body_W[i], w.dt, *limits[i], alt_offset_m=self.origin[2])
            for i, spec in enumerate((CARRIER, CHILD))
        ]
        self.dt = w.dt
        self.camera_every = self._interval(self.scfg.camera_rate_hz)  # control steps per camera frame
        self.steps = 0
        self.transitions: list[PhaseTransition] = []
        self.phase_history: list[list[dict[str, Any]]] = [[], []]
        self.flags_seen: set[str] = set()
        self.attempts = 0
        self._ended_at: float | None = None
        self.geodetic = EnuToGeodetic(*self.origin)
        self._tel_step = -1
        self._tel: list[_Telemetry] = []
        self._range_max_cm = round(self.world._range_max_m() * 100.0)
        self._started = False
        self._powered_off = False
        for ep in self.endpoints:
            ep.intervals = {k: self._interval(hz) for k, hz in DEFAULT_RATES_HZ.items()}
            ep.companion_timeout_s = float(self.scfg.companion_timeout_s)
        self.rng_camera = np.random.default_rng([self.seed, self.trial, 0x5C])
        try:
            if camera_port is not None:
                self._start_camera(camera_port)
            if radio_port is not None:
                self._start_radio(radio_port)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ hooks

    def _listen_camera(self, port: int) -> None:
        try:
            from skydock.deploy.camera_stream import CameraStreamServer
        except ImportError as exc:  # pragma: no cover - the module ships with skydock.deploy
            raise SitlError(f"--camera-port: the camera stream is not available ({exc})") from None
        self.camera = CameraStreamServer(HOST, int(port)).start()

    def _start_camera(self, port: int) -> None:
        """The renderer of the child camera's frames (the stream listens since :meth:`_listen_camera`)."""
        from skydock.autonomy.vision.camera import CameraMount
        from skydock.vision.render import FastRenderer

        if self.camera is None:
            self._listen_camera(port)
        self.renderer = FastRenderer(self.cfg)
        cam = self.cfg.vision.camera
        self.blank = np.full((cam.height_px, cam.width_px), 128, dtype=np.uint8)
        self.max_range2 = float(self.cfg.sensors.marker.max_range_m) ** 2
        self.mount = CameraMount.from_config(self.cfg.vision.camera, self.cfg.rigid_world.seated_com_height_m)

    def _start_radio(self, port: int) -> None:
        try:
            from skydock.deploy.radio import RadioRelay
        except ImportError as exc:  # pragma: no cover - the module ships with skydock.deploy
            raise SitlError(f"--radio-port: the radio relay is not available ({exc})") from None
        if not 1 <= port <= 65534:
            raise SitlError(f"--radio-port {port}: needs 1..65534 (it uses {port} and {port + 1})")
        try:
            self.radio = RadioRelay(
                carrier_side=(HOST, int(port)),
                child_side=(HOST, int(port) + 1),
                loss=float(self.scfg.radio_loss_prob),
                latency_s=float(self.scfg.radio_latency_s),
                outages=self.outages,
                clock_s=lambda: self.world.t_s,
                seed=int(self.seed) * 1_000_003 + int(self.trial),
                inject=self.radio_inject,
            )
        except OSError as exc:
            raise SitlError(
                f"--radio-port {port}: cannot bind udp {HOST}:{port}/{port + 1} ({exc.strerror or exc})"
            ) from None
        self.radio.start()

    def _publish_camera(self) -> None:
        """This step's child camera frame to the stream's clients; nothing is rendered while none is connected."""
        from skydock.autonomy.vision.camera import camera_in_deck

        if self.camera.client_count == 0:
            self.camera_unwatched += 1
            return
        R_W_B, p_com, R_W_D, p_D = self.world.camera_pose()
        R_D_C, p_D_C = camera_in_deck(R_W_B, p_com, R_W_D, p_D, self.mount)
        visible = float(p_D_C @ p_D_C) <= self.max_range2 and self.renderer.marker_in_frame(R_D_C, p_D_C)
        if visible:
            image = self.renderer.render(R_D_C, p_D_C, rng=self.rng_camera)
            self.camera_rendered += 1
        else:  # as in the loop (vision.in_loop): a frame whose marker cannot be in view is a miss, not drawn
            image = self.blank
        self.camera.publish(image, round(self.world.t_s * 1e6), self.steps)
        self.camera_frames += 1

    # ------------------------------------------------------------------ clock

    def _interval(self, rate_hz: float) -> int:
        return max(1, round(1.0 / (rate_hz * self.dt))) if rate_hz > 0 else 0

    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def time_boot_ms(self) -> int:
        return round(self.world.t_s * 1000.0)

    # ------------------------------------------------------------------ receiving

    def poll(self, timeout_s: float = 0.0) -> int:
        """Wait up to ``timeout_s`` for datagrams and handle every message received; returns how many."""
        socks = [ep.sock for ep in self.endpoints]
        try:
            ready, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return 0
        n = 0
        for ep in self.endpoints:
            if ep.sock not in ready:
                continue
            with ep.batch():  # the answers (COMMAND_ACK, STATUSTEXT, requested messages) in one datagram
                for msg in ep.receive():
                    n += 1
                    self._handle(ep, msg)
        return n

    def _for_us(self, ep: Endpoint, system: int, component: int | None = None) -> bool:
        ok = int(system) in (0, ep.spec.sysid)
        return ok and (component is None or int(component) in (0, MAV.MAV_COMP_ID_AUTOPILOT1))

    def _handle(self, ep: Endpoint, msg: Any) -> None:
        kind = msg.get_type()
        ep.received[kind] += 1
        veh = self.vehicles[ep.spec.instance]
        t = self.t_s
        if kind == "HEARTBEAT":
            ep.heartbeat_seen = True
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_us(ep, msg.target_system, msg.target_component):
                return
            if kind == "COMMAND_LONG":
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            cmd = int(msg.command)
            if cmd in (MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAV_CMD_REQUEST_MESSAGE,
                       MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):  # fmt: skip
                result, then = self._stream_command(ep, cmd, params)
                veh.commands.append(
                    {"t_s": round(t, 6), "command": _cmd_name(cmd),
                     "params": [None if not math.isfinite(float(x)) else float(x) for x in params],
                     "result": _result_name(result)}
                )  # fmt: skip
            else:
                result, then = veh.command(cmd, params, t), None
            ep.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
            if then is not None:
                self._send_message(ep, then)
            if veh.latch_release_pending:
                veh.latch_release_pending = False
                self.world.release_latch()
            self.world.latch_armed = self.vehicles[0].latch_armed
            self._flush_text(ep, veh)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._for_us(ep, msg.target_system, msg.target_component):
                return
            ep.streaming = True
            ep.answered_ms = max(ep.answered_ms, int(msg.time_boot_ms))
            veh.setpoint(
                int(msg.coordinate_frame), int(msg.type_mask), (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                int(msg.time_boot_ms), t,
            )  # fmt: skip
        elif kind == "NAMED_VALUE_INT":
            self._named_int(ep, msg)
        elif kind == "TIMESYNC":
            if int(msg.tc1) == 0:  # a request: answer with our (simulated) clock, as PX4 does
                ep.mav.timesync_send(round(self.t_s * 1e9), int(msg.ts1))
        else:
            self.stats.ignored[kind] += 1

    def _named_int(self, ep: Endpoint, msg: Any) -> None:
        name = msg.name.decode(errors="replace") if isinstance(msg.name, bytes) else str(msg.name)
        name = name.rstrip("\x00").strip()
        i = ep.spec.instance
        w = self.world
        if name == PHASE_NAME:
            try:
                dst = Phase(int(msg.value))
            except ValueError:
                self.stats.ignored[f"{PHASE_NAME}={msg.value}"] += 1
                return
            src = Phase(int(w.phase[i]))
            if dst != src:
                w.phase[i] = int(dst)
                reason = f"companion {PHASE_NAME} (sysid {ep.spec.sysid})"
                self.transitions.append(
                    PhaseTransition(self.t_s, ep.spec.name, src.name.lower(), dst.name.lower(), reason)
                )
                self.phase_history[i].append({"t_s": round(self.t_s, 6), "phase": dst.name.lower()})
                if i == CHILD.instance and dst == Phase.TERMINAL:
                    self.attempts += 1
        elif name in FLAG_NAMES:
            w.flags_in[FLAG_NAMES[name]] = bool(msg.value)
            self.flags_seen.add(FLAG_NAMES[name])
        else:
            self.stats.ignored[f"NAMED_VALUE_INT {name}"] += 1

    def _stream_command(self, ep: Endpoint, cmd: int, p: tuple[float, ...]) -> tuple[int, str | None]:
        """SET_MESSAGE_INTERVAL / REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES: (result, message to send now)."""
        if cmd == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return MAV.MAV_RESULT_ACCEPTED, "AUTOPILOT_VERSION"
        mid = round(p[0]) if math.isfinite(p[0]) else -1
        name = _MSG_NAMES.get(mid)
        if name is None:
            return MAV.MAV_RESULT_DENIED, None
        if cmd == MAV.MAV_CMD_REQUEST_MESSAGE:
            return MAV.MAV_RESULT_ACCEPTED, name
        if name not in DEFAULT_RATES_HZ:
            return MAV.MAV_RESULT_DENIED, None
        us = p[1]
        if not math.isfinite(us):
            return MAV.MAV_RESULT_DENIED, None
        if us < 0:
            ep.intervals[name] = 0
        elif us == 0:
            ep.intervals[name] = self._interval(DEFAULT_RATES_HZ[name])
        else:
            ep.intervals[name] = max(1, round(us * 1e-6 / self.dt))
        return MAV.MAV_RESULT_ACCEPTED, None

    # ------------------------------------------------------------------ sending

    def _flush_text(self, ep: Endpoint, veh: SitlVehicle) -> None:
        for severity, text in veh.statustexts:
            ep.mav.statustext_send(severity, text.encode()[:50])
        veh.statustexts.clear()

    def _send_streams(self) -> None:
        """Each vehicle's pending STATUSTEXTs, then the streams due at this step, in one datagram per vehicle."""
        k = self.steps
        for ep, veh in zip(self.endpoints, self.vehicles, strict=True):
            with ep.batch():
                self._flush_text(ep, veh)
                for name in DEFAULT_RATES_HZ:
                    every = ep.intervals.get(name, 0)
                    if every > 0 and k % every == 0:
                        self._send_message(ep, name)

    def _telemetry(self) -> list[_Telemetry]:
        """Both vehicles' telemetry values of this step (computed once per step, in plain floats)."""
        if self._tel_step == self.steps:
            return self._tel
        s = self.world.sensed
        q_all = [quat_frd_ned(q) for q in s.quat_wxyz.tolist()]
        out = []
        for i, (p, v, q, w, r, ok) in enumerate(
            zip(s.p_body_W.tolist(), s.v_body_W.tolist(), q_all, s.omega_B.tolist(), s.range_m.tolist(),
                s.range_ok.tolist(), strict=True)
        ):  # fmt: skip
            o = self.vehicles[i].origin_W_m
            lat, lon, h = self.geodetic(p[0], p[1], p[2])
            qw, qx, qy, qz = q
            yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
            out.append(
                _Telemetry(
                    p_W=p, v_W=v, lat_e7=round(lat * 1e7), lon_e7=round(lon * 1e7), alt_mm=round(h * 1e3),
                    p_ned=(p[1] - float(o[1]), p[0] - float(o[0]), -(p[2] - float(o[2]))),
                    v_ned=(v[1], v[0], -v[2]), q_frd_ned=(qw, qx, qy, qz), rates_frd=(w[0], -w[1], -w[2]),
                    hdg_cdeg=round(math.degrees(yaw) * 100.0) % 36000,
                    range_m=r, range_ok=bool(ok) and math.isfinite(r),
                )
            )  # fmt: skip
        self._tel_step, self._tel = self.steps, out
        return out

    def _send_message(self, ep: Endpoint, name: str) -> None:
        i = ep.spec.instance
        veh = self.vehicles[i]
        mav = ep.mav
        tb = self.time_boot_ms
        if name == "HEARTBEAT":
            mav.heartbeat_send(
                ep.spec.mav_type, MAV.MAV_AUTOPILOT_PX4, veh.base_mode, veh.custom_mode, veh.system_status
            )
        elif name == "SYSTEM_TIME":
            mav.system_time_send(self.world.utc_start_us + round(self.t_s * 1e6), tb)
        elif name == "EXTENDED_SYS_STATE":
            mav.extended_sys_state_send(MAV.MAV_VTOL_STATE_UNDEFINED, veh.landed_state)
        elif name == "AUTOPILOT_VERSION":
            caps = (MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)  # fmt: skip
            mav.autopilot_version_send(caps, FIRMWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, ep.spec.sysid)
        elif name == "HOME_POSITION":
            lat, lon, h = self.geodetic(*(float(c) for c in veh.home_W_m))
            x, y, z = veh.local_ned(veh.home_W_m)
            mav.home_position_send(
                round(lat * 1e7), round(lon * 1e7), round(h * 1e3), float(x), float(y), float(z),
                [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, round(self.t_s * 1e6),
            )  # fmt: skip
        elif name == "GLOBAL_POSITION_INT":
            t = self._telemetry()[i]
            rel_mm = round((t.p_W[2] - float(veh.home_W_m[2])) * 1e3)
            vx, vy, vz = (min(max(round(c * 100.0), -32768), 32767) for c in t.v_ned)
            mav.global_position_int_send(tb, t.lat_e7, t.lon_e7, t.alt_mm, rel_mm, vx, vy, vz, t.hdg_cdeg)
        elif name == "GPS_RAW_INT":
            t = self._telemetry()[i]
            rtk = self.cfg.sensors.rtk
            v = t.v_W
            speed = math.hypot(v[0], v[1])
            cog = round(math.degrees(math.atan2(v[0], v[1])) * 100.0) % 36000 if speed > 0.2 else 65535
            mav.gps_raw_int_send(
                round(self.t_s * 1e6), MAV.GPS_FIX_TYPE_RTK_FIXED, t.lat_e7, t.lon_e7, t.alt_mm, 50, 80,
                min(round(speed * 100.0), 65534), cog, 24, t.alt_mm, round(rtk.sigma_horizontal_m * 1e3),
                round(rtk.sigma_vertical_m * 1e3), round(rtk.velocity_sigma_m_s * 1e3), 0, 0,
            )  # fmt: skip
        elif name == "ATTITUDE_QUATERNION":
            t = self._telemetry()[i]
            mav.attitude_quaternion_send(tb, *t.q_frd_ned, *t.rates_frd)
        elif name == "DISTANCE_SENSOR":
            t = self._telemetry()[i]
            max_cm = self._range_max_cm
            cur = min(max(round(t.range_m * 100.0), 1), max_cm) if t.range_ok else max_cm + 1
            mav.distance_sensor_send(
                tb, 1, max_cm, cur, MAV.MAV_DISTANCE_SENSOR_LASER, 0, ep.spec.range_orientation, 255, 0.0, 0.0,
                [0.0, 0.0, 0.0, 0.0], 100 if t.range_ok else 1,
            )  # fmt: skip
        elif name == "LOCAL_POSITION_NED":
            t = self._telemetry()[i]
            mav.local_position_ned_send(tb, *t.p_ned, *t.v_ned)

    # ------------------------------------------------------------------ stepping

    def start(self) -> None:
        """Send the telemetry of t = 0 (once)."""
        if self._started:
            return
        self._started = True
        self.stats.wall_start = time.monotonic()
        self._update_vehicles()
        self.world.record(self.attempts)
        self._send_streams()

    def ready(self) -> bool:
        """Lockstep: every vehicle with a companion has answered this step's telemetry."""
        tb = self.time_boot_ms
        return all(ep.answered_ms >= tb for ep in self.endpoints if ep.companion)

    def step(self) -> None:
        """One control step: references -> world -> vehicles -> telemetry."""
        if not self._started:
            self.start()
        w = self.world
        refs = [v.reference() for v in self.vehicles]
        for i, (v, ref) in enumerate(zip(self.vehicles, refs, strict=True)):
            if v.control_reset or (ref.on_support and v.landed):
                v.control_reset = False
                w.reset_control(i)
        carrier, child = self.vehicles
        v_child = child.velocity_command(refs[1]) if refs[1].armed else np.zeros(3)
        w.latch_armed = carrier.latch_armed
        w.sitl_step(refs[0].p_W_m, refs[0].v_W_m_s, v_child, refs[1].armed)
        carrier.latch_armed = w.latch_armed
        self.steps += 1
        self._update_vehicles()
        w.record(self.attempts)
        if self.camera is not None and self.steps % self.camera_every == 0:
            self._publish_camera()
        self._send_streams()

    def _update_vehicles(self) -> None:
        s = self.world.sensed
        for i, v in enumerate(self.vehicles):
            v.update(NavState(s.t_s, s.p_body_W[i].copy(), s.v_body_W[i].copy(), bool(s.on_support[i])))
        self.world.armed[:] = [v.armed for v in self.vehicles]

    def mission_over(self) -> bool:
        """Both vehicles have flown and are now landed and disarmed."""
        return all(v.ever_flown and v.landed and not v.armed for v in self.vehicles)

    def done(self) -> bool:
        if self.stop_event.is_set():
            self.stats.end_reason = self.stats.end_reason or "stop requested"
            return True
        if self.duration_s is not None and self.t_s >= self.duration_s - 1e-9:
            self.stats.end_reason = "duration reached"
            return True
        if self.mission_over():
            if self._ended_at is None:
                self._ended_at = self.t_s
            if self.t_s - self._ended_at >= MISSION_END_TAIL_S - 1e-9:
                self.stats.end_reason = "both vehicles landed and disarmed"
                return True
        else:
            self._ended_at = None
        return False

    def run(self) -> None:
        """Step until :meth:`done` (the duration, :attr:`stop_event`, or the mission's end)."""
        self.start()
        dt_wall = self.dt / self.scfg.realtime_factor
        next_wall = time.monotonic() + dt_wall
        while not self.done():
            self.poll(0.0)
            locked = self.lockstep and self._has_companion()
            if not locked:  # the real-time clock paces (in lockstep until a companion shows up)
                while not self.stop_event.is_set() and not (self.lockstep and self._has_companion()):
                    left = next_wall - time.monotonic()
                    if left <= 0.0:
                        break
                    self.poll(min(left, 0.05))
                locked = self.lockstep and self._has_companion()
            if locked:
                deadline = time.monotonic() + self.scfg.lockstep_timeout_s
                while not self.ready() and not self.stop_event.is_set():
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        self.stats.lockstep_timeouts += 1
                        if len(self.stats.lockstep_timeout_t_s) < 50:
                            self.stats.lockstep_timeout_t_s.append(round(self.t_s, 3))
                        break
                    self.poll(min(left, 0.05))
            if self.stop_event.is_set():
                self.stats.end_reason = self.stats.end_reason or "stop requested"
                break
            self.step()
            now = time.monotonic()
            next_wall = now + dt_wall if locked else max(next_wall + dt_wall, now - dt_wall)
        self.stats.wall_end = time.monotonic()
        self.power_off()

    def power_off(self) -> None:
        """Tell each vehicle's clients that the simulation ends: one HEARTBEAT with system_status MAV_STATE_POWEROFF
        ("initialized its power-down sequence, will shut down now"; skydock's choice, so that a companion can stop at
        once instead of waiting out its autopilot timeout). Sent once, by :meth:`run` when it returns."""
        if self._powered_off:
            return
        self._powered_off = True
        for ep, veh in zip(self.endpoints, self.vehicles, strict=True):
            ep.mav.heartbeat_send(
                ep.spec.mav_type, MAV.MAV_AUTOPILOT_PX4, veh.base_mode, veh.custom_mode, MAV.MAV_STATE_POWEROFF
            )

    def _has_companion(self) -> bool:
        return any(ep.companion for ep in self.endpoints)

    # ------------------------------------------------------------------ outputs

    @property
    def wall_s(self) -> float:
        end = self.stats.wall_end if math.isfinite(self.stats.wall_end) else time.monotonic()
        return float(end - self.stats.wall_start)

    def build_trace(self) -> MissionTrace | None:
        meta = {"sitl": True, "lockstep": self.lockstep, "controller": "companion"}
        return self.world.trace(self.transitions, meta)

    def invariants(self, trace: MissionTrace | None) -> dict[str, Any]:
        """The mission campaign's two safety invariants on the trace (world truth for the heights).

        Invariant 1 uses the companion's SKD_QDOCK if it reported one, else the latch state (the child
        captured) as q_dock; invariant 2 needs the safety gate's state (SKD_GATE) and is skipped without it.
        """
        from skydock.mission.campaign import check_invariants, gate_crossings

        notes: list[str] = []
        if trace is None:
            return {"ok": True, "violations": [], "checked": [], "notes": ["fewer than two steps: nothing checked"]}
        flags = dict(trace.flags)
        checked = ["coupled_descent_after_q_dock_dwell"]
        if "q_dock" not in self.flags_seen:
            flags["q_dock"] = np.asarray(flags["captured"], dtype=bool)
            notes.append("q_dock: the companion sent no SKD_QDOCK; the latch state (child captured) stands for it")
        if "gate_open" in self.flags_seen:
            checked.append("no_descent_below_gate_height_with_gate_closed")
        else:
            flags.pop("gate_open", None)
            notes.append("gate invariant not checked: the companion sent no SKD_GATE (the safety gate's state)")
        t = MissionTrace(trace.t_s, trace.carrier, trace.child, trace.transitions, flags, trace.qpos, trace.meta)
        m = self.cfg.mission
        h_gate = self.cfg.autonomy.gate.gate_height_m
        violations = check_invariants(t, h_gate, m.docking.dwell_s, m.gate_invariant_allowance_s)
        crossings = gate_crossings(t, h_gate)
        return {"ok": not violations, "violations": violations, "checked": checked, "notes": notes,
                "paused_gate_crossings": len(crossings)}  # fmt: skip

    def summary(
        self, invariants: dict[str, Any] | None = None, outputs: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        wall = self.wall_s
        vehicles = {}
        for ep, v, hist in zip(self.endpoints, self.vehicles, self.phase_history, strict=True):
            vehicles[v.spec.name] = {
                "instance": v.spec.instance,
                "sysid": v.spec.sysid,
                "udp_bound": f"{HOST}:{ep.bind_port}",
                "udp_remote": f"{ep.remote[0]}:{ep.remote[1]}",
                "companion_seen": ep.heartbeat_seen,
                "companion_streamed_setpoints": ep.streaming,
                "final_mode": v.mode,
                "armed": v.armed,
                "landed": v.landed,
                "mode_history": v.mode_history,
                "arming": v.arming,
                "commands": v.commands,
                "failsafes": v.failsafes,
                "setpoints_received": v.setpoints_received,
                "setpoints_ignored": v.setpoints_ignored,
                "phase_history": hist,
                "messages_received": dict(ep.received),
                "messages_sent": ep.sent,
                "datagrams_sent": ep.datagrams,
                "send_errors": ep.send_errors,
            }
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "trial": self.trial,
            "seed": self.seed,
            "lockstep": self.lockstep,
            "base_port": self.base_port,
            "steps": self.steps,
            "sim_time_s": round(self.t_s, 6),
            "wall_s": round(wall, 3),
            "real_time_factor": round(self.t_s / wall, 3) if wall > 0 else None,
            "steps_per_wall_s": round(self.steps / wall, 2) if wall > 0 else None,
            "lockstep_timeouts": self.stats.lockstep_timeouts,
            "lockstep_timeout_t_s": self.stats.lockstep_timeout_t_s,
            "end_reason": self.stats.end_reason,
            "vehicles": vehicles,
            "latch": {"captures_t_s": self.world.captures, "releases_t_s": self.world.releases},
            "attempts": self.attempts,
            "companion_flags": sorted(self.flags_seen),
            "ignored_messages": dict(self.stats.ignored),
        }
        if self.camera is not None:
            out["camera"] = {"port": self.camera.port, "rate_hz": round(1.0 / (self.camera_every * self.dt), 3),
                             "frames": self.camera_frames, "rendered": self.camera_rendered,
                             "unwatched": self.camera_unwatched}  # fmt: skip
        if self.radio is not None:
            out["radio"] = {"carrier_port": self.radio.carrier_port, "child_port": self.radio.child_port,
                            "outages": self.outages, **self.radio.stats()}  # fmt: skip
        if invariants is not None:
            out["invariants"] = invariants
        if outputs is not None:
            out["outputs"] = outputs
        return out

    def write_outputs(self, out_dir: Path, gps_layout: str = "v115") -> dict[str, Any]:
        """Write ``trace.npz``, ``logs/carrier.ulg``, ``logs/child.ulg``, ``config.toml`` and ``sitl.json``."""
        from skydock.mission.ulog_export import write_mission_logs

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "config.toml", to_toml(self.cfg))
        trace = self.build_trace()
        files: dict[str, Any] = {"config": "config.toml"}
        if trace is not None:
            trace.save(out / "trace.npz")
            carrier, child = write_mission_logs(trace, out / "logs", gps_layout=gps_layout)
            files.update(trace="trace.npz", logs=[str(p.relative_to(out)) for p in (carrier, child)])
        inv = self.invariants(trace)
        summary = self.summary(inv, files)
        write_text_atomic(out / "sitl.json", json.dumps(_json_clean(summary), indent=2) + "\n")
        return summary

    def close(self) -> None:
        if self.camera is not None:
            self.camera.stop()
            self.camera = None
        if self.radio is not None:
            self.radio.stop()
            self.radio = None
        for ep in self.endpoints:
            ep.close()
        self.endpoints = []
        world = getattr(self, "world", None)
        if world is not None:
            world.close()
            self.world = None  # type: ignore[assignment]

    def __enter__(self) -> SitlBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _cmd_name(cmd: int) -> str:
    entry = MAV.enums["MAV_CMD"].get(cmd)
    return entry.name if entry is not None else str(cmd)


def _result_name(result: int) -> str:
    entry = MAV.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)


def _json_clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj
