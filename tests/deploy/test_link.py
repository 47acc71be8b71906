"""The signed carrier-child link on loopback: what is accepted, what is rejected and how it is counted."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from skydock.autonomy.mission import Phase
from skydock.deploy.link import (
    FLAG_DOCK_Q,
    FLAG_LATCH_ARMED,
    REASONS,
    LinkEndpoint,
    LinkState,
    decode_state,
    encode_state,
    signing_timestamp,
)
from skydock.deploy.link_config import LinkConfig
from skydock.deploy.px4 import COMPANION_COMPONENT
from skydock.errors import SkydockError
from skydock.rotations import quat_from_yaw

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
CARRIER, CHILD = 1, 2
T0_US = 1_760_000_000_000_000  # a fixed UTC time (2025-10-09), µs


class Clock:
    """A settable UTC clock (µs)."""

    def __init__(self, t_us: int = T0_US) -> None:
        self.t_us = t_us

    def __call__(self) -> int:
        return self.t_us

    def advance(self, dt_s: float) -> None:
        self.t_us += round(dt_s * 1e6)


def wait_for(pred: Callable[[], bool], *polls: LinkEndpoint, timeout_s: float = 3.0) -> None:
    """Poll ``polls`` until ``pred()`` holds (loopback delivery is immediate but not synchronous)."""
    end = time.monotonic() + timeout_s
    while True:
        for ep in polls:
            ep.poll()
        if pred():
            return
        if time.monotonic() > end:
            raise AssertionError("timed out waiting on the link")
        time.sleep(0.002)


def total(ep: LinkEndpoint) -> int:
    return sum(ep.counters().values())


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def child(clock: Clock) -> Iterator[LinkEndpoint]:
    """The child's end, listening on a free loopback port, expecting the carrier."""
    ep = LinkEndpoint("udpin:127.0.0.1:0", KEY, CHILD, CARRIER, LinkConfig(), clock)
    yield ep
    ep.close()


@pytest.fixture
def carrier(child: LinkEndpoint, clock: Clock) -> Iterator[LinkEndpoint]:
    ep = LinkEndpoint(f"udpout:127.0.0.1:{child.local_address[1]}", KEY, CARRIER, CHILD, LinkConfig(), clock)
    yield ep
    ep.close()


@pytest.fixture
def attacker(child: LinkEndpoint) -> Iterator[Callable[[bytes], None]]:
    """Send raw datagrams to the child's port."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port = child.local_address[1]
    yield lambda data: s.sendto(data, ("127.0.0.1", port)) and None
    s.close()


P0, V0 = np.array([10.0, -4.0, 12.0]), np.array([1.0, 0.5, -0.2])


def state(t_us: int, p: tuple[float, float, float] | None = None, v=None, **kw: int) -> LinkState:
    """A state at ``t_us``; by default on the straight track through ``P0`` at ``T0_US`` with velocity ``V0``."""
    pos = P0 + V0 * (t_us - T0_US) * 1e-6 if p is None else np.array(p)
    return LinkState(t_us, pos, V0 if v is None else np.array(v), kw.pop("phase", int(Phase.RETURN)), **kw)


def forger(key: bytes | None, sysid: int = CARRIER, link_id: int = 0, t_us: int = T0_US) -> mavlink2.MAVLink:
    """A pymavlink MAVLink 2 sender in ``sysid``'s name, signing with ``key`` (None: unsigned)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=COMPANION_COMPONENT)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp(t_us)
    return mav


CONFIRM = LinkConfig().confirm_states  # 3


def establish(child: LinkEndpoint, send: Callable[[LinkState], None], clock: Clock) -> None:
    """CONFIRM states on the track 50 ms apart (confirming each other): all accepted; the clock at the last."""
    n = child.counters()["accepted"]
    for k in range(CONFIRM):
        if k:
            clock.advance(0.05)
        send(state(clock()))
    wait_for(lambda: child.counters()["accepted"] == n + CONFIRM, child)


def test_right_key_accepted_both_ways_in_the_shared_frame(
    carrier: LinkEndpoint, child: LinkEndpoint, clock: Clock
) -> None:
    for k in range(CONFIRM):
        if k:
            clock.advance(0.05)
        s = state(clock(), flags=FLAG_DOCK_Q | FLAG_LATCH_ARMED, attempt=2, phase=int(Phase.TERMINAL))
        carrier.send(s)
    wait_for(lambda: child.counters()["accepted"] == CONFIRM, child)
    got = child.latest()
    assert got is not None
    assert got.t_us == s.t_us and (got.phase, got.flags, got.attempt) == (int(Phase.TERMINAL), 3, 2)
    np.testing.assert_allclose(got.p_W, s.p_W, atol=1e-5)  # float32 on the wire
    np.testing.assert_allclose(got.v_W, s.v_W, atol=1e-6)
    # the child answers (udpin replies to the address it heard from)
    for _ in range(CONFIRM):
        clock.advance(0.05)
        child.send(state(clock(), p=(9.0, -4.0, 11.5), v=(0.0, 0.0, 0.0), phase=int(Phase.VERIFY)))
    wait_for(lambda: carrier.counters()["accepted"] == CONFIRM, carrier)
    assert carrier.latest() is not None and carrier.latest().phase == int(Phase.VERIFY)  # type: ignore[union-attr]
    assert {k: v for k, v in child.counters().items() if k != "accepted"} == dict.fromkeys(REASONS, 0)


def test_first_states_wait_for_their_streams_confirmation(
    child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    assert CONFIRM == 3
    genuine, faulty = forger(KEY), forger(KEY, link_id=9)  # a second signed stream of the peer (a faulty sender)
    seen: list[LinkState] = []
    child.on_accept = seen.append
    times = []
    for k in range(CONFIRM - 1):
        times.append(clock())
        attacker(encode_state(genuine, state(clock())))
        clock.advance(0.02)  # another stream's states, even on the track, do not confirm the genuine stream's
        attacker(encode_state(faulty, state(clock(), p=tuple(P0 + V0 * (clock() - T0_US) * 1e-6 + [k, 0.0, 0.0]))))
        clock.advance(0.03)
    wait_for(lambda: child.messages == 4 * (CONFIRM - 1), child)
    assert child.latest() is None and child.counters()["accepted"] == 0  # alone they are not yet believed
    times.append(clock())
    attacker(encode_state(genuine, state(clock())))  # the genuine stream's third agreeing state: all accepted
    wait_for(lambda: child.counters()["accepted"] == CONFIRM, child)
    assert [s.t_us for s in seen] == times
    assert child.counters()["stale"] == CONFIRM - 1  # the faulty candidates, older than the states now accepted
    # a contradicted chain: the stream's next state disagrees with the two before it
    clock.advance(5.0)
    for mav in (genuine, faulty):
        mav.signing.timestamp = signing_timestamp(clock())
    for p in ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (40.0, 0.0, 0.0)):
        attacker(encode_state(faulty, state(clock(), p=p, v=(0.0, 0.0, 0.0))))
        clock.advance(0.05)
    wait_for(lambda: child.counters()["implausible"] == 2, child)
    assert child.latest() is not None and child.latest().t_us == times[-1]  # type: ignore[union-attr]


def test_wire_format_odometry_ned_and_debug_vect_signed(clock: Clock) -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    with LinkEndpoint(f"udpout:127.0.0.1:{rx.getsockname()[1]}", KEY, CARRIER, CHILD, LinkConfig(), clock) as ep:
        ep.send(state(clock(), p=(1.0, 2.0, 3.0), v=(0.1, 0.2, 0.3), attempt=4))
        data = rx.recv(65535)
        north = np.asarray(quat_from_yaw(np.array(math.pi / 2)))  # nose north, level: PX4's yaw 0
        ep.send(LinkState(clock() + 1, np.zeros(3), np.zeros(3), int(Phase.RETURN), q_W_B=north))
        with_q = rx.recv(65535)
    rx.close()
    parser = mavlink2.MAVLink(None)
    parser.signing.secret_key = KEY  # verifies the signatures
    msgs = parser.parse_buffer(data)
    assert msgs is not None and [m.get_type() for m in msgs] == ["ODOMETRY", "DEBUG_VECT"]
    assert parser.signing.goodsig_count == 2
    odo, dbg = msgs
    assert odo.frame_id == odo.child_frame_id == mavlink2.MAV_FRAME_LOCAL_NED
    assert (odo.x, odo.y, odo.z) == pytest.approx((2.0, 1.0, -3.0))  # ENU (1, 2, 3) -> NED (2, 1, -3)
    assert (odo.vx, odo.vy, odo.vz) == pytest.approx((0.2, 0.1, -0.3))
    assert math.isnan(odo.q[0]) and odo.get_srcSystem() == CARRIER
    assert dbg.name == "SKD_STATE" and dbg.time_usec == odo.time_usec == clock()
    assert (dbg.x, dbg.y, dbg.z) == (float(Phase.RETURN), 0.0, 4.0)
    assert decode_state(data) is not None
    odo_q = mavlink2.MAVLink(None).parse_buffer(with_q)[0]  # type: ignore[index]
    np.testing.assert_allclose(odo_q.q, [1.0, 0.0, 0.0, 0.0], atol=1e-6)


def test_attitude_round_trip_and_a_non_unit_quaternion_rejected(
    child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    mav = forger(KEY)
    q = np.asarray(quat_from_yaw(np.array([0.7])))[0]  # body FLU -> world ENU, yawed 0.7 rad from east
    for _ in range(CONFIRM):
        attacker(encode_state(mav, LinkState(clock(), np.zeros(3), np.zeros(3), int(Phase.TERMINAL), q_W_B=q)))
        clock.advance(0.05)
    wait_for(lambda: child.counters()["accepted"] == CONFIRM, child)
    got = child.latest()
    assert got is not None and got.q_W_B is not None
    assert abs(float(np.dot(got.q_W_B, q))) == pytest.approx(1.0, abs=1e-6)
    odo = mavlink2.MAVLink_odometry_message(
        clock() + 50_000,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_LOCAL_NED,
        0,
        0,
        0,
        [2.0, 0, 0, 0],
        0,
        0,
        0,
        0,
        0,
        0,
        [math.nan] + [0.0] * 20,
        [math.nan] + [0.0] * 20,
    )
    dbg = mavlink2.MAVLink_debug_vect_message(b"SKD_STATE", clock() + 50_000, float(Phase.TERMINAL), 0.0, 0.0)
    attacker(odo.pack(mav) + dbg.pack(mav))
    wait_for(lambda: total(child) == CONFIRM + 1, child)
    assert child.counters()["implausible"] == 1 and child.latest() is got


def test_wrong_key_rejected_counted_and_never_latest(
    child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    attacker(encode_state(forger(OTHER_KEY), state(clock())))
    wait_for(lambda: total(child) == 2, child)
    assert child.counters()["bad_signature"] == 2 and child.counters()["accepted"] == 0
    assert child.latest() is None and math.isinf(child.age_s(clock()))


def test_unsigned_rejected_and_counted(child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock) -> None:
    attacker(encode_state(forger(None), state(clock())))
    wait_for(lambda: total(child) == 2, child)
    assert child.counters()["unsigned"] == 2 and child.latest() is None


def test_forged_future_timestamp_does_not_block_the_genuine_stream(
    carrier: LinkEndpoint, child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    # pymavlink records a stream's timestamp before it compares the signature; the link checks the signature first
    far = forger(OTHER_KEY, t_us=clock() + 3600 * 10**6)
    attacker(encode_state(far, state(clock())))
    wait_for(lambda: child.counters()["bad_signature"] == 2, child)
    establish(child, carrier.send, clock)
    assert child.counters()["replayed"] == 0


def test_replay_byte_identical_rejected(child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock) -> None:
    genuine = forger(KEY)
    establish(child, lambda st: attacker(encode_state(genuine, st)), clock)
    clock.advance(0.05)
    first = encode_state(genuine, state(clock()))
    attacker(first)
    wait_for(lambda: child.counters()["accepted"] == CONFIRM + 1, child)
    clock.advance(0.05)
    attacker(first)  # the same bytes again, well within max_age_s
    wait_for(lambda: child.counters()["replayed"] == 2, child)
    clock.advance(0.05)
    genuine.signing.timestamp = signing_timestamp(clock())
    attacker(encode_state(genuine, state(clock())))
    attacker(first)
    wait_for(lambda: child.counters()["replayed"] == 4 and child.counters()["accepted"] == CONFIRM + 2, child)
    assert child.latest() is not None and child.latest().t_us == clock()  # type: ignore[union-attr]


def test_new_stream_over_a_minute_behind_rejected_as_replayed(
    child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    old = forger(KEY, t_us=clock() - 61 * 10**6)  # a recording made 61 s ago, never seen by this receiver
    attacker(encode_state(old, state(clock() - 61 * 10**6)))
    wait_for(lambda: total(child) == 2, child)
    assert child.counters()["replayed"] == 2


def test_stale_and_future_states_rejected(child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock) -> None:
    mav = forger(KEY)
    max_age_us = round(LinkConfig().max_age_s * 1e6)
    for dt_us in (-max_age_us - 1000, max_age_us + 1000):
        attacker(encode_state(mav, state(clock() + dt_us)))
    wait_for(lambda: total(child) == 2, child)
    assert child.counters()["stale"] == 2 and child.latest() is None
    # within the age, accepted (confirming each other); then one not newer than the latest is stale too
    for dt_us in (-3000, -2000, -1000, -1500):
        attacker(encode_state(mav, state(clock() + dt_us)))
    wait_for(lambda: total(child) == 6, child)
    assert child.counters()["accepted"] == 3 and child.counters()["stale"] == 3
    assert child.latest() is not None and child.latest().t_us == clock() - 1000  # type: ignore[union-attr]


def test_implausible_rejected_and_never_the_reference(
    child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    mav = forger(KEY)
    establish(child, lambda st: attacker(encode_state(mav, st)), clock)
    ref = child.latest()
    assert ref is not None
    t = clock()
    on_track = [P0 + V0 * (t + dt - T0_US) * 1e-6 for dt in range(0, 100_001, 10_000)]
    bad = [
        state(t + 50_000, tuple(on_track[5] + [1.5, 0.0, 0.0])),  # a 1.5 m jump
        state(t + 60_000, tuple(on_track[6]), (16.0, 0.0, 0.0)),  # above 15 m/s
        state(t + 70_000, (math.nan, 0.0, 0.0)),
        state(t + 80_000, tuple(on_track[8]), (math.inf, 0.0, 0.0)),
        state(t + 90_000, phase=77),  # no such phase
    ]
    for s in bad:
        attacker(encode_state(mav, s))
    wait_for(lambda: total(child) == CONFIRM + 5, child)
    assert child.counters()["implausible"] == 5
    assert child.latest() is ref
    # the reference is still the last accepted state: one on its extrapolated path is accepted
    attacker(encode_state(mav, state(t + 100_000, tuple(on_track[10] + [0.3, 0.0, 0.0]))))
    wait_for(lambda: child.counters()["accepted"] == CONFIRM + 1, child)


def test_after_a_gap_the_link_reacquires_a_moved_vehicle(
    child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock
) -> None:
    mav = forger(KEY)
    establish(child, lambda st: attacker(encode_state(mav, st)), clock)
    clock.advance(2.0)  # an outage: 2 s later the vehicle is 3 m off the extrapolated track, now hovering
    mav.signing.timestamp = signing_timestamp(clock())
    p = P0 + V0 * (clock() - T0_US) * 1e-6 + [3.0, 0.0, 0.0]
    for k in range(CONFIRM):
        if k:
            clock.advance(0.05)
        attacker(encode_state(mav, state(clock(), tuple(p), (0.0, 0.0, 0.0))))
    wait_for(lambda: child.counters()["accepted"] == 2 * CONFIRM, child)
    assert child.latest() is not None and child.latest().t_us == clock()  # type: ignore[union-attr]


def test_wrong_source_and_other(child: LinkEndpoint, attacker: Callable[[bytes], None], clock: Clock) -> None:
    attacker(encode_state(forger(KEY, sysid=7), state(clock())))  # right key, another system
    wait_for(lambda: total(child) == 2, child)
    assert child.counters()["wrong_source"] == 2
    mav = forger(KEY)
    hb = mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    attacker(hb.pack(mav))  # signed by the peer, not a link message
    attacker(b"\x00garbage\xff" * 3)
    whole = encode_state(mav, state(clock()))
    attacker(whole[:-5])  # truncated: the second half is lost, the first is an unpaired half
    wait_for(lambda: child.counters()["other"] >= 3, child)
    assert child.counters()["accepted"] == 0 and child.latest() is None


def test_link_loss_age_grows(carrier: LinkEndpoint, child: LinkEndpoint, clock: Clock) -> None:
    assert math.isinf(child.age_s(clock()))
    establish(child, carrier.send, clock)
    ages = []
    for _ in range(3):
        clock.advance(0.4)
        ages.append(child.age_s(clock()))
    assert ages == pytest.approx([0.4, 0.8, 1.2])


@pytest.mark.parametrize(
    ("url", "words"),
    [
        ("tcp:127.0.0.1:5760", "expected udpin:HOST:PORT"),
        ("udpout:127.0.0.1", "expected udpin:HOST:PORT"),
        ("udpout:127.0.0.1:port", "is not a number"),
        ("udpout:127.0.0.1:0", "outside [1, 65535]"),
        ("udpin:127.0.0.1:70000", "outside [0, 65535]"),
        ("udpout:no-such-host.invalid:14550", "cannot be resolved"),
    ],
)
def test_bad_url_is_one_line(url: str, words: str, clock: Clock) -> None:
    with pytest.raises(SkydockError, match=None) as exc:
        LinkEndpoint(url, KEY, CARRIER, CHILD, LinkConfig(), clock)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_port_in_use_is_one_line(child: LinkEndpoint, clock: Clock) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(SkydockError, match="cannot open the socket"):
            LinkEndpoint(f"udpin:127.0.0.1:{s.getsockname()[1]}", KEY, CARRIER, CHILD, LinkConfig(), clock)
    finally:
        s.close()
