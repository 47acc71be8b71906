"""The child camera's frames: a TCP stream from the SITL bridge, or an OpenCV camera or video on a vehicle.

The SITL bridge renders the child's camera and publishes each frame on a
:class:`CameraStreamServer`; the companion reads frames through :func:`open_camera`, which
gives the same :class:`FrameSource` interface (``read(timeout_s) -> Frame | None``,
``close()``, ``alive``) for the stream (``tcp://HOST:PORT``), a camera device (``N`` or
``/dev/videoN``) and a video file.

Wire format (version :data:`VERSION`, little-endian, one message per frame, no handshake;
the client only reads)::

    offset size  field
    0      4     magic b"SKDC"
    4      2     version (uint16), 1
    6      2     flags (uint16), 0 (reserved)
    8      8     index (uint64): the publisher's frame counter
    16     8     capture time (int64, µs) on the publisher's clock (SITL: simulated time)
    24     4     width (uint32, px)
    28     4     height (uint32, px)
    32     4     channels (uint32): 1 (grey) or 3 (BGR, OpenCV's order)
    36     4     payload length (uint32, bytes) = width * height * channels
    40     ...   payload: the uint8 pixels, row-major, channels interleaved

A frame published with shape (H, W) or (H, W, 1) arrives as (H, W). Skydock's choices: raw
pixels, no compression (a QVGA grey frame is 77 KB, 2.3 MB/s at 30 Hz, nothing on loopback);
a slow client is never waited for: the server keeps, per client, only the newest frame not yet
sent and replaces it when a newer one is published, and the client's reader thread keeps only
the newest frame received, so a slow consumer always gets the newest frame and never a backlog.
A new client is sent the newest frame published so far at once.

Capture times: the stream carries the publisher's; a camera device stamps each frame with this
host's monotonic clock (``time.monotonic_ns() // 1000``) when the driver hands it over
(``grab``); a video file gives the container's timestamp of the frame (µs from the start).
"""

from __future__ import annotations

import contextlib
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Protocol, Self, runtime_checkable

import numpy as np

from skydock.errors import InputFileError, SkydockError
from skydock.runio import check_input_file

MAGIC = b"SKDC"
VERSION = 1
HEADER = struct.Struct("<4sHHQqIIII")  # magic, version, flags, index, capture_us, width, height, channels, length
HEADER_BYTES = HEADER.size  # 40
MAX_SIDE_PX = 16384
MAX_PAYLOAD_BYTES = 256 * 2**20  # a 8K x 8K BGR frame is 192 MiB
SPEC_HELP = "tcp://HOST:PORT, a camera index N, /dev/videoN or a video file"


class CameraError(SkydockError):
    """A camera spec is malformed, or the camera or stream it names cannot be opened."""


@dataclass(frozen=True)
class Frame:
    """One camera frame: ``image`` uint8 (H, W) or (H, W, 3) BGR, capture time (µs) and index."""

    image: np.ndarray
    capture_time_us: int
    index: int


@runtime_checkable
class FrameSource(Protocol):
    """Where frames come from: ``read`` the newest frame not yet read (``None`` after ``timeout_s``
    without one, or once the source has ended), ``close`` it, ``alive`` while it can give frames."""

    @property
    def alive(self) -> bool: ...

    def read(self, timeout_s: float) -> Frame | None: ...

    def close(self) -> None: ...


def encode_frame(frame: np.ndarray, capture_time_us: int, index: int) -> bytes:
    """The wire message of one frame (header + pixels); ``ValueError`` for an image it cannot carry."""
    a = np.asarray(frame)
    if a.dtype != np.uint8:
        raise ValueError(f"camera frames are uint8, got {a.dtype}")
    if a.ndim == 2:
        channels = 1
    elif a.ndim == 3 and a.shape[2] in (1, 3):
        channels = a.shape[2]
    else:
        raise ValueError(f"a camera frame has shape (H, W) or (H, W, 3), got {a.shape}")
    h, w = a.shape[:2]
    if not (0 < h <= MAX_SIDE_PX and 0 < w <= MAX_SIDE_PX):
        raise ValueError(f"a camera frame is 1 to {MAX_SIDE_PX} px a side, got {w} x {h}")
    if index < 0:
        raise ValueError(f"frame index must be >= 0, got {index}")
    payload = np.ascontiguousarray(a).tobytes()
    return HEADER.pack(MAGIC, VERSION, 0, int(index), int(capture_time_us), w, h, channels, len(payload)) + payload


def decode_header(raw: bytes) -> tuple[int, int, int, int, int, int]:
    """(index, capture_time_us, width, height, channels, payload length) of a header; ``ValueError`` if bad."""
    magic, version, _flags, index, t_us, w, h, c, n = HEADER.unpack(raw)
    if magic != MAGIC:
        raise ValueError(f"not a skydock camera stream (magic {magic!r}, expected {MAGIC!r})")
    if version != VERSION:
        raise ValueError(f"camera stream version {version}, this build reads {VERSION}")
    if c not in (1, 3) or not (0 < w <= MAX_SIDE_PX and 0 < h <= MAX_SIDE_PX):
        raise ValueError(f"frame of {w} x {h} px x {c} channels is not a camera frame")
    if n != w * h * c or n > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {n} bytes for a {w} x {h} x {c} frame")
    return index, t_us, w, h, c, n


class _Subscriber:
    """One connected client: the newest frame not yet sent, and the thread that sends it."""

    def __init__(self, sock: socket.socket, server: CameraStreamServer) -> None:
        self.sock = sock
        self.cond = threading.Condition()
        self.pending: bytes | None = None
        self.closed = False
        self.sent = 0
        self.skipped = 0
        self.thread = threading.Thread(target=self._run, args=(server,), name="skydock-camera-send", daemon=True)

    def offer(self, packet: bytes) -> None:
        with self.cond:
            if self.pending is not None:
                self.skipped += 1
            self.pending = packet
            self.cond.notify()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify()
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)  # wakes a sendall blocked on a stalled client

    def _run(self, server: CameraStreamServer) -> None:
        try:
            while True:
                with self.cond:
                    while self.pending is None and not self.closed:
                        self.cond.wait()
                    if self.closed:
                        return
                    packet, self.pending = self.pending, None
                assert packet is not None
                try:
                    self.sock.sendall(packet)
                except OSError:  # the client went away
                    return
                self.sent += 1
        finally:
            server._drop(self)
            with contextlib.suppress(OSError):
                self.sock.close()


class CameraStreamServer:
    """Publishes camera frames to any number of TCP clients (see the module docstring for the format).

    ``port=0`` picks a free port; :attr:`port` is the bound one (known once constructed).
    :meth:`publish` never blocks on a client. Use :meth:`start` / :meth:`stop` or ``with``.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host = host
        try:
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            self._listener = socket.create_server((host, port), family=family)
        except (OSError, OverflowError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            raise CameraError(f"camera stream server cannot listen on {host}:{port} ({reason})") from None
        self._listener.settimeout(0.1)
        self.port: int = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._subscribers: list[_Subscriber] = []
        self._latest: bytes | None = None
        self._stop = threading.Event()
        self._accept_thread: threading.Thread | None = None
        self.published = 0

    @property
    def url(self) -> str:
        """The spec a client opens: ``tcp://HOST:PORT``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tcp://{host}:{self.port}"

    @property
    def client_count(self) -> int:
        """Clients connected now."""
        with self._lock:
            return len(self._subscribers)

    def start(self) -> Self:
        """Accept clients (in a background thread)."""
        if self._accept_thread is None and not self._stop.is_set():
            self._accept_thread = threading.Thread(target=self._accept, name="skydock-camera-accept", daemon=True)
            self._accept_thread.start()
        return self

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                sock, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            sock.settimeout(None)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sub = _Subscriber(sock, self)
            with self._lock:
                if self._stop.is_set():
                    sock.close()
                    return
                self._subscribers.append(sub)
                latest = self._latest
            sub.thread.start()
            if latest is not None:
                sub.offer(latest)

    def _drop(self, sub: _Subscriber) -> None:
        with self._lock:
            if sub in self._subscribers:
                self._subscribers.remove(sub)

    def publish(self, frame: np.ndarray, capture_time_us: int, index: int) -> None:
        """Send ``frame`` (uint8 (H, W) or (H, W, 3)) to every client; returns at once.

        A client still sending an older frame gets this one next instead of the ones between.
        After :meth:`stop` it does nothing.
        """
        packet = encode_frame(frame, capture_time_us, index)
        with self._lock:
            if self._stop.is_set():
                return
            self._latest = packet
            subscribers = list(self._subscribers)
            self.published += 1
        for sub in subscribers:
            sub.offer(packet)

    def stop(self) -> None:
        """Close the listener and every client connection (their reads then end)."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._listener.close()
        with self._lock:
            subscribers, self._subscribers = list(self._subscribers), []
        for sub in subscribers:
            sub.close()
        if self._accept_thread is not None:
            self._accept_thread.join(timeout=2.0)
        for sub in subscribers:
            if sub.thread.ident is not None:
                sub.thread.join(timeout=2.0)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()


class _Newest:
    """The newest frame from a producer thread, and whether it has been read yet."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.frame: Frame | None = None
        self.fresh = False
        self.alive = True
        self.received = 0

    def put(self, frame: Frame) -> None:
        with self.cond:
            self.frame, self.fresh = frame, True
            self.received += 1
            self.cond.notify_all()

    def end(self) -> None:
        with self.cond:
            self.alive = False
            self.cond.notify_all()

    def take(self, timeout_s: float) -> Frame | None:
        deadline = time.monotonic() + max(0.0, float(timeout_s))
        with self.cond:
            while not self.fresh:
                remaining = deadline - time.monotonic()
                if not self.alive or remaining <= 0:
                    return None
                self.cond.wait(remaining)
            self.fresh = False
            return self.frame


class CameraStreamClient:
    """Reads a :class:`CameraStreamServer`'s frames; a background thread keeps the newest one.

    Connecting retries a refused connection for ``connect_timeout_s`` (the bridge may start
    later), then raises :class:`CameraError`. Once connected, nothing raises: when the server
    stops or sends something that is not the format, :attr:`alive` turns False (:attr:`error`
    says why, ``None`` for a clean close) and reads return ``None`` (after any frame received
    and not yet read).
    """

    def __init__(self, host: str, port: int, connect_timeout_s: float = 5.0) -> None:
        self.host, self.port = host, int(port)
        self.error: str | None = None
        self._newest = _Newest()
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                self._sock = socket.create_connection((host, self.port), timeout=max(0.1, connect_timeout_s))
                break
            except (ConnectionRefusedError, TimeoutError) as exc:
                if time.monotonic() >= deadline:
                    raise CameraError(
                        f"camera stream tcp://{host}:{port}: cannot connect ({exc.strerror or exc})"
                    ) from None
                time.sleep(0.05)
            except (OSError, OverflowError) as exc:
                reason = getattr(exc, "strerror", None) or str(exc)
                raise CameraError(f"camera stream tcp://{host}:{port}: cannot connect ({reason})") from None
        self._sock.settimeout(None)
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="skydock-camera-recv", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        """True while connected to the server."""
        return self._newest.alive

    @property
    def frames_received(self) -> int:
        return self._newest.received

    def _recv_exact(self, buf: memoryview) -> bool:
        got = 0
        while got < len(buf):
            n = self._sock.recv_into(buf[got:])
            if n == 0:
                return False
            got += n
        return True

    def _run(self) -> None:
        header = bytearray(HEADER_BYTES)
        try:
            while True:
                if not self._recv_exact(memoryview(header)):
                    return  # the server closed the stream (error stays None)
                try:
                    index, t_us, w, h, c, n = decode_header(bytes(header))
                except ValueError as exc:
                    self.error = str(exc)
                    return
                payload = bytearray(n)
                if not self._recv_exact(memoryview(payload)):
                    self.error = "the stream ended inside a frame"
                    return
                shape = (h, w) if c == 1 else (h, w, c)
                self._newest.put(Frame(np.frombuffer(payload, np.uint8).reshape(shape), t_us, index))
        except OSError as exc:
            if not self._closing:
                self.error = f"connection lost ({exc.strerror or exc})"
        finally:
            self._newest.end()
            with contextlib.suppress(OSError):
                self._sock.close()

    def read(self, timeout_s: float) -> Frame | None:
        """The newest frame received and not yet read, waiting up to ``timeout_s``; ``None`` if none came."""
        return self._newest.take(timeout_s)

    def close(self) -> None:
        self._closing = True
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._thread.join(timeout=2.0)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class CameraSpec:
    """A parsed camera spec: ``kind`` tcp (``host``, ``port``), device (``device`` index) or file (``path``)."""

    text: str
    kind: Literal["tcp", "device", "file"]
    host: str | None = None
    port: int | None = None
    device: int | None = None
    path: Path | None = None


_SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9+.\-]*)://(.*)", re.DOTALL)


def parse_camera_spec(spec: str) -> CameraSpec:
    """``tcp://HOST:PORT`` (``[v6]:PORT`` too), ``N`` or ``/dev/videoN``, or a video file's path.

    A malformed spec (no or a bad port, another scheme, empty, a negative index, a missing
    file) raises :class:`CameraError`, one line naming the spec.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise CameraError(f"camera spec {spec!r} is empty; give {SPEC_HELP}")
    text = spec.strip()
    m = _SCHEME.fullmatch(text)
    if m:
        scheme, rest = m.group(1).lower(), m.group(2).rstrip("/")
        if scheme != "tcp":
            raise CameraError(f"camera spec {text!r}: unknown scheme {scheme}://; give {SPEC_HELP}")
        if rest.startswith("["):  # an IPv6 address: tcp://[::1]:PORT
            close = rest.find("]")
            if close < 0:
                raise CameraError(f"camera spec {text!r}: an IPv6 host needs its closing ']'")
            host, port_text = rest[1:close], rest[close + 2 :]
            sep = ":" if rest[close + 1 : close + 2] == ":" else ""
        else:
            host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise CameraError(f"camera spec {text!r} has no port; give tcp://HOST:PORT")
        if not host:
            raise CameraError(f"camera spec {text!r} has no host; give tcp://HOST:PORT")
        if not port_text.isascii() or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise CameraError(f"camera spec {text!r}: port {port_text!r} is not a port number in [1, 65535]")
        return CameraSpec(text, "tcp", host=host, port=int(port_text))
    if re.fullmatch(r"[+-]?\d+", text):
        n = int(text)
        if n < 0:
            raise CameraError(f"camera spec {text!r}: a camera index is >= 0")
        return CameraSpec(text, "device", device=n)
    dev = re.fullmatch(r"/dev/video(\d+)", text)
    if dev:
        return CameraSpec(text, "device", device=int(dev.group(1)))
    try:
        path = check_input_file(text, "video file")
    except InputFileError as exc:
        raise CameraError(f"camera spec {text!r}: {exc}") from None
    return CameraSpec(text, "file", path=path)


def _video_capture(source: int | str) -> Any:
    import cv2

    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # the error below says it in one line
    try:
        cap = cv2.VideoCapture(source)
    finally:
        cv2.utils.logging.setLogLevel(level)
    return cap


class OpenCVCamera:
    """A camera device through ``cv2.VideoCapture``: a thread grabs every frame and keeps the newest.

    Draining the driver continuously means a slow consumer gets the newest frame, not one
    queued in the driver's buffers. Capture time: this host's monotonic clock (µs) at ``grab``.
    """

    def __init__(self, device: int, text: str | None = None) -> None:
        self.spec = text or str(device)
        self._cap = _video_capture(device)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"camera spec {self.spec!r}: camera device {device} cannot be opened")
        self._newest = _Newest()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="skydock-camera-grab", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._newest.alive

    def _run(self) -> None:
        index = 0
        try:
            while not self._stop.is_set():
                if not self._cap.grab():
                    return
                t_us = time.monotonic_ns() // 1000
                ok, image = self._cap.retrieve()
                if not ok or image is None:
                    return
                self._newest.put(Frame(image, t_us, index))
                index += 1
        finally:
            self._newest.end()

    def read(self, timeout_s: float) -> Frame | None:
        """The newest frame grabbed and not yet read, waiting up to ``timeout_s``."""
        return self._newest.take(timeout_s)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if not self._thread.is_alive():
            self._cap.release()


class VideoFile:
    """A video file through ``cv2.VideoCapture``: every frame in order; capture time = the container's (µs)."""

    def __init__(self, path: str | Path, text: str | None = None) -> None:
        self.path = Path(path)
        self.spec = text or str(path)
        self._cap = _video_capture(str(self.path))
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"camera spec {self.spec!r}: {self.path} cannot be opened as a video")
        self._alive = True
        self._index = 0

    @property
    def alive(self) -> bool:
        return self._alive

    def read(self, timeout_s: float = 0.0) -> Frame | None:
        """The next frame (``timeout_s`` is not used: a file does not wait); ``None`` at the end."""
        import cv2

        if not self._alive:
            return None
        ok, image = self._cap.read()
        if not ok or image is None:
            self._alive = False
            self._cap.release()
            return None
        t_us = round(float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) * 1000.0)
        frame = Frame(image, t_us, self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self._alive = False
        self._cap.release()


def open_camera(spec: str | CameraSpec, connect_timeout_s: float = 5.0) -> FrameSource:
    """The :class:`FrameSource` a spec names (see :func:`parse_camera_spec`); :class:`CameraError` if it cannot open."""
    s = spec if isinstance(spec, CameraSpec) else parse_camera_spec(spec)
    if s.kind == "tcp":
        assert s.host is not None and s.port is not None
        return CameraStreamClient(s.host, s.port, connect_timeout_s=connect_timeout_s)
    if s.kind == "device":
        assert s.device is not None
        return OpenCVCamera(s.device, s.text)
    assert s.path is not None
    return VideoFile(s.path, s.text)
