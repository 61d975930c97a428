"""Tapo pan/tilt camera (C200/C210 and similar): RTSP frames + pytapo relative moves, dead-reckoned.

Tapo cameras move only *relative* to where they are, in whole degrees, and cannot report
their position. :class:`TapoPtz` (pure logic, no I/O) keeps a dead-reckoned pan/tilt: it
turns absolute targets into relative ``moveMotor(x, y)`` steps, skips steps below the
motor's minimum, models how long a move takes (so ``joint_states`` says ``moving``), and
re-zeroes with the camera's own calibration sweep (``calibrateMotor()``) at start-up and
whenever a move hits an end stop (error -64304). :class:`TapoCamera` is the
``PanTiltCamera`` a node uses: frames from :mod:`saccade_ros.cameras.rtsp`, moves executed by
a worker thread so that a slow camera never blocks the node.

Sign conventions (checked against pytapo 3.4.30 and the Home Assistant Tapo integration,
whose "move right" button sends ``moveMotor(+deg, 0)`` and "move up" ``moveMotor(0, +deg)``):
pytapo's ``x`` positive turns the camera to its right (clockwise seen from above) and ``y``
positive tilts it up. This package's pan is positive counter-clockwise and tilt positive
down (DESIGN.md), so ``x = -Δpan`` and ``y = -Δtilt`` in degrees; ``invert_pan`` /
``invert_tilt`` flip an axis for a camera mounted upside down.

pytapo is imported lazily: without it the package still imports, frames still stream,
and the diagnostics say how to install it.
"""

from __future__ import annotations

import logging
import math
import os
import re
import socket
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol

from saccade_ros.cameras.base import Frame, JointLimits, PanTiltState
from saccade_ros.cameras.registry import DriverParameter
from saccade_ros.cameras.rtsp import RtspConfig, RtspReader, diagnose, status_fields, tapo_path

LOG = logging.getLogger(__name__)

PYTAPO_PIN = "pytapo==3.4.30"

#: pytapo's x positive = camera turns right (clockwise from above) = negative pan here.
PYTAPO_PAN_SIGN = -1.0
#: pytapo's y positive = camera tilts up = negative tilt here (tilt positive = down).
PYTAPO_TILT_SIGN = -1.0

# Error kinds (TapoError.kind).
CREDENTIALS = "credentials"
THIRD_PARTY = "third_party"
LOCKOUT = "lockout"
UNREACHABLE = "unreachable"
END_STOP = "end_stop"
BUSY = "busy"
PRIVACY = "privacy"
PRIVACY_ZONE = "privacy_zone"
UNSUPPORTED = "unsupported"
MISSING_PYTAPO = "missing_pytapo"
REFUSED = "refused"


#: Default soft limits: pan ±160° (a C200/C210 turns about ±170°), tilt ±30° around level.
TAPO_LIMITS = JointLimits(
    pan_min=-math.radians(160.0),
    pan_max=math.radians(160.0),
    tilt_min=-math.radians(30.0),
    tilt_max=math.radians(30.0),
)


class TapoClient(Protocol):
    """The pytapo ``Tapo`` methods the driver uses (pytapo 3.4.x names)."""

    def moveMotor(self, x: int, y: int) -> Any: ...

    def calibrateMotor(self) -> Any: ...


@dataclass(frozen=True)
class TapoConfig:
    """Settings of a Tapo pan/tilt camera (radians, seconds).

    Attributes
    ----------
    host : str
        Camera IP address.
    control_user, control_password : str
        Login for pan/tilt (pytapo). Current firmware: user ``admin`` and the password of
        the TP-Link (Tapo app) cloud account; "Third-Party Compatibility" must be on in the
        app (Me > Tapo Lab > Third-Party Compatibility). Older firmware also accepts the
        camera account.
    rtsp_user, rtsp_password : str
        The camera account for the video stream (Tapo app > camera > Advanced settings >
        Camera account).
    stream_quality : str
        ``hd`` (``/stream1``) or ``sd`` (``/stream2``).
    limits : JointLimits
        Soft limits; targets are clamped into them. Keep them a few degrees inside the
        mechanical range so that normal moves never hit an end stop.
    pan_speed, tilt_speed : float
        rad/s, motor speeds of the move-time model.
    move_latency : float
        s, from sending ``moveMotor`` to the start of the motion.
    settle_time : float
        s, after the modelled end of a move during which the state still says ``moving``.
    min_step : float
        rad; an axis whose remaining error is below this is not moved (the motor ignores or
        overshoots tiny steps). Moves are also rounded to whole degrees.
    calibrate_on_start : bool
        Run the calibration sweep at start-up so that the estimate starts at home.
    rezero_on_end_stop : bool
        On error -64304 (end stop), run the calibration sweep and retry the target once.
    calibration_time : float
        s the calibration sweep takes (state says ``moving``; commands wait).
    home_pan, home_tilt : float
        rad, where the camera points after calibration, in the package convention; also
        the assumed start position without ``calibrate_on_start``.
    invert_pan, invert_tilt : bool
        Flip an axis (camera mounted upside down).
    retry_initial, retry_max : float
        s, backoff for reconnecting to an unreachable camera / retrying a busy motor.
    rtsp : RtspConfig
        Derived stream settings (built by :func:`tapo_config_from_params`).
    """

    host: str
    control_user: str = "admin"
    control_password: str = field(default="", repr=False)
    rtsp_user: str = ""
    rtsp_password: str = field(default="", repr=False)
    stream_quality: str = "hd"
    limits: JointLimits = TAPO_LIMITS
    pan_speed: float = math.radians(30.0)
    tilt_speed: float = math.radians(20.0)
    move_latency: float = 0.4
    settle_time: float = 0.3
    min_step: float = math.radians(2.0)
    calibrate_on_start: bool = True
    rezero_on_end_stop: bool = True
    calibration_time: float = 25.0
    home_pan: float = 0.0
    home_tilt: float = 0.0
    invert_pan: bool = False
    invert_tilt: bool = False
    retry_initial: float = 1.0
    retry_max: float = 30.0
    rtsp: RtspConfig | None = None

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("host must be the camera's IP address, got an empty string")
        tapo_path(self.stream_quality)  # validates hd/sd
        checks = {
            "pan_speed": (self.pan_speed, 1e-3, 10.0),
            "tilt_speed": (self.tilt_speed, 1e-3, 10.0),
            "move_latency": (self.move_latency, 0.0, 10.0),
            "settle_time": (self.settle_time, 0.0, 10.0),
            "min_step": (self.min_step, 0.0, math.radians(20.0)),
            "calibration_time": (self.calibration_time, 0.0, 120.0),
            "home_pan": (self.home_pan, -math.pi, math.pi),
            "home_tilt": (self.home_tilt, -math.pi / 2, math.pi / 2),
            "retry_initial": (self.retry_initial, 0.01, 600.0),
            "retry_max": (self.retry_max, 0.01, 3600.0),
        }
        for name, (value, lo, hi) in checks.items():
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value}")
        if self.retry_max < self.retry_initial:
            raise ValueError(
                f"retry_max ({self.retry_max}) must be >= retry_initial ({self.retry_initial})"
            )
        if self.rtsp is None:
            object.__setattr__(
                self,
                "rtsp",
                RtspConfig(
                    host=self.host,
                    user=self.rtsp_user,
                    password=self.rtsp_password,
                    path=tapo_path(self.stream_quality),
                ),
            )


# -- errors ------------------------------------------------------------------------------


@dataclass(frozen=True)
class TapoError:
    """A pytapo failure, classified.

    Attributes
    ----------
    kind : str
        One of the kind constants of this module (``credentials``, ``end_stop``, ...).
    message : str
        What happened and what the user should do (never contains a password).
    retry_after : float | None
        Seconds after which trying again may help; None = do not retry (user must act).
    code : int | None
        The Tapo error code when there was one (e.g. -64304).
    """

    kind: str
    message: str
    retry_after: float | None
    code: int | None = None


_CODE_RE = re.compile(r'"error_code":\s*(-?\d+)|error_code=(-?\d+)')
_SUSPENSION_RE = re.compile(r"Try again in (\d+) seconds")


def error_code(err: BaseException) -> int | None:
    """The Tapo error code in a pytapo exception (``"error_code": -64304`` in its text)."""
    code = getattr(err, "code", None)
    if isinstance(code, int):
        return code
    m = _CODE_RE.search(str(err))
    if m:
        return int(m.group(1) or m.group(2))
    return None


def classify_error(err: BaseException, host: str = "the camera") -> TapoError:
    """Turn a pytapo (or network) exception into a :class:`TapoError` with advice.

    pytapo raises plain ``Exception`` with texts such as ``"Invalid authentication data"``
    or ``"Error: Maximum Pan/Tilt range reached (MOTOR_LOCKED_ROTOR), Response: {...
    "error_code": -64304}"``; ``requests`` raises ``OSError`` subclasses when the camera
    cannot be reached.
    """
    text = str(err)
    code = error_code(err)
    if isinstance(err, ImportError):
        return TapoError(
            MISSING_PYTAPO,
            f"pytapo is not installed, so pan/tilt is off (frames still work): "
            f"pip install {PYTAPO_PIN}",
            None,
        )
    if code == -64304 or "MOTOR_LOCKED_ROTOR" in text:
        return TapoError(
            END_STOP,
            "the camera hit its end stop (error -64304, maximum pan/tilt range reached): the "
            "dead-reckoned position had drifted or the target is outside the mechanical range; "
            "re-zeroing by calibration. If it repeats, narrow pan_min/pan_max/tilt_min/tilt_max",
            0.0,
            -64304,
        )
    m = _SUSPENSION_RE.search(text)
    if m or "Temporary Suspension" in text:
        wait = float(m.group(1)) if m else 1800.0
        return TapoError(
            LOCKOUT,
            f"{host} locked logins after failed attempts; it accepts them again in "
            f"{wait:.0f} s. Check control_user/control_password meanwhile (every failed try "
            "extends the lock)",
            wait,
            code,
        )
    if code == -40211 or "pake_register failed" in text:
        return TapoError(
            THIRD_PARTY,
            f"{host} refuses third-party logins: turn on Third-Party Compatibility in the Tapo "
            "app (Me > Tapo Lab > Third-Party Compatibility), wait a minute, restart the driver",
            None,
            code,
        )
    if "Invalid authentication data" in text or code in (-40209, -40411, -40401, 401, -1501):
        return TapoError(
            CREDENTIALS,
            f"{host} rejected the pan/tilt login: set control_user to 'admin' and "
            "control_password to your TP-Link (Tapo app) account password, not the camera "
            "account; also make sure Third-Party Compatibility is on in the Tapo app (Me > "
            "Tapo Lab > Third-Party Compatibility). The driver stops trying (the camera locks "
            "out repeated failed logins)",
            None,
            code,
        )
    if code == -64324:
        return TapoError(
            PRIVACY,
            f"{host} is in privacy mode and refuses moves: turn privacy mode off in the Tapo "
            "app (camera > Privacy mode)",
            5.0,
            code,
        )
    if code == -64336:
        return TapoError(
            PRIVACY_ZONE,
            "the camera refused the move: the target lies in a privacy zone set in the Tapo "
            "app; remove the zone or narrow the pan/tilt limits",
            None,
            code,
        )
    if code == -64303:
        return TapoError(
            BUSY,
            "the motor is busy (patrol/cruise, motion tracking or a move in progress); turn "
            "off patrol and 'Smart Track' in the Tapo app. Retrying",
            1.0,
            code,
        )
    if code in (-40105, -40106, -40210) or "Method does not exist" in text:
        return TapoError(
            UNSUPPORTED,
            f"{host} does not accept pan/tilt commands (error {code}): it has no motor "
            "(e.g. C100/C110) or its firmware does not expose motorMove; use a C200/C210-class "
            "camera or set driver: sim",
            None,
            code,
        )
    if isinstance(err, OSError) or "Failed to establish a new connection" in text:
        return TapoError(
            UNREACHABLE,
            f"{host} is unreachable for pan/tilt ({type(err).__name__}): check the IP "
            "address, that the camera is powered and on this network, and that TCP port 443 "
            "is not blocked. Retrying",
            1.0,
            code,
        )
    return TapoError(
        REFUSED,
        f"the camera refused the command (error {code}): {_scrub(text)}. Update the camera "
        "firmware in the Tapo app; if it persists, report the error code",
        5.0,
        code,
    )


def _scrub(text: str, limit: int = 160) -> str:
    """First ``limit`` characters of an error text, without JSON payload noise."""
    text = text.split(", Response:")[0]
    return text[:limit]


# -- the PTZ model (pure) ----------------------------------------------------------------


@dataclass(frozen=True)
class Connect:
    """Create the pytapo client (logs in)."""


@dataclass(frozen=True)
class Calibrate:
    """Run the camera's calibration sweep; the estimate becomes home afterwards."""

    reason: str


@dataclass(frozen=True)
class Move:
    """One relative ``moveMotor(x, y)`` call (whole degrees, pytapo convention).

    ``pan``/``tilt`` are the estimated position after the move (rad, package convention).
    """

    x: int
    y: int
    pan: float
    tilt: float


Action = Connect | Calibrate | Move


class TapoPtz:
    """Dead-reckoned pan/tilt of a Tapo camera; plans relative moves, models their timing.

    Not thread-safe and does no I/O: the caller runs ``plan`` -> executes the action ->
    ``done``. Times are seconds on the caller's clock.
    """

    def __init__(self, config: TapoConfig) -> None:
        self.config = config
        self.limits = config.limits
        self._pan, self._tilt = config.home_pan, config.home_tilt
        # Motion segment: from (p0, t0) at time seg_start to (pan, tilt) at seg_end.
        self._p0, self._t0 = self._pan, self._tilt
        self._seg_start = self._seg_end = -math.inf
        self._busy_until = -math.inf
        self._calibrating = False
        self._in_flight: Action | None = None
        self._connected = False
        self._connect_at = -math.inf
        self._retry_delay = config.retry_initial
        self._retry_at = -math.inf
        self._disabled: TapoError | None = None
        self._needs_calibration: str | None = (
            "start-up calibration" if config.calibrate_on_start else None
        )
        self._zeroed = False
        self._target: tuple[float, float] | None = None
        self._end_stop_retry: tuple[float, float] | None = None
        self.last_error: TapoError | None = None
        self.moves = 0
        self.calibrations = 0
        self.end_stops = 0

    # -- inputs --------------------------------------------------------------------------
    def request(self, pan: float, tilt: float) -> None:
        """Set a new absolute target (rad); it replaces any target not yet started."""
        if not (math.isfinite(pan) and math.isfinite(tilt)):
            raise ValueError(f"target must be finite, got pan={pan}, tilt={tilt}")
        self._target = self.limits.clamp(pan, tilt)

    def plan(self, now: float) -> Action | None:
        """The next action to execute at ``now``, or None (idle, busy or disabled)."""
        if self._in_flight is not None or self._disabled is not None:
            return None
        if not self._connected:
            if now < self._connect_at:
                return None
            self._in_flight = Connect()
            return self._in_flight
        if now < self._busy_until or now < self._retry_at:
            return None
        if self._needs_calibration is not None:
            self._in_flight = Calibrate(self._needs_calibration)
            return self._in_flight
        if self._target is None:
            return None
        move = self._plan_move(*self._target)
        if move is None:
            self._target = None  # already there within the minimum step
            return None
        self._in_flight = move
        return move

    def _plan_move(self, pan: float, tilt: float) -> Move | None:
        c = self.config
        dpan, dtilt = pan - self._pan, tilt - self._tilt
        sx = PYTAPO_PAN_SIGN * (-1.0 if c.invert_pan else 1.0)
        sy = PYTAPO_TILT_SIGN * (-1.0 if c.invert_tilt else 1.0)
        x = round(sx * math.degrees(dpan)) if abs(dpan) >= c.min_step else 0
        y = round(sy * math.degrees(dtilt)) if abs(dtilt) >= c.min_step else 0
        if x == 0 and y == 0:
            return None
        # The estimate moves by what was really commanded (whole degrees), so the
        # dead-reckoning error stays bounded by the rounding and the minimum step.
        new_pan = self._pan + math.radians(x) / sx
        new_tilt = self._tilt + math.radians(y) / sy
        return Move(int(x), int(y), new_pan, new_tilt)

    def done(
        self,
        action: Action,
        started: float,
        finished: float,
        error: BaseException | None = None,
    ) -> TapoError | None:
        """Record the outcome of ``action`` (sent at ``started``, returned at ``finished``).

        Returns the classified error, if any (also kept in ``last_error``).
        """
        if action != self._in_flight:
            raise ValueError(
                f"done() for {action!r}, but the action in flight is {self._in_flight!r}"
            )
        self._in_flight = None
        if error is None:
            self._succeeded(action, started, finished)
            return None
        problem = classify_error(error, self.config.host)
        self.last_error = problem
        self._failed(action, problem, finished)
        return problem

    def _succeeded(self, action: Action, started: float, finished: float) -> None:
        c = self.config
        self._retry_delay = c.retry_initial
        self._retry_at = -math.inf
        if not isinstance(action, Calibrate):  # a re-zero does not clear why it was needed
            self.last_error = None
        if isinstance(action, Connect):
            self._connected = True
            return
        if isinstance(action, Calibrate):
            self.calibrations += 1
            self._calibrating = True
            self._needs_calibration = None
            self._pan, self._tilt = c.home_pan, c.home_tilt
            self._p0, self._t0 = c.home_pan, c.home_tilt
            self._seg_start = self._seg_end = started + c.calibration_time
            self._busy_until = started + c.calibration_time
            self._zeroed = True
            return
        self.moves += 1
        self._calibrating = False
        self._p0, self._t0 = self._pan, self._tilt
        self._pan, self._tilt = action.pan, action.tilt
        duration = max(
            abs(action.x) / math.degrees(c.pan_speed), abs(action.y) / math.degrees(c.tilt_speed)
        )
        self._seg_start = started + c.move_latency
        self._seg_end = self._seg_start + duration
        self._busy_until = max(self._seg_end + c.settle_time, finished)
        if self._end_stop_retry is not None and self._target == self._end_stop_retry:
            self._end_stop_retry = None
        if self._target is not None and self._plan_move(*self._target) is None:
            self._target = None

    def _failed(self, action: Action, problem: TapoError, now: float) -> None:
        c = self.config
        if problem.kind == END_STOP and isinstance(action, Move):
            self.end_stops += 1
            self._zeroed = False
            if not c.rezero_on_end_stop:
                LOG.warning(
                    "%s (rezero_on_end_stop is off: the estimate may be wrong)", problem.message
                )
                self._target = None
                return
            if self._end_stop_retry is not None and self._end_stop_retry == self._target:
                # Hit again right after a re-zero: the target is beyond the real range.
                self.last_error = TapoError(
                    END_STOP,
                    f"target pan={self._target[0]:.3f} tilt={self._target[1]:.3f} rad is "
                    "outside the camera's mechanical range even after re-zeroing: narrow "
                    "pan_min/pan_max/tilt_min/tilt_max (README: calibrating the pan/tilt "
                    "range)",
                    None,
                    -64304,
                )
                self._target = None
                self._end_stop_retry = None
            else:
                self._end_stop_retry = self._target
            self._needs_calibration = "end stop hit"
            return
        if problem.retry_after is None:
            if problem.kind in (PRIVACY_ZONE, REFUSED) and isinstance(action, Move):
                self._target = None  # drop this target, keep accepting new ones
                return
            self._disabled = problem
            return
        if problem.kind == LOCKOUT:
            delay = problem.retry_after
        else:
            delay = max(problem.retry_after, self._retry_delay)
            self._retry_delay = min(self._retry_delay * 2.0, c.retry_max)
        if isinstance(action, Connect):
            self._connect_at = now + delay
        else:
            self._retry_at = now + delay

    def has_work(self) -> bool:
        """True while something is in flight or waiting to be done (a target, a re-zero)."""
        if self._disabled is not None:
            return False
        return (
            self._in_flight is not None
            or not self._connected
            or self._needs_calibration is not None
            or self._target is not None
        )

    def cancel_in_flight(self) -> None:
        """Forget the action in flight (its executor died); it will be planned again."""
        self._in_flight = None

    # -- outputs -------------------------------------------------------------------------
    def state(self, now: float) -> PanTiltState:
        """Estimated pan/tilt at ``now``: interpolated along the modelled move."""
        moving = (
            self._in_flight is not None and not isinstance(self._in_flight, Connect)
        ) or now < self._busy_until
        if self._calibrating and now < self._busy_until:
            return PanTiltState(self._p0, self._t0, now, moving=True)
        if now >= self._seg_end:
            return PanTiltState(self._pan, self._tilt, now, moving=moving)
        if now <= self._seg_start:
            return PanTiltState(self._p0, self._t0, now, moving=True)
        span = self._seg_end - self._seg_start
        a = (now - self._seg_start) / span
        vp, vt = (self._pan - self._p0) / span, (self._tilt - self._t0) / span
        return PanTiltState(
            self._p0 + a * (self._pan - self._p0),
            self._t0 + a * (self._tilt - self._t0),
            now,
            pan_velocity=vp,
            tilt_velocity=vt,
            moving=True,
        )

    @property
    def estimate(self) -> tuple[float, float]:
        """The dead-reckoned position once the current move ends (rad)."""
        return self._pan, self._tilt

    def diagnostics(self, now: float) -> dict[str, Any]:
        """Key/values for the node's diagnostics (``ptz_state``, ``ptz_error``, ...)."""
        if self._disabled is not None:
            state = f"failing: {self._disabled.kind}"
        elif not self._connected:
            state = "connecting"
        elif (self._calibrating and now < self._busy_until) or isinstance(
            self._in_flight, Calibrate
        ):
            state = "calibrating"
        elif self.state(now).moving:
            state = "moving"
        else:
            state = "ready"
        err = self._disabled or self.last_error
        return {
            "ptz_state": state,
            "ptz_error": "" if err is None else err.message,
            "ptz_error_code": 0 if err is None or err.code is None else err.code,
            "ptz_zeroed": self._zeroed,
            "ptz_moves": self.moves,
            "ptz_calibrations": self.calibrations,
            "ptz_end_stops": self.end_stops,
        }

    @property
    def disabled(self) -> TapoError | None:
        """The error that stopped pan/tilt for good (user action needed), or None."""
        return self._disabled


# -- the device --------------------------------------------------------------------------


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
        if disabled is not None or stream.state == "failing":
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


# -- the driver contract (saccade_ros.cameras.registry) ------------------------------------

#: The driver's own parameters, declared by camera_driver as ``tapo.<name>``.
PARAMETERS = (
    DriverParameter("host", "", "camera IP address (Tapo app > camera > Device info)"),
    DriverParameter("control_user", "admin", "pan/tilt login user (pytapo): admin"),
    DriverParameter(
        "control_password",
        "",
        "pan/tilt login password: your TP-Link (Tapo app) account password; empty = "
        "environment variable TAPO_CONTROL_PASSWORD",
    ),
    DriverParameter("rtsp_user", "", "camera account user (Advanced settings > Camera account)"),
    DriverParameter(
        "rtsp_password",
        "",
        "camera account password; empty = environment variable TAPO_RTSP_PASSWORD",
    ),
    DriverParameter("stream_quality", "hd", "hd (/stream1) or sd (/stream2)"),
    DriverParameter("rtsp_port", 554, "RTSP port"),
    DriverParameter("rtsp_transport", "tcp", "RTSP transport: tcp or udp"),
    DriverParameter("rtsp_timeout", 5.0, "s, FFmpeg open/read timeout before a reconnect"),
    DriverParameter(
        "frame_latency", 0.0, "s, subtracted from the arrival time to estimate capture time"
    ),
    DriverParameter("resize", True, "resize frames to width x height (False: native size)"),
    DriverParameter("min_step", math.radians(2.0), "rad, smallest move sent to the motor"),
    DriverParameter("settle_time", 0.3, "s, still 'moving' after the modelled end of a move"),
    DriverParameter("calibrate_on_start", True, "run the calibration sweep at start-up"),
    DriverParameter("rezero_on_end_stop", True, "calibrate and retry when a move hits an end stop"),
    DriverParameter("calibration_time", 25.0, "s, duration of the calibration sweep"),
    DriverParameter("home_pan", 0.0, "rad, pan after calibration (package convention)"),
    DriverParameter("home_tilt", 0.0, "rad, tilt after calibration (package convention)"),
    DriverParameter("invert_pan", False, "flip pan (camera mounted upside down)"),
    DriverParameter("invert_tilt", False, "flip tilt (camera mounted upside down)"),
)

#: camera_driver's common parameters with Tapo defaults (registry ``COMMON_DEFAULTS``): the
#: soft limits, the move-time model and a 16:9 C200/C210 picture, as in config/tapo.yaml.
COMMON_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "width": 640,
        "height": 360,
        "hfov": 1.2,
        "vfov": 0.7,
        "pan_min": TAPO_LIMITS.pan_min,
        "pan_max": TAPO_LIMITS.pan_max,
        "tilt_min": TAPO_LIMITS.tilt_min,
        "tilt_max": TAPO_LIMITS.tilt_max,
        "pan_speed": TapoConfig.pan_speed,
        "tilt_speed": TapoConfig.tilt_speed,
        "latency": TapoConfig.move_latency,
        "publish_ground_truth": False,
    }
)

# Config field -> node parameter, so that errors name what the user must change.
_PARAM_NAMES = {
    "pan_speed": "pan_speed",
    "tilt_speed": "tilt_speed",
    "move_latency": "latency",
    **{p.name: f"tapo.{p.name}" for p in PARAMETERS},
}


def tapo_config_from_params(params: Mapping[str, Any]) -> TapoConfig:
    """Build a ``TapoConfig`` from the camera_driver parameters (``tapo.*`` + common ones).

    Raises ``ValueError`` naming the parameter for an invalid value.
    """

    def p(name: str) -> Any:
        key = f"tapo.{name}"
        if key in params:
            return params[key]
        return next(d.default for d in PARAMETERS if d.name == name)

    try:
        host = str(p("host")).strip()
        if not host:
            raise ValueError(
                "parameter tapo.host is empty: set it to the camera's IP address (Tapo app > "
                "camera > Device info), e.g. in config/tapo.yaml"
            )
        limits = JointLimits(
            float(params.get("pan_min", TAPO_LIMITS.pan_min)),
            float(params.get("pan_max", TAPO_LIMITS.pan_max)),
            float(params.get("tilt_min", TAPO_LIMITS.tilt_min)),
            float(params.get("tilt_max", TAPO_LIMITS.tilt_max)),
        )
        quality = str(p("stream_quality"))
        rtsp = RtspConfig(
            host=host,
            user=str(p("rtsp_user")),
            password=str(p("rtsp_password")),
            port=int(p("rtsp_port")),
            path=tapo_path(quality),
            transport=str(p("rtsp_transport")),
            read_timeout=float(p("rtsp_timeout")),
            open_timeout=float(p("rtsp_timeout")),
            latency=float(p("frame_latency")),
        )
        d = TapoConfig(host=host)
        return TapoConfig(
            host=host,
            control_user=str(p("control_user")),
            control_password=str(p("control_password")),
            rtsp_user=rtsp.user,
            rtsp_password=rtsp.password,
            stream_quality=quality,
            limits=limits,
            pan_speed=float(params.get("pan_speed", d.pan_speed)),
            tilt_speed=float(params.get("tilt_speed", d.tilt_speed)),
            move_latency=float(params.get("latency", d.move_latency)),
            settle_time=float(p("settle_time")),
            min_step=float(p("min_step")),
            calibrate_on_start=bool(p("calibrate_on_start")),
            rezero_on_end_stop=bool(p("rezero_on_end_stop")),
            calibration_time=float(p("calibration_time")),
            home_pan=float(p("home_pan")),
            home_tilt=float(p("home_tilt")),
            invert_pan=bool(p("invert_pan")),
            invert_tilt=bool(p("invert_tilt")),
            rtsp=rtsp,
        )
    except ValueError as err:
        text = str(err)
        first = text.split(" ", 1)[0]
        if first in _PARAM_NAMES and not text.startswith("parameter"):
            text = f"parameter {_PARAM_NAMES[first]}{text[len(first) :]}"
        elif first in ("read_timeout", "open_timeout"):
            text = f"parameter tapo.rtsp_timeout{text[len(first) :]}"
        elif first in ("latency",):
            text = f"parameter tapo.frame_latency{text[len(first) :]}"
        elif first in ("port", "transport"):
            text = f"parameter tapo.rtsp_{first}{text[len(first) :]}"
        raise ValueError(text) from None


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
