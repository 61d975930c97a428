"""The live view: the run video's frame and the agent's status, served to a browser (MJPEG).

:class:`ViewServer` is Python's ``http.server`` on a thread of its own. Endpoints:

- ``/``: a page with the stream and the status text, refreshed every second;
- ``/stream.mjpg``: ``multipart/x-mixed-replace`` JPEG stream, one part per new frame;
- ``/frame.jpg``: the newest frame as one JPEG;
- ``/status.json``: the status as JSON (non-finite numbers as ``null``).

Frames are whatever the owner hands to :meth:`ViewServer.offer` (the composed frame of
:func:`saccade_ros.run.frames.compose_frame`, BGR); each is JPEG-encoded once, on the first
request after it arrived, whatever the number of clients. No ROS here.
"""

from __future__ import annotations

import ipaddress
import json
import math
import threading
from collections.abc import Callable, Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

BOUNDARY = "frame"


def is_local(host: str) -> bool:
    """Whether binding ``host`` keeps the view on this machine (a loopback address or
    ``localhost``); any other address is announced with a warning: the view has no
    authentication."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        return False


PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>saccade_ros live view</title>
<style>
body { background: #111; color: #ddd; font: 14px monospace; margin: 1em; }
img { max-width: 100%; display: block; margin-bottom: 0.5em; }
pre { white-space: pre-wrap; }
</style></head>
<body>
<img src="stream.mjpg" alt="camera view with detections, belief heatmap">
<pre id="line">waiting for the agent...</pre>
<pre id="status"></pre>
<script>
async function poll() {
  try {
    const r = await fetch("status.json", {cache: "no-store"});
    const s = await r.json();
    document.getElementById("line").textContent = s.line || "";
    document.getElementById("status").textContent = JSON.stringify(s, null, 1);
  } catch (e) {
    document.getElementById("line").textContent = "agent not reachable";
  }
}
setInterval(poll, 1000);
poll();
</script>
</body></html>
"""


def json_safe(value: Any) -> Any:
    """``value`` with NaN and infinities as None (browsers' JSON.parse rejects them)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


class FrameBoard:
    """The newest frame, its JPEG (made once, on demand) and a condition to wait for the next.

    Parameters
    ----------
    quality : int
        JPEG quality, 1..100.
    """

    def __init__(self, quality: int = 80) -> None:
        if not 1 <= quality <= 100:
            raise ValueError(f"JPEG quality must be in 1..100, got {quality}")
        self.quality = quality
        self._cond = threading.Condition()
        self._frame: np.ndarray | None = None
        self._seq = 0
        self._jpeg: tuple[int, bytes] | None = None
        self._closed = False

    def offer(self, frame: np.ndarray) -> None:
        """Make ``frame`` (H, W, 3) BGR uint8 the newest one; waiting streams wake up."""
        with self._cond:
            self._frame = frame
            self._seq += 1
            self._cond.notify_all()

    @property
    def seq(self) -> int:
        """Sequence number of the newest frame (0: none yet)."""
        with self._cond:
            return self._seq

    def close(self) -> None:
        """Wake every waiting stream for good."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def latest(self, after: int = 0, timeout: float = 0.0) -> tuple[int, bytes] | None:
        """The newest frame's (sequence number, JPEG), once it is newer than ``after``;
        None when none came within ``timeout`` seconds or the board was closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._closed or self._seq > after, timeout)
            if self._closed or self._seq <= after or self._frame is None:
                return None
            seq, frame = self._seq, self._frame
            if self._jpeg is not None and self._jpeg[0] == seq:
                return self._jpeg
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            return None
        jpeg = (seq, buf.tobytes())
        with self._cond:
            if self._jpeg is None or self._jpeg[0] < seq:
                self._jpeg = jpeg
        return jpeg


class ViewServer:
    """Serve the view on ``http://host:port/`` from a thread, until :meth:`close`.

    Parameters
    ----------
    status : callable
        () -> mapping, the status document (called on each ``/status.json``).
    host : str
        Address to bind; the default keeps the view on this machine.
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    max_clients : int
        Streams served at once; more are answered 503.
    quality : int
        JPEG quality of the frames.

    Raises
    ------
    OSError
        The address cannot be bound (a port in use, an unknown host).
    """

    def __init__(
        self,
        status: Callable[[], Mapping[str, Any]] = dict,
        host: str = "127.0.0.1",
        port: int = 8080,
        max_clients: int = 8,
        quality: int = 80,
    ) -> None:
        self.status = status
        self.board = FrameBoard(quality)
        self.stopping = threading.Event()
        self.streams = threading.BoundedSemaphore(max_clients)
        self.frames_sent = 0
        self.clients = 0  # streams open now
        self.clients_lock = threading.Lock()
        self.wanted = threading.Event()  # a snapshot asked for a frame since the last one
        self.wanted.set()  # the first frame is drawn even before anyone connects
        self.httpd = ThreadingHTTPServer((host, port), _handler(self))
        self.httpd.daemon_threads = True
        self.host = host
        self.port = int(self.httpd.server_address[1])
        self._thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2}, name="view", daemon=True
        )

    @property
    def url(self) -> str:
        """The page's address."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def active(self) -> bool:
        """True while a stream or a snapshot may want frames (someone connected lately)."""
        return self.clients > 0 or self.wanted.is_set()

    def offer(self, frame: np.ndarray) -> None:
        """Hand over the newest composed frame (BGR)."""
        self.wanted.clear()
        self.board.offer(frame)

    def start(self) -> ViewServer:
        """Start serving."""
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving: streams end within a second, the socket is closed."""
        self.stopping.set()
        self.board.close()
        if self._thread.is_alive():
            self.httpd.shutdown()
            self._thread.join(timeout=5.0)
        self.httpd.server_close()

    def __enter__(self) -> ViewServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _handler(server: ViewServer) -> type[BaseHTTPRequestHandler]:
    """The request handler class bound to ``server``."""

    class Handler(BaseHTTPRequestHandler):
        server_version = "saccade-view"
        timeout = 10.0  # a client that stops reading is dropped after this many seconds

        def log_message(self, format: str, *args: Any) -> None:
            """Quiet: the agent's stderr is for its status."""

        def _send(self, code: int, kind: str, body: bytes) -> None:
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            try:
                if path in ("/", "/index.html"):
                    self._send(HTTPStatus.OK, "text/html; charset=utf-8", PAGE.encode())
                elif path == "/status.json":
                    self._status()
                elif path == "/frame.jpg":
                    self._snapshot()
                elif path == "/stream.mjpg":
                    self._stream()
                else:
                    self._send(HTTPStatus.NOT_FOUND, "text/plain", b"not found\n")
            except (BrokenPipeError, ConnectionResetError, TimeoutError):
                pass  # the client went away

        def _status(self) -> None:
            try:
                doc = json.dumps(json_safe(dict(server.status())), allow_nan=False)
            except Exception as exc:  # the owner's status failed: say so, keep serving
                body = f"status unavailable: {exc!r}\n".encode()
                self._send(HTTPStatus.INTERNAL_SERVER_ERROR, "text/plain", body)
                return
            self._send(HTTPStatus.OK, "application/json", doc.encode())

        def _snapshot(self) -> None:
            current = server.board.seq
            server.wanted.set()  # a fresh frame, not the one drawn when someone last looked
            item = server.board.latest(current, timeout=1.0) or server.board.latest(0)
            if item is None:
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, "text/plain", b"no frame yet\n")
                return
            self._send(HTTPStatus.OK, "image/jpeg", item[1])

        def _stream(self) -> None:
            if not server.streams.acquire(blocking=False):
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, "text/plain", b"too many viewers\n")
                return
            with server.clients_lock:
                server.clients += 1
            try:
                self.send_response(HTTPStatus.OK)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-store")
                self.send_header("Connection", "close")
                self.end_headers()
                seq = 0
                while not server.stopping.is_set():
                    item = server.board.latest(seq, timeout=1.0)
                    if item is None:
                        continue
                    seq, jpeg = item
                    head = (
                        f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                        f"Content-Length: {len(jpeg)}\r\n\r\n"
                    )
                    self.wfile.write(head.encode() + jpeg + b"\r\n")
                    self.wfile.flush()
                    server.frames_sent += 1
            finally:
                with server.clients_lock:
                    server.clients -= 1
                server.streams.release()
                self.close_connection = True

    return Handler
