"""The camera-frame stream over loopback TCP, camera specs, and OpenCV video sources."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from skydock.deploy.camera_stream import (
    HEADER,
    HEADER_BYTES,
    MAGIC,
    CameraError,
    CameraSpec,
    CameraStreamClient,
    CameraStreamServer,
    Frame,
    FrameSource,
    decode_header,
    encode_frame,
    open_camera,
    parse_camera_spec,
)
from skydock.errors import SkydockError


def _grey(index: int, h: int = 240, w: int = 320) -> np.ndarray:
    g = np.random.default_rng(index)
    return g.integers(0, 256, (h, w), dtype=np.uint8)


def _read_until(client: CameraStreamClient, index: int, timeout_s: float = 5.0) -> Frame:
    """Read until the frame with ``index`` arrives (earlier ones may be skipped)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        f = client.read(0.5)
        if f is not None and f.index == index:
            return f
    raise AssertionError(f"frame {index} not received")


def _wait(cond, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


@pytest.fixture
def server() -> Iterator[CameraStreamServer]:
    with CameraStreamServer() as s:
        yield s


def test_round_trip_grey_and_colour(server: CameraStreamServer) -> None:
    assert server.port > 0 and server.url == f"tcp://127.0.0.1:{server.port}"
    with CameraStreamClient("127.0.0.1", server.port) as client:
        _wait(lambda: server.client_count == 1)
        grey = _grey(1)
        server.publish(grey, capture_time_us=1_234_567_890_123, index=7)
        f = client.read(5.0)
        assert f is not None and f.index == 7 and f.capture_time_us == 1_234_567_890_123
        assert f.image.dtype == np.uint8 and f.image.shape == (240, 320)
        np.testing.assert_array_equal(f.image, grey)
        bgr = np.random.default_rng(2).integers(0, 256, (48, 64, 3), dtype=np.uint8)
        server.publish(bgr, capture_time_us=-5, index=8)  # a capture time may be any int64
        f = client.read(5.0)
        assert f is not None and f.index == 8 and f.capture_time_us == -5
        np.testing.assert_array_equal(f.image, bgr)
        f.image[0, 0, 0] ^= 1  # frames are writable arrays
        assert client.read(0.05) is None  # each frame is read once
        assert client.alive and client.error is None


def test_client_that_reads_slowly_gets_the_newest_frame(server: CameraStreamServer) -> None:
    with CameraStreamClient("127.0.0.1", server.port) as client:
        _wait(lambda: server.client_count == 1)
        for i in range(50):
            server.publish(_grey(i), capture_time_us=1000 * i, index=i)
        # the client's reader thread drains the socket; the frame it keeps is the newest
        _wait(lambda: client.frames_received > 0 and client._newest.frame.index == 49)
        f = client.read(1.0)
        assert f is not None and f.index == 49 and f.capture_time_us == 49_000
        np.testing.assert_array_equal(f.image, _grey(49))
        assert client.read(0.05) is None


def test_a_stalled_client_never_blocks_publish_and_skips_to_the_newest(server: CameraStreamServer) -> None:
    raw = socket.create_connection(("127.0.0.1", server.port))
    _wait(lambda: server.client_count == 1)
    frame = np.zeros((480, 640, 3), np.uint8)  # 0.9 MB: the socket buffers hold a few at most
    n = 120
    times: list[float] = []

    def publish_all() -> None:
        for i in range(n):
            t = time.perf_counter()
            server.publish(frame, capture_time_us=i, index=i)
            times.append(time.perf_counter() - t)

    publisher = threading.Thread(target=publish_all, daemon=True)
    publisher.start()
    publisher.join(timeout=20.0)  # a publish that waited for the client would never return
    assert not publisher.is_alive() and len(times) == n
    assert max(times) < 0.25 and sum(times) < 5.0, (max(times), sum(times))
    # the stalled client now reads: it gets a few frames, the last one the newest
    raw.settimeout(0.3)
    indices: list[int] = []
    buf = bytearray()
    with contextlib.suppress(TimeoutError):
        while True:
            chunk = raw.recv(1 << 20)
            if not chunk:
                break
            buf += chunk
            while len(buf) >= HEADER_BYTES:
                fields = decode_header(bytes(buf[:HEADER_BYTES]))
                index, size = fields[0], fields[5]
                if len(buf) < HEADER_BYTES + size:
                    break
                indices.append(index)
                del buf[: HEADER_BYTES + size]
    raw.close()
    assert indices and indices[-1] == n - 1
    assert len(indices) < n // 2 and indices == sorted(indices)


def test_two_clients_get_the_same_frames(server: CameraStreamServer) -> None:
    with (
        CameraStreamClient("127.0.0.1", server.port) as a,
        CameraStreamClient("127.0.0.1", server.port) as b,
    ):
        _wait(lambda: server.client_count == 2)
        for i in range(3):
            server.publish(_grey(i), capture_time_us=10 * i, index=i)
            fa, fb = _read_until(a, i), _read_until(b, i)
            assert fa.capture_time_us == fb.capture_time_us == 10 * i
            np.testing.assert_array_equal(fa.image, fb.image)
            np.testing.assert_array_equal(fa.image, _grey(i))


def test_a_late_client_gets_the_newest_frame_at_once(server: CameraStreamServer) -> None:
    server.publish(_grey(3), capture_time_us=3, index=3)
    server.publish(_grey(4), capture_time_us=4, index=4)
    with open_camera(server.url) as client:
        f = client.read(5.0)
        assert f is not None and f.index == 4
        np.testing.assert_array_equal(f.image, _grey(4))


def test_stopped_server_gives_none_reads_and_not_alive() -> None:
    server = CameraStreamServer().start()
    client = CameraStreamClient("127.0.0.1", server.port)
    _wait(lambda: server.client_count == 1)
    server.publish(_grey(0), 0, 0)
    assert client.read(5.0) is not None
    server.stop()
    _wait(lambda: not client.alive)
    t0 = time.monotonic()
    for _ in range(3):
        assert client.read(1.0) is None
    assert time.monotonic() - t0 < 0.5  # a dead stream does not wait for the timeout
    assert client.error is None  # a clean close
    server.publish(_grey(1), 1, 1)  # publishing after stop is a no-op
    client.close()
    client.close()  # closing twice is harmless
    with pytest.raises(CameraError, match="cannot connect"):
        CameraStreamClient("127.0.0.1", server.port, connect_timeout_s=0.2)


def test_client_of_something_else_records_the_error() -> None:
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def serve() -> None:
        conn, _ = listener.accept()
        conn.sendall(HEADER.pack(b"HTTP", 1, 0, 0, 0, 1, 1, 1, 1) + b"x")
        time.sleep(0.2)
        conn.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    client = CameraStreamClient("127.0.0.1", port)
    _wait(lambda: not client.alive)
    assert client.read(0.1) is None
    assert client.error is not None and "not a skydock camera stream" in client.error
    client.close()
    t.join()
    listener.close()


def test_refused_connection_is_one_error_line() -> None:
    holder = socket.socket()  # bound but not listening: connections to it are refused
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        t0 = time.monotonic()
        with pytest.raises(CameraError) as exc:
            open_camera(f"tcp://127.0.0.1:{port}", connect_timeout_s=0.3)
        assert time.monotonic() - t0 < 3.0
        text = str(exc.value)
        assert "\n" not in text and f"tcp://127.0.0.1:{port}" in text and "cannot connect" in text
    finally:
        holder.close()


def test_publish_refuses_what_the_format_cannot_carry(server: CameraStreamServer) -> None:
    with pytest.raises(ValueError, match="uint8"):
        server.publish(np.zeros((4, 4), np.float32), 0, 0)
    with pytest.raises(ValueError, match="shape"):
        server.publish(np.zeros((4, 4, 2), np.uint8), 0, 0)
    with pytest.raises(ValueError, match="index"):
        server.publish(np.zeros((4, 4), np.uint8), 0, -1)


def test_wire_header_layout() -> None:
    msg = encode_frame(np.arange(6, dtype=np.uint8).reshape(2, 3), capture_time_us=99, index=5)
    assert HEADER_BYTES == 40 and msg[:4] == MAGIC and len(msg) == 40 + 6
    assert decode_header(msg[:40]) == (5, 99, 3, 2, 1, 6)
    assert msg[40:] == bytes(range(6))
    bad_version = bytearray(msg[:40])
    bad_version[4] = 9
    with pytest.raises(ValueError, match="version 9"):
        decode_header(bytes(bad_version))


@pytest.mark.parametrize(
    ("spec", "want"),
    [
        ("tcp://127.0.0.1:5600", CameraSpec("tcp://127.0.0.1:5600", "tcp", host="127.0.0.1", port=5600)),
        ("TCP://bridge.local:1/", CameraSpec("TCP://bridge.local:1/", "tcp", host="bridge.local", port=1)),
        ("tcp://[::1]:65535", CameraSpec("tcp://[::1]:65535", "tcp", host="::1", port=65535)),
        ("0", CameraSpec("0", "device", device=0)),
        (" 2 ", CameraSpec("2", "device", device=2)),
        ("/dev/video3", CameraSpec("/dev/video3", "device", device=3)),
    ],
)
def test_good_specs(spec: str, want: CameraSpec) -> None:
    assert parse_camera_spec(spec) == want


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("tcp://host", "has no port"),
        ("tcp://h:notaport", "port 'notaport' is not a port number"),
        ("tcp://h:0", "port '0' is not a port number"),
        ("tcp://h:70000", "port '70000' is not a port number"),
        ("tcp://:5600", "has no host"),
        ("tcp://[::1", "closing ']'"),
        ("foo://x", "unknown scheme foo://"),
        ("", "is empty"),
        ("   ", "is empty"),
        ("-1", "a camera index is >= 0"),
        ("/nonexistent/clip.mp4", "does not exist"),
    ],
)
def test_malformed_specs_are_one_error_line_naming_the_spec(spec: str, needle: str) -> None:
    with pytest.raises(CameraError) as exc:
        parse_camera_spec(spec)
    text = str(exc.value)
    assert isinstance(exc.value, SkydockError) and "\n" not in text
    assert needle in text, text
    if spec.strip():
        assert repr(spec.strip()) in text


def test_video_file_gives_every_frame_in_order(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (64, 48))
    assert writer.isOpened()
    levels = [20, 90, 160, 230]
    for v in levels:
        writer.write(np.full((48, 64, 3), v, np.uint8))
    writer.release()
    source = open_camera(str(path))
    assert isinstance(source, FrameSource) and source.alive
    frames = [source.read(0.1) for _ in levels]
    assert all(f is not None for f in frames)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.capture_time_us for f in frames] == [0, 50_000, 100_000, 150_000]
    for f, v in zip(frames, levels, strict=True):
        assert f.image.shape == (48, 64, 3) and abs(float(f.image.mean()) - v) < 3
    assert source.read(0.1) is None and not source.alive
    source.close()


def test_sources_that_cannot_open(tmp_path: Path) -> None:
    text = tmp_path / "notes.mp4"
    text.write_text("not a video\n")
    with pytest.raises(CameraError, match=r"cannot be opened as a video"):
        open_camera(str(text))
    with pytest.raises(CameraError, match=r"camera spec '/dev/video99': camera device 99 cannot be opened"):
        open_camera("/dev/video99")


def test_stream_client_is_a_frame_source(server: CameraStreamServer) -> None:
    with open_camera(server.url) as client:
        assert isinstance(client, FrameSource)


def test_stop_with_a_stalled_client_returns_promptly() -> None:
    server = CameraStreamServer().start()
    raw = socket.create_connection(("127.0.0.1", server.port))
    _wait(lambda: server.client_count == 1)
    frame = np.zeros((480, 640, 3), np.uint8)
    for i in range(30):  # more than the socket buffers hold: the sender blocks in sendall
        server.publish(frame, capture_time_us=i, index=i)
    before = {t.name for t in threading.enumerate()}
    assert "skydock-camera-send" in before
    t0 = time.monotonic()
    server.stop()
    assert time.monotonic() - t0 < 1.0
    _wait(lambda: not any(t.name.startswith("skydock-camera") for t in threading.enumerate()), 2.0)
    raw.close()
