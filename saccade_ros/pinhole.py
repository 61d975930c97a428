"""Pinhole intrinsics <-> fields of view: the one formula camera_info and the planner share.

An ideal pinhole camera with its principal point at the image centre, pixel (u, v) index
coordinates with (0, 0) at the centre of the top-left pixel (as ``sensor_msgs/CameraInfo``
and the simulated camera): ``fx = (width / 2) / tan(hfov / 2)``, ``fy = (height / 2) /
tan(vfov / 2)``, ``cx = (width - 1) / 2``, ``cy = (height - 1) / 2``. Pixels need not be
square. The inverse, ``hfov = 2 atan(width / (2 fx))``, is how a calibrated camera's
intrinsics give the planner its field of view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Intrinsics:
    """Focal lengths and principal point, pixels, of an image ``width`` x ``height``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> tuple[float, ...]:
        """The 3x3 intrinsic matrix, row-major, 9 values (CameraInfo ``k``)."""
        return (self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)


def intrinsics_from_fov(width: int, height: int, hfov: float, vfov: float) -> Intrinsics:
    """The pinhole intrinsics of an image of ``width`` x ``height`` px with these fields of
    view (rad).

    Raises
    ------
    ValueError
        Sizes below 1 px, or a field of view outside (0, pi).
    """
    if width < 1 or height < 1:
        raise ValueError(f"image size must be at least 1x1 px, got {width}x{height}")
    for name, fov in (("hfov", hfov), ("vfov", vfov)):
        if not (math.isfinite(fov) and 0.0 < fov < math.pi):
            raise ValueError(f"{name} must be in (0, pi) rad, got {fov!r}")
    return Intrinsics(
        width=int(width),
        height=int(height),
        fx=(width / 2) / math.tan(hfov / 2),
        fy=(height / 2) / math.tan(vfov / 2),
        cx=(width - 1) / 2,
        cy=(height - 1) / 2,
    )


def fov_from_intrinsics(width: int, height: int, fx: float, fy: float) -> tuple[float, float]:
    """``(hfov, vfov)`` in rad of a pinhole camera with focal lengths ``fx``, ``fy`` (px).

    Raises
    ------
    ValueError
        A size below 1 px or a focal length that is not finite and > 0 (an uncalibrated
        CameraInfo has K all zero).
    """
    if width < 1 or height < 1:
        raise ValueError(f"image size must be at least 1x1 px, got {width}x{height}")
    for name, f in (("fx", fx), ("fy", fy)):
        if not (math.isfinite(f) and f > 0.0):
            raise ValueError(f"focal length {name} must be finite and > 0 px, got {f!r}")
    return 2.0 * math.atan(width / (2.0 * fx)), 2.0 * math.atan(height / (2.0 * fy))
