"""Where the planner's field of view comes from: the camera's CameraInfo, else the parameters.

One source of truth: a camera that publishes ``camera_info`` says its field of view (hfov,
vfov from K and the image size, :func:`saccade_ros.pinhole.fov_from_intrinsics`), and the
planner's ``hfov``/``vfov`` parameters are only the fallback for a camera that does not.

The grid is structural (its K x L blocks, the W x H cells of a view and the belief are
built from the field of view), so the FOV is settled once: the first CameraInfo that
arrives before the planner's first decision is adopted, and the grid is rebuilt from it if
it differs from the parameters (nothing has been learned on the old grid yet). After the
first decision a CameraInfo that disagrees with the grid is warned about, never applied:
rebuilding would throw away the belief and the coverage; restart the planner to apply it.
With ``wait`` > 0 the planner holds its first decision up to that long after start for a
CameraInfo (``waiting``), so the choice does not depend on which message comes first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PARAMETERS = "parameters"
CAMERA_INFO = "camera_info"

#: What :meth:`FovChoice.offer` asks the caller to do.
ADOPT = "adopt"  # rebuild the grid with the CameraInfo's field of view
SAME = "same"  # it agrees with the grid: nothing to do
MISMATCH = "mismatch"  # it disagrees, after the first decision: warn, keep the grid

#: rad: fields of view closer than this agree (a K rounded to 0.1 px at 640 px is ~1e-4)
FOV_TOLERANCE = 1e-3


@dataclass(frozen=True)
class CameraFov:
    """A CameraInfo's image size (px) and fields of view (rad)."""

    width: int
    height: int
    hfov: float
    vfov: float


class FovChoice:
    """The planner's field of view and where it came from.

    Parameters
    ----------
    hfov, vfov : float
        rad, the parameters: the fallback.
    wait : float
        s after ``start`` during which the first decision waits for a CameraInfo (0 = none).
    start : float
        The node's start time (any monotonic clock, the one ``waiting`` is given).
    tolerance : float
        rad, see :data:`FOV_TOLERANCE`.
    """

    def __init__(
        self, hfov: float, vfov: float, wait: float = 0.0, start: float = 0.0,
        tolerance: float = FOV_TOLERANCE,
    ) -> None:  # fmt: skip
        if not (math.isfinite(wait) and wait >= 0.0):
            raise ValueError(f"wait must be finite and >= 0 s, got {wait!r}")
        self.parameters = (float(hfov), float(vfov))
        self.hfov, self.vfov = self.parameters
        self.source = PARAMETERS
        self.wait, self.start, self.tolerance = float(wait), float(start), float(tolerance)
        self.locked = False
        self.last: CameraFov | None = None  # the newest CameraInfo's
        self.rejected = ""  # why a CameraInfo's field of view could not be used

    def _differs(self, fov: CameraFov) -> bool:
        return (
            abs(fov.hfov - self.hfov) > self.tolerance or abs(fov.vfov - self.vfov) > self.tolerance
        )

    def offer(self, fov: CameraFov) -> str:
        """A CameraInfo arrived: :data:`ADOPT`, :data:`SAME` or :data:`MISMATCH`.

        Before the first decision the CameraInfo becomes the source (``ADOPT`` when the grid
        must be rebuilt for it: call :meth:`adopted` or :meth:`refuse` after trying).
        """
        self.last = fov
        if self.locked:
            return MISMATCH if self._differs(fov) else SAME
        if self.source == CAMERA_INFO and not self._differs(fov):
            return SAME
        if self.rejected:  # this field of view was tried and refused already
            return MISMATCH if self._differs(fov) else SAME
        if not self._differs(fov):
            self.source = CAMERA_INFO
            return SAME
        return ADOPT

    def adopted(self, fov: CameraFov) -> None:
        """The grid was rebuilt with ``fov``."""
        self.hfov, self.vfov, self.source = fov.hfov, fov.vfov, CAMERA_INFO

    def refuse(self, reason: str) -> None:
        """The grid cannot be built with the CameraInfo's field of view: the parameters stay."""
        self.rejected = reason

    def lock(self) -> None:
        """The first decision was taken on the current grid: the field of view is final."""
        self.locked = True

    def waiting(self, now: float) -> bool:
        """Whether the first decision should wait for a CameraInfo."""
        return not self.locked and self.source == PARAMETERS and now - self.start < self.wait

    @property
    def mismatch(self) -> bool:
        """The newest CameraInfo disagrees with the field of view in use."""
        return self.last is not None and self._differs(self.last)

    def describe(self) -> str:
        """The source in words, for the log and diagnostics."""
        if self.source == CAMERA_INFO:
            text = (
                f"camera_info ({self.last.width}x{self.last.height})" if self.last else CAMERA_INFO
            )
        elif self.rejected:
            text = f"parameters (camera_info refused: {self.rejected})"
        elif self.last is None:
            text = "parameters (no camera_info)"
        else:
            text = "parameters (camera_info came after the first decision)"
        if self.mismatch:
            text += (
                f"; camera_info now says hfov {self.last.hfov:.4f}, vfov {self.last.vfov:.4f} rad:"
                " restart the planner to apply it"
            )
        return text
