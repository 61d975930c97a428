"""Writing the run video: MP4 through OpenCV, or a GIF where no encoder works, and the
schedule that keeps it in real time."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import cv2
import numpy as np

_log = logging.getLogger(__name__)


class FrameSchedule:
    """The video's frame slots on a clock, so that the video lasts as long as the run.

    Slot ``i`` begins at ``start + i / fps``. Each slot gets exactly one frame: the newest
    drawn by then. When drawing falls behind, the slots that passed meanwhile repeat the
    last frame; camera frames arriving faster than ``fps`` are dropped (only the newest is
    drawn for a slot). ``frames_written / fps`` is then the time from ``start`` to the last
    :meth:`take`, within one slot.

    Parameters
    ----------
    fps : float
        Slots per second (> 0).
    start : float
        Clock time (s) of slot 0: the run's start.
    """

    def __init__(self, fps: float, start: float) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be finite and > 0, got {fps}")
        if not math.isfinite(start):
            raise ValueError(f"start must be finite, got {start}")
        self.fps = float(fps)
        self.start = float(start)
        #: slots handed out so far
        self.taken = 0

    def due(self, now: float) -> int:
        """Slots begun by ``now`` that have no frame yet."""
        begun = math.floor((now - self.start) * self.fps + 1e-9) + 1
        return max(0, begun - self.taken)

    def take(self, now: float) -> int:
        """Hand out the slots :meth:`due` at ``now``; the caller writes that many frames."""
        n = self.due(now)
        self.taken += n
        return n

    def next_at(self) -> float:
        """Clock time the next slot begins."""
        return self.start + self.taken / self.fps


class VideoSink:
    """Write frames to an MP4 (OpenCV ``mp4v``) or, where no encoder works, a GIF (imageio).

    Frames whose size differs from the first are resized to it (the run video's frames all
    have one size, :func:`~saccade_ros.run.frames.compose_frame`, unless the camera changes
    its resolution during the run).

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

    def write(self, frame: np.ndarray, repeat: int = 1) -> None:
        """Append one BGR uint8 frame (H, W, 3), ``repeat`` times (0 writes nothing)."""
        if repeat <= 0:
            return
        if self._size is None:
            self._open((frame.shape[1], frame.shape[0]))
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size)
        if self._cv is not None:
            frame = np.ascontiguousarray(frame)
            for _ in range(repeat):
                self._cv.write(frame)
        else:
            # GIFs are big: keep every frame but at half size (a repeat is the same array).
            small = cv2.resize(frame, (self._size[0] // 2, self._size[1] // 2))
            self._gif.extend([cv2.cvtColor(small, cv2.COLOR_BGR2RGB)] * repeat)
        self.frames += repeat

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
