"""Tapo pan/tilt camera (C200/C210 and similar): the ``PanTiltCamera`` and the driver entry point.

:class:`TapoCamera` is the ``PanTiltCamera`` a node uses: frames from
:mod:`saccade_ros.cameras.rtsp`, pan/tilt planned by :class:`~saccade_ros.cameras.tapo_ptz.TapoPtz`
(dead reckoning, pure logic) and executed over pytapo by a worker thread, so that a slow
camera never blocks the node. Settings and parameters are in
:mod:`saccade_ros.cameras.tapo_config`, the error taxonomy in
:mod:`saccade_ros.cameras.tapo_errors`. This module is what the registry maps the driver
name ``tapo`` to: ``make_camera``, ``PARAMETERS``, ``COMMON_DEFAULTS``.

pytapo is imported lazily: without it the package still imports, frames still stream,
and the diagnostics say how to install it.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from saccade_ros.cameras.base import Frame, JointLimits, PanTiltState
from saccade_ros.cameras.rtsp import FAILED, FAILING, RtspReader, diagnose, status_fields
from saccade_ros.cameras.tapo_config import (
    COMMON_DEFAULTS,
    PARAMETERS,
    TapoConfig,
    tapo_config_from_params,
)
from saccade_ros.cameras.tapo_errors import PYTAPO_PIN
from saccade_ros.cameras.tapo_ptz import Action, Calibrate, Connect, TapoPtz

#: The driver contract of saccade_ros.cameras.registry, and the camera.
__all__ = ["COMMON_DEFAULTS", "PARAMETERS", "TapoCamera", "make_camera", "pytapo_client"]

LOG = logging.getLogger(__name__)


class TapoClient(Protocol):
    """The pytapo ``Tapo`` methods the driver uses (pytapo 3.4.x names)."""

    def moveMotor(self, x: int, y: int) -> Any: ...

    def calibrateMotor(self) -> Any: ...


def pytapo_client(config: TapoConfig) -> TapoClient:
    """Log in with pytapo (imported here, so the package works without it)."""
    try:
        from pytapo import Tapo
    except ImportError as err:
        raise ImportError(f"pytapo is not installed: pip install {PYTAPO_PIN}") from err
    return Tapo(config.host, config.control_user, config.control_password)


class TapoCamera:
    """A Tapo pan/tilt camera implementing ``PanTiltCamera``.

    Parameters
    ----------
    config : TapoConfig
    clock : callable returning float
        Wall-clock seconds (default ``time.time``); stamps frames and times moves. The
        ``now`` arguments of the protocol are ignored: hardware runs on its own clock.
    client_factory : callable, optional
        ``client_factory(config) -> TapoClient``; default :func:`pytapo_client`.
    reader : RtspReader, optional
        Frame source; default a reader for ``config.rtsp``.
    threaded : bool
        Run pan/tilt in a worker thread (default). Tests pass False and call ``process``.
    start_reader : bool
        Start the frame reader now (default); False leaves it stopped (pan/tilt-only use).
    output_size : (width, height), optional
        Resize frames to this size (``cv2.INTER_AREA``); None keeps the stream's size.
    """

    def __init__(
        self,
        config: TapoConfig,
        clock: Callable[[], float] = time.time,
        client_factory: Callable[[TapoConfig], TapoClient] = pytapo_client,
        reader: RtspReader | None = None,
        threaded: bool = True,
        start_reader: bool = True,
        output_size: tuple[int, int] | None = None,
    ) -> None:
        if output_size is not None and not (
            16 <= output_size[0] <= 8192 and 16 <= output_size[1] <= 8192
        ):
            raise ValueError(f"output size must be 16..8192 px, got {output_size}")
        self.config = config
        self.output_size = output_size
        self.limits: JointLimits = config.limits
        self._clock = clock
        self._factory = client_factory
        self._client: TapoClient | None = None
        self._ptz = TapoPtz(config)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        assert config.rtsp is not None
        self.reader = reader if reader is not None else RtspReader(config.rtsp, clock=clock)
        if start_reader:
            self.reader.start()
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name="tapo-ptz", daemon=True)
            self._thread.start()

    # -- PanTiltCamera -------------------------------------------------------------------
    def read_frame(self, now: float) -> Frame | None:
        """Newest RTSP frame not returned yet (stamped at arrival), or None."""
        frame = self.reader.latest()
        if frame is None or self.output_size is None:
            return frame
        h, w = frame.image.shape[:2]
        if (w, h) == self.output_size:
            return frame
        import cv2  # local: OpenCV is only needed once frames flow

        image = cv2.resize(frame.image, self.output_size, interpolation=cv2.INTER_AREA)
        return Frame(image=image, stamp=frame.stamp, encoding=frame.encoding)

    def read_state(self, now: float) -> PanTiltState:
        """Dead-reckoned pan/tilt (the camera cannot report its position)."""
        with self._lock:
            return self._ptz.state(self._clock())

    def command(self, pan: float, tilt: float, now: float) -> None:
        """Queue an absolute target; the worker turns it into relative moves."""
        with self._lock:
            self._ptz.request(pan, tilt)
        self._wake.set()

    def close(self) -> None:
        """Stop the worker and the stream, log out."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            # A pytapo request in flight cannot be interrupted (up to its 10 s timeout); the
            # worker is a daemon, so do not hold up the node's shutdown for it.
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                LOG.warning("Tapo: a pan/tilt request is still in flight at shutdown")
        self.reader.close(timeout=2.0)
        client, self._client = self._client, None
        close = getattr(client, "close", None)
        if callable(close):
            try:
                close()
            except Exception as err:
                LOG.debug("pytapo close failed: %s", type(err).__name__)

    # -- extras for the node -------------------------------------------------------------
    def diagnostics(self, now: float | None = None) -> dict[str, Any]:
        """Stream and pan/tilt health as flat key/values (own clock; ``now`` is ignored).

        ``_level`` (0 ok, 1 warn, 2 error) and ``_message`` summarise the worst problem.
        """
        now = self._clock()
        with self._lock:
            fields = self._ptz.diagnostics(now)
            disabled = self._ptz.disabled
        stream = self.reader.status()
        fields.update(status_fields(stream, now))
        level, message = 0, f"stream {stream.state}, pan/tilt {fields['ptz_state']}"
        if stream.state != "connected" or fields["ptz_error"]:
            level = 1
            message = stream.reason if stream.state != "connected" else fields["ptz_error"]
        if disabled is not None or stream.state in (FAILING, FAILED):
            level = 2
            message = disabled.message if disabled is not None else stream.reason
        fields["_level"], fields["_message"] = level, message
        return fields

    @property
    def ptz(self) -> TapoPtz:
        """The pan/tilt model (read it under no assumption of thread safety)."""
        return self._ptz

    def process(self) -> Action | None:
        """Plan and execute at most one action now (what the worker does in a loop)."""
        with self._lock:
            action = self._ptz.plan(self._clock())
        if action is None:
            return None
        started = self._clock()
        error: BaseException | None = None
        try:
            if isinstance(action, Connect):
                self._client = self._factory(self.config)
            elif self._client is None:
                raise RuntimeError("pan/tilt client missing")
            elif isinstance(action, Calibrate):
                LOG.info(
                    "Tapo: calibrating pan/tilt (%s), ~%.0f s",
                    action.reason,
                    self.config.calibration_time,
                )
                self._client.calibrateMotor()
            else:
                self._client.moveMotor(action.x, action.y)
        except Exception as err:
            error = err
        finished = self._clock()
        with self._lock:
            problem = self._ptz.done(action, started, finished, error)
        if problem is not None:
            log = LOG.error if problem.retry_after is None else LOG.warning
            log("Tapo: %s", problem.message)
        elif isinstance(action, Connect):
            LOG.info("Tapo: pan/tilt connected to %s", self.config.host)
        return action

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                action = self.process()
            except Exception:
                LOG.exception("Tapo pan/tilt worker error")
                with self._lock:
                    self._ptz.cancel_in_flight()
                action = None
            if action is None:
                self._wake.wait(0.02)
                self._wake.clear()


# -- the driver entry point (saccade_ros.cameras.registry) -------------------------------


def make_camera(params: Mapping[str, Any]) -> TapoCamera:
    """Build and start a :class:`TapoCamera` from camera_driver parameters (registry contract).

    Empty passwords are taken from ``TAPO_CONTROL_PASSWORD`` / ``TAPO_RTSP_PASSWORD`` so
    they need not sit in a YAML file. Fails fast with ``OSError`` when nothing answers on the
    RTSP port (wrong IP is the most common first-run mistake); later drops are retried.
    """
    values = dict(params)
    for key, env in (
        ("tapo.control_password", "TAPO_CONTROL_PASSWORD"),
        ("tapo.rtsp_password", "TAPO_RTSP_PASSWORD"),
    ):
        if not values.get(key):
            values[key] = os.environ.get(env, "")
    config = tapo_config_from_params(values)
    assert config.rtsp is not None
    try:
        socket.create_connection((config.host, config.rtsp.port), timeout=3.0).close()
    except OSError:
        raise OSError(diagnose(config.rtsp, timeout=3.0)) from None
    size = None
    if bool(values.get("tapo.resize", True)) and "width" in values and "height" in values:
        size = (int(values["width"]), int(values["height"]))
    camera = TapoCamera(config, output_size=size)
    pan, tilt = float(values.get("initial_pan", 0.0)), float(values.get("initial_tilt", 0.0))
    if (pan, tilt) != (config.home_pan, config.home_tilt):
        camera.command(*config.limits.clamp(pan, tilt), time.time())
    return camera
