"""``skydock companion``: the onboard node of one vehicle (see :mod:`skydock.deploy.companion`, docs/deploy.md)."""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

from skydock.errors import SkydockError

CONNECT_TIMEOUT_S = 10.0
UTC_WAIT_S = 3.0  # SYSTEM_TIME comes at 1 Hz; without it within this time the link runs on the host's clock


def _autopilot_url(text: str) -> str:
    """``--autopilot``: a pymavlink connection string (udpin:/udpout:/tcp:HOST:PORT or a serial device)."""
    t = text.strip()
    if t.startswith(("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")):
        host_port = t.split(":", 1)[1]
        host, _, port = host_port.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise argparse.ArgumentTypeError(f"{text!r} is not SCHEME:HOST:PORT (e.g. udpin:0.0.0.0:14541)")
        return t
    if t.startswith("/dev/"):
        return t
    raise argparse.ArgumentTypeError(
        f"{text!r}: give udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device /dev/...[,BAUD]"
    )


def _clock(autopilot: Any) -> Any:
    """UTC µs for the link: the autopilot's (SYSTEM_TIME), else the host's until the autopilot's is known."""

    def now_us() -> int:
        t = autopilot.utc_us()
        return t if t > 0 else int(time.time() * 1e6)

    return now_us


def _open(args: argparse.Namespace) -> tuple[Any, Any, Any, Any, Any]:
    """(cfg, autopilot, link, camera, policy) from the arguments; every problem is one error line."""
    from skydock.config import load_config
    from skydock.deploy import px4
    from skydock.deploy.autopilot import Autopilot

    cfg = load_config(args.config, list(args.overrides))
    if args.peer is not None and args.key is None:
        raise SkydockError("--peer needs --key FILE (the pair's link key: skydock keys new)")
    if args.peer is not None:
        from skydock.deploy.link import check_url

        check_url(args.peer)  # a malformed --peer is refused before any waiting
    key = None
    if args.key is not None:
        from skydock.deploy.keys import load_key

        key = load_key(args.key)
    camera = None
    if args.camera is not None:
        if args.role != "child":
            raise SkydockError("--camera: only the child's companion reads the camera")
        from skydock.deploy.camera_stream import open_camera, parse_camera_spec

        spec = parse_camera_spec(args.camera)  # a malformed spec fails before any socket opens
        camera = open_camera(spec, connect_timeout_s=args.connect_timeout)
    policy = None
    if args.role == "child":
        from skydock.controllers.onnx_policy import load_runtime_policy
        from skydock.controllers.policy import SHIPPED_POLICIES, shipped_policy_path
        from skydock.controllers.registry import CONTROLLER_NAMES, make_controller

        if args.policy in SHIPPED_POLICIES:
            policy = load_runtime_policy(shipped_policy_path(args.policy), args.runtime)
        elif args.policy in CONTROLLER_NAMES:  # a classical controller (pd with the shipped tuned gains)
            from skydock.commands.evaluate import resolve_pd_gains

            cfg = resolve_pd_gains(cfg, [args.policy], None)[0]
            policy = make_controller(args.policy, cfg)
        else:
            policy = load_runtime_policy(Path(args.policy), args.runtime)
    instance = px4.CARRIER_INSTANCE if args.role == "carrier" else px4.CHILD_INSTANCE
    if args.instance is not None:
        instance = args.instance
    m = cfg.mission
    autopilot = Autopilot(args.autopilot, instance, (m.origin_lat_deg, m.origin_lon_deg, m.origin_alt_m))
    # the link's clock (signing timestamps, staleness) is the autopilot's UTC: wait for its SYSTEM_TIME first
    if autopilot.wait_heartbeat(args.connect_timeout):
        autopilot.wait_utc(UTC_WAIT_S)
    link = None
    if args.peer is not None and key is not None:
        from skydock.deploy.link import LinkEndpoint

        peer_instance = px4.CHILD_INSTANCE if args.role == "carrier" else px4.CARRIER_INSTANCE
        link = LinkEndpoint(
            args.peer,
            key,
            px4.sysid(instance),
            px4.sysid(peer_instance),
            cfg.deploy.link,
            _clock(autopilot),
            link_id=instance,
        )
    return cfg, autopilot, link, camera, policy


def _check(args: argparse.Namespace, autopilot: Any, link: Any, camera: Any, policy: Any) -> int:
    """The preflight: one line per item, exit 0 when every item passes, else 2."""
    import numpy as np

    from skydock.deploy.px4 import MAV

    lines: list[tuple[bool, str, str]] = []
    hb = math.isfinite(autopilot.state.heartbeat_wall_s)  # _open waited for it
    lines.append((hb, "autopilot link", f"HEARTBEAT from system {autopilot.target_system}" if hb else "no HEARTBEAT"))
    deadline = time.monotonic() + (2.0 if hb else 0.0)
    while hb and time.monotonic() < deadline:
        autopilot.poll()
        if link is not None:
            link.poll()
        if autopilot.offset_W is not None and autopilot.state.attitude_ok:
            break
        time.sleep(0.02)
    st = autopilot.state
    mode_ok = hb and st.mode != "UNKNOWN"
    lines.append((mode_ok, "PX4 modes", f"custom mode {st.mode}, {'armed' if st.armed else 'disarmed'}"))
    pos_ok = autopilot.offset_W is not None and st.attitude_ok
    lines.append((pos_ok, "telemetry", "position, attitude and global position" if pos_ok else "streams missing"))
    gnss_ok = st.fix_type >= MAV.GPS_FIX_TYPE_RTK_FIXED
    lines.append((gnss_ok, "estimator / GNSS", f"fix type {st.fix_type} (6 = RTK fixed needed)"))
    down = args.role == "child"
    r_ok = st.range_down_ok if down else st.range_up_ok
    lines.append((bool(r_ok), "range sensor", f"{'downward' if down else 'upward'} DISTANCE_SENSOR"))
    if link is not None:
        got = _probe_link(args, autopilot, link)
        lines.append((got, "carrier-child link", f"accepted states from the peer: {'yes' if got else 'none'}"))
    if camera is not None:
        frame = camera.read(2.0)
        lines.append((frame is not None, "camera", "a frame" if frame is not None else "no frame within 2 s"))
    if policy is not None:
        a = np.asarray(policy.act(np.zeros((1, 12), dtype=np.float32)))
        lines.append((bool(np.all(np.isfinite(a))), "policy", f"{type(policy).__name__} gives a finite action"))
    for ok, item, detail in lines:
        print(f"{'ok  ' if ok else 'FAIL'} {item}: {detail}")
    return 0 if all(ok for ok, _, _ in lines) else 2


def _probe_link(args: argparse.Namespace, autopilot: Any, link: Any, timeout_s: float = 3.0) -> bool:
    """Send this vehicle's state (phase GROUND: the node is not flying) at 20 Hz so that a relay learns this
    end, and poll the link until a peer state is accepted or ``timeout_s`` passes."""
    import numpy as np

    from skydock.autonomy.mission import Phase
    from skydock.config import load_config
    from skydock.deploy.geometry import deck_centre_from_body, gear_from_body
    from skydock.deploy.link import LinkState

    cfg = load_config(args.config, list(args.overrides))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        autopilot.poll()
        st = autopilot.state
        p_body = autopilot.p_shared_W
        if np.all(np.isfinite(p_body)):
            ref = deck_centre_from_body if args.role == "carrier" else gear_from_body
            p, v = ref(p_body, st.R_W_B, cfg), np.nan_to_num(st.v_W)
            t_us = autopilot.utc_us()
            link.send(LinkState(t_us=t_us if t_us > 0 else int(time.time() * 1e6), p_W=p, v_W=v, phase=Phase.GROUND))
        link.poll()
        if link.latest() is not None:
            return True
        time.sleep(0.05)
    return False


def _companion(args: argparse.Namespace) -> int:
    from skydock.deploy.companion import Companion

    if args.out is not None:
        out = Path(args.out)
        if out.exists() and any(out.iterdir()) and not args.force:
            raise SkydockError(f"--out {out} exists and is not empty; use --force to overwrite")
    cfg, autopilot, link, camera, policy = _open(args)
    try:
        if args.check:
            return _check(args, autopilot, link, camera, policy)
        if not math.isfinite(autopilot.state.heartbeat_wall_s):
            raise SkydockError(f"--autopilot {args.autopilot}: no HEARTBEAT within {args.connect_timeout:g} s")
        node = Companion(
            args.role,
            cfg,
            autopilot,
            link,
            scenario=args.scenario,
            policy=policy,
            camera=camera,
            route_bearing_deg=args.route_bearing_deg,
            route_scale=args.route_scale,
        )
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        try:
            why = node.run(duration_s=args.duration, stop=stop)
        finally:
            node.close()
        summary = node.summary()
        if args.out is not None:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            node.write_summary(out / "companion.json")
        keys = ("role", "final_phase", "ticks", "setpoints", "stopped")
        print(json.dumps({k: summary[k] for k in keys if k in summary}))
        return 3 if why.startswith("autopilot") else 0  # the autopilot went away (silent or powered off)
    finally:
        for thing in (camera, link, autopilot):
            if thing is not None:
                thing.close()


def register(sub: Any) -> None:
    from skydock.cli import add_config_arguments
    from skydock.commands.argtypes import int_in

    p = sub.add_parser(
        "companion",
        help="the onboard node of one vehicle: autonomy against a PX4 autopilot over MAVLink 2",
        description="Run one vehicle's autonomy (mission supervisor in its role; the child also the terminal "
        "estimator, safety gate, policy and marker detector) against a PX4 autopilot: telemetry in, offboard "
        "setpoints and commands out; the other vehicle's state over the signed carrier-child link. "
        "See docs/deploy.md.",
    )
    p.add_argument("--role", choices=("child", "carrier"), required=True, help="which vehicle this node flies")
    p.add_argument(
        "--autopilot",
        required=True,
        type=_autopilot_url,
        metavar="URL",
        help="the autopilot's MAVLink link, e.g. udpin:0.0.0.0:14541 (PX4 SITL instance 1) or /dev/ttyAMA0,921600",
    )
    p.add_argument("--instance", type=int_in(0, 254), help="PX4 instance (sysid - 1; default carrier 0, child 1)")
    p.add_argument("--peer", metavar="URL", help="the carrier-child link, e.g. udpout:127.0.0.1:15700")
    p.add_argument("--key", metavar="FILE", help="the pair's link key (skydock keys new)")
    p.add_argument("--camera", metavar="SPEC", help="child camera: tcp://HOST:PORT (SITL), N, /dev/videoN or a video")
    p.add_argument(
        "--policy",
        default="ppo",
        help="terminal controller: a .npz/.onnx policy file, a shipped policy (ppo, ppo_long, bc) or pd / teacher",
    )
    p.add_argument("--runtime", choices=("auto", "onnx", "numpy"), default="auto", help="policy runtime")
    p.add_argument("--scenario", choices=("near", "translating"), default="near", help="mission scenario")
    p.add_argument("--route-bearing-deg", type=float, default=0.0, help="rotation of the sortie route, deg")
    p.add_argument("--route-scale", type=float, default=1.0, help="scale of the sortie route")
    p.add_argument("--duration", type=float, default=None, help="stop after this much autopilot time, s")
    p.add_argument(
        "--connect-timeout", type=float, default=CONNECT_TIMEOUT_S, help="wait this long for the autopilot, s"
    )
    p.add_argument("--check", action="store_true", help="preflight: one line per item, exit 0 (all ok) or 2")
    p.add_argument("--out", metavar="DIR", help="write companion.json here")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    add_config_arguments(p)
    p.set_defaults(func=_companion)


__all__ = ["register"]
