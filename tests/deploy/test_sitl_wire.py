"""What the SITL bridge puts on the wire, and its fast paths: one datagram per vehicle and step (parsed by
pymavlink's ``udpin`` connection message by message and by a raw parser), the datagram cap, the end-of-run
POWEROFF heartbeat, the geodetic and attitude conversions against pymap3d / :mod:`skydock.rotations`, and the
camera rendered only for a connected client at its rate."""

from __future__ import annotations

import itertools
import socket
import time
from typing import Any

import numpy as np
import pymap3d
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.deploy.px4 import MAV
from skydock.deploy.sitl import MAX_DATAGRAM_BYTES, EnuToGeodetic, SitlBridge, quat_frd_ned
from skydock.rotations import quat_flu_enu_to_frd_ned

from .test_sitl import Rig, free_base_port


@pytest.fixture(scope="module")
def cfg() -> SkydockConfig:
    return SkydockConfig()


class RawClient:
    """A plain UDP socket on a vehicle's offboard port: the datagrams as sent, parsed by pymavlink's parser."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.parser = MAV.MAVLink(None)

    def datagrams(self) -> list[list[Any]]:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return out
            out.append(self.parser.parse_buffer(data) or [])
            assert len(data) <= MAX_DATAGRAM_BYTES

    def close(self) -> None:
        self.sock.close()


def test_one_datagram_per_vehicle_and_step_ending_with_local_position(cfg: SkydockConfig) -> None:
    base = free_base_port()
    bridge = SitlBridge(cfg, "near", base_port=base)
    raw = [RawClient(base), RawClient(base + 1)]
    try:
        bridge.start()
        for _ in range(40):
            bridge.step()
        time.sleep(0.05)
        for i, c in enumerate(raw):
            grams = c.datagrams()
            assert len(grams) == 41  # t = 0 and 40 steps
            for k, msgs in enumerate(grams):
                types = [m.get_type() for m in msgs]
                assert types[-1] == "LOCAL_POSITION_NED" and msgs[-1].time_boot_ms == 50 * k
                assert types.count("ATTITUDE_QUATERNION") == 1 and types.count("GLOBAL_POSITION_INT") == 1
                assert ("HEARTBEAT" in types) == (k % 20 == 0) and ("GPS_RAW_INT" in types) == (k % 2 == 0)
                assert all(m.get_srcSystem() == i + 1 for m in msgs)
            ep = bridge.endpoints[i]
            assert ep.datagrams == 41 and ep.sent == sum(len(g) for g in grams) and ep.send_errors == 0
    finally:
        for c in raw:
            c.close()
        bridge.close()


def test_pymavlink_udpin_reads_every_message_of_a_batched_datagram(cfg: SkydockConfig) -> None:
    r = Rig(cfg)
    try:
        r.start()
        r.steps(40)  # Rig.steps drains each client with recv_match after every step
        for c in r.clients:
            lp = c.of("LOCAL_POSITION_NED")
            assert [m.time_boot_ms for m in lp] == [50 * k for k in range(41)]
            assert len(c.of("ATTITUDE_QUATERNION")) == 41 and len(c.of("DISTANCE_SENSOR")) == 41
            assert len(c.of("GPS_RAW_INT")) == 21 and len(c.of("HEARTBEAT")) == 3
            # pymavlink's sequence numbers show nothing was lost between the messages of a datagram
            seqs = [m.get_seq() for m in c.all]
            assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
    finally:
        r.close()


def test_a_batch_beyond_the_cap_is_split_at_message_boundaries(cfg: SkydockConfig) -> None:
    base = free_base_port()
    bridge = SitlBridge(cfg, "near", base_port=base)
    raw = RawClient(base)
    try:
        bridge.start()
        raw.datagrams()
        texts = [f"message {k:02d} " + "x" * 38 for k in range(40)]  # 40 STATUSTEXTs of 68 bytes each
        bridge.vehicles[0].statustexts.extend((MAV.MAV_SEVERITY_INFO, t) for t in texts)
        bridge.step()
        time.sleep(0.05)
        grams = raw.datagrams()
        assert len(grams) >= 2  # 40 x 68 bytes + the streams do not fit one datagram
        msgs = [m for g in grams for m in g]
        got = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
        assert got == [t[:50] for t in texts]  # in order, none lost
        assert msgs[-1].get_type() == "LOCAL_POSITION_NED"
        assert bridge.endpoints[0].datagrams == 1 + len(grams)
    finally:
        raw.close()
        bridge.close()


def test_run_ends_with_a_poweroff_heartbeat(cfg: SkydockConfig) -> None:
    r = Rig(with_overrides(cfg, {"deploy.sitl.realtime_factor": 10.0}), duration_s=0.5)
    try:
        r.start()
        r.bridge.run()
        time.sleep(0.05)
        for c in r.clients:
            c.drain()
            hb = c.of("HEARTBEAT")
            assert [m.system_status for m in hb] == [MAV.MAV_STATE_STANDBY, MAV.MAV_STATE_POWEROFF]
        r.bridge.power_off()  # once only
        time.sleep(0.05)
        assert all(not c.drain() for c in r.clients)
    finally:
        r.close()


def test_geodetic_fix_equals_pymap3d() -> None:
    origin = (47.397742, 8.545594, 488.0)
    conv = EnuToGeodetic(*origin)
    rng = np.random.default_rng(3)
    p = rng.uniform([-3000.0, -3000.0, -50.0], [3000.0, 3000.0, 800.0], size=(5000, 3))
    ref = np.array(pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], *origin)).T
    got = np.array([conv(*x) for x in p.tolist()])
    assert np.abs(got[:, :2] - ref[:, :2]).max() < 1e-12  # deg
    assert np.abs(got[:, 2] - ref[:, 2]).max() < 1e-7  # m
    # what goes on the wire (degE7, mm) is the same
    assert np.array_equal(np.round(got[:, :2] * 1e7), np.round(ref[:, :2] * 1e7))
    assert np.array_equal(np.round(got[:, 2] * 1e3), np.round(ref[:, 2] * 1e3))
    # the polar axis (pymap3d's special case) is pymap3d's own answer
    pole = EnuToGeodetic(90.0, 0.0, 0.0)
    assert pole(0.0, 0.0, 10.0) == pytest.approx(tuple(float(x) for x in pymap3d.enu2geodetic(0, 0, 10, 90, 0, 0)))


def test_attitude_conversion_equals_rotations() -> None:
    q = np.random.default_rng(4).normal(size=(2000, 4))
    assert np.array_equal(np.array([quat_frd_ned(x) for x in q.tolist()]), quat_flu_enu_to_frd_ned(q))


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_camera_renders_only_for_a_client_at_its_rate(cfg: SkydockConfig) -> None:
    from skydock.deploy.camera_stream import CameraStreamClient

    port = _port()
    r = Rig(with_overrides(cfg, {"deploy.sitl.camera_rate_hz": 10.0}), camera_port=port)
    b = r.bridge
    try:
        r.start()
        r.steps(6)  # no client: frames due at steps 2, 4, 6 are neither rendered nor published
        assert (b.camera_frames, b.camera_unwatched, b.camera.published) == (0, 3, 0)
        client = CameraStreamClient("127.0.0.1", port)
        deadline = time.monotonic() + 5.0
        while b.camera.client_count == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        r.steps(6)  # 10 Hz: one frame per two 20 Hz steps
        assert (b.camera_frames, b.camera_unwatched) == (3, 3)
        frame = client.read(2.0)
        assert frame is not None and frame.index % 2 == 0 and frame.capture_time_us % 100_000 == 0
        client.close()
        assert b.summary()["camera"]["rate_hz"] == 10.0
    finally:
        r.close()
