"""Writing the run video: MP4 through OpenCV, or a GIF where no encoder works."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

_log = logging.getLogger(__name__)


class VideoSink:
    """Write frames to an MP4 (OpenCV ``mp4v``) or, where no encoder works, a GIF (imageio).

    Frames whose size differs from the first are resized to it.

    Parameters
    ----------
    path_stem : path
        Output path without suffix; ``.mp4`` or ``.gif`` is added.
    fps : float
    prefer : {"mp4", "gif"}
    """

    def __init__(self, path_stem: str | Path, fps: float, prefer: str = "mp4") -> None:
        if prefer not in ("mp4", "gif"):
            raise ValueError(f"prefer must be 'mp4' or 'gif', got {prefer!r}")
        self.stem = Path(path_stem)
        self.fps = float(fps)
        self.prefer = prefer
        self.path: Path | None = None
        self.frames = 0
        self._cv: cv2.VideoWriter | None = None
        self._gif: list[np.ndarray] | None = None
        self._size: tuple[int, int] | None = None

    def _open(self, size: tuple[int, int]) -> None:
        self._size = size
        if self.prefer == "mp4":
            path = self.stem.with_suffix(".mp4")
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, size)
            if writer.isOpened():
                self._cv, self.path = writer, path
                return
            writer.release()
            path.unlink(missing_ok=True)
            _log.warning("no MP4 encoder available in OpenCV; writing a GIF instead")
        self._gif, self.path = [], self.stem.with_suffix(".gif")

    def write(self, frame: np.ndarray) -> None:
        """Append one BGR uint8 frame (H, W, 3)."""
        if self._size is None:
            self._open((frame.shape[1], frame.shape[0]))
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size)
        if self._cv is not None:
            self._cv.write(np.ascontiguousarray(frame))
        else:
            # GIFs are big: keep every frame but at half size.
            small = cv2.resize(frame, (self._size[0] // 2, self._size[1] // 2))
            self._gif.append(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
        self.frames += 1

    def close(self) -> Path | None:
        """Finish the file; return its path (None when no frame was written)."""
        if self._cv is not None:
            self._cv.release()
            self._cv = None
        elif self._gif is not None:
            if self._gif:
                import imageio.v3 as iio

                iio.imwrite(self.path, np.stack(self._gif), duration=1000.0 / self.fps, loop=0)
            self._gif = None
        return self.path if self.frames else None
