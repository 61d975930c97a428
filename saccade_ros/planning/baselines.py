"""Comparison policies for the planner: a raster sweep and centre-on-detection (no ROS).

A policy takes accepted evidence (a still frame's detections and the pose at capture, as the
planner's timing rule accepts them) and returns the next pan/tilt target. The policies here
are what a user would try before an active-inference planner, so that the planner's
behaviour can be judged against them on the same scenarios (``scripts/bench_function.py``).

:class:`PolicyPipeline` is the planner's per-message pipeline
(:class:`~saccade_ros.planning.evidence.EvidencePipeline`: detection clean-up, the timing
rule, commands clamped into the joint limits) with the policy making the decision; the
planner's agent still takes every observation, so its belief, coverage and entropy stay
comparable, but its choice is not used. :func:`build_pipeline` selects one by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from saccade_ros.cameras.base import JointLimits
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.evidence import EvidencePipeline
from saccade_ros.planning.model import PlannerConfig
from saccade_ros.planning.timing import TimingConfig

#: Policy names: ``aif`` is the planner itself (:class:`EvidencePipeline` as the node runs it).
POLICIES = ("aif", "raster", "centre_on_detection")


@dataclass(frozen=True)
class Evidence:
    """One accepted detection message.

    Attributes
    ----------
    stamp : float
        Capture time (s).
    pan, tilt : float
        Pose at capture (rad), from the joint-state history.
    det : Detections
        The frame's detections after clean-up (valid rows, boxes clipped to the image).
    """

    stamp: float
    pan: float
    tilt: float
    det: Detections


class Policy(Protocol):
    """Accepted evidence in, the next pan/tilt target (rad) out."""

    def decide(self, ev: Evidence) -> tuple[float, float]:
        """The target after ``ev`` (the pipeline clamps it into the joint limits)."""
        ...


def raster_order(geometry: GridGeometry) -> np.ndarray:
    """Every fixation in a serpentine sweep: row ``l = 0`` (pointing up) with increasing
    ``k``, the next row back, and so on.

    Returns
    -------
    blocks : array, shape (K*L,), int64
    """
    k = np.arange(geometry.K)
    rows = [row * geometry.K + (k if row % 2 == 0 else k[::-1]) for row in range(geometry.L)]
    return np.concatenate(rows).astype(np.int64)


@dataclass(frozen=True)
class RasterConfig:
    """Settings of :class:`Raster`.

    Attributes
    ----------
    dwell_s : float
        s of still frames to look at each fixation before moving on (> 0).
    """

    dwell_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dwell_s) and self.dwell_s > 0):
            raise ValueError(f"dwell_s must be finite and > 0, got {self.dwell_s}")


class Raster:
    """Visit every fixation of the grid in a serpentine sweep (:func:`raster_order`), again
    and again, looking ``dwell_s`` seconds at each.

    The dwell starts with the first accepted frame captured at the fixation (within half a
    block of its angles), so frames from the way there do not count.
    """

    def __init__(self, geometry: GridGeometry, config: RasterConfig | None = None) -> None:
        self.geometry = geometry
        self.config = config or RasterConfig()
        self.order = raster_order(geometry)
        self.index = 0
        self._since: float | None = None

    @property
    def target(self) -> tuple[float, float]:
        """The angles of the fixation the sweep is at."""
        return self.geometry.fixation_angles(int(self.order[self.index]))

    def decide(self, ev: Evidence) -> tuple[float, float]:
        """Stay until ``dwell_s`` of evidence at the current fixation, then the next one."""
        g = self.geometry
        pan, tilt = self.target
        if abs(ev.pan - pan) <= g.block_pan / 2 and abs(ev.tilt - tilt) <= g.block_tilt / 2:
            if self._since is None:
                self._since = ev.stamp
            if ev.stamp - self._since >= self.config.dwell_s:
                self.index = (self.index + 1) % len(self.order)
                self._since = None
        return self.target


@dataclass(frozen=True)
class CentreConfig:
    """Settings of :class:`CentreOnDetection`.

    Attributes
    ----------
    hold_s : float
        s without a target detection in a still frame after which the raster resumes.
    deadband : float
        Re-point only when the chosen box's centre is further than this from the image
        centre on either axis (fraction of the image, in [0, 0.5)); closer, hold.
    target_classes : tuple of int
        Detector class ids that count as the target (COCO 0 = person).
    raster : RasterConfig
        The sweep used while no target is seen.
    """

    hold_s: float = 1.5
    deadband: float = 0.1
    target_classes: tuple[int, ...] = (0,)
    raster: RasterConfig = field(default_factory=RasterConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise ValueError(f"hold_s must be finite and >= 0, got {self.hold_s}")
        if not 0.0 <= self.deadband < 0.5:
            raise ValueError(f"deadband must be in [0, 0.5), got {self.deadband}")


class CentreOnDetection:
    """Raster until a target is detected in a still frame, then point at the box centre.

    The box centre ``(x, y)`` of an image captured at ``(pan, tilt)`` points at pan
    ``pan - (x - 0.5) * hfov``, tilt ``tilt + (y - 0.5) * vfov`` (the planner's image-to-angle
    model). While following, the box nearest the image centre is kept (the same person);
    otherwise the highest-scoring one is taken. After ``hold_s`` without a target detection
    the raster resumes where it left off.
    """

    def __init__(self, geometry: GridGeometry, config: CentreConfig | None = None) -> None:
        self.geometry = geometry
        self.config = config or CentreConfig()
        self.raster = Raster(geometry, self.config.raster)
        self.following: tuple[float, float] | None = None
        self._last_seen = -math.inf

    def decide(self, ev: Evidence) -> tuple[float, float]:
        """Point at the target box's centre, hold it, or sweep (see the class)."""
        cfg, g = self.config, self.geometry
        det = ev.det.select(np.isin(ev.det.class_id, cfg.target_classes))
        if len(det):
            centres = (det.xyxy[:, :2] + det.xyxy[:, 2:]) / 2 - 0.5
            offset = np.abs(centres).max(axis=1)
            i = int(np.argmin(offset)) if self.following else int(np.argmax(det.score))
            self._last_seen = ev.stamp
            if self.following is None or offset[i] > cfg.deadband:
                dx, dy = centres[i]
                self.following = (ev.pan - dx * g.hfov, ev.tilt + dy * g.vfov)
            return self.following
        if self.following is not None and ev.stamp - self._last_seen <= cfg.hold_s:
            return self.following
        self.following = None
        return self.raster.decide(ev)


class PolicyPipeline(EvidencePipeline):
    """:class:`EvidencePipeline` with ``policy`` deciding on accepted evidence.

    Everything before the decision is the planner's own (clean-up, the timing rule, the
    joint-state rules). The agent still takes each observation (its belief, coverage and
    entropy are reported as for the planner); the command is the policy's target, clamped
    into the joint limits, and ``target`` is the fixation nearest to it.
    """

    def __init__(
        self,
        geometry: GridGeometry,
        planner: PlannerConfig,
        timing: TimingConfig,
        limits: JointLimits,
        policy: Policy,
    ) -> None:
        super().__init__(geometry, planner, timing, limits)
        self.policy = policy

    def decide(
        self, stamp: float, pan: float, tilt: float, det: Detections
    ) -> tuple[int, int, tuple[float, float]]:
        """The agent's update (its choice unused), then the policy's clamped target."""
        fixation, _, _ = super().decide(stamp, pan, tilt, det)
        command = self.limits.clamp(*self.policy.decide(Evidence(stamp, pan, tilt, det)))
        return fixation, self.geometry.nearest_fixation(*command), command


def build_pipeline(
    policy: str,
    geometry: GridGeometry,
    planner: PlannerConfig,
    timing: TimingConfig,
    limits: JointLimits,
) -> EvidencePipeline:
    """The per-message pipeline of ``policy`` (one of :data:`POLICIES`), default settings.

    ``aif`` is the planner (:class:`EvidencePipeline`); the others a :class:`PolicyPipeline`
    whose target classes are the planner's.
    """
    if policy == "aif":
        return EvidencePipeline(geometry, planner, timing, limits)
    if policy == "raster":
        chosen: Policy = Raster(geometry)
    elif policy == "centre_on_detection":
        chosen = CentreOnDetection(geometry, CentreConfig(target_classes=planner.target_classes))
    else:
        raise ValueError(f"policy must be one of {list(POLICIES)}, got {policy!r}")
    return PolicyPipeline(geometry, planner, timing, limits, chosen)
