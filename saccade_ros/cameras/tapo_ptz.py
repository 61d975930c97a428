"""Tapo pan/tilt control: the dead-reckoned position and the relative moves, as pure logic.

Tapo cameras move only *relative* to where they are, in whole degrees, and cannot report
their position. :class:`TapoPtz` (no I/O) keeps a dead-reckoned pan/tilt: it turns absolute
targets into relative ``moveMotor(x, y)`` steps, skips steps below the motor's minimum,
models how long a move takes (so ``joint_states`` says ``moving``), and re-zeroes with the
camera's own calibration sweep (``calibrateMotor()``) at start-up and whenever a move hits an
end stop (error -64304). The caller (:class:`saccade_ros.cameras.tapo.TapoCamera`) executes
the actions it plans.

Sign conventions (checked against pytapo 3.4.30 and the Home Assistant Tapo integration,
whose "move right" button sends ``moveMotor(+deg, 0)`` and "move up" ``moveMotor(0, +deg)``):
pytapo's ``x`` positive turns the camera to its right (clockwise seen from above) and ``y``
positive tilts it up. This package's pan is positive counter-clockwise and tilt positive
down (DESIGN.md), so ``x = -Δpan`` and ``y = -Δtilt`` in degrees; ``invert_pan`` /
``invert_tilt`` flip an axis for a camera mounted upside down.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from saccade_ros.cameras.base import PanTiltState
from saccade_ros.cameras.tapo_config import TapoConfig
from saccade_ros.cameras.tapo_errors import (
    END_STOP,
    LOCKOUT,
    PRIVACY_ZONE,
    REFUSED,
    TapoError,
    classify_error,
)

LOG = logging.getLogger(__name__)

#: pytapo's x positive = camera turns right (clockwise from above) = negative pan here.
PYTAPO_PAN_SIGN = -1.0
#: pytapo's y positive = camera tilts up = negative tilt here (tilt positive = down).
PYTAPO_TILT_SIGN = -1.0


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
                    "pan_min/pan_max/tilt_min/tilt_max (docs/cameras.md: calibrating the "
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
