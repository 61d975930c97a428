"""One detection message -> evidence at the pose of capture -> the planner's next fixation."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from saccade_ros.cameras.base import JointLimits, PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.model import PlannerConfig
from saccade_ros.planning.pointing import Pointer
from saccade_ros.planning.timing import ACCEPTED, JointHistory, TimingConfig

#: Outcome kind when the agent refused the observation (not expected after clean-up).
REJECTED = "rejected"
#: Outcome kind of a message with rejected rows: skipped as a whole, never evidence.
INVALID = "invalid_rows"
#: Box coordinates further than this outside [0, 1] are reported (they are clipped anyway).
OUTSIDE_TOLERANCE = 1e-3
#: A box coordinate further than this outside [0, 1] is not a normalised coordinate (pixel
#: coordinates, most likely): the row is rejected.
MAX_OUTSIDE = 0.5


@dataclass(frozen=True)
class CleanDetections:
    """Detections fit for the planner, and what clean-up had to change.

    Attributes
    ----------
    det : Detections
        Valid rows only, boxes clipped to the image ``[0, 1]^2``.
    rejected : int
        Rows rejected: NaN/inf values, ``x2 < x1`` or ``y2 < y1``, score outside [0, 1],
        a coordinate more than ``MAX_OUTSIDE`` outside [0, 1] (not normalised), or a box
        entirely outside the image. :class:`EvidencePipeline` skips a message with any.
    received : int
        Rows before clean-up.
    outside_image : bool
        Some kept box reached more than ``OUTSIDE_TOLERANCE`` outside the image; only its
        part inside the image is used.
    reasons : str
        The rejected rows counted by reason, e.g. ``"1 non-finite, 2 not normalised"``;
        empty when none was rejected.
    """

    det: Detections
    rejected: int
    received: int
    outside_image: bool
    reasons: str = ""


def clean_detections(det: Detections) -> CleanDetections:
    """Find the invalid rows, keep the others with boxes clipped to the image; never edits
    ``det``."""
    xyxy = det.xyxy
    with np.errstate(invalid="ignore"):
        unnormalised = np.any((xyxy < -MAX_OUTSIDE) | (xyxy > 1.0 + MAX_OUTSIDE), axis=1)
        checks = {  # the reasons of Detections.valid_mask() and the normalisation check
            "non-finite": ~(np.all(np.isfinite(xyxy), axis=1) & np.isfinite(det.score)),
            "x2 < x1 or y2 < y1": ~((xyxy[:, 0] <= xyxy[:, 2]) & (xyxy[:, 1] <= xyxy[:, 3])),
            "score outside [0, 1]": ~((det.score >= 0.0) & (det.score <= 1.0)),
            f"not normalised (a coordinate more than {MAX_OUTSIDE} outside [0, 1])": unnormalised,
        }
    valid = det.valid_mask() & ~unnormalised
    left = ~valid
    counts = []
    for name, bad in checks.items():  # each rejected row counted once, for its first reason
        n = int((bad & left).sum())
        left &= ~bad
        if n:
            counts.append(f"{n} {name}")
    if left.any():
        counts.append(f"{int(left.sum())} entirely outside the image")
    kept = det if valid.all() else det.select(valid)
    xyxy = kept.xyxy
    outside = bool(
        len(kept) and (np.any(xyxy < -OUTSIDE_TOLERANCE) or np.any(xyxy > 1.0 + OUTSIDE_TOLERANCE))
    )
    if len(kept) and (np.any(xyxy < 0.0) or np.any(xyxy > 1.0)):
        kept = Detections(np.clip(xyxy, 0.0, 1.0), kept.score, kept.class_id)
    return CleanDetections(kept, int((~valid).sum()), len(det), outside, ", ".join(counts))


@dataclass(frozen=True)
class Outcome:
    """What one detection message did.

    Attributes
    ----------
    kind : str
        ``accepted`` (the agent decided), ``invalid_rows`` (rows were rejected: the whole
        message is skipped), a timing-rule rejection (``no_joint_states``, ``stale``,
        ``out_of_order``, ``moving``; see :mod:`saccade_ros.planning.timing`) or
        ``rejected`` (the agent refused the observation).
    reason : str
        Why, in words (for logs).
    cleaned : CleanDetections
        The clean-up report (dropped rows, boxes outside the image).
    stamp : float
        Capture stamp (s) of the message.
    pose : tuple of float
        ``(pan, tilt)`` (rad) at capture from the joint history; NaN when unknown.
    fixation : int
        Block the evidence was for (nearest fixation to ``pose``); -1 without a decision.
    target : int
        The next fixation (block id); -1 without a decision.
    command : tuple of float, optional
        ``(pan, tilt)`` (rad) to command for ``target``, inside the joint limits; None
        without a decision.
    """

    kind: str
    reason: str
    cleaned: CleanDetections
    stamp: float
    pose: tuple[float, float] = (math.nan, math.nan)
    fixation: int = -1
    target: int = -1
    command: tuple[float, float] | None = None

    @property
    def decided(self) -> bool:
        """True when the message was evidence and the agent chose ``target``."""
        return self.kind == ACCEPTED


class EvidencePipeline:
    """The planner's per-message decision: the one place the node and replay share.

    For each detection message: clean the detections (:func:`clean_detections`) and skip
    the message as a whole if any row was rejected (a detector that emits garbage rows
    cannot be trusted for that frame's misses: an empty cell would otherwise count as
    evidence of absence), apply the timing rule to its capture stamp
    (:meth:`JointHistory.evaluate`), give an accepted frame to the agent at the pose of
    capture (:meth:`Agent.observe_at`), and turn the chosen block into a pan/tilt command
    inside the joint limits (:class:`~saccade_ros.planning.pointing.Pointer`: the block's
    angles, or while tracking the target's detection).

    Joint states go through :meth:`GridGeometry.pose_problem` (angles further than
    ``timing.limit_tolerance`` outside the grid are bad input) and then the history's rules
    (:mod:`saccade_ros.planning.timing`).

    Parameters
    ----------
    geometry : GridGeometry
    planner : PlannerConfig
    timing : TimingConfig
    limits : JointLimits
        Commands are clamped into these.
    """

    def __init__(
        self,
        geometry: GridGeometry,
        planner: PlannerConfig,
        timing: TimingConfig,
        limits: JointLimits,
    ) -> None:
        self.geometry = geometry
        self.limits = limits
        self.agent = Agent(geometry, planner)
        self.history = JointHistory(timing)
        self.pointer = Pointer(geometry, self.agent.config, limits)

    def reconfigure(self, planner: PlannerConfig) -> None:
        """Decide with ``planner`` from the next message on: the agent's model is rebuilt
        with the belief kept (:meth:`Agent.reconfigure`), the joint-state history and the
        pointer's held point are kept."""
        self.agent.reconfigure(planner)
        self.pointer.config = self.agent.config

    def add_joint_state(self, state: PanTiltState) -> str | None:
        """Record a joint state; None, or why it was rejected (non-finite, outside the joint
        limits by more than the tolerance, duplicate, out of order, a jump ahead held)."""
        problem = self.geometry.pose_problem(
            state.pan, state.tilt, self.history.config.limit_tolerance
        )
        if problem:
            return f"joint state at {state.stamp:.3f}: {problem}"
        return self.history.add(state)

    def command_angles(self, block: int) -> tuple[float, float]:
        """``(pan, tilt)`` (rad) that fixate ``block``, clamped into the joint limits."""
        return self.limits.clamp(*self.geometry.fixation_angles(int(block)))

    def start_target(self) -> int | None:
        """The grid fixation nearest the newest joint state (where to settle before any
        evidence, so that the first frames are usable); None before any joint state."""
        latest = self.history.latest
        if latest is None:
            return None
        return self.geometry.nearest_fixation(latest.pan, latest.tilt)

    def process(self, det: Detections, stamp: float, now: float | None = None) -> Outcome:
        """Run one detection message through the pipeline.

        Parameters
        ----------
        det : Detections
            As decoded; a message with invalid rows is skipped here (``invalid_rows``).
        stamp : float
            Capture time (s) of the image the detections come from.
        now : float, optional
            Current time (s) for the staleness test (receive time in a replay).

        Returns
        -------
        Outcome
            Never raises on bad input; a rejection is an ``Outcome`` with its reason.
        """
        cleaned = clean_detections(det)
        if cleaned.rejected:
            return Outcome(
                INVALID,
                f"{cleaned.rejected} of {cleaned.received} detection row(s) rejected "
                f"({cleaned.reasons}): skipping the whole message, none of it is evidence",
                cleaned,
                stamp,
            )
        verdict = self.history.evaluate(stamp, now)
        pose = (verdict.pan, verdict.tilt)
        if verdict.kind != ACCEPTED:
            return Outcome(verdict.kind, verdict.reason, cleaned, stamp, pose)
        try:
            fixation, target, command = self.decide(stamp, verdict.pan, verdict.tilt, cleaned.det)
        except ValueError as e:  # not expected after clean-up; never crash on input
            return Outcome(REJECTED, str(e), cleaned, stamp, pose)
        return Outcome(ACCEPTED, verdict.reason, cleaned, stamp, pose, fixation, target, command)

    def decide(
        self, stamp: float, pan: float, tilt: float, det: Detections
    ) -> tuple[int, int, tuple[float, float]]:
        """The decision on accepted evidence (capture ``stamp``, clean ``det``): the agent's
        update at the pose of capture ``(pan, tilt)`` and time ``stamp``, and the pointer's
        command for the chosen block.

        Returns ``(fixation the evidence was for, next fixation, its command (pan, tilt))``;
        raises ValueError when the agent refuses the observation. The comparison policies
        (:mod:`saccade_ros.planning.baselines`) replace this step and keep the rest.
        """
        agent = self.agent
        target = agent.observe_at(pan, tilt, det, stamp)
        mine = np.isin(det.class_id, np.asarray(agent.config.target_classes))
        angles = self.geometry.angles_of_points(det.centres()[mine], pan, tilt)
        tracking = agent.submode == "track"
        return agent.fixation, target, self.pointer.command(target, tracking, angles, stamp)


class StallMonitor:
    """Whether decisions have stopped while detection messages keep arriving, and why.

    Fed with every detection message's outcome kind and every rejected joint state, at
    times ``t`` (s) of a monotonic clock. A run of detection messages without a decision
    starts with the first one after a decision or after a gap of more than ``stall_after``
    s between messages; the planner is stalled when such a run has lasted more than
    ``stall_after`` s and its last message is at most ``stall_after`` s old.

    Parameters
    ----------
    stall_after : float
        s (> 0).
    """

    def __init__(self, stall_after: float) -> None:
        if not (math.isfinite(stall_after) and stall_after > 0.0):
            raise ValueError(f"stall_after must be finite and > 0, got {stall_after}")
        self.stall_after = float(stall_after)
        self._last_detection = -math.inf
        self._run_start: float | None = None
        self._kinds: Counter[str] = Counter()
        self._last_reason: dict[str, str] = {}
        self._joint_rejected = 0
        self._joint_reason = ""

    def detection(self, t: float, kind: str, reason: str = "") -> None:
        """Record one detection message's outcome (``accepted`` = a decision)."""
        if kind == ACCEPTED:
            self._run_start = None
            self._kinds.clear()
            self._joint_rejected = 0
        else:
            if self._run_start is None or t - self._last_detection > self.stall_after:
                self._run_start = t
                self._kinds.clear()
            self._kinds[kind] += 1
            self._last_reason[kind] = reason
        self._last_detection = t

    def joint_state_rejected(self, reason: str) -> None:
        """Record one rejected joint state (counted until the next decision)."""
        self._joint_rejected += 1
        self._joint_reason = reason

    def stall(self, t: float) -> str | None:
        """Why no decision was made for more than ``stall_after`` s while detections
        arrive, in words naming the counts and the last reasons; None when not stalled."""
        if self._run_start is None or t - self._last_detection > self.stall_after:
            return None
        waited = t - self._run_start
        if waited <= self.stall_after:
            return None
        kinds = self._kinds.most_common()
        top = kinds[0][0]
        text = (
            f"no decision for {waited:.1f} s while detections arrive: "
            f"{sum(self._kinds.values())} detection message(s) not used ("
            + ", ".join(f"{n} {kind}" for kind, n in kinds)
            + f"; last {top}: {self._last_reason[top]})"
        )
        if self._joint_rejected:
            text += (
                f"; {self._joint_rejected} joint state(s) rejected since the last decision "
                f"(last: {self._joint_reason})"
            )
        return text
