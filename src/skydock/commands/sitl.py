"""``skydock sitl``: the MuJoCo mission world as two PX4-like vehicles over MAVLink 2 (see ``docs/sitl.md``).

::

    skydock sitl --scenario near|translating [--lockstep] [--base-port 14540] [--trial K] [--seed S]
                 [--duration S] [--out DIR] [--force] [--camera-port P] [--radio-port P]

The carrier is PX4 SITL instance 0 (system 1; a companion or MAVSDK listens on udp
``base_port``), the child instance 1 (system 2, ``base_port + 1``). Runs until ``--duration``
simulated seconds (default ``mission.time_limit_s``), both vehicles landed and disarmed after
flying, or Ctrl-C / SIGTERM; then writes ``sitl.json``, the mission trace, one ULog per vehicle
and the resolved config into ``--out``.
"""

from __future__ import annotations

import argparse
import math
import signal
from pathlib import Path
from typing import Any

from skydock.cli import add_config_arguments
from skydock.commands.argtypes import config_int, config_int_from, float_in, int_in, output_dir
from skydock.errors import SkydockError


def _injection(args: argparse.Namespace, clock: Any) -> Any:
    """The relay's InjectionPlan from --radio-inject (None without); forged states carry the simulated UTC."""
    if args.radio_inject is None:
        return None
    from skydock.deploy.radio import KINDS, InjectionPlan

    kinds = [k.strip() for k in args.radio_inject.split(",") if k.strip()]
    unknown = sorted(set(kinds) - set(KINDS))
    if not kinds or unknown:
        raise SkydockError(f"--radio-inject {args.radio_inject!r}: kinds are {', '.join(KINDS)}")
    if args.radio_port is None:
        raise SkydockError("--radio-inject needs --radio-port (the relay injects)")
    if args.radio_key is not None:
        from skydock.deploy.keys import load_key

        key = load_key(args.radio_key)
    elif set(kinds) & {"stale", "jump", "speed"}:
        raise SkydockError("--radio-inject stale/jump/speed sign with the pair's key: give --radio-key FILE")
    else:
        key = bytes(range(32))  # unused: the spoofed kinds sign with a key of their own or not at all
    return InjectionPlan(key=key, rates_hz=dict.fromkeys(kinds, float(args.radio_inject_rate)), clock_us=clock)


class _SimUtc:
    """UTC µs of the simulation, set once the bridge exists (the forged states must look current)."""

    def __init__(self) -> None:
        self.bridge: Any = None

    def __call__(self) -> int:
        b = self.bridge
        return 0 if b is None else int(b.world.utc_start_us + round(b.world.t_s * 1e6))


def _sitl(args: argparse.Namespace) -> int:
    from skydock.config import load_config
    from skydock.deploy.sitl import SitlBridge, prepare_out_dir

    cfg = load_config(args.config, args.overrides)
    cfg.mission.scenario(args.scenario)
    out = prepare_out_dir(args.out, args.force)
    duration = float(args.duration) if args.duration is not None else float(cfg.mission.time_limit_s)
    sim_utc = _SimUtc()
    inject = _injection(args, sim_utc)
    bridge = SitlBridge(
        cfg,
        args.scenario,
        lockstep=args.lockstep,
        base_port=args.base_port,
        trial=args.trial,
        seed=args.seed,
        duration_s=duration,
        camera_port=args.camera_port,
        radio_port=args.radio_port,
        radio_inject=inject,
    )
    sim_utc.bridge = bridge
    previous: dict[int, Any] = {}

    def stop(signum: int, _frame: Any) -> None:
        bridge.stop_event.set()
        bridge.stats.end_reason = f"signal {signal.Signals(signum).name}"

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, stop)
    try:
        c, k = bridge.endpoints
        print(
            f"skydock sitl: {args.scenario} trial {args.trial} seed {args.seed}, "
            f"{'lockstep' if args.lockstep else 'real time'}; carrier sysid 1 udp {c.bind_port} -> {c.remote[1]}, "
            f"child sysid 2 udp {k.bind_port} -> {k.remote[1]}"
            + (f", camera tcp {bridge.camera.port}" if bridge.camera is not None else "")
            + (f", radio udp {bridge.radio.carrier_port}/{bridge.radio.child_port}" if bridge.radio is not None else "")
            # the trial's route (the mission plan the companions fly: companion --route-bearing-deg/--route-scale)
            + f"; route bearing {math.degrees(float(bridge.world.route_bearing_rad[0])):.9g} deg"
            f" scale {float(bridge.world.route_scale[0]):.9g}",
            flush=True,  # the start line says the sockets are bound (scripts wait for it)
        )
        bridge.run()
        summary = bridge.write_outputs(out)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        bridge.close()
    inv = summary.get("invariants", {})
    print(
        f"{summary['steps']} steps, {summary['sim_time_s']:.2f} s simulated in {summary['wall_s']:.2f} s wall "
        f"({summary['end_reason']}); invariants {'ok' if inv.get('ok', True) else 'BROKEN'}; wrote {out}"
    )
    if not inv.get("ok", True):
        raise SkydockError(
            f"{len(inv['violations'])} safety-invariant violation(s) (first: {inv['violations'][0]}); results in {out}"
        )
    return 0


def register(sub: Any) -> None:
    from skydock.mission.config import SCENARIOS

    p = sub.add_parser(
        "sitl",
        help="run the MuJoCo mission world as two PX4-like vehicles over MAVLink 2 (a SITL bridge for the "
        "companion, MAVSDK or pymavlink)",
    )
    add_config_arguments(p)
    p.add_argument("--scenario", choices=SCENARIOS, default="near", help="the mission scenario's start and conditions")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="advance a step only when every companion has answered the step's telemetry with a setpoint "
        "(or after deploy.sitl.lockstep_timeout_s); default: real time",
    )
    p.add_argument(
        "--base-port",
        type=int_in(1, 65535 - 41),
        default=14540,
        help="PX4 SITL's offboard port: instance i sends to base+i from base+40+i (default 14540)",
    )
    p.add_argument(
        "--trial",
        type=config_int_from("mission.trials", 0),
        default=0,
        metavar="K",
        help="the world's randomness (wind, gusts, wake, sensor noise) of mission trial K",
    )
    p.add_argument("--seed", type=config_int("evaluation.seed"), default=0, help="campaign seed (mission seed space)")
    p.add_argument(
        "--duration",
        type=float_in(0.0, 86400.0, lo_open=True),
        default=None,
        metavar="S",
        help="simulated seconds to run at most (default: mission.time_limit_s)",
    )
    p.add_argument("--out", type=output_dir, default=Path("runs/sitl"), help="run folder")
    p.add_argument("--force", action="store_true", help="replace the results of an earlier run in --out")
    p.add_argument(
        "--camera-port",
        type=int_in(1, 65535),
        default=None,
        metavar="P",
        help="stream the child's rendered downward camera on tcp 127.0.0.1:P",
    )
    p.add_argument(
        "--radio-port",
        type=int_in(1, 65534),
        default=None,
        metavar="P",
        help="relay the carrier-child radio: carrier side udp P, child side P+1 (loss, latency, outages: "
        "deploy.sitl.radio_*)",
    )
    p.add_argument(
        "--radio-inject",
        metavar="KINDS",
        default=None,
        help="the relay also sends bad carrier states to the child: comma list of unsigned, wrong_key, replay, "
        "stale, jump, speed (needs --radio-port and, for stale/jump/speed, --radio-key)",
    )
    p.add_argument(
        "--radio-inject-rate",
        type=float_in(0.0, 1000.0),
        default=20.0,
        metavar="HZ",
        help="datagrams per second of each injected kind (default 20)",
    )
    p.add_argument(
        "--radio-key", metavar="FILE", default=None, help="the pair's link key (the faulty-sender kinds sign with it)"
    )
    p.set_defaults(func=_sitl)
