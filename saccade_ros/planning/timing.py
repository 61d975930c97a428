"""The timing rule: pan/tilt at an image stamp from joint-state history, and whether settled.

Which joint states the history takes (:meth:`JointHistory.add`), so that one bad stamp never
stalls the planner:

- a state with a non-finite value, or stamped the same as the newest state, is rejected;
- a state stamped more than ``max_jump`` s after the newest one is held back, not added: it
  is added only when the next state confirms it (stamped after it, within ``max_jump``);
  a state that continues the history instead drops it as an outlier (one joint state
  stamped 2^31-1 s costs nothing);
- a state stamped before the newest one is rejected as out of order; after ``reset_after``
  such rejections in a row the history restarts from the current state (the clock stepped
  back, or the newest stamp was from the future), the detection watermark with it, and
  :attr:`JointHistory.resets` / :attr:`JointHistory.reset_reason` say so.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from saccade_ros.cameras.base import PanTiltState
from saccade_ros.params_spec import ParamSpec

# verdict kinds
ACCEPTED = "accepted"
NO_JOINT_STATES = "no_joint_states"
STALE = "stale"
OUT_OF_ORDER = "out_of_order"
MOVING = "moving"

#: The settle rule's parameters, declared by aif_planner and by yolo_detector (which skips
#: frames captured while moving) under the same names, so one override sets both.
SETTLE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "settle_tolerance", 0.01, "rad: pose drift within the dwell window that counts as moving"
    ),
    ParamSpec(
        "velocity_tolerance", 0.02, "rad/s: joint speed within the dwell window that is moving"
    ),
    ParamSpec("dwell_time", 0.15, "s: still time required before a frame's stamp"),
)

#: Which rows of ``joint_states`` are the pan and tilt joints, declared alike by every node
#: that reads them (``aif_planner`` also writes them into ``pan_tilt_cmd``).
JOINT_NAME_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "pan_joint",
        "pan",
        "name of the pan joint in joint_states (and in pan_tilt_cmd's joint_names)",
    ),
    ParamSpec(
        "tilt_joint",
        "tilt",
        "name of the tilt joint in joint_states (and in pan_tilt_cmd's joint_names)",
    ),
)


@dataclass(frozen=True)
class TimingConfig:
    """Settings of the timing rule and of which joint states the history takes.

    Attributes
    ----------
    settle_tolerance : float
        rad: the camera counts as still while pan and tilt stay within this of their value
        at the capture stamp over the dwell window.
    velocity_tolerance : float
        rad/s: reported joint speeds above this within the window mean "moving".
    dwell_time : float
        s: the window before the capture stamp that must be still.
    max_age : float
        s: detections whose stamp is older than this (relative to the newest joint state
        and to ``now``) are stale.
    history_duration : float
        s of joint-state history kept (must exceed ``max_age`` and ``dwell_time``).
    max_extrapolation : float
        s: a stamp up to this much newer than the newest joint state uses the newest
        state; newer than that is rejected as "joint states lag behind".
    limit_tolerance : float
        rad: a joint state further than this outside the grid's pan/tilt range is bad
        input (:meth:`GridGeometry.pose_problem <saccade_ros.geometry.GridGeometry.pose_problem>`,
        applied by the evidence pipeline).
    max_jump : float
        s (> 0): a joint state stamped more than this after the newest one waits for the
        next state to confirm it (module docstring).
    reset_after : int
        >= 1: out-of-order joint states in a row after which the history restarts.
    """

    settle_tolerance: float = 0.01
    velocity_tolerance: float = 0.02
    dwell_time: float = 0.15
    max_age: float = 1.0
    history_duration: float = 5.0
    max_extrapolation: float = 0.25
    limit_tolerance: float = 0.5
    max_jump: float = 1.0
    reset_after: int = 10

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        if self.max_jump <= 0.0:
            raise ValueError(f"max_jump must be > 0, got {self.max_jump}")
        if not (isinstance(self.reset_after, int | np.integer) and self.reset_after >= 1):
            raise ValueError(f"reset_after must be an integer >= 1, got {self.reset_after!r}")
        if self.history_duration <= max(self.max_age, self.dwell_time):
            raise ValueError(
                f"history_duration ({self.history_duration}) must exceed max_age "
                f"({self.max_age}) and dwell_time ({self.dwell_time})"
            )


@dataclass(frozen=True)
class Verdict:
    """Outcome of the timing rule for one detection stamp.

    ``kind`` is one of accepted, no_joint_states, stale, out_of_order, moving;
    ``reason`` says why in words; ``pan``/``tilt`` are the pose at capture when known.
    """

    kind: str
    reason: str
    pan: float = math.nan
    tilt: float = math.nan

    @property
    def accepted(self) -> bool:
        """True when the frame is evidence for the pose ``(pan, tilt)``."""
        return self.kind == ACCEPTED


def settle_check(
    stamp: float,
    t: np.ndarray,
    pan: np.ndarray,
    tilt: np.ndarray,
    speed: np.ndarray,
    config: TimingConfig,
) -> Verdict:
    """The settle rule: was the camera still over the dwell window before ``stamp``?

    Moving means that within ``dwell_time`` before the stamp a reported joint speed (the
    state in force at the window start included) exceeds ``velocity_tolerance``, or the pose
    drifts more than ``settle_tolerance`` from the pose at the stamp (the drift test catches
    drivers that report no velocities).

    Parameters
    ----------
    stamp : float
        Capture time (s) of the frame.
    t, pan, tilt, speed : array, shape (n,)
        Joint-state history, oldest first: stamps (s, increasing), pose (rad), max |joint
        speed| (rad/s).
    config : TimingConfig

    Returns
    -------
    Verdict
        ``accepted`` (settled) or ``moving`` with the pose at the stamp; ``stale`` when the
        history cannot tell: it starts after the dwell window, or its newest state is more
        than ``max_extrapolation`` before the stamp; ``no_joint_states`` when it is empty.
    """
    cfg = config
    if not len(t):
        return Verdict(NO_JOINT_STATES, "no joint states received yet")
    if not math.isfinite(stamp):
        return Verdict(STALE, f"detection stamp is not finite ({stamp})")
    if stamp - cfg.dwell_time < t[0]:
        return Verdict(
            STALE,
            f"detection stamp {stamp:.3f} minus dwell {cfg.dwell_time} s is older than the "
            f"joint-state history (starts {t[0]:.3f})",
        )
    if stamp - t[-1] > cfg.max_extrapolation:
        return Verdict(
            STALE,
            f"joint states lag the detection by {stamp - t[-1]:.3f} s "
            f"(max_extrapolation {cfg.max_extrapolation} s)",
        )
    p0, t0 = float(np.interp(stamp, t, pan)), float(np.interp(stamp, t, tilt))
    lo = stamp - cfg.dwell_time
    window = (t >= lo) & (t <= stamp)
    # include the interpolated poses at both ends of the window
    pans = np.append(pan[window], [np.interp(lo, t, pan), p0])
    tilts = np.append(tilt[window], [np.interp(lo, t, tilt), t0])
    drift = max(np.abs(pans - p0).max(), np.abs(tilts - t0).max())
    # the state in force at the window start (last one before it) counts too
    first = max(int(np.searchsorted(t, lo, side="right")) - 1, 0)
    span = slice(first, int(np.searchsorted(t, stamp, side="right")))
    fast = speed[span].max(initial=0.0)
    if drift > cfg.settle_tolerance or fast > cfg.velocity_tolerance:
        return Verdict(
            MOVING,
            f"camera moving at capture (drift {drift:.4f} rad, speed {fast:.3f} rad/s "
            f"within {cfg.dwell_time} s before the stamp)",
            p0,
            t0,
        )
    return Verdict(ACCEPTED, "settled", p0, t0)


class JointHistory:
    """Ring buffer of pan/tilt states, and the timing rule on top of it.

    A frame counts as captured while moving when, within ``dwell_time`` before its stamp,
    a reported joint speed exceeds ``velocity_tolerance`` or the pose drifts more than
    ``settle_tolerance`` from the pose at the stamp (the drift test catches drivers that
    report no velocities). The driver's ``moving`` flag is not used: it is derived from a
    much smaller speed threshold than hardware velocity noise.

    Parameters
    ----------
    config : TimingConfig
    capacity : int
        Maximum number of states kept (the oldest are dropped first).
    """

    def __init__(self, config: TimingConfig | None = None, capacity: int = 2000) -> None:
        self.config = TimingConfig() if config is None else config
        # rows (stamp, pan, tilt, max |joint speed|), oldest first
        self._rows: deque[tuple[float, float, float, float]] = deque(maxlen=capacity)
        self._latest: PanTiltState | None = None
        self._last_detection_stamp = -math.inf
        self._held: PanTiltState | None = None  # a jump ahead, waiting for confirmation
        self._older_in_row = 0
        #: times the history restarted after ``reset_after`` out-of-order states in a row
        self.resets = 0
        #: why it last restarted, in words ("" before the first restart)
        self.reset_reason = ""

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def latest(self) -> PanTiltState | None:
        """The newest state, or None before the first."""
        return self._latest

    def add(self, state: PanTiltState) -> str | None:
        """Take a state by the rules in the module docstring.

        Returns
        -------
        None when the state was added (a restart of the history also returns None; see
        :attr:`resets`), else why it was not added (non-finite, duplicate, out of order,
        or a jump ahead held for confirmation).
        """
        values = (state.pan, state.tilt, state.stamp, state.pan_velocity, state.tilt_velocity)
        if not all(math.isfinite(v) for v in values):
            return f"joint state has non-finite values {values}"
        latest, cfg = self._latest, self.config
        if latest is None:
            self._append(state)
            return None
        dt = state.stamp - latest.stamp
        if dt < 0.0:
            self._older_in_row += 1
            if self._older_in_row >= cfg.reset_after:
                self.resets += 1
                self.reset_reason = (
                    f"{self._older_in_row} joint states in a row were older than the newest "
                    f"{latest.stamp:.3f} (the clock stepped back {-dt:.3f} s, or that stamp was "
                    f"from the future): joint-state history restarted at {state.stamp:.3f}"
                )
                self._restart()
                self._append(state)
                return None
            return (
                f"joint state stamp {state.stamp:.3f} is not newer than the previous "
                f"{latest.stamp:.3f} (out of order, {self._older_in_row} in a row; the history "
                f"restarts after {cfg.reset_after})"
            )
        if dt == 0.0:
            return f"joint state stamp {state.stamp:.3f} repeats the previous one (duplicate)"
        if dt > cfg.max_jump:
            held = self._held
            if held is not None and 0.0 < state.stamp - held.stamp <= cfg.max_jump:
                self._append(held)  # confirmed: a real jump (a pause, a clock step ahead)
                self._append(state)
                return None
            self._held = state
            return (
                f"joint state stamp {state.stamp:.3f} is {dt:.3f} s after the previous "
                f"{latest.stamp:.3f} (max_jump {cfg.max_jump} s): held until a later stamp "
                "confirms it"
            )
        self._append(state)
        return None

    def _restart(self) -> None:
        self._rows.clear()
        self._latest = None
        self._last_detection_stamp = -math.inf

    def _append(self, state: PanTiltState) -> None:
        self._held = None  # confirmed or outdated by this state
        self._older_in_row = 0
        speed = max(abs(state.pan_velocity), abs(state.tilt_velocity))
        self._rows.append((state.stamp, state.pan, state.tilt, speed))
        self._latest = state
        horizon = state.stamp - self.config.history_duration
        while len(self._rows) > 2 and self._rows[1][0] < horizon:
            self._rows.popleft()

    def _arrays(self) -> tuple[np.ndarray, ...]:
        """Columns ``t, pan, tilt, speed`` of the history, each shape (n,)."""
        return tuple(np.array(self._rows, dtype=np.float64).T)

    def pose_at(self, stamp: float) -> tuple[float, float]:
        """Pan/tilt at ``stamp``, linearly interpolated (newest state past the end)."""
        t, pan, tilt, _ = self._arrays()
        return float(np.interp(stamp, t, pan)), float(np.interp(stamp, t, tilt))

    def settled_at(self, stamp: float) -> Verdict:
        """The settle rule alone for a frame captured at ``stamp`` (:func:`settle_check`):
        no age or order test, and the history is not changed (the detector asks this)."""
        if not self._rows:
            return Verdict(NO_JOINT_STATES, "no joint states received yet")
        return settle_check(stamp, *self._arrays(), self.config)

    def evaluate(self, stamp: float, now: float | None = None) -> Verdict:
        """Apply the timing rule to a detection captured at ``stamp``.

        Accepted frames advance the out-of-order watermark; rejected ones do not.
        """
        cfg = self.config
        if not math.isfinite(stamp):
            return Verdict(STALE, f"detection stamp is not finite ({stamp})")
        if not self._rows:
            return Verdict(NO_JOINT_STATES, "no joint states received yet")
        t, pan, tilt, speed = self._arrays()
        newest = t[-1] if now is None else max(t[-1], now)
        if newest - stamp > cfg.max_age:
            return Verdict(
                STALE, f"detection stamp is {newest - stamp:.3f} s old (max_age {cfg.max_age} s)"
            )
        if stamp <= self._last_detection_stamp:
            return Verdict(
                OUT_OF_ORDER,
                f"detection stamp {stamp:.3f} is not newer than the last accepted "
                f"{self._last_detection_stamp:.3f}",
            )
        verdict = settle_check(stamp, t, pan, tilt, speed, cfg)
        if not verdict.accepted:
            return verdict
        self._last_detection_stamp = stamp
        return verdict
