"""The radio relay on loopback: forwarding, seeded loss, latency and outages on its clock, and fault injection."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from skydock.autonomy.mission import Phase
from skydock.deploy.link import LinkEndpoint, LinkState
from skydock.deploy.link_config import LinkConfig
from skydock.deploy.radio import KINDS, InjectionPlan, RadioRelay

KEY = bytes(range(7, 39))
CARRIER, CHILD = 1, 2
T0_US = 1_760_000_000_000_000


class SimClock:
    """Simulated seconds (the relay's clock_s) and the matching UTC µs (the links' clock_us)."""

    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s

    def utc_us(self) -> int:
        return T0_US + round(self.t_s * 1e6)


def until(pred: Callable[[], bool], step: Callable[[], object] = lambda: None, timeout_s: float = 3.0) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        step()
        if time.monotonic() > end:
            raise AssertionError("timed out")
        time.sleep(0.002)


@pytest.fixture
def udp() -> Iterator[Callable[[], socket.socket]]:
    """Plain loopback UDP sockets (closed after the test)."""
    made: list[socket.socket] = []

    def make() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def drain(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recv(65535))
        except BlockingIOError:
            return out


def test_forwards_both_ways_after_the_latency_on_its_clock(udp: Callable[[], socket.socket]) -> None:
    clock = SimClock()
    car, kid = udp(), udp()
    with RadioRelay(latency_s=0.1, clock_s=clock) as r:
        kid.sendto(b"hello carrier", ("127.0.0.1", r.child_port))  # the relay learns the child; no carrier yet
        until(lambda: r.stats()["child_to_carrier"]["no_peer"] == 1, lambda: setattr(clock, "t_s", clock.t_s + 0.01))
        car.sendto(b"state 1", ("127.0.0.1", r.carrier_port))
        until(lambda: r.stats()["carrier_to_child"]["received"] == 1)
        t_sent = clock.t_s
        time.sleep(0.05)
        assert drain(kid) == []  # simulated time has not moved: nothing delivered
        clock.t_s = t_sent + 0.099
        time.sleep(0.05)
        assert drain(kid) == []
        clock.t_s = t_sent + 0.1
        got: list[bytes] = []
        until(lambda: bool(got.extend(drain(kid)) or got))
        assert got == [b"state 1"]
        kid.sendto(b"state 2", ("127.0.0.1", r.child_port))
        until(lambda: r.stats()["child_to_carrier"]["received"] == 2)
        clock.t_s += 0.1
        until(lambda: bool(got.extend(drain(car)) or len(got) > 1))
        assert got[1:] == [b"state 2"]


def _lossy_run(udp: Callable[[], socket.socket], seed: int, n: int = 400) -> tuple[list[int], dict]:
    car, kid = udp(), udp()
    got: list[int] = []

    def read() -> None:  # keep the loopback buffers from overflowing
        got.extend(int.from_bytes(d, "little") for d in drain(kid))

    with RadioRelay(loss=0.3, seed=seed) as r:
        kid.sendto(b"x", ("127.0.0.1", r.child_port))
        until(lambda: r.stats()["child_to_carrier"]["received"] == 1)
        for i in range(n):
            car.sendto(i.to_bytes(4, "little"), ("127.0.0.1", r.carrier_port))
            if i % 20 == 19:
                until(lambda i=i: r.stats()["carrier_to_child"]["received"] == i + 1, read)
        until(lambda: sum(r.stats()["carrier_to_child"][k] for k in ("forwarded", "lost")) == n, read)
        until(lambda: len(got) == r.stats()["carrier_to_child"]["forwarded"], read)
        return got, r.stats()


def test_seeded_loss_is_independent_and_reproducible(udp: Callable[[], socket.socket]) -> None:
    got, st = _lossy_run(udp, seed=3)
    c2k = st["carrier_to_child"]
    assert c2k["forwarded"] + c2k["lost"] == c2k["received"] == 400
    assert len(got) == c2k["forwarded"] and got == sorted(got)  # in order, none duplicated
    assert 0.22 <= c2k["lost"] / 400 <= 0.38
    again, _ = _lossy_run(udp, seed=3)
    other, _ = _lossy_run(udp, seed=4)
    assert again == got and other != got


def test_foreign_sender_dropped(udp: Callable[[], socket.socket]) -> None:
    car, kid, stranger = udp(), udp(), udp()
    with RadioRelay() as r:
        kid.sendto(b"k", ("127.0.0.1", r.child_port))
        car.sendto(b"c", ("127.0.0.1", r.carrier_port))
        until(lambda: r.stats()["carrier_to_child"]["forwarded"] == 1)
        stranger.sendto(b"spoof", ("127.0.0.1", r.carrier_port))
        until(lambda: r.stats()["carrier_to_child"]["foreign"] == 1)
        time.sleep(0.02)
        assert drain(kid) == [b"c"]


def _state(clock: SimClock, x: float) -> LinkState:
    return LinkState(clock.utc_us(), np.array([x, 0.0, 10.0]), np.array([1.0, 0.0, 0.0]), int(Phase.RETURN))


def test_outage_on_the_sim_clock_and_the_link_age_grows() -> None:
    clock = SimClock()
    cfg = LinkConfig()
    with RadioRelay(outages=[(1.0, 2.0)], clock_s=clock) as r:
        carrier = LinkEndpoint(f"udpout:127.0.0.1:{r.carrier_port}", KEY, CARRIER, CHILD, cfg, clock.utc_us)
        child = LinkEndpoint(f"udpout:127.0.0.1:{r.child_port}", KEY, CHILD, CARRIER, cfg, clock.utc_us)
        child.send(_state(clock, 0.0))  # the relay learns the child's address
        until(lambda: r.stats()["child_to_carrier"]["received"] == 1)
        ages, accepted, delivered = [], [], 0
        for k in range(60):  # 3 s of 20 Hz lockstep
            clock.t_s = 0.05 * k
            carrier.send(_state(clock, clock.t_s))
            until(lambda k=k: r.stats()["carrier_to_child"]["received"] == k + 1)
            if not r.in_outage(clock.t_s):  # delivered: wait until the child has read it (two messages)
                delivered += 1
                until(lambda n=delivered: child.messages == 2 * n, child.poll)
            child.poll()
            accepted.append(child.counters()["accepted"])
            ages.append(child.age_s(clock.utc_us()))
        carrier.close()
        child.close()
        st = r.stats()["carrier_to_child"]
    in_window = [k for k in range(60) if 1.0 <= 0.05 * k < 2.0]
    assert st["outage"] == len(in_window) == 20 and st["forwarded"] == 40
    assert accepted[-1] == 40
    out_ages = [ages[k] for k in in_window]
    assert out_ages == pytest.approx([0.05 * (i + 1) for i in range(20)])  # grows through the outage
    assert out_ages[-1] > 1.0 - 1e-9  # beyond mission.link.timeout_s: the supervisor's link hold
    # the first states after it wait for the confirmation of the next ones (deploy.link.confirm_states = 3)
    assert ages[40:42] == pytest.approx([1.05, 1.10])
    assert ages[-1] == pytest.approx(0.0)  # back after it


def test_injected_attacks_and_faults_all_rejected_genuine_accepted() -> None:
    cfg = LinkConfig()
    plan = InjectionPlan(
        KEY, dict.fromkeys(KINDS, 200.0), toward=("child", "carrier"), start_s=0.5, limit=25, attempt=99
    )
    got: dict[str, list[LinkState]] = {"carrier": [], "child": []}
    with RadioRelay(latency_s=0.005, inject=plan, seed=1) as r:
        ends = {
            side: LinkEndpoint(
                f"udpout:127.0.0.1:{port}",
                KEY,
                own,
                peer,
                cfg,
                lambda: time.time_ns() // 1000,
                on_accept=got[side].append,
            )
            for side, port, own, peer in (
                ("carrier", r.carrier_port, CARRIER, CHILD),
                ("child", r.child_port, CHILD, CARRIER),
            )
        }
        sent = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5 or any(
            min(r.stats()["injected"][s].values()) < 25 for s in ("child", "carrier")
        ):
            t = time.monotonic() - t0
            for side, ep in ends.items():
                x = t if side == "carrier" else -t
                ep.send(
                    LinkState(
                        time.time_ns() // 1000,
                        [x, 0.0, 10.0],
                        [1.0 if side == "carrier" else -1.0, 0, 0],
                        int(Phase.TERMINAL),
                        attempt=1,
                    )
                )
            sent += 1
            t_next = t0 + 0.05 * sent
            while time.monotonic() < t_next:
                for ep in ends.values():
                    ep.poll()
                time.sleep(0.002)
            assert time.monotonic() - t0 < 10.0
        time.sleep(0.05)
        for ep in ends.values():
            ep.poll()
        stats = r.stats()
    for side, ep in ends.items():
        n, c = stats["injected"][side], ep.counters()
        genuine = stats["child_to_carrier" if side == "carrier" else "carrier_to_child"]["forwarded"]
        assert all(n[k] == 25 for k in KINDS)
        # the signing rules count each forged message exactly (a state is two messages)
        assert c["unsigned"] == 2 * n["unsigned"] and c["bad_signature"] == 2 * n["wrong_key"]
        assert c["replayed"] == 2 * n["replay"] and c["wrong_source"] == c["other"] == 0
        # no forged state was ever accepted; every one is counted stale or implausible (a jump that waited as a
        # candidate while the link had no fresh reference is counted stale once a newer state is accepted)
        assert all(s.attempt == 1 for s in got[side])
        assert c["stale"] >= n["stale"] and c["stale"] + c["implausible"] >= n["stale"] + n["jump"] + n["speed"]
        waiting = 2 * (LinkConfig().confirm_states - 1)  # candidates of the two streams may still wait
        judged = c["accepted"] + c["stale"] + c["implausible"]
        assert genuine + n["stale"] + n["jump"] + n["speed"] - waiting <= judged <= genuine + 75
        assert len({s.t_us for s in got[side]}) == len(got[side]) == c["accepted"] >= 0.8 * genuine
        ep.close()


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="loss"):
        RadioRelay(loss=1.5)
    with pytest.raises(ValueError, match="end_s > start_s"):
        RadioRelay(outages=[(2.0, 1.0)])
    with pytest.raises(ValueError, match="unknown kinds"):
        InjectionPlan(KEY, {"flood": 1.0})
