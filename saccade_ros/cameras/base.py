"""The driver interface every pan/tilt camera (sim, Tapo, LoCoBot) implements, without ROS."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class JointLimits:
    """Pan/tilt position limits (rad) in the package convention (DESIGN.md).

    Pan positive = counter-clockwise seen from above (camera turns left); tilt positive =
    camera pointing down.
    """

    pan_min: float = -math.pi / 2
    pan_max: float = math.pi / 2
    tilt_min: float = -math.pi / 2
    tilt_max: float = 1.309

    def __post_init__(self) -> None:
        for name in ("pan_min", "pan_max", "tilt_min", "tilt_max"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"joint limit {name} must be finite, got {getattr(self, name)}")
        if not self.pan_min < self.pan_max:
            raise ValueError(f"pan_min ({self.pan_min}) must be < pan_max ({self.pan_max})")
        if not self.tilt_min < self.tilt_max:
            raise ValueError(f"tilt_min ({self.tilt_min}) must be < tilt_max ({self.tilt_max})")

    def clamp(self, pan: float, tilt: float) -> tuple[float, float]:
        """Clamp a finite target into the limits."""
        return (
            float(min(max(pan, self.pan_min), self.pan_max)),
            float(min(max(tilt, self.tilt_min), self.tilt_max)),
        )


@dataclass(frozen=True)
class Frame:
    """One captured image.

    Attributes
    ----------
    image : array, shape (H, W, 3) uint8 in ``encoding`` order, or (H, W) for mono8
    stamp : float
        Capture time, seconds on the driver's clock (the node's ROS clock, wall time).
    encoding : str
        A sensor_msgs/Image encoding: ``bgr8``, ``rgb8`` or ``mono8``.
    """

    image: np.ndarray
    stamp: float
    encoding: str = "bgr8"


@dataclass(frozen=True)
class PanTiltState:
    """Pan/tilt position (rad) and velocity (rad/s) at ``stamp``; ``moving`` while a move runs."""

    pan: float
    tilt: float
    stamp: float
    pan_velocity: float = 0.0
    tilt_velocity: float = 0.0
    moving: bool = False


class PanTiltCamera(Protocol):
    """What ``camera_driver`` needs from a device: frames, current pan/tilt, absolute targets.

    ``now`` is the caller's clock (seconds). Simulated devices are driven by it; hardware
    devices may ignore it and stamp with their own wall-clock arrival time.
    """

    limits: JointLimits

    def read_frame(self, now: float) -> Frame | None:
        """Return the newest frame not yet returned, or None when there is none."""
        ...

    def read_state(self, now: float) -> PanTiltState:
        """Return the current (measured or estimated) pan/tilt state."""
        ...

    def command(self, pan: float, tilt: float, now: float) -> None:
        """Start a move to the absolute target (rad, already clamped to ``limits``)."""
        ...

    def close(self) -> None:
        """Release the device (threads, sockets, streams)."""
        ...
