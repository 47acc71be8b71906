"""The signed carrier-child link: each companion sends its vehicle's state to the other over MAVLink 2.

Messages (standard MAVLink, ``common`` dialect, both signed, sent together in one datagram so a
radio drops both or neither):

* ``ODOMETRY`` (#331, MAVLink 2 only): ``time_usec`` = the state's UTC time ``t_us`` (µs);
  ``frame_id`` = ``child_frame_id`` = ``MAV_FRAME_LOCAL_NED`` about the shared mission reference
  (skydock's world ENU about the mission's geodetic origin, converted with
  :func:`skydock.deploy.px4.enu_to_ned`): position ``x, y, z`` (m) and velocity ``vx, vy, vz``
  (m/s, the velocity frame is ``child_frame_id``); ``q`` = the attitude as PX4 writes it (body FRD
  -> NED, :func:`skydock.rotations.quat_flu_enu_to_frd_ned` of skydock's body FLU -> world ENU), or
  ``q[0]`` NaN (MAVLink's "unknown") when the state has none; the body rates and both covariances'
  first elements are NaN (not carried); ``estimator_type`` is ``MAV_ESTIMATOR_TYPE_GPS`` (RTK).
* ``DEBUG_VECT`` named ``SKD_STATE``: ``time_usec`` = the same ``t_us``; ``x`` = mission phase
  (:class:`skydock.autonomy.mission.Phase`), ``y`` = flags (bit field below), ``z`` = attempt.
  Chosen over ``NAMED_VALUE_INT`` because it has a 64-bit µs ``time_usec`` (``NAMED_VALUE_INT``
  only a 32-bit ``time_boot_ms``), so the receiver pairs it with the ``ODOMETRY`` of *exactly* the
  same state, and three fields without bit packing (integers below 2**24 are exact in float32).

Pairing: a state is complete when both messages with the same ``time_usec`` have arrived on
one signing stream of the peer's system; a half whose partner does not come (a newer half replaces it) is counted as
``other`` and never used.

Signing (pymavlink's MAVLink 2 signing, ``setup_signing``): every outgoing message is signed with
the pair's 32-byte key (:mod:`skydock.deploy.keys`); no unsigned message is accepted. The signing
timestamp (10 µs units since 2015-01-01 UTC) follows the link's clock (``clock_us``), so it keeps
increasing across companion restarts. pymavlink's ``check_signature`` tracks the newest timestamp
per stream (link id, system, component) and rejects one not newer (a replay), and a *new* stream
more than one minute behind the receiver's timestamp; it records the timestamp *before* it
compares the signature, so one forged packet with a far-future timestamp would make every genuine
packet after it look replayed. :class:`_SignedMAVLink` therefore runs pymavlink's check twice:
first on an empty stream table (the signature alone: ``bad_signature``), then on the real one (the
timestamp rules: ``replayed``); a forged packet never touches the stream table.

Acceptance, in order (each rejection counted once under its reason, :meth:`LinkEndpoint.counters`):
``unsigned``, ``bad_signature``, ``replayed`` (per MAVLink message); ``wrong_source`` (a signed
message from another system than the peer's); ``other`` (malformed, CRC error, a message the
link does not carry, an unpaired half); then per complete state: ``implausible`` (NaN/inf in
position or velocity, an attitude that is not a unit quaternion, a phase that is not a
:class:`Phase`, flags or attempt not an integer in [0, 2**24)); ``stale`` (``|clock_us() - t_us|
> max_age_s``, or not newer than the latest accepted state); ``implausible`` (speed above
``max_speed_m_s``); then the jump rule against a reference: with a *fresh* reference (the latest
accepted state at most ``max_age_s`` older), the position must lie within ``max_jump_m +
max_accel_m_s2 dt**2 / 2`` of the reference extrapolated to ``t_us`` (else ``implausible``).
Without one (the first state, or after an outage or a burst of rejections) states are judged
against the states *of their own signing stream* (link id, system, component): they wait as
candidates until ``confirm_states`` of them in a row each agree with the one before by the same
rule; then they are accepted together. Candidates that the stream's next state contradicts are
counted ``implausible``. So the link recovers from an outage or a genuine RTK jump two periods
later, while a faulty sender's jumps are accepted neither against a fresh reference nor alone.
A rejected state is never :meth:`LinkEndpoint.latest` and never a reference.

Flags (bit field, bits 4-23 reserved and sent 0, ignored by receivers): see ``FLAG_*``.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from skydock.autonomy.mission import Phase
from skydock.deploy.link_config import LinkConfig
from skydock.deploy.px4 import COMPANION_COMPONENT, enu_to_ned, ned_to_enu
from skydock.errors import SkydockError
from skydock.rotations import quat_flu_enu_to_frd_ned_one

FLAG_DOCK_Q = 1 << 0  # the sender's docking confirmation (child: q_C, carrier: q_M)
FLAG_LATCH_ARMED = 1 << 1  # carrier: the latch may close on a touchdown (capture enabled)
FLAG_LATCH_OPEN = 1 << 2  # carrier: the latch is commanded open
FLAG_PEER_LINK_UP = 1 << 3  # the sender accepts the receiver's states (its own link age is within the timeout)
INT_FIELD_LIMIT = 1 << 24  # phase, flags and attempt travel as float32: integers below this are exact

STATE_NAME = "SKD_STATE"  # DEBUG_VECT.name of the phase/flags/attempt half
SIGNING_EPOCH_US = 1_420_070_400 * 1_000_000  # 2015-01-01T00:00:00Z in UTC µs
KEY_BYTES = 32
REASONS: tuple[str, ...] = (
    "unsigned",
    "bad_signature",
    "replayed",
    "stale",
    "implausible",
    "wrong_source",
    "other",
)
URL_SCHEMES: tuple[str, ...] = ("udpin", "udpout", "udp")
RCVBUF_BYTES = 1 << 20  # asked of the kernel (it caps the request at net.core.rmem_max)

_NAN_COV = [math.nan] + [0.0] * 20
_PHASES = frozenset(int(p) for p in Phase)


def utc_clock_us() -> int:
    """The system's UTC time (µs): the link's clock on a vehicle whose clock follows GNSS time."""
    return time.time_ns() // 1000


def signing_timestamp(t_us: int) -> int:
    """MAVLink 2 signing timestamp (10 µs units since 2015-01-01 UTC) of the UTC time ``t_us`` (µs)."""
    return max(0, (int(t_us) - SIGNING_EPOCH_US) // 10)


@dataclass(frozen=True, eq=False)
class LinkState:
    """One vehicle's state as the link carries it.

    ``t_us``: the sender's UTC time of the state (µs); ``p_W`` (3,) m and ``v_W`` (3,) m/s in skydock's
    world ENU (the shared mission frame about the mission's geodetic origin); ``phase``: the sender's
    :class:`~skydock.autonomy.mission.Phase`; ``flags``: ``FLAG_*`` bits; ``attempt``: the terminal attempt;
    ``q_W_B``: optional attitude (4,) wxyz, body FLU -> world ENU (received: unit norm, w >= 0), None if unknown.
    """

    t_us: int
    p_W: np.ndarray
    v_W: np.ndarray
    phase: int
    flags: int = 0
    attempt: int = 0
    q_W_B: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.q_W_B is not None:
            q = np.array(self.q_W_B, dtype=np.float64)
            if q.shape != (4,):
                raise ValueError(f"LinkState.q_W_B must have shape (4,), got {q.shape}")
            q.flags.writeable = False
            object.__setattr__(self, "q_W_B", q)
        for name in ("p_W", "v_W"):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != (3,):
                raise ValueError(f"LinkState.{name} must have shape (3,), got {a.shape}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        for name in ("t_us", "phase", "flags", "attempt"):
            object.__setattr__(self, name, int(getattr(self, name)))


def encode_state(mav: Any, state: LinkState) -> bytes:
    """One datagram: ``ODOMETRY`` then ``DEBUG_VECT`` ``SKD_STATE`` of ``state``, packed (and signed) by ``mav``.

    ``mav`` is a pymavlink ``MAVLink`` (v2 dialect); its sequence number advances by two, as two
    ``mav.send`` calls would.
    """
    for name, v in (("phase", state.phase), ("flags", state.flags), ("attempt", state.attempt)):
        if not 0 <= v < INT_FIELD_LIMIT:
            raise ValueError(f"LinkState.{name} = {v} is outside [0, 2**24)")
    p_N = enu_to_ned(state.p_W)
    v_N = enu_to_ned(state.v_W)
    q = [math.nan, 0.0, 0.0, 0.0]
    if state.q_W_B is not None:
        if not (np.isfinite(state.q_W_B).all() and float(np.linalg.norm(state.q_W_B)) > 0.0):
            raise ValueError(f"LinkState.q_W_B = {state.q_W_B} is not a rotation")
        q = [float(x) for x in quat_flu_enu_to_frd_ned_one(state.q_W_B)]
    odo = mavlink2.MAVLink_odometry_message(
        state.t_us,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_LOCAL_NED,
        float(p_N[0]),
        float(p_N[1]),
        float(p_N[2]),
        q,
        float(v_N[0]),
        float(v_N[1]),
        float(v_N[2]),
        math.nan,
        math.nan,
        math.nan,
        _NAN_COV,
        _NAN_COV,
        0,
        mavlink2.MAV_ESTIMATOR_TYPE_GPS,
        0,
    )
    dbg = mavlink2.MAVLink_debug_vect_message(
        STATE_NAME.encode(), state.t_us, float(state.phase), float(state.flags), float(state.attempt)
    )
    out = b""
    for msg in (odo, dbg):
        out += msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
    return out


def _state_from(odo: Any, dbg: Any) -> LinkState:
    pv_W = ned_to_enu(np.array([[odo.x, odo.y, odo.z], [odo.vx, odo.vy, odo.vz]], dtype=np.float64))
    nums = [float(dbg.x), float(dbg.y), float(dbg.z)]
    ints = [int(x) if math.isfinite(x) and x.is_integer() else -1 for x in nums]
    q = np.array(odo.q, dtype=np.float64)
    q_W_B = None
    if not math.isnan(q[0]):
        n = float(np.linalg.norm(q))
        # FRD -> NED back to FLU -> ENU (the conversion is its own inverse); not a rotation: NaN, rejected
        q_W_B = quat_flu_enu_to_frd_ned_one(q) if math.isfinite(n) and abs(n - 1.0) <= 1e-3 else np.full(4, math.nan)
    return LinkState(int(odo.time_usec), pv_W[0], pv_W[1], ints[0], ints[1], ints[2], q_W_B)


def decode_state(data: bytes) -> tuple[int, int, LinkState] | None:
    """``(sysid, compid, state)`` read from a datagram of :func:`encode_state`, signature *not* checked.

    For tools that watch the traffic (the radio relay's fault injection); never for acceptance.
    """
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    odo = dbg = None
    m = parser.parse_char(data)
    while m is not None:
        if m.get_type() == "ODOMETRY":
            odo = m
        elif m.get_type() == "DEBUG_VECT" and m.name == STATE_NAME:
            dbg = m
        m = parser.parse_char(b"")
    if odo is None or dbg is None or odo.time_usec != dbg.time_usec:
        return None
    return odo.get_srcSystem(), odo.get_srcComponent(), _state_from(odo, dbg)


class _SignedMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 parser whose signature check tells why it rejected (``reject_reason``).

    The signature is checked before the stream timestamps are touched (see the module docstring).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.reject_reason: str | None = None
        self.link_id_seen = 0  # signing link id of the last message whose signature was accepted

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        s = self.signing
        streams, now = s.stream_timestamps, s.timestamp
        s.stream_timestamps, s.timestamp = {}, 0  # a new stream at time 0: only the signature can fail
        try:
            genuine = super().check_signature(msgbuf, srcSystem, srcComponent)
        finally:
            s.stream_timestamps, s.timestamp = streams, now
        if not genuine:
            self.reject_reason = "bad_signature"
            return False
        if not super().check_signature(msgbuf, srcSystem, srcComponent):
            self.reject_reason = "replayed"
            return False
        self.link_id_seen = msgbuf[-13]  # where pymavlink's check reads it: the stream's first key
        return True


def _refuse_unsigned(mav: Any, _msg_id: int) -> bool:
    """pymavlink's ``allow_unsigned_callback``: nothing unsigned is accepted (called after a failed check too)."""
    if mav.reject_reason is None:
        mav.reject_reason = "unsigned"
    return False


def check_url(url: str) -> tuple[str, str, int]:
    """(scheme, host, port) of a link URL, or one :class:`SkydockError` line naming what is wrong."""
    return _check_url(url)


def _check_url(url: str) -> tuple[str, str, int]:
    scheme, _, rest = str(url).partition(":")
    host, _, port_text = rest.rpartition(":")
    if scheme not in URL_SCHEMES or not host or not port_text:
        raise SkydockError(
            f"link url {url!r}: expected udpin:HOST:PORT or udpout:HOST:PORT (a pymavlink UDP connection string)"
        )
    try:
        port = int(port_text)
    except ValueError:
        raise SkydockError(f"link url {url!r}: port {port_text!r} is not a number") from None
    if not (0 if scheme == "udpin" else 1) <= port <= 65535:
        raise SkydockError(f"link url {url!r}: port {port} is outside [{0 if scheme == 'udpin' else 1}, 65535]")
    try:
        socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError as exc:
        raise SkydockError(f"link url {url!r}: host {host!r} cannot be resolved ({exc.strerror or exc})") from None
    return scheme, host, port


class LinkEndpoint:
    """One companion's end of the signed link: sends its vehicle's state, accepts the peer's.

    ``url``: pymavlink UDP connection string (``udpin:0.0.0.0:P`` listens and answers whoever sent last,
    ``udpout:127.0.0.1:P`` sends there and reads the replies); ``key``: the pair's 32-byte secret;
    ``own_sysid`` / ``peer_sysid``: MAVLink system ids (PX4 SITL: instance + 1); ``clock_us``: UTC µs
    (feeds the signing timestamp and the staleness rule); ``link_id``: this sender's signing link id.
    ``on_accept``: optional callback given every accepted state (all of them, not only the newest).
    Not thread-safe: one thread calls ``send`` and ``poll``.
    """

    def __init__(
        self,
        url: str,
        key: bytes,
        own_sysid: int,
        peer_sysid: int,
        cfg: LinkConfig,
        clock_us: Callable[[], int],
        link_id: int = 0,
        *,
        on_accept: Callable[[LinkState], None] | None = None,
    ) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"the link key must be {KEY_BYTES} bytes, got {len(key)}")
        for name, v in (("own_sysid", own_sysid), ("peer_sysid", peer_sysid)):
            if not 1 <= int(v) <= 255:
                raise ValueError(f"{name} = {v} is outside [1, 255]")
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"link_id = {link_id} is outside [0, 255]")
        scheme, host, port = _check_url(url)
        self.url, self.cfg, self.clock_us = url, cfg, clock_us
        self.own_sysid, self.peer_sysid = int(own_sysid), int(peer_sysid)
        self.on_accept = on_accept
        try:
            self._conn = mavutil.mavlink_connection(
                f"{scheme}:{host}:{port}", source_system=self.own_sysid, source_component=COMPANION_COMPONENT
            )
        except OSError as exc:
            raise SkydockError(f"link url {url!r}: cannot open the socket ({exc.strerror or exc})") from None
        with contextlib.suppress(OSError):  # room for a burst (a flood of forgeries must not crowd out the genuine)
            self._conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        # pymavlink's connection picks its parser from a process-wide dialect switch; the link always speaks
        # MAVLink 2 (common dialect) with its own parser, and never switches protocol on the first byte
        self._mav = _SignedMAVLink(self._conn, srcSystem=self.own_sysid, srcComponent=COMPANION_COMPONENT)
        self._mav.robust_parsing = True
        self._conn.mav = self._mav
        self._conn.first_byte = False
        self._conn.WIRE_PROTOCOL_VERSION = "2.0"
        self._conn.setup_signing(
            bytes(key),
            sign_outgoing=True,
            allow_unsigned_callback=_refuse_unsigned,
            initial_timestamp=signing_timestamp(clock_us()),
            link_id=int(link_id),
        )
        self._counts = dict.fromkeys(("accepted", *REASONS), 0)
        self._latest: LinkState | None = None
        self._latest_rx_us: int | None = None
        self._pending: dict[tuple[tuple[int, int, int], str], Any] = {}  # (stream, "odo" | "dbg") -> half
        self._chains: dict[tuple[int, int, int], list[LinkState]] = {}  # stream -> states awaiting confirmation
        self.sent = 0
        self.messages = 0  # MAVLink messages parsed (good or bad)

    # ------------------------------------------------------------------ sending

    @property
    def local_address(self) -> tuple[str, int]:
        """The socket's local (host, port): the port a ``udpin:...:0`` endpoint was given."""
        host, port = self._conn.port.getsockname()[:2]
        return str(host), int(port)

    def _bump_clock(self) -> None:
        s = self._mav.signing
        s.timestamp = max(s.timestamp, signing_timestamp(self.clock_us()))

    def send(self, state: LinkState) -> None:
        """Send ``state`` (ODOMETRY + DEBUG_VECT, signed, one datagram)."""
        self._bump_clock()
        self._conn.write(encode_state(self._mav, state))
        self.sent += 1

    # ------------------------------------------------------------------ receiving

    def poll(self) -> int:
        """Read every pending datagram without blocking; accept or reject each message. Returns datagrams read."""
        n = 0
        while True:
            data = self._conn.recv()
            if not data:
                return n
            n += 1
            self.handle_datagram(bytes(data))

    def handle_datagram(self, data: bytes) -> None:
        """Accept or reject the messages of one datagram (``poll`` calls it; tests and benchmarks may too)."""
        self._bump_clock()  # the new-stream rule compares against the receiver's own time
        mav = self._mav
        # a datagram is parsed on its own: a truncated one must not swallow the start of the next
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, mavlink2.HEADER_LEN_V1 + 2
        mav.reject_reason = None
        m = mav.parse_char(data)
        while m is not None:
            self._message(m, mav.reject_reason)
            mav.reject_reason = None
            m = mav.parse_char(b"")
        if mav.buf_len() > 0:  # a truncated packet at the end
            self._counts["other"] += 1

    def _message(self, m: Any, reason: str | None) -> None:
        self.messages += 1
        kind = m.get_type()
        if kind == "BAD_DATA":
            self._counts[reason or "other"] += 1
            return
        stream = (int(self._mav.link_id_seen), m.get_srcSystem(), m.get_srcComponent())
        if stream[1] != self.peer_sysid:
            self._counts["wrong_source"] += 1
            return
        if kind == "ODOMETRY":
            if m.frame_id != mavlink2.MAV_FRAME_LOCAL_NED or m.child_frame_id != mavlink2.MAV_FRAME_LOCAL_NED:
                self._counts["other"] += 1
                return
            self._half(stream, "odo", m, "dbg")
        elif kind == "DEBUG_VECT" and m.name == STATE_NAME:
            self._half(stream, "dbg", m, "odo")
        else:
            self._counts["other"] += 1

    def _half(self, stream: tuple[int, int, int], kind: str, m: Any, other: str) -> None:
        mate = self._pending.get((stream, other))
        if mate is not None and mate.time_usec == m.time_usec:
            del self._pending[(stream, other)]
            odo, dbg = (m, mate) if kind == "odo" else (mate, m)
            self._consider(_state_from(odo, dbg), stream)
            return
        if self._pending.get((stream, kind)) is not None:
            self._counts["other"] += 1  # an unpaired half, replaced
        self._pending[(stream, kind)] = m

    def _agrees(self, ref: LinkState, s: LinkState) -> bool:
        """``s`` is within the jump allowance of ``ref`` extrapolated to its time, at most ``max_age_s`` later."""
        c = self.cfg
        dt = (s.t_us - ref.t_us) * 1e-6
        if not 0.0 < dt <= c.max_age_s:
            return False
        p, pp, pv = s.p_W.tolist(), ref.p_W.tolist(), ref.v_W.tolist()  # plain floats: faster than numpy here
        miss = math.hypot(*(p[i] - (pp[i] + pv[i] * dt) for i in range(3)))
        return miss <= c.max_jump_m + 0.5 * c.max_accel_m_s2 * dt * dt

    def _verdict(self, s: LinkState, now_us: int) -> str | None:
        """The rules a state must pass on its own (the jump rule needs a reference: :meth:`_consider`)."""
        c = self.cfg
        if not all(map(math.isfinite, s.p_W.tolist() + s.v_W.tolist())):
            return "implausible"
        if s.q_W_B is not None and not all(map(math.isfinite, s.q_W_B.tolist())):
            return "implausible"
        if s.phase not in _PHASES or not (0 <= s.flags < INT_FIELD_LIMIT and 0 <= s.attempt < INT_FIELD_LIMIT):
            return "implausible"
        if abs(now_us - s.t_us) > c.max_age_s * 1e6:
            return "stale"
        if self._latest is not None and s.t_us <= self._latest.t_us:
            return "stale"
        if math.hypot(*s.v_W.tolist()) > c.max_speed_m_s:
            return "implausible"
        return None

    def _consider(self, s: LinkState, stream: tuple[int, int, int]) -> None:
        now_us = int(self.clock_us())
        why = self._verdict(s, now_us)
        if why is not None:
            self._counts[why] += 1
            return
        prev = self._latest
        if prev is not None and s.t_us - prev.t_us <= self.cfg.max_age_s * 1e6:  # a fresh reference
            if not self._agrees(prev, s):
                self._counts["implausible"] += 1
                return
            self._accept(s, now_us)
            return
        # no fresh reference (the first state, or after a gap): confirm_states states of one stream in a row,
        # each agreeing with the one before, are believed together
        chain = self._chains.pop(stream, [])
        if chain and not self._agrees(chain[-1], s):
            self._counts["implausible"] += len(chain)  # contradicted by the stream's next state
            chain = []
        chain.append(s)
        if len(chain) < self.cfg.confirm_states:
            self._chains[stream] = chain
            return
        for c in chain:
            latest = self._latest
            if abs(now_us - c.t_us) <= self.cfg.max_age_s * 1e6 and (latest is None or c.t_us > latest.t_us):
                self._accept(c, now_us)
            else:
                self._counts["stale"] += 1

    def _accept(self, s: LinkState, now_us: int) -> None:
        self._counts["accepted"] += 1
        self._latest, self._latest_rx_us = s, now_us
        for key in list(self._chains):  # candidates not newer than the latest accepted are superseded
            chain = self._chains[key]
            keep = [c for c in chain if c.t_us > s.t_us]
            self._counts["stale"] += len(chain) - len(keep)
            if keep:
                self._chains[key] = keep
            else:
                del self._chains[key]
        if self.on_accept is not None:
            self.on_accept(s)

    def latest(self) -> LinkState | None:
        """The newest accepted state (never a rejected one), or None."""
        return self._latest

    def age_s(self, now_us: int) -> float:
        """Age of the newest accepted state at ``now_us`` (UTC µs): s since its ``t_us``; inf if none."""
        return math.inf if self._latest is None else (int(now_us) - self._latest.t_us) * 1e-6

    def counters(self) -> dict[str, int]:
        """``accepted`` (states) and one count per rejection reason (:data:`REASONS`; see the module docstring).

        ``unsigned``, ``bad_signature``, ``replayed``, ``wrong_source`` and ``other`` count MAVLink messages (a
        state is two); ``accepted``, ``stale`` and ``implausible`` count complete states. A state waiting for its
        stream's confirmation is counted once that comes (accepted) or does not (implausible, or stale when a
        newer state was accepted meanwhile).
        """
        return dict(self._counts)

    def close(self) -> None:
        """Close the socket."""
        self._conn.close()

    def __enter__(self) -> LinkEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "FLAG_DOCK_Q",
    "FLAG_LATCH_ARMED",
    "FLAG_LATCH_OPEN",
    "FLAG_PEER_LINK_UP",
    "REASONS",
    "LinkEndpoint",
    "LinkState",
    "decode_state",
    "encode_state",
    "signing_timestamp",
    "utc_clock_us",
]
