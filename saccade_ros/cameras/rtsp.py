"""RTSP frame reader: newest-frame-only capture thread with reconnect, backoff and a health state.

OpenCV's ``VideoCapture`` with the FFmpeg backend decodes the stream in a background thread
that keeps only the newest frame (a detector that is slower than the camera must see the
latest image, not a queue of old ones), stamps each frame with its arrival time, and
reconnects with exponential backoff whenever the stream drops. ``status()`` tells the node
whether the stream is ``connected``, ``reconnecting`` (and why), ``failing`` (and what the
user should check) or ``failed``: after a credentials error the reader stops trying at once,
because cameras lock the account after repeated failed logins. No ROS here.

The password is part of the URL FFmpeg needs, but it never appears in a log line, an
exception or ``repr``: use :meth:`RtspConfig.redacted_url` for messages.
"""

from __future__ import annotations

import base64
import hashlib
import logging
import os
import re
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol
from urllib.parse import quote

import numpy as np

from saccade_ros.cameras.base import Frame

LOG = logging.getLogger(__name__)

#: Tapo stream paths: ``stream1`` is the main (HD) stream, ``stream2`` the sub (SD) stream.
TAPO_STREAMS = {"hd": "stream1", "sd": "stream2"}

CONNECTING = "connecting"
CONNECTED = "connected"
RECONNECTING = "reconnecting"
FAILING = "failing"
FAILED = "failed"  # stopped trying: only the user can fix it (credentials)
STOPPED = "stopped"

# Why a stream does not open (RtspProblem.kind).
UNREACHABLE = "unreachable"
NO_CREDENTIALS = "no_credentials"
BAD_CREDENTIALS = "credentials"
NOT_FOUND = "not_found"
NO_FRAMES = "no_frames"
NOT_RTSP = "not_rtsp"
OTHER = "other"
#: Problems after which the reader stops trying (another login would count as one more
#: failed attempt against the account).
GIVE_UP_KINDS = frozenset({NO_CREDENTIALS, BAD_CREDENTIALS})


@dataclass(frozen=True)
class RtspProblem:
    """Why the stream does not open: a kind (``credentials``, ``unreachable``, ...) and a
    sentence saying what to check (never the password)."""

    kind: str
    reason: str


@dataclass(frozen=True)
class RtspConfig:
    """Where the stream is and how hard to try.

    Attributes
    ----------
    host : str
        Camera IP address or host name.
    user, password : str
        RTSP credentials (for a Tapo: the *camera account* made in the Tapo app under
        Advanced settings > Camera account). Empty user = no credentials in the URL.
    port : int
        RTSP port (554 on Tapo cameras).
    path : str
        Stream path, ``stream1`` (HD) or ``stream2`` (SD) on a Tapo.
    transport : str
        ``tcp`` (default, robust over Wi-Fi) or ``udp``.
    open_timeout, read_timeout : float
        Seconds FFmpeg may block opening the stream / waiting for a frame before the
        stream counts as dropped.
    backoff_initial, backoff_max : float
        Reconnect delay: starts at ``backoff_initial`` s, doubles per failed attempt, capped.
    failing_after : int
        Consecutive failed attempts after which the state is ``failing`` (still retrying).
    latency : float
        Seconds subtracted from the arrival time to estimate the capture time (encoder +
        network + decoder delay; measure it as docs/cameras.md describes). 0 = arrival time.
    """

    host: str
    user: str = ""
    password: str = field(default="", repr=False)
    port: int = 554
    path: str = "stream1"
    transport: str = "tcp"
    open_timeout: float = 5.0
    read_timeout: float = 5.0
    backoff_initial: float = 0.5
    backoff_max: float = 10.0
    failing_after: int = 3
    latency: float = 0.0

    def __post_init__(self) -> None:
        if not self.host or any(c in self.host for c in "/@ "):
            raise ValueError(
                f"host must be a bare IP address or host name (no scheme, path or user), "
                f"got {self.host!r}"
            )
        if not 0 < self.port < 65536:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if self.transport not in ("tcp", "udp"):
            raise ValueError(f"transport must be 'tcp' or 'udp', got {self.transport!r}")
        for name in ("open_timeout", "read_timeout", "backoff_initial", "backoff_max"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.backoff_max < self.backoff_initial:
            raise ValueError(
                f"backoff_max ({self.backoff_max}) must be >= backoff_initial "
                f"({self.backoff_initial})"
            )
        if self.failing_after < 1:
            raise ValueError(f"failing_after must be >= 1, got {self.failing_after}")
        if not 0.0 <= self.latency < 10.0:
            raise ValueError(f"latency must be in [0, 10) s, got {self.latency}")
        object.__setattr__(self, "path", self.path.strip("/"))

    def _url(self, password: str) -> str:
        auth = ""
        if self.user:
            auth = f"{quote(self.user, safe='')}:{password}@"
        return f"rtsp://{auth}{self.host}:{self.port}/{self.path}"

    def url(self) -> str:
        """The full URL with credentials, for FFmpeg only: never log it."""
        return self._url(quote(self.password, safe=""))

    def redacted_url(self) -> str:
        """The URL with the password replaced by ``***``, safe for logs and messages."""
        return self._url("***" if self.password else "")


def tapo_path(quality: str) -> str:
    """Stream path for a Tapo quality name: ``hd`` -> ``stream1``, ``sd`` -> ``stream2``."""
    try:
        return TAPO_STREAMS[quality]
    except KeyError:
        raise ValueError(f"stream quality must be 'hd' or 'sd', got {quality!r}") from None


@dataclass(frozen=True)
class ReaderStatus:
    """Health of the stream, for diagnostics.

    Attributes
    ----------
    state : str
        ``connecting``, ``connected``, ``reconnecting``, ``failing`` or ``stopped``.
    reason : str
        Why the state is not ``connected`` (what to check), empty when connected.
    frames : int
        Frames received since start.
    reconnects : int
        Successful connections after the first.
    failures : int
        Consecutive failed attempts (0 when connected).
    last_frame_stamp : float | None
        Arrival stamp of the newest frame.
    """

    state: str
    reason: str
    frames: int
    reconnects: int
    failures: int
    last_frame_stamp: float | None


# OpenCV reads its FFmpeg options from the environment at open time: opens that set them
# are serialised so that two readers opening at once cannot see each other's options.
_CAPTURE_OPTIONS_LOCK = threading.Lock()


class Capture(Protocol):
    """The part of ``cv2.VideoCapture`` the reader uses."""

    def isOpened(self) -> bool: ...
    def grab(self) -> bool: ...
    def retrieve(self) -> tuple[bool, np.ndarray | None]: ...
    def release(self) -> None: ...


def open_opencv_capture(config: RtspConfig) -> Capture:
    """Open the stream with OpenCV's FFmpeg backend and the configured timeouts.

    OpenCV takes FFmpeg's demuxer options only from the ``OPENCV_FFMPEG_CAPTURE_OPTIONS``
    environment variable, read at open time; it is set for the duration of this open only
    (unless the user set it), so that other captures in the process (a video file, say) keep
    FFmpeg's defaults. Besides
    the transport, ``fflags;nobuffer`` and a 1 s ``analyzeduration`` stop FFmpeg from
    queueing the frames it reads while probing the stream: without them the first ~2 s of
    frames after a (re)connect are delivered in a burst and would be stamped seconds late.
    """
    import cv2  # local: the reader is importable without OpenCV for config work

    key = "OPENCV_FFMPEG_CAPTURE_OPTIONS"
    params = [
        cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
        int(config.open_timeout * 1000),
        cv2.CAP_PROP_READ_TIMEOUT_MSEC,
        int(config.read_timeout * 1000),
    ]
    ours = f"rtsp_transport;{config.transport}|fflags;nobuffer|analyzeduration;1000000"
    with _CAPTURE_OPTIONS_LOCK:
        set_here = key not in os.environ
        if set_here:
            os.environ[key] = ours
        try:
            return cv2.VideoCapture(config.url(), cv2.CAP_FFMPEG, params)
        finally:
            if set_here:
                os.environ.pop(key, None)


def diagnose(config: RtspConfig, timeout: float = 2.0) -> str:
    """Explain why the stream does not open: :func:`diagnose_problem`'s sentence."""
    return diagnose_problem(config, timeout).reason


def diagnose_problem(config: RtspConfig, timeout: float = 2.0) -> RtspProblem:
    """Explain why the stream does not open, by talking RTSP to the camera directly.

    FFmpeg prints the reason (refused, 401, 404) on stderr only, so the reader asks the
    server itself: TCP connect, then DESCRIBE (answering a Basic or Digest challenge).

    Returns
    -------
    problem : RtspProblem
        Its kind and a sentence saying what is wrong and what to check; never contains the
        password.
    """
    where = f"{config.host}:{config.port}"
    try:
        sock = socket.create_connection((config.host, config.port), timeout=timeout)
    except TimeoutError:
        return RtspProblem(
            UNREACHABLE,
            f"camera unreachable: no answer from {where} within {timeout:.0f} s; check the IP "
            "address (Tapo app > camera > Device info), that the camera is powered and on the "
            "same network, and that no firewall blocks TCP port 554",
        )
    except OSError as err:
        return RtspProblem(
            UNREACHABLE,
            f"camera unreachable: cannot connect to {where} ({err.strerror or err}); check the "
            "IP address, that the camera is powered and on the same network, and that RTSP is "
            "enabled (a Tapo needs a camera account: Advanced settings > Camera account)",
        )
    try:
        sock.settimeout(timeout)
        code, headers = _describe(sock, config, None)
        if code == 401:
            challenge = headers.get("www-authenticate", "")
            if not config.user:
                return RtspProblem(
                    NO_CREDENTIALS,
                    f"{config.redacted_url()} needs credentials: set the camera account user "
                    "and password (Tapo app > camera > Advanced settings > Camera account)",
                )
            code, headers = _describe(sock, config, challenge)
            if code == 401:
                return RtspProblem(
                    BAD_CREDENTIALS,
                    f"wrong RTSP credentials for {config.redacted_url()}: the camera refused "
                    f"user {config.user!r}; use the camera account made in the Tapo app "
                    "(Advanced settings > Camera account), not the TP-Link cloud account",
                )
        if code == 404:
            return RtspProblem(
                NOT_FOUND,
                f"stream path /{config.path} not found on {where}: a Tapo serves /stream1 "
                "(HD) and /stream2 (SD)",
            )
        if code == 200:
            return RtspProblem(
                NO_FRAMES,
                f"{config.redacted_url()} answers DESCRIBE but no frame could be decoded "
                f"within {config.open_timeout:.0f} s; the camera may be busy (a Tapo serves "
                "at most a few RTSP clients), in privacy mode, or the network too slow "
                "(try stream_quality: sd)",
            )
        return RtspProblem(OTHER, f"{where} answered DESCRIBE with RTSP status {code}")
    except (OSError, ValueError) as err:
        return RtspProblem(
            NOT_RTSP, f"{where} accepted TCP but did not speak RTSP ({err}); is the port right?"
        )
    finally:
        sock.close()


def _describe(
    sock: socket.socket, config: RtspConfig, challenge: str | None
) -> tuple[int, dict[str, str]]:
    """Send one DESCRIBE (with credentials answering ``challenge`` if given); return status."""
    url = f"rtsp://{config.host}:{config.port}/{config.path}"
    lines = [
        f"DESCRIBE {url} RTSP/1.0",
        f"CSeq: {2 if challenge else 1}",
        "Accept: application/sdp",
    ]
    if challenge is not None:
        lines.append("Authorization: " + _authorization(challenge, config, "DESCRIBE", url))
    sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(4096)
        if not chunk:
            raise ValueError("connection closed before an RTSP reply")
        data += chunk
        if len(data) > 65536:
            raise ValueError("reply header too long")
    head, _, rest = data.partition(b"\r\n\r\n")
    status_line, *header_lines = head.decode("latin-1").split("\r\n")
    parts = status_line.split(" ")
    if len(parts) < 2 or not parts[0].startswith("RTSP/") or not parts[1].isdigit():
        raise ValueError(f"not an RTSP reply: {status_line[:40]!r}")
    headers: dict[str, str] = {}
    for line in header_lines:
        if ":" in line:
            key, value = line.split(":", 1)
            headers[key.strip().lower()] = value.strip()
    # Read (and drop) the body so the connection can carry the next request.
    remaining = int(headers.get("content-length", "0") or 0) - len(rest)
    while remaining > 0:
        chunk = sock.recv(min(remaining, 65536))
        if not chunk:
            break
        remaining -= len(chunk)
    return int(parts[1]), headers


def _authorization(challenge: str, config: RtspConfig, method: str, uri: str) -> str:
    """The Authorization header value answering a Basic or Digest (RFC 2617, MD5) challenge."""
    if challenge.lower().startswith("digest"):
        fields = dict(re.findall(r'(\w+)="?([^",]*)"?', challenge[6:]))
        realm, nonce = fields.get("realm", ""), fields.get("nonce", "")

        def md5(text: str) -> str:
            return hashlib.md5(text.encode()).hexdigest()

        ha1 = md5(f"{config.user}:{realm}:{config.password}")
        response = md5(f"{ha1}:{nonce}:{md5(f'{method}:{uri}')}")
        return (
            f'Digest username="{config.user}", realm="{realm}", nonce="{nonce}", '
            f'uri="{uri}", response="{response}"'
        )
    token = base64.b64encode(f"{config.user}:{config.password}".encode()).decode()
    return f"Basic {token}"


class RtspReader:
    """Background reader keeping only the newest frame of an RTSP stream.

    Parameters
    ----------
    config : RtspConfig
    clock : callable returning float, optional
        Stamps frames at arrival (default ``time.time``, i.e. ROS wall-clock time).
    open_capture : callable, optional
        ``open_capture(config) -> Capture``; default :func:`open_opencv_capture`. Tests may
        pass a fake.
    diagnose_fn : callable, optional
        ``diagnose_fn(config) -> RtspProblem`` (or a plain ``str``) explaining a failed
        open; default :func:`diagnose_problem`. A problem of a kind in
        :data:`GIVE_UP_KINDS` (credentials) ends the retries: state ``failed``.
    """

    def __init__(
        self,
        config: RtspConfig,
        clock: Callable[[], float] = time.time,
        open_capture: Callable[[RtspConfig], Capture] = open_opencv_capture,
        diagnose_fn: Callable[[RtspConfig], RtspProblem | str] | None = None,
    ) -> None:
        self.config = config
        self._clock = clock
        self._open = open_capture
        self._diagnose = diagnose_fn if diagnose_fn is not None else diagnose_problem
        self._gave_up = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame: Frame | None = None
        self._seq = 0
        self._returned_seq = 0
        self._state = STOPPED
        self._reason = "not started"
        self._frames = 0
        self._connections = 0
        self._failures = 0

    # -- public API ----------------------------------------------------------------------
    def start(self) -> RtspReader:
        """Start the reader thread (idempotent); returns self."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._gave_up = False
            self._set_state(CONNECTING, f"opening {self.config.redacted_url()}")
            self._thread = threading.Thread(target=self._run, name="rtsp-reader", daemon=True)
            self._thread.start()
        return self

    def latest(self) -> Frame | None:
        """Return the newest frame not returned before, or None when there is none."""
        with self._lock:
            if self._frame is None or self._seq == self._returned_seq:
                return None
            self._returned_seq = self._seq
            return self._frame

    def status(self) -> ReaderStatus:
        """Current health of the stream."""
        with self._lock:
            return ReaderStatus(
                state=self._state,
                reason=self._reason,
                frames=self._frames,
                reconnects=max(self._connections - 1, 0),
                failures=self._failures,
                last_frame_stamp=None if self._frame is None else self._frame.stamp,
            )

    def close(self, timeout: float | None = None) -> None:
        """Stop the thread and release the stream (waits up to the longer FFmpeg timeout + 1 s)."""
        self._stop.set()
        thread = self._thread
        if thread is not None:
            if timeout is None:
                timeout = max(self.config.read_timeout, self.config.open_timeout) + 1.0
            thread.join(timeout=timeout)
            if thread.is_alive():
                LOG.warning("RTSP reader thread did not stop in time; it is a daemon and exits")
        self._set_state(STOPPED, "closed")

    def __enter__(self) -> RtspReader:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the thread ----------------------------------------------------------------------
    def _set_state(self, state: str, reason: str) -> None:
        with self._lock:
            changed = state != self._state or reason != self._reason
            self._state, self._reason = state, reason
        if changed and state == FAILED:
            LOG.error("RTSP %s: %s", state, reason)
        elif changed and state in (RECONNECTING, FAILING):
            LOG.warning("RTSP %s: %s", state, reason)
        elif changed and state == CONNECTED:
            LOG.info("RTSP connected to %s", self.config.redacted_url())

    def _run(self) -> None:
        delay = self.config.backoff_initial
        while not self._stop.is_set():
            cap = self._try_open()
            if self._gave_up:
                break
            if cap is not None:
                frames_before = self._frames
                reason = self._pump(cap)
                cap.release()
                if self._stop.is_set():
                    break
                self._set_state(RECONNECTING, reason)
                if self._frames > frames_before:
                    delay = self.config.backoff_initial
                    continue  # reconnect at once after a drop of a working stream
                # opened but gave no frame (e.g. the camera's client limit): back off too
            if self._stop.wait(delay):
                break
            delay = min(delay * 2.0, self.config.backoff_max)

    def _try_open(self) -> Capture | None:
        try:
            cap = self._open(self.config)
            opened = cap.isOpened()
        except Exception as err:
            cap, opened = None, False
            reason = f"opening {self.config.redacted_url()} raised {type(err).__name__}"
        else:
            reason = ""
        if opened:
            with self._lock:
                self._failures = 0
                self._connections += 1
            return cap
        if cap is not None:
            cap.release()
        kind = OTHER
        if not reason:
            try:
                problem = self._diagnose(self.config)
            except Exception as err:
                problem = f"could not open {self.config.redacted_url()} ({type(err).__name__})"
            if isinstance(problem, RtspProblem):
                kind, reason = problem.kind, problem.reason
            else:
                reason = str(problem)
        with self._lock:
            self._failures += 1
            failures = self._failures
        if kind in GIVE_UP_KINDS:
            self._gave_up = True
            self._set_state(
                FAILED,
                f"{reason}. Not retrying: cameras lock the account after repeated failed "
                "logins; fix the credentials and restart the driver",
            )
        elif failures >= self.config.failing_after:
            self._set_state(FAILING, f"{reason} ({failures} attempts; retrying)")
        else:
            self._set_state(RECONNECTING, reason)
        return None

    def _pump(self, cap: Capture) -> str:
        """Read frames until the stream drops or stop is requested; return why it ended."""
        first = True
        while not self._stop.is_set():
            if not cap.grab():
                return (
                    f"stream dropped: no frame from {self.config.redacted_url()} within "
                    f"{self.config.read_timeout:.1f} s"
                )
            stamp = self._clock() - self.config.latency
            ok, image = cap.retrieve()
            if not ok or image is None:
                continue  # undecodable frame (e.g. before the first key frame)
            frame = Frame(image=image, stamp=stamp, encoding="bgr8" if image.ndim == 3 else "mono8")
            with self._lock:
                self._frame = frame
                self._seq += 1
                self._frames += 1
            if first:
                self._set_state(CONNECTED, "")
                first = False
        return "stopped"


def status_fields(status: ReaderStatus, now: float) -> dict[str, Any]:
    """Diagnostic key/values for a reader status (``stream_state``, ``stream_reason``, ...)."""
    age = -1.0 if status.last_frame_stamp is None else max(now - status.last_frame_stamp, 0.0)
    return {
        "stream_state": status.state,
        "stream_reason": status.reason,
        "stream_frames": status.frames,
        "stream_reconnects": status.reconnects,
        "stream_failures": status.failures,
        "stream_last_frame_age_s": round(age, 3),
    }
