"""Link security under attack: forged and faulty packets among genuine 20 Hz traffic through the radio relay; JSON.

On loopback, in one process: the carrier's and the child's :class:`~skydock.deploy.link.LinkEndpoint`
send their states at 20 Hz through a :class:`~skydock.deploy.radio.RadioRelay` (``--latency-s``,
``--loss``) whose :class:`~skydock.deploy.radio.InjectionPlan` sends, towards the child,
``--per-kind`` datagrams of each kind (unsigned, wrong key, replayed genuine datagram, stale, position
jump, speed beyond the limit; each one state, that is two MAVLink messages) at ``--rate-hz`` each,
interleaved with the genuine traffic. Reported: what was injected; how many forged states the child
accepted, per kind (forged states carry a marker attempt number; a replay accepted would repeat a
genuine time; target 0); how many genuine states it accepted of those the relay forwarded; the child's
counters and the counts the injection implies; the child's verify time per datagram (µs, parse +
signature + acceptance rules, by outcome) during the run and, isolated from the relay thread, over
prepared datagrams. The machine's 1-minute load average is recorded: the times are wall-clock and
grow on a shared machine.

    .venv/bin/python benchmarks/bench_link_security.py [--per-kind 1000 --rate-hz 150 --latency-s 0.02]
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from skydock.autonomy.mission import Phase
from skydock.bench import machine_info
from skydock.deploy.link import LinkEndpoint, LinkState, encode_state, signing_timestamp, utc_clock_us
from skydock.deploy.link_config import LinkConfig
from skydock.deploy.px4 import CARRIER_INSTANCE, CHILD_INSTANCE, COMPANION_COMPONENT, sysid
from skydock.deploy.radio import KINDS, InjectionPlan, RadioRelay

CARRIER, CHILD = sysid(CARRIER_INSTANCE), sysid(CHILD_INSTANCE)
GENUINE_ATTEMPT, MARK = 1, 1000  # forged states carry MARK + KINDS.index(kind)
RATE_HZ = 20.0
OUTCOME_OF = {  # the counter a datagram of each outcome moves
    "accepted": "genuine",
    "unsigned": "unsigned",
    "bad_signature": "wrong_key",
    "replayed": "replay",
    "stale": "stale",
    "implausible": "jump/speed",
}


def _us(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs) * 1e6
    return {
        "n": len(xs),
        "median": round(float(np.median(a)), 1),
        "p99": round(float(np.percentile(a, 99)), 1),
        "mean": round(float(a.mean()), 1),
    }


def _timed(ep: LinkEndpoint, times: dict[str, list[float]]) -> None:
    """Wrap ``ep.handle_datagram`` to time each datagram and file it under the counter it moved."""
    inner = ep.handle_datagram

    def handle(data: bytes) -> None:
        before = ep.counters()
        t0 = time.perf_counter()
        inner(data)
        dt = time.perf_counter() - t0
        after = ep.counters()
        moved = [k for k in after if after[k] != before[k]]
        times.setdefault(OUTCOME_OF.get(moved[0], moved[0]) if len(moved) == 1 else "mixed", []).append(dt)

    ep.handle_datagram = handle  # type: ignore[method-assign]


def _state(t_us: int, t_s: float, sign: float) -> LinkState:
    """A vehicle circling slowly (r = 5 m, 0.5 m/s), 20 m up: the genuine traffic."""
    w = 0.1
    p = [sign * 5.0 * np.cos(w * t_s), 5.0 * np.sin(w * t_s), 20.0]
    v = [-sign * 0.5 * np.sin(w * t_s), 0.5 * np.cos(w * t_s), 0.0]
    return LinkState(t_us, p, v, int(Phase.TERMINAL), attempt=GENUINE_ATTEMPT)


def live(args: argparse.Namespace, key: bytes, cfg: LinkConfig) -> dict[str, Any]:
    plan = InjectionPlan(
        key,
        dict.fromkeys(KINDS, float(args.rate_hz)),
        toward=("child",),
        start_s=1.0,
        limit=int(args.per_kind),
        attempt=MARK,
    )
    accepted: list[LinkState] = []
    times: dict[str, list[float]] = {}
    with RadioRelay(latency_s=args.latency_s, loss=args.loss, seed=args.seed, inject=plan) as r:
        carrier = LinkEndpoint(f"udpout:127.0.0.1:{r.carrier_port}", key, CARRIER, CHILD, cfg, utc_clock_us)
        child = LinkEndpoint(
            f"udpout:127.0.0.1:{r.child_port}", key, CHILD, CARRIER, cfg, utc_clock_us, on_accept=accepted.append
        )
        _timed(child, times)
        sent_t: set[int] = set()
        t0 = time.monotonic()
        k, done_at = 0, None
        while done_at is None or time.monotonic() < done_at:
            t = time.monotonic() - t0
            now = utc_clock_us()
            s = _state(now, t, 1.0)
            carrier.send(s)
            sent_t.add(s.t_us)
            child.send(_state(now, t, -1.0))
            k += 1
            while time.monotonic() < t0 + k / RATE_HZ:
                child.poll()
                carrier.poll()
                time.sleep(0.0005)
            if done_at is None and min(r.stats()["injected"]["child"].values()) >= args.per_kind:
                done_at = time.monotonic() + 0.5  # let the last ones through
            if time.monotonic() - t0 > 600:
                raise SystemExit("bench_link_security: the injection did not finish in 600 s")
        wall_s = time.monotonic() - t0
        stats = r.stats()
        child.poll()
        counters = child.counters()
        carrier.close()
        child.close()
    inj = stats["injected"]["child"]
    forged = {kind: sum(1 for s in accepted if s.attempt == MARK + i) for i, kind in enumerate(KINDS)}
    genuine_t = [s.t_us for s in accepted if s.attempt == GENUINE_ATTEMPT]
    forged["replay"] = len(genuine_t) - len(set(genuine_t)) + sum(1 for t in genuine_t if t not in sent_t)
    expected = {
        "unsigned": 2 * inj["unsigned"],
        "bad_signature": 2 * inj["wrong_key"],
        "replayed": 2 * inj["replay"],
        "stale": inj["stale"],
        "implausible": inj["jump"] + inj["speed"],
        "wrong_source": 0,
        "other": 0,
    }
    return {
        "wall_s": round(wall_s, 2),
        "injected": inj,
        "injected_accepted": forged,
        "injected_accepted_total": sum(forged.values()),
        "genuine": {
            "sent_by_carrier": len(sent_t),
            "forwarded_by_relay": stats["carrier_to_child"]["forwarded"],
            "accepted_by_child": len(set(genuine_t)),
        },
        "counters_child": counters,
        "counters_expected_from_injection": expected,
        "counters_match": all(counters[k] == v for k, v in expected.items()),
        # a forged jump that waited as a candidate (no fresh reference: the genuine states went stale in a stall)
        # is counted stale, not implausible, once a newer genuine state is accepted: the sum is what must match
        "signing_counters_match": all(counters[k] == expected[k] for k in ("unsigned", "bad_signature", "replayed")),
        "state_rejections_match": counters["stale"] + counters["implausible"]
        == expected["stale"] + expected["implausible"] + stats["carrier_to_child"]["forwarded"] - len(set(genuine_t)),
        "relay": {d: stats[d] for d in ("carrier_to_child", "child_to_carrier")},
        "verify_us_per_datagram_live": {k: _us(v) for k, v in sorted(times.items())},
    }


def isolated(key: bytes, cfg: LinkConfig, n: int) -> dict[str, Any]:
    """Verify time per datagram of each kind fed straight to ``handle_datagram`` (no sockets, no relay thread)."""
    clock_us = [utc_clock_us()]
    ep = LinkEndpoint("udpin:127.0.0.1:0", key, CHILD, CARRIER, cfg, lambda: clock_us[0])

    def mav(k: bytes | None, link_id: int = 0) -> Any:
        m = mavlink2.MAVLink(None, srcSystem=CARRIER, srcComponent=COMPANION_COMPONENT)
        if k is not None:
            m.signing.secret_key, m.signing.sign_outgoing, m.signing.link_id = k, True, link_id
            m.signing.timestamp = signing_timestamp(clock_us[0])
        return m

    genuine, unsigned, wrong, faulty = mav(key), mav(None), mav(secrets.token_bytes(32)), mav(key, 201)
    dt_us = 50_000
    t_start = clock_us[0]
    good = [encode_state(genuine, _state(t_start + i * dt_us, i * dt_us * 1e-6, 1.0)) for i in range(n + 1)]

    def at(i: int, **kw: Any) -> LinkState:  # 1 ms after the genuine state i
        s = _state(t_start + i * dt_us + 1000, (i * dt_us + 1000) * 1e-6, 1.0)
        return LinkState(kw.get("t_us", s.t_us), kw.get("p", s.p_W), kw.get("v", s.v_W), s.phase, attempt=MARK)

    makers: dict[str, Callable[[int], bytes]] = {
        "unsigned": lambda i: encode_state(unsigned, at(i)),
        "wrong_key": lambda i: encode_state(wrong, at(i)),
        "replay": lambda i: good[i],
        "stale": lambda i: encode_state(faulty, at(i, t_us=t_start + i * dt_us - 2_000_000)),
        "jump": lambda i: encode_state(faulty, at(i, p=at(i).p_W + np.array([5.0, 0.0, 0.0]))),
        "speed": lambda i: encode_state(faulty, at(i, v=[40.0, 0.0, 0.0])),
    }
    timings: dict[str, list[float]] = {k: [] for k in ("genuine", *KINDS)}
    for i in range(n):
        clock_us[0] = t_start + i * dt_us
        batch = [("genuine", good[i])] + [(kind, makers[kind](i)) for kind in KINDS]  # the replay: good[i] again
        for kind, data in batch:
            t0 = time.perf_counter()
            ep.handle_datagram(data)
            timings[kind].append(time.perf_counter() - t0)
    c = ep.counters()
    ep.close()
    out: dict[str, Any] = {k: _us(v) for k, v in timings.items()}
    out["counters"] = c
    out["accepted_is_genuine_only"] = c["accepted"] == n
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-kind", type=int, default=1000, help="injected datagrams of each kind (>= 1000)")
    ap.add_argument("--rate-hz", type=float, default=150.0, help="injection rate of each kind")
    ap.add_argument("--latency-s", type=float, default=0.02, help="the relay's one-way latency")
    ap.add_argument("--loss", type=float, default=0.0, help="the relay's loss probability")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--isolated", type=int, default=2000, help="datagrams of each kind in the isolated timing")
    args = ap.parse_args()
    key, cfg = secrets.token_bytes(32), LinkConfig()
    result = {
        "bench": "link_security",
        "machine": {**machine_info(), "load_avg_1m_before": round(os.getloadavg()[0], 2)},
        "settings": {
            "per_kind": args.per_kind,
            "rate_hz_per_kind": args.rate_hz,
            "genuine_rate_hz": RATE_HZ,
            "latency_s": args.latency_s,
            "loss": args.loss,
            "link": {k: getattr(cfg, k) for k in ("max_age_s", "max_speed_m_s", "max_jump_m", "max_accel_m_s2")},
        },
        "live": live(args, key, cfg),
        "verify_us_per_datagram_isolated": isolated(key, cfg, args.isolated),
        "note": "a datagram is one state = ODOMETRY + DEBUG_VECT (two signed MAVLink messages)",
    }
    result["machine"]["load_avg_1m_after"] = round(os.getloadavg()[0], 2)
    lv = result["live"]
    result["target_met"] = lv["injected_accepted_total"] == 0  # issue 13: no injected packet accepted
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
