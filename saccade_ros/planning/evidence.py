"""One detection message -> evidence at the pose of capture -> the planner's next fixation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from saccade_ros.cameras.base import JointLimits, PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.model import PlannerConfig
from saccade_ros.planning.timing import ACCEPTED, JointHistory, TimingConfig

#: Outcome kind when the agent refused the observation (not expected after clean-up).
REJECTED = "rejected"
#: Box coordinates further than this outside [0, 1] are reported (they are clipped anyway).
OUTSIDE_TOLERANCE = 1e-3


@dataclass(frozen=True)
class CleanDetections:
    """Detections fit for the planner, and what clean-up had to change.

    Attributes
    ----------
    det : Detections
        Valid rows only, boxes clipped to the image ``[0, 1]^2``.
    dropped : int
        Rows removed: NaN/inf values, ``x2 < x1`` or ``y2 < y1``, score outside [0, 1],
        or a box entirely outside the image.
    received : int
        Rows before clean-up.
    outside_image : bool
        Some kept box reached more than ``OUTSIDE_TOLERANCE`` outside the image (a sign of
        pixel instead of normalised coordinates); only its part inside the image is used.
    """

    det: Detections
    dropped: int
    received: int
    outside_image: bool


def clean_detections(det: Detections) -> CleanDetections:
    """Drop invalid rows and clip boxes to the image; never edits ``det``."""
    valid = det.valid_mask()
    kept = det if valid.all() else det.select(valid)
    xyxy = kept.xyxy
    outside = bool(
        len(kept) and (np.any(xyxy < -OUTSIDE_TOLERANCE) or np.any(xyxy > 1.0 + OUTSIDE_TOLERANCE))
    )
    if len(kept) and (np.any(xyxy < 0.0) or np.any(xyxy > 1.0)):
        kept = Detections(np.clip(xyxy, 0.0, 1.0), kept.score, kept.class_id)
    return CleanDetections(kept, int((~valid).sum()), len(det), outside)


@dataclass(frozen=True)
class Outcome:
    """What one detection message did.

    Attributes
    ----------
    kind : str
        ``accepted`` (the agent decided), a timing-rule rejection (``no_joint_states``,
        ``stale``, ``out_of_order``, ``moving``; see :mod:`saccade_ros.planning.timing`)
        or ``rejected`` (the agent refused the observation).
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

    For each detection message: clean the detections (:func:`clean_detections`), apply the
    timing rule to its capture stamp (:meth:`JointHistory.evaluate`), give an accepted frame
    to the agent at the pose of capture (:meth:`Agent.observe_at`), and turn the chosen
    block into a pan/tilt command inside the joint limits.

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

    def add_joint_state(self, state: PanTiltState) -> str | None:
        """Record a joint state; None, or why it was rejected (non-finite, out of order)."""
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
            As decoded; invalid rows are dropped here.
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
        verdict = self.history.evaluate(stamp, now)
        pose = (verdict.pan, verdict.tilt)
        if verdict.kind != ACCEPTED:
            return Outcome(verdict.kind, verdict.reason, cleaned, stamp, pose)
        try:
            target = self.agent.observe_at(verdict.pan, verdict.tilt, cleaned.det)
        except ValueError as e:  # not expected after clean-up; never crash on input
            return Outcome(REJECTED, str(e), cleaned, stamp, pose)
        return Outcome(
            ACCEPTED,
            verdict.reason,
            cleaned,
            stamp,
            pose,
            self.agent.fixation,
            target,
            self.command_angles(target),
        )
