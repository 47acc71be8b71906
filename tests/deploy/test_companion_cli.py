"""``skydock companion`` on the command line: bad arguments are one error line and exit 2; ``--check``.

Everything runs in-process through :func:`skydock.cli.main` (stderr captured). The preflight tests
fly a :class:`~skydock.deploy.sitl.SitlBridge` on a thread (real-time clock at four times real
time, free loopback ports from :class:`~skydock.deploy.e2e.MissionPorts`); the companion connects
to it as it would to PX4 SITL.
"""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skydock import cli
from skydock.config import SkydockConfig, with_overrides
from skydock.deploy.e2e import MissionPorts
from skydock.deploy.keys import write_key
from skydock.deploy.sitl import SitlBridge


@pytest.fixture(autouse=True)
def keep_signal_handlers() -> Iterator[None]:
    """``skydock companion`` installs SIGINT / SIGTERM handlers in its process; restore pytest's."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run ``skydock argv``; assert exit 2 and exactly one ``skydock: error:`` line on stderr; return it."""
    rc, _, err = run(capsys, *argv)
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("skydock: error:"), err
    return lines[0]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def key(tmp_path: Path) -> Path:
    p = tmp_path / "link.key"
    write_key(p)
    return p


# ---------------------------------------------------------------------------------------------- bad arguments


def test_unreachable_autopilot(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"udpin:127.0.0.1:{free_udp_port()}"  # nobody sends there
    t0 = time.monotonic()
    line = fails(capsys, "companion", "--role", "carrier", "--autopilot", url, "--connect-timeout", "0.3")
    assert url in line and "no HEARTBEAT within 0.3 s" in line
    assert time.monotonic() - t0 < 10.0


def test_unreachable_autopilot_child_with_policy(capsys: pytest.CaptureFixture[str]) -> None:
    url = f"udpin:127.0.0.1:{free_udp_port()}"
    line = fails(capsys, "companion", "--role", "child", "--autopilot", url, "--connect-timeout", "0.2")
    assert "no HEARTBEAT" in line


@pytest.mark.parametrize(
    "url",
    ["foo", "udpin:127.0.0.1", "udpin:127.0.0.1:0", "udpin::14540", "udpout:127.0.0.1:70000", "udp:127.0.0.1:x", ""],
)
def test_malformed_autopilot_url(capsys: pytest.CaptureFixture[str], url: str) -> None:
    line = fails(capsys, "companion", "--role", "carrier", "--autopilot", url)
    assert "--autopilot" in line


def test_autopilot_host_that_does_not_resolve(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(capsys, "companion", "--role", "carrier", "--autopilot", "udpin:no-such-host.invalid:14540")
    assert "--autopilot udpin:no-such-host.invalid:14540: cannot open" in line


def test_serial_autopilot_that_does_not_exist(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(capsys, "companion", "--role", "carrier", "--autopilot", "/dev/skydock-no-such-tty,921600")
    assert "/dev/skydock-no-such-tty" in line


def test_missing_key_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = tmp_path / "nope.key"
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", "udpin:127.0.0.1:14540",
        "--peer", "udpout:127.0.0.1:15700", "--key", str(missing),
    )  # fmt: skip
    assert str(missing) in line and "does not exist" in line and "skydock keys new" in line


def test_key_file_with_open_permissions(capsys: pytest.CaptureFixture[str], key: Path) -> None:
    os.chmod(key, 0o644)
    line = fails(
        capsys, "companion", "--role", "child", "--autopilot", "udpin:127.0.0.1:14541",
        "--peer", "udpout:127.0.0.1:15701", "--key", str(key),
    )  # fmt: skip
    assert str(key) in line and "0644" in line and "chmod 600" in line


def test_key_file_that_is_not_a_key(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.key"
    bad.write_text("hello\n")
    os.chmod(bad, 0o600)
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", "udpin:127.0.0.1:14540",
        "--peer", "udpout:127.0.0.1:15700", "--key", str(bad),
    )  # fmt: skip
    assert str(bad) in line


def test_peer_without_key(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", "udpin:127.0.0.1:14540", "--peer",
        "udpout:127.0.0.1:15700",
    )  # fmt: skip
    assert "--peer needs --key" in line


@pytest.mark.parametrize("peer", ["udpout:127.0.0.1:x", "udpout:127.0.0.1", "tcp:127.0.0.1:5000"])
def test_malformed_peer_url(capsys: pytest.CaptureFixture[str], key: Path, peer: str) -> None:
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", f"udpin:127.0.0.1:{free_udp_port()}",
        "--peer", peer, "--key", str(key), "--connect-timeout", "0.2",
    )  # fmt: skip
    assert repr(peer) in line


def test_malformed_peer_url_is_refused_before_waiting(capsys: pytest.CaptureFixture[str], key: Path) -> None:
    t0 = time.monotonic()
    fails(
        capsys, "companion", "--role", "carrier", "--autopilot", f"udpin:127.0.0.1:{free_udp_port()}",
        "--peer", "udpout:127.0.0.1:x", "--key", str(key), "--connect-timeout", "3",
    )  # fmt: skip
    assert time.monotonic() - t0 < 1.5


@pytest.mark.parametrize("spec", ["xyz://host:1", "tcp://127.0.0.1", "tcp://:5000", "tcp://127.0.0.1:99999", ""])
def test_malformed_camera_spec(capsys: pytest.CaptureFixture[str], spec: str) -> None:
    t0 = time.monotonic()
    line = fails(capsys, "companion", "--role", "child", "--autopilot", "udpin:127.0.0.1:14541", "--camera", spec)
    assert "camera spec" in line
    assert time.monotonic() - t0 < 5.0  # refused before any socket is opened or waited on


def test_camera_with_carrier_role(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", "udpin:127.0.0.1:14540", "--camera",
        "tcp://127.0.0.1:14600",
    )  # fmt: skip
    assert "--camera" in line and "child" in line


def test_unknown_role(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(capsys, "companion", "--role", "tug", "--autopilot", "udpin:127.0.0.1:14540")
    assert "--role" in line and "tug" in line


@pytest.mark.parametrize(
    ("name", "content"),
    [("garbage.npz", b"not a zip file"), ("garbage.onnx", b"\x00\x01 not protobuf"), ("policy.txt", b"x")],
)
def test_policy_file_that_is_not_a_policy(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, name: str, content: bytes
) -> None:
    p = tmp_path / name
    p.write_bytes(content)
    line = fails(capsys, "companion", "--role", "child", "--autopilot", "udpin:127.0.0.1:14541", "--policy", str(p))
    assert str(p) in line


def test_npz_that_is_not_a_policy(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    p = tmp_path / "arrays.npz"
    np.savez(p, a=np.zeros(3))
    line = fails(capsys, "companion", "--role", "child", "--autopilot", "udpin:127.0.0.1:14541", "--policy", str(p))
    assert str(p) in line and "policy" in line


def test_missing_policy_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    p = tmp_path / "none.onnx"
    line = fails(capsys, "companion", "--role", "child", "--autopilot", "udpin:127.0.0.1:14541", "--policy", str(p))
    assert str(p) in line and "does not exist" in line


def test_out_not_empty_without_force(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "companion.json").write_text("{}")
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", "udpin:127.0.0.1:14540", "--out", str(tmp_path)
    )
    assert "--force" in line


def test_bad_config_override(capsys: pytest.CaptureFixture[str]) -> None:
    line = fails(
        capsys, "companion", "--role", "carrier", "--autopilot", "udpin:127.0.0.1:14540",
        "--set", "deploy.companion.autopilot_timeout_s=-1",
    )  # fmt: skip
    assert "deploy.companion.autopilot_timeout_s" in line


# ---------------------------------------------------------------------------------------------- --check


class RunningSitl:
    """A SITL bridge running on a thread (real-time clock, ``factor`` x real time) on free loopback ports."""

    def __init__(self, factor: float = 4.0, camera: bool = True, radio: bool = True) -> None:
        cfg = with_overrides(SkydockConfig(), {"deploy.sitl.realtime_factor": factor})
        self.ports = MissionPorts.allocate()
        self.bridge = SitlBridge(
            cfg,
            "near",
            base_port=self.ports.base,
            duration_s=600.0,
            camera_port=self.ports.camera if camera else None,
            radio_port=self.ports.radio if radio else None,
        )
        self.thread = threading.Thread(target=self.bridge.run, name="sitl", daemon=True)

    def url(self, instance: int) -> str:
        return f"udpin:127.0.0.1:{self.ports.base + instance}"

    def __enter__(self) -> RunningSitl:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bridge.stop_event.set()
        self.thread.join(timeout=10.0)
        self.bridge.close()


def check_lines(out: str) -> dict[str, tuple[bool, str]]:
    """``--check`` output: item -> (ok, detail); every line is ``ok   item: detail`` or ``FAIL item: detail``."""
    items: dict[str, tuple[bool, str]] = {}
    for line in out.strip().splitlines():
        assert line.startswith(("ok   ", "FAIL ")), line
        item, _, detail = line[5:].partition(": ")
        items[item] = (line.startswith("ok"), detail)
    return items


def test_check_all_pass_against_the_sitl(capsys: pytest.CaptureFixture[str]) -> None:
    with RunningSitl() as sitl:
        rc, out, err = run(
            capsys, "companion", "--role", "child", "--autopilot", sitl.url(1), "--check",
            "--camera", f"tcp://127.0.0.1:{sitl.ports.camera}", "--connect-timeout", "5",
        )  # fmt: skip
        assert rc == 0, out + err
        items = check_lines(out)
        assert list(items) == [
            "autopilot link", "PX4 modes", "telemetry", "estimator / GNSS", "range sensor", "camera", "policy",
        ]  # fmt: skip
        assert all(ok for ok, _ in items.values()), out
        assert items["autopilot link"][1] == "HEARTBEAT from system 2"
        assert "LOITER" in items["PX4 modes"][1] and "disarmed" in items["PX4 modes"][1]
        assert "fix type 6" in items["estimator / GNSS"][1]
        assert "downward" in items["range sensor"][1]
        # the carrier: its own system, the upward range sensor, no camera and no policy
        rc, out, _ = run(capsys, "companion", "--role", "carrier", "--autopilot", sitl.url(0), "--check")
        assert rc == 0, out
        items = check_lines(out)
        assert list(items) == ["autopilot link", "PX4 modes", "telemetry", "estimator / GNSS", "range sensor"]
        assert items["autopilot link"][1] == "HEARTBEAT from system 1" and "upward" in items["range sensor"][1]


def test_check_fails_without_a_camera_stream(capsys: pytest.CaptureFixture[str]) -> None:
    from skydock.deploy.camera_stream import CameraStreamServer

    with RunningSitl(camera=False, radio=False) as sitl, CameraStreamServer("127.0.0.1", 0) as silent:
        silent.start()  # accepts the connection, never publishes a frame
        rc, out, _ = run(
            capsys, "companion", "--role", "child", "--autopilot", sitl.url(1), "--check",
            "--camera", f"tcp://127.0.0.1:{silent.port}",
        )  # fmt: skip
    assert rc == 2
    items = check_lines(out)
    assert items["camera"] == (False, "no frame within 2 s")
    assert all(ok for name, (ok, _) in items.items() if name != "camera"), out


def test_check_fails_with_a_silent_peer(capsys: pytest.CaptureFixture[str], key: Path) -> None:
    with RunningSitl(camera=False) as sitl:
        rc, out, _ = run(
            capsys, "companion", "--role", "child", "--autopilot", sitl.url(1), "--check",
            "--peer", f"udpout:127.0.0.1:{sitl.ports.radio + 1}", "--key", str(key),
        )  # fmt: skip
    assert rc == 2
    items = check_lines(out)
    assert items["carrier-child link"] == (False, "accepted states from the peer: none")
    assert "camera" not in items
    assert all(ok for name, (ok, _) in items.items() if name != "carrier-child link"), out


def test_check_without_an_autopilot(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(
        capsys, "companion", "--role", "carrier", "--autopilot", f"udpin:127.0.0.1:{free_udp_port()}", "--check",
        "--connect-timeout", "0.2",
    )  # fmt: skip
    assert rc == 2
    items = check_lines(out)
    assert items["autopilot link"] == (False, "no HEARTBEAT")
    assert not any(ok for ok, _ in items.values())


def _carrier_node(sitl: RunningSitl, key: Path) -> Any:
    """The carrier's companion flying on a thread (its link sends the states the child's check waits for)."""
    from skydock.commands.companion import _clock
    from skydock.deploy import px4
    from skydock.deploy.autopilot import Autopilot
    from skydock.deploy.companion import Companion
    from skydock.deploy.keys import load_key
    from skydock.deploy.link import LinkEndpoint

    cfg = sitl.bridge.cfg
    m = cfg.mission
    ap = Autopilot(sitl.url(0), 0, (m.origin_lat_deg, m.origin_lon_deg, m.origin_alt_m))
    link = LinkEndpoint(
        f"udpout:127.0.0.1:{sitl.ports.radio}", load_key(key), px4.sysid(0), px4.sysid(1), cfg.deploy.link,
        _clock(ap), link_id=0,
    )  # fmt: skip
    return Companion("carrier", cfg, ap, link)


def test_check_link_passes_with_the_carrier_flying(capsys: pytest.CaptureFixture[str], key: Path) -> None:
    with RunningSitl(camera=False) as sitl:
        node = _carrier_node(sitl, key)
        stop = threading.Event()
        th = threading.Thread(target=node.run, kwargs={"stop": stop}, daemon=True)
        th.start()
        try:
            deadline = time.monotonic() + 10.0
            while node.link.sent < 40 and time.monotonic() < deadline:  # 2 s of simulated time of states
                time.sleep(0.02)
            assert node.link.sent >= 40
            rc, out, _ = run(
                capsys, "companion", "--role", "child", "--autopilot", sitl.url(1), "--check",
                "--peer", f"udpout:127.0.0.1:{sitl.ports.radio + 1}", "--key", str(key),
            )  # fmt: skip
        finally:
            stop.set()
            th.join(timeout=5.0)
            node.ap.close()
            node.link.close()
    items = check_lines(out)
    assert items["carrier-child link"] == (True, "accepted states from the peer: yes"), out
    assert rc == 0, out
