"""Fine pointing: the block grid decides where to look, the detection box exactly where to point."""

from __future__ import annotations

import numpy as np

from saccade_ros.cameras.base import JointLimits
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.model import PlannerConfig


class Pointer:
    """Turns the agent's chosen block into the pan/tilt command.

    Searching, or with ``fine_pointing`` off, the command is the block's fixation angles. Tracking,
    the command is the direction of the target's detection (box centre from the pose at
    capture, :meth:`GridGeometry.angles_of_points`): the detection on the chosen block, or
    within a block of the point held now, nearest that point. It is re-pointed only when the
    target is more than ``deadband`` from the held point on either axis, so a target on a
    block boundary, or a box that jitters, does not move the camera; a frame without the
    target keeps the held point while the chosen block is the held point's or its
    neighbour. Commands are always inside the joint limits.

    Parameters
    ----------
    geometry : GridGeometry
    config : PlannerConfig
        ``fine_pointing``, ``pointing_deadband``, ``pointing_lead_time``.
    limits : JointLimits
    """

    def __init__(self, geometry: GridGeometry, config: PlannerConfig, limits: JointLimits):
        self.geometry = geometry
        self.config = config
        self.limits = limits
        self.aim: tuple[float, float] | None = None
        self._seen: tuple[float, float, float] | None = None  # (stamp, pan, tilt) last seen
        self._velocity = np.zeros(2)

    def reset(self) -> None:
        """Forget the held point (the next tracking command points afresh)."""
        self.aim, self._seen, self._velocity = None, None, np.zeros(2)

    def command(
        self,
        target: int,
        tracking: bool,
        angles: np.ndarray,
        stamp: float | None = None,
    ) -> tuple[float, float]:
        """The pan/tilt command (rad, inside the joint limits) for the chosen ``target``.

        Parameters
        ----------
        target : int
            The block the agent chose.
        tracking : bool
            The agent holds a target (track mode, or hunt's track).
        angles : array, shape (M, 2)
            ``pan, tilt`` (rad) of this frame's target detections.
        stamp : float, optional
            Capture time (s), for the velocity used by ``pointing_lead_time``.
        """
        g, cfg = self.geometry, self.config
        block_angles = self.limits.clamp(*g.fixation_angles(int(target)))
        if not (cfg.fine_pointing and tracking):
            self.reset()
            return block_angles
        angles = np.asarray(angles, np.float64).reshape(-1, 2)
        near_aim = self.aim is not None and self._near(self.aim, target)
        if not near_aim:
            self.reset()
        ref = self.aim if self.aim is not None else g.block_centres()[int(target)]
        pick = None
        if len(angles):
            on_target = g.blocks_of_angles(angles) == int(target)
            close = on_target
            if self.aim is not None:
                d = np.abs(angles - np.asarray(self.aim))
                close = close | ((d[:, 0] <= g.block_pan) & (d[:, 1] <= g.block_tilt))
            if close.any():
                idx = np.flatnonzero(close)
                err = np.hypot(*(angles[idx] - np.asarray(ref)).T)
                pick = angles[idx[int(np.argmin(err))]]
        if pick is None:
            return block_angles if self.aim is None else self.limits.clamp(*self.aim)
        self._update_velocity(pick, stamp)
        goal = pick + self._velocity * cfg.pointing_lead_time
        if self.aim is None or self._outside_deadband(goal):
            self.aim = self.limits.clamp(float(goal[0]), float(goal[1]))
        return self.aim

    def _near(self, aim: tuple[float, float], target: int) -> bool:
        """Whether ``target`` is the held point's block or a neighbour of it."""
        g = self.geometry
        block = int(g.blocks_of_angles(np.array([aim]))[0])
        if block < 0:
            block = g.nearest_fixation(*aim)
        (k0, l0), (k1, l1) = (g.block_kl(block), g.block_kl(int(target)))
        return abs(int(k0) - int(k1)) <= 1 and abs(int(l0) - int(l1)) <= 1

    def _outside_deadband(self, goal: np.ndarray) -> bool:
        g, db = self.geometry, self.config.pointing_deadband
        assert self.aim is not None
        return bool(
            abs(goal[0] - self.aim[0]) > db * g.hfov or abs(goal[1] - self.aim[1]) > db * g.vfov
        )

    def _update_velocity(self, pick: np.ndarray, stamp: float | None) -> None:
        if stamp is None:
            return
        if self._seen is not None and stamp > self._seen[0]:
            dt = stamp - self._seen[0]
            v = (pick - np.array(self._seen[1:])) / dt
            self._velocity = 0.5 * self._velocity + 0.5 * v if dt < 1.0 else np.zeros(2)
        self._seen = (float(stamp), float(pick[0]), float(pick[1]))
