"""The run's video, drawn and encoded while the run goes, and its best frame as frame.png."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from saccade_ros.cli.status import LiveStatus
from saccade_ros.detections import Detections
from saccade_ros.run.frames import compose_frame
from saccade_ros.run.report import ReportConfig
from saccade_ros.run.samples import TruthSample
from saccade_ros.run.video import VideoSink

#: Names drawn on the video for the detector's class ids (COCO; the SSD person model uses 0).
COCO_LABELS = {0: "person"}


class ThrottledLogger(Protocol):
    """The part of an rclpy logger the video uses."""

    def warn(self, message: str, *, throttle_duration_sec: float) -> object: ...


@dataclass
class Overlay:
    """What the video draws over and beside the camera frame, as the monitor last heard it.

    Attributes
    ----------
    detections : Detections
        The latest detection message's boxes.
    belief : array, shape (L, K), optional
        The latest belief grid.
    truth : TruthSample, optional
        The simulator's latest ground truth.
    trail : deque of (pan, tilt)
        The recent distinct poses (rad), oldest first, at most 200.
    """

    detections: Detections = field(default_factory=Detections.empty)
    belief: np.ndarray | None = None
    truth: TruthSample | None = None
    trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=200))

    def add_pose(self, pan: float, tilt: float) -> None:
        """Extend the trail with a pose that differs from the last one by more than 1 mrad."""
        last = self.trail[-1] if self.trail else None
        if last is None or np.hypot(last[0] - pan, last[1] - tilt) > 1e-3:
            self.trail.append((pan, tilt))


class LiveVideo:
    """Draw the newest camera frame with its :class:`Overlay` and encode it, on a thread of
    its own (never on the executor), at ``cfg.video_fps`` at most.

    Parameters
    ----------
    run_dir : path
        Gets ``video.mp4`` (or ``video.gif``) and ``frame.png``, the frame with the most
        detection score (plus one with a belief) drawn after the first 3 s.
    cfg : ReportConfig
    overlay : Overlay
    status : LiveStatus
        Its mode and fixation go in the caption.
    t0 : float
        The run's start (wall-clock s), for the caption's time.
    decode : callable
        Serialized image -> (pixels, encoding); raises on a bad message.
    logger : rclpy logger
    """

    def __init__(
        self,
        run_dir: Path,
        cfg: ReportConfig,
        overlay: Overlay,
        status: LiveStatus,
        t0: float,
        decode: Callable[[bytes], tuple[np.ndarray, str]],
        logger: ThrottledLogger,
    ) -> None:
        self.cfg = cfg
        self.sink = VideoSink(run_dir / "video", cfg.video_fps)
        self.frame_png = run_dir / "frame.png"
        self._overlay = overlay
        self._status = status
        self._t0 = t0
        self._decode = decode
        self._logger = logger
        self._best_frame_score = -1.0
        self._latest: bytes | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="video", daemon=True)

    def offer(self, data: bytes) -> None:
        """Hand over the newest serialized image; the video thread picks it up."""
        self._latest = data

    def start(self) -> None:
        """Start the video thread."""
        self._thread.start()

    def close(self) -> Path | None:
        """Stop the thread and finish the file; return its path (None without frames)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)
        return self.sink.close()

    def _loop(self) -> None:
        period = 1.0 / self.cfg.video_fps
        last = None
        while not self._stop.wait(period):
            data = self._latest
            if data is None or data is last:
                continue
            last = data
            try:
                self.write_frame(data)
            except Exception as exc:  # never let the video take the run down
                self._logger.warn(f"video frame failed: {exc}", throttle_duration_sec=5.0)

    def write_frame(self, data: bytes) -> None:
        """Draw and encode one serialized image (rgb8, bgr8 or mono8; others are skipped)."""
        try:
            img, enc = self._decode(data)
        except Exception as exc:
            self._logger.warn(f"cannot decode image: {exc}", throttle_duration_sec=5.0)
            return
        if enc == "rgb8":
            img = img[..., ::-1]
        elif enc not in ("bgr8", "mono8"):
            return
        now = time.time()
        o, s = self._overlay, self._status
        trail = np.array(list(o.trail), np.float64).reshape(-1, 2)
        caption = f"t={now - self._t0:5.1f}s  {s.mode}  fix {s.fixation}"
        det, belief = o.detections, o.belief
        frame = compose_frame(
            img, det, belief, trail, self.cfg, caption, o.truth, labels=COCO_LABELS
        )
        self.sink.write(frame)
        score = float(det.score.sum()) + (belief is not None)
        if score > self._best_frame_score and now - self._t0 > 3.0:
            self._best_frame_score = score
            cv2.imwrite(str(self.frame_png), frame, [cv2.IMWRITE_PNG_COMPRESSION, 9])
