"""A radio between the two companions on loopback: seeded loss, fixed latency, outages, and attacks.

:class:`RadioRelay` stands for the telemetry radio pair. It has a UDP port for each side
(``carrier_port``, ``child_port``); each companion points its link there (carrier:
``--peer udpout:127.0.0.1:<carrier_port>``, child: ``udpout:127.0.0.1:<child_port>``). The relay
learns a side's companion address from the first datagram on that side's port (later datagrams
from another address are counted as ``foreign`` and dropped) and forwards each datagram to the
other side: lost with probability ``loss`` (one seeded generator per direction), during an outage
window dropped, otherwise delivered ``latency_s`` after it arrived, in order. Times are seconds on
``clock_s``; a SITL in lockstep passes its simulated time, so an outage ``(10.0, 12.5)`` drops
everything sent from 10 s to 12.5 s of simulated time. Without ``clock_s`` the relay's clock is
``time.monotonic`` counted from :meth:`RadioRelay.start`.

:class:`InjectionPlan` makes the relay an attacker, or a faulty sender, next to a side: it sends
datagrams straight to that side's companion (from its own socket), at a rate per kind:

* ``unsigned``: a state in the genuine sender's name (system and component learned from the traffic),
  not signed; ``wrong_key``: the same, signed with another key;
* ``replay``: a genuine datagram delivered to that side earlier, re-sent byte-identical;
* ``stale``: a state signed with the true key whose time is ``stale_s`` in the past (even counts) or
  the future (odd counts) - a sender with a broken clock, or a store-and-forward delay;
* ``jump``: signed with the true key, the genuine state moved ``jump_m`` away (a faulty position);
* ``speed``: signed with the true key, the genuine state with ``speed_m_s`` added to its velocity.

Forged states start from the newest genuine state delivered to that side (moved to the injection
time at its velocity), so a side gets nothing injected before genuine traffic reaches it. The
faulty sender signs on its own signing link id (``faulty_link_id``): it is another stream, not a
replay of the genuine one. ``stats()["injected"]`` counts what was sent, per side and kind.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from skydock.deploy.link import LinkState, decode_state, encode_state, signing_timestamp, utc_clock_us

SIDES: tuple[str, ...] = ("carrier", "child")
KINDS: tuple[str, ...] = ("unsigned", "wrong_key", "replay", "stale", "jump", "speed")
_DIRECTIONS = {"carrier": "carrier_to_child", "child": "child_to_carrier"}  # keyed by the side that sent
_MAX_DATAGRAM = 65535
_CAPTURED = 64  # genuine datagrams kept per side for replays
_CATCH_UP_S = 0.05  # overdue injections sent at once after a stall (s of schedule)


@dataclass(frozen=True)
class InjectionPlan:
    """What the relay injects towards each side in ``toward``: ``rates_hz[kind]`` datagrams/s (kinds: :data:`KINDS`).

    ``key``: the pair's true key (the faulty-sender kinds ``stale``, ``jump``, ``speed`` sign with it);
    ``start_s``: the relay's time (``clock_s``) of the first injection; ``limit``:
    at most this many of each kind per side (None: no limit); ``attempt``: forged states carry attempt number
    ``attempt + KINDS.index(kind)`` (None: the genuine one; a marker tells an accepted forgery's kind); ``link_id``: the
    signing link id of the spoofed (unsigned / wrong-key) stream; ``faulty_link_id``: the faulty sender's;
    ``clock_us``: UTC µs for the forged states' times and signing timestamps.
    """

    key: bytes
    rates_hz: Mapping[str, float]
    toward: tuple[str, ...] = ("child",)
    start_s: float = 0.0
    limit: int | None = None
    jump_m: float = 5.0
    speed_m_s: float = 40.0
    stale_s: float = 2.0
    attempt: int | None = None
    link_id: int = 0
    faulty_link_id: int = 201
    clock_us: Callable[[], int] = field(default=utc_clock_us)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.rates_hz) - set(KINDS))
        if unknown:
            raise ValueError(f"InjectionPlan: unknown kinds {unknown} (kinds: {', '.join(KINDS)})")
        bad = [k for k, r in self.rates_hz.items() if not (math.isfinite(r) and r >= 0)]
        if bad:
            raise ValueError(f"InjectionPlan: rates of {bad} must be finite and >= 0 Hz")
        if not set(self.toward) <= set(SIDES):
            raise ValueError(f"InjectionPlan.toward {self.toward}: sides are {SIDES}")
        if len(self.key) != 32:
            raise ValueError("InjectionPlan.key must be the pair's 32-byte key")


class _Injector:
    """Builds and schedules the injected datagrams towards one side."""

    def __init__(self, plan: InjectionPlan, rng: np.random.Generator) -> None:
        self.plan, self.rng = plan, rng
        wrong = bytes(rng.bytes(32))
        while wrong == plan.key:  # pragma: no cover - 2**-256
            wrong = bytes(rng.bytes(32))
        self.wrong_key = wrong
        self.identity: tuple[int, int] | None = None
        self.mavs: dict[str, Any] = {}
        self.base: LinkState | None = None
        self.captured: deque[bytes] = deque(maxlen=_CAPTURED)
        self.next_s: dict[str, float] = {}
        self.counts = dict.fromkeys(KINDS, 0)

    def learn(self, data: bytes) -> None:
        """A genuine datagram delivered to this side: keep it for replays and its state as the forgeries' base."""
        self.captured.append(data)
        got = decode_state(data)
        if got is None:
            return
        sysid, compid, state = got
        if self.identity != (sysid, compid):
            self.identity, self.mavs = (sysid, compid), {}
        self.base = state

    def _mav(self, kind: str) -> Any:
        key = {"unsigned": None, "wrong_key": self.wrong_key}.get(kind, self.plan.key)
        name = kind if kind in ("unsigned", "wrong_key") else "faulty"
        mav = self.mavs.get(name)
        if mav is None:
            assert self.identity is not None
            mav = mavlink2.MAVLink(None, srcSystem=self.identity[0], srcComponent=self.identity[1])
            if key is not None:
                mav.signing.secret_key = key
                mav.signing.sign_outgoing = True
                mav.signing.link_id = self.plan.faulty_link_id if name == "faulty" else self.plan.link_id
            self.mavs[name] = mav
        if key is not None:
            mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp(self.plan.clock_us()))
        return mav

    def build(self, kind: str) -> bytes | None:
        """One datagram of ``kind``, or None while nothing genuine has been seen."""
        if self.base is None or self.identity is None:
            return None
        if kind == "replay":
            return self.captured[int(self.rng.integers(len(self.captured)))]
        p = self.plan
        now_us = int(p.clock_us())
        b = self.base
        dt = (now_us - b.t_us) * 1e-6
        pos, vel, t_us = b.p_W + b.v_W * dt, b.v_W.copy(), now_us
        if kind in ("unsigned", "wrong_key", "jump"):
            u = self.rng.normal(size=3)
            pos = pos + p.jump_m * u / max(float(np.linalg.norm(u)), 1e-9)
        elif kind == "speed":
            u = self.rng.normal(size=3)
            vel = vel + p.speed_m_s * u / max(float(np.linalg.norm(u)), 1e-9)
        elif kind == "stale":
            sign = -1 if self.counts["stale"] % 2 == 0 else 1
            t_us = now_us + sign * round(p.stale_s * 1e6)
            pos = b.p_W + b.v_W * ((t_us - b.t_us) * 1e-6)
        attempt = b.attempt if p.attempt is None else p.attempt + KINDS.index(kind)
        return encode_state(self._mav(kind), LinkState(t_us, pos, vel, b.phase, b.flags, attempt, b.q_W_B))

    def due(self, t_s: float) -> list[str]:
        """The kinds due at ``t_s`` (the relay's time, s), one entry per datagram to send."""
        p, out = self.plan, list[str]()
        if t_s < p.start_s:
            return out
        for kind, rate in p.rates_hz.items():
            if rate <= 0 or (p.limit is not None and self.counts[kind] >= p.limit):
                continue
            nxt = max(self.next_s.setdefault(kind, t_s), t_s - _CATCH_UP_S)  # a stalled relay: a short burst only
            while nxt <= t_s and (p.limit is None or self.counts[kind] + out.count(kind) < p.limit):
                out.append(kind)
                nxt += 1.0 / rate
            self.next_s[kind] = nxt
        return out


class RadioRelay:
    """Two UDP ports joined by a lossy, delayed radio with outages, and optional injection (module docstring).

    ``loss``: probability [0, 1] a datagram is lost; ``latency_s``: fixed one-way delay (s); ``outages``:
    ``(start_s, end_s)`` windows on ``clock_s`` (s; default clock: since :meth:`start`) in which every datagram is
    dropped; ``seed``: the loss draws and the injector's choices.
    """

    def __init__(
        self,
        carrier_side: tuple[str, int] = ("127.0.0.1", 0),
        child_side: tuple[str, int] = ("127.0.0.1", 0),
        *,
        loss: float = 0.0,
        latency_s: float = 0.0,
        outages: Sequence[tuple[float, float]] = (),
        clock_s: Callable[[], float] | None = None,
        seed: int = 0,
        inject: InjectionPlan | None = None,
    ) -> None:
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"loss = {loss} is outside [0, 1]")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ValueError(f"latency_s = {latency_s} must be >= 0")
        self.outages = [(float(a), float(b)) for a, b in outages]
        if any(not b > a for a, b in self.outages):
            raise ValueError(f"outages {self.outages}: each window is (start_s, end_s) with end_s > start_s")
        self.loss, self.latency_s = float(loss), float(latency_s)
        self._clock = clock_s
        self.plan = inject
        seeds = np.random.SeedSequence(seed).spawn(2 + len(SIDES))
        self._loss_rng = {side: np.random.default_rng(s) for side, s in zip(SIDES, seeds)}
        self._socks: dict[str, socket.socket] = {}
        for side, addr in (("carrier", carrier_side), ("child", child_side)):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(addr)
            s.setblocking(False)
            self._socks[side] = s
        self._inject_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._inject_sock.bind((carrier_side[0], 0))
        self._inject_sock.setblocking(False)
        self._injectors: dict[str, _Injector] = {}
        if inject is not None:
            for side, seq in zip(SIDES, seeds[2:]):
                if side in inject.toward:
                    self._injectors[side] = _Injector(inject, np.random.default_rng(seq))
        self._peer: dict[str, tuple[str, int] | None] = dict.fromkeys(SIDES)
        self._queue: deque[tuple[float, str, bytes]] = deque()  # (due_s, destination side, datagram)
        names = ("received", "forwarded", "lost", "outage", "no_peer", "foreign")
        self._stats = {d: dict.fromkeys(names, 0) for d in _DIRECTIONS.values()}
        self._skipped = 0
        self._t0: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def carrier_port(self) -> int:
        """The UDP port the carrier's companion sends to."""
        return int(self._socks["carrier"].getsockname()[1])

    @property
    def child_port(self) -> int:
        """The UDP port the child's companion sends to."""
        return int(self._socks["child"].getsockname()[1])

    def clock_s(self) -> float:
        """The relay's time (s): ``clock_s()``, or by default ``time.monotonic`` since :meth:`start` (0 before)."""
        if self._clock is not None:
            return float(self._clock())
        return 0.0 if self._t0 is None else time.monotonic() - self._t0

    def in_outage(self, t_s: float) -> bool:
        """Whether ``t_s`` (the relay's time, s) is inside an outage window."""
        return any(a <= t_s < b for a, b in self.outages)

    # ------------------------------------------------------------------ the thread

    def start(self) -> RadioRelay:
        """Start forwarding (a daemon thread); the default clock counts from now."""
        if self._thread is not None:
            raise RuntimeError("RadioRelay already started")
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="skydock-radio-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the sockets (what is still in flight is dropped)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for s in (*self._socks.values(), self._inject_sock):
            s.close()

    def __enter__(self) -> RadioRelay:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        socks = list(self._socks.values())
        side_of = {s: side for side, s in self._socks.items()}
        while not self._stop.is_set():
            busy = bool(self._queue) or bool(self._injectors)
            try:
                ready, _, _ = select.select(socks, [], [], 0.001 if busy else 0.01)
            except (OSError, ValueError):  # closed under us by stop()
                return
            t = self.clock_s()
            for s in ready:
                self._drain(side_of[s], s, t)
            self._deliver(self.clock_s())
            for side, inj in self._injectors.items():
                for kind in inj.due(self.clock_s()):
                    self._inject(side, inj, kind)

    def _drain(self, side: str, s: socket.socket, t: float) -> None:
        st = self._stats[_DIRECTIONS[side]]
        while True:
            try:
                data, addr = s.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ECONNREFUSED left by an earlier send to a closed port
                continue
            if self._peer[side] is None:
                self._peer[side] = addr
            elif addr != self._peer[side]:
                st["foreign"] += 1
                continue
            st["received"] += 1
            if self.in_outage(t):
                st["outage"] += 1
            elif self.loss > 0.0 and self._loss_rng[side].random() < self.loss:
                st["lost"] += 1
            else:
                self._queue.append((t + self.latency_s, "child" if side == "carrier" else "carrier", data))

    def _deliver(self, t: float) -> None:
        while self._queue and self._queue[0][0] <= t:
            _, dest, data = self._queue.popleft()
            st = self._stats[_DIRECTIONS["carrier" if dest == "child" else "child"]]
            addr = self._peer[dest]
            if addr is None:
                st["no_peer"] += 1
                continue
            with contextlib.suppress(OSError):
                self._socks[dest].sendto(data, addr)
            st["forwarded"] += 1
            inj = self._injectors.get(dest)
            if inj is not None:
                inj.learn(data)

    def _inject(self, side: str, inj: _Injector, kind: str) -> None:
        addr = self._peer[side]
        data = inj.build(kind) if addr is not None else None
        if data is None or addr is None:
            self._skipped += 1
            return
        with contextlib.suppress(OSError):
            self._inject_sock.sendto(data, addr)
        inj.counts[kind] += 1

    def stats(self) -> dict[str, Any]:
        """Per direction (``carrier_to_child``, ``child_to_carrier``): datagrams received, forwarded, lost, dropped
        in an outage, with no known destination yet (``no_peer``), from a foreign address; ``injected``: per
        side, per kind; ``injection_skipped``: injections due before any genuine traffic reached the side.
        """
        out: dict[str, Any] = {d: dict(v) for d, v in self._stats.items()}
        out["injected"] = {side: dict(inj.counts) for side, inj in self._injectors.items()}
        out["injection_skipped"] = self._skipped
        return out


__all__ = ["KINDS", "SIDES", "InjectionPlan", "RadioRelay"]
