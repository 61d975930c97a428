"""A minimal RTSP server on 127.0.0.1 for tests: relays an FFmpeg-generated RTP stream to clients.

FFmpeg can push RTSP (ANNOUNCE/RECORD) and can *receive* in ``-rtsp_flags listen`` mode, but it
cannot serve a playback client (DESCRIBE/SETUP/PLAY), which is what a camera does. This helper
plays the camera's part: FFmpeg encodes a generated test video (lavfi ``testsrc``) to RTP/H.264
on a loopback UDP port and writes the SDP; the server answers OPTIONS / DESCRIBE / SETUP / PLAY /
TEARDOWN on TCP, optionally demands Digest (as a Tapo does) or Basic credentials (401
otherwise), serves one path (404 for others), and forwards every RTP packet to the playing
clients interleaved on the RTSP connection (RFC 2326 section 10.12).

``stop()`` drops every client and closes the listening socket (the stream "goes away");
``start()`` again on the same port brings it back; ``stalled.set()`` keeps the connections
open but sends no packet (a hung encoder or a dead Wi-Fi link). Only loopback addresses
are ever used.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import re
import shutil
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path
from urllib.parse import urlsplit

REALM = "saccade-test"


def ffmpeg_available() -> bool:
    """True when an ``ffmpeg`` executable is on PATH."""
    return shutil.which("ffmpeg") is not None


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RtpSource:
    """FFmpeg encoding ``testsrc`` to RTP/H.264 on 127.0.0.1; packets are read from ``sock``."""

    def __init__(self, workdir: Path, size: str = "160x120", rate: int = 15) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        port = self.sock.getsockname()[1]
        # RTCP goes to port + 1; bind it too (best effort) so it is not answered by ICMP.
        self._rtcp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self._rtcp.bind(("127.0.0.1", port + 1))
        self.sdp_path = workdir / "stream.sdp"
        self.log_path = workdir / "ffmpeg.log"
        cmd = [
            "ffmpeg", "-hide_banner", "-nostdin", "-loglevel", "warning", "-re",
            "-f", "lavfi", "-i", f"testsrc=size={size}:rate={rate}",
            "-c:v", "libx264", "-preset", "ultrafast", "-tune", "zerolatency",
            "-pix_fmt", "yuv420p", "-g", str(max(rate // 3, 1)), "-bf", "0",
            "-f", "rtp", "-sdp_file", str(self.sdp_path),
            f"rtp://127.0.0.1:{port}?pkt_size=1200",
        ]  # fmt: skip
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT)

    def sdp(self, timeout: float = 10.0) -> str:
        """The SDP FFmpeg wrote, waiting up to ``timeout`` s for it."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.sdp_path.exists():
                text = self.sdp_path.read_text()
                if "m=video" in text:
                    return text
            if self.proc.poll() is not None:
                raise RuntimeError(f"ffmpeg exited: {self.log_path.read_text()[-2000:]}")
            time.sleep(0.05)
        raise TimeoutError("ffmpeg wrote no SDP")

    def close(self) -> None:
        """Stop FFmpeg and close the sockets."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._log.close()
        self.sock.close()
        self._rtcp.close()


class RtspTestServer:
    """Serve ``source`` as ``rtsp://127.0.0.1:port/<path>`` (any path), optionally with auth."""

    def __init__(
        self,
        source: RtpSource,
        port: int,
        user: str | None = None,
        password: str | None = None,
        auth: str = "digest",
        path: str | None = None,
    ) -> None:
        self.source = source
        self.port = port
        self.user, self.password = user, password or ""
        self.auth = auth  # "digest" (what a Tapo uses) or "basic"
        self.path = path  # only this path is served (404 otherwise); None = any path
        self._nonce = "5accade0nonce"
        self._lock = threading.Lock()
        self._players: list[socket.socket] = []
        self._clients: list[socket.socket] = []
        self._listener: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._relay_stop = threading.Event()
        self.requests: list[str] = []  # request lines seen, e.g. "DESCRIBE rtsp://..."
        self.sessions = 0  # PLAY requests answered
        self.stalled = threading.Event()  # set: connections stay open but no packet is sent
        self._relay = threading.Thread(target=self._relay_loop, daemon=True)
        self._relay.start()

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Listen (again) on the port."""
        self._stop.clear()
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen(4)
        listener.settimeout(0.2)
        self._listener = listener
        t = threading.Thread(target=self._accept_loop, args=(listener,), daemon=True)
        t.start()
        self._threads.append(t)

    def stop(self) -> None:
        """Stop listening and drop every client: the stream goes away."""
        self._stop.set()
        with self._lock:
            clients, self._clients, self._players = self._clients, [], []
        for c in clients:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
            c.close()
        for t in self._threads:
            t.join(timeout=2)
        self._threads = []
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def close(self) -> None:
        """Stop serving and stop the relay thread (the source is closed by its owner)."""
        self.stop()
        self._relay_stop.set()
        self._relay.join(timeout=2)

    # -- internals ------------------------------------------------------------------------
    def _relay_loop(self) -> None:
        while not self._relay_stop.is_set():
            try:
                packet = self.source.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            if self.stalled.is_set():
                continue  # a camera whose encoder hangs: TCP is up, no video
            frame = b"$\x00" + struct.pack(">H", len(packet)) + packet
            with self._lock:
                players = list(self._players)
            for p in players:
                try:
                    p.sendall(frame)
                except OSError:
                    with self._lock:
                        if p in self._players:
                            self._players.remove(p)

    def _accept_loop(self, listener: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = listener.accept()
            except (TimeoutError, OSError):
                continue
            conn.settimeout(0.2)
            with self._lock:
                self._clients.append(conn)
            t = threading.Thread(target=self._client_loop, args=(conn,), daemon=True)
            t.start()
            self._threads.append(t)

    def _client_loop(self, conn: socket.socket) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                break
            if not chunk:
                break
            buf += chunk
            while True:
                # Interleaved RTCP receiver reports from the client: skip them.
                if buf[:1] == b"$":
                    if len(buf) < 4:
                        break
                    n = struct.unpack(">H", buf[2:4])[0]
                    if len(buf) < 4 + n:
                        break
                    buf = buf[4 + n :]
                    continue
                end = buf.find(b"\r\n\r\n")
                if end < 0:
                    break
                head, buf = buf[:end].decode("latin-1"), buf[end + 4 :]
                if not self._answer(conn, head):
                    return
        with self._lock:
            if conn in self._players:
                self._players.remove(conn)

    def _answer(self, conn: socket.socket, head: str) -> bool:
        lines = head.split("\r\n")
        method, url = lines[0].split(" ")[:2]
        headers = {}
        for line in lines[1:]:
            if ":" in line:
                k, v = line.split(":", 1)
                headers[k.strip().lower()] = v.strip()
        self.requests.append(f"{method} {url}")
        cseq = headers.get("cseq", "0")
        extra: list[str] = []
        body = ""
        status = "200 OK"
        if (
            self.user is not None
            and method != "OPTIONS"
            and not self._authorised(method, headers.get("authorization", ""))
        ):
            status = "401 Unauthorized"
            if self.auth == "digest":
                extra.append(f'WWW-Authenticate: Digest realm="{REALM}", nonce="{self._nonce}"')
            else:
                extra.append(f'WWW-Authenticate: Basic realm="{REALM}"')
        elif self.path is not None and urlsplit(url).path.strip("/").split("/")[0] != self.path:
            status = "404 Not Found"
        elif method == "OPTIONS":
            extra.append("Public: OPTIONS, DESCRIBE, SETUP, PLAY, TEARDOWN")
        elif method == "DESCRIBE":
            body = self._sdp()
            extra += ["Content-Type: application/sdp", f"Content-Base: {url.rstrip('/')}/"]
        elif method == "SETUP":
            if "interleaved" not in headers.get("transport", ""):
                status = "461 Unsupported Transport"
            else:
                extra += ["Transport: RTP/AVP/TCP;unicast;interleaved=0-1", "Session: 5ACCADE"]
        elif method == "PLAY":
            extra += ["Session: 5ACCADE", "Range: npt=0.000-"]
        elif method == "TEARDOWN":
            extra.append("Session: 5ACCADE")
        else:
            status = "405 Method Not Allowed"
        raw = body.encode()
        reply = [f"RTSP/1.0 {status}", f"CSeq: {cseq}", *extra, f"Content-Length: {len(raw)}"]
        try:
            conn.sendall(("\r\n".join(reply) + "\r\n\r\n").encode() + raw)
        except OSError:
            return False
        if method == "PLAY" and status.startswith("200"):
            with self._lock:
                self._players.append(conn)
                self.sessions += 1
        if method == "TEARDOWN":
            with self._lock:
                if conn in self._players:
                    self._players.remove(conn)
            return False
        return True

    def _authorised(self, method: str, header: str) -> bool:
        if self.auth == "basic":
            token = base64.b64encode(f"{self.user}:{self.password}".encode()).decode()
            return header == f"Basic {token}"
        if not header.startswith("Digest "):
            return False
        fields = dict(re.findall(r'(\w+)="([^"]*)"', header))

        def h(text: str) -> str:
            return hashlib.md5(text.encode()).hexdigest()

        ha1 = h(f"{self.user}:{REALM}:{self.password}")
        expected = h(f"{ha1}:{self._nonce}:{h(method + ':' + fields.get('uri', ''))}")
        return fields.get("username") == self.user and fields.get("response") == expected

    def _sdp(self) -> str:
        out = []
        for line in self.source.sdp().splitlines():
            if line.startswith("c="):
                line = "c=IN IP4 0.0.0.0"
            elif line.startswith("m=video"):
                parts = line.split(" ")
                parts[1] = "0"
                line = " ".join(parts)
            out.append(line)
            if line.startswith("m=video"):
                out.append("a=control:trackID=0")
        return "\r\n".join(out) + "\r\n"
