"""The pan/tilt head as a chain of frames, base -> pan -> tilt -> optical (TF, urdf/pan_tilt.urdf).

REP-103 body frames (x forward, y left, z up): the ``pan`` joint turns the pan link about
the base's +z (pan positive = the camera turns left), the ``tilt`` joint the tilt link about
the pan link's +y (tilt positive = the camera points down), and the optical frame (z
forward, x right, y down, REP-103's ``_optical`` convention, the frame of ``image_raw``) is
fixed to the tilt link. All origins coincide: the head's offsets are not modelled (the
planner needs only directions). ``urdf/pan_tilt.urdf`` describes the same chain for
``robot_state_publisher``; ``test/test_kinematics.py`` checks the two against each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Quaternion (x, y, z, w) of the optical frame in the tilt link: the rotation whose columns
#: are the optical axes in body coordinates (x_opt = -y, y_opt = -z, z_opt = x), URDF
#: ``rpy="-pi/2 0 -pi/2"``.
OPTICAL_IN_BODY = (-0.5, 0.5, -0.5, 0.5)


@dataclass(frozen=True)
class HeadFrames:
    """The frame ids of the chain; ``optical`` is ``image_raw``'s frame_id."""

    base: str = "pan_tilt_base"
    pan: str = "pan_link"
    tilt: str = "tilt_link"
    optical: str = "camera_optical_frame"

    def __post_init__(self) -> None:
        names = (self.base, self.pan, self.tilt, self.optical)
        if any(not n or n.startswith("/") for n in names) or len(set(names)) != 4:
            raise ValueError(
                f"head frame ids must be four different non-empty names without a leading '/',"
                f" got {names}"
            )


@dataclass(frozen=True)
class Transform:
    """``child``'s pose in ``parent``: translation (m) and rotation quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def axis_angle_quaternion(axis: str, angle: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by ``angle`` (rad) about ``axis`` 'x', 'y' or 'z'."""
    s, c = math.sin(angle / 2.0), math.cos(angle / 2.0)
    if axis == "x":
        return (s, 0.0, 0.0, c)
    if axis == "y":
        return (0.0, s, 0.0, c)
    if axis == "z":
        return (0.0, 0.0, s, c)
    raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")


def joint_transforms(pan: float, tilt: float, frames: HeadFrames) -> tuple[Transform, Transform]:
    """The two moving links at joint angles ``pan``, ``tilt`` (rad): base -> pan, pan -> tilt."""
    zero = (0.0, 0.0, 0.0)
    return (
        Transform(frames.base, frames.pan, zero, axis_angle_quaternion("z", pan)),
        Transform(frames.pan, frames.tilt, zero, axis_angle_quaternion("y", tilt)),
    )


def optical_transform(frames: HeadFrames) -> Transform:
    """The fixed tilt link -> optical frame transform (``/tf_static``)."""
    return Transform(frames.tilt, frames.optical, (0.0, 0.0, 0.0), OPTICAL_IN_BODY)
