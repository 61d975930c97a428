"""The run's video, drawn and encoded while the run goes, and its best frame as frame.png."""

from __future__ import annotations

import math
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
from saccade_ros.run.video import FrameSchedule, VideoSink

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
    detections_stamp : float
        Its image stamp (s; -inf before the first).
    moved : bool
        The camera moved since those boxes arrived (a joint speed above
        ``velocity_tolerance`` or the pose off by more than ``settle_tolerance``): they no
        longer match what the camera shows.
    belief : array, shape (L, K), optional
        The latest belief grid.
    truth : TruthSample, optional
        The simulator's latest ground truth.
    trail : deque of (pan, tilt)
        The recent distinct poses (rad), oldest first, at most 200.
    velocity_tolerance, settle_tolerance : float
        rad/s and rad: what counts as moving (the planner's settle rule's tolerances).
    """

    detections: Detections = field(default_factory=Detections.empty)
    detections_stamp: float = -math.inf
    moved: bool = False
    belief: np.ndarray | None = None
    truth: TruthSample | None = None
    trail: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=200))
    velocity_tolerance: float = 0.02
    settle_tolerance: float = 0.01
    # the newest joint state's pose, and the pose when the boxes arrived
    _pose: tuple[float, float] | None = field(default=None, init=False, repr=False)
    _boxes_pose: tuple[float, float] | None = field(default=None, init=False, repr=False)

    def add_pose(self, pan: float, tilt: float) -> None:
        """Extend the trail with a pose that differs from the last one by more than 1 mrad."""
        last = self.trail[-1] if self.trail else None
        if last is None or np.hypot(last[0] - pan, last[1] - tilt) > 1e-3:
            self.trail.append((pan, tilt))

    def add_joint_state(self, pan: float, tilt: float, speed: float = 0.0) -> None:
        """Note a joint state: the trail, and whether the camera moved since the boxes came."""
        self.add_pose(pan, tilt)
        self._pose = (pan, tilt)
        ref = self._boxes_pose
        off = ref is not None and max(abs(pan - ref[0]), abs(tilt - ref[1])) > self.settle_tolerance
        if speed > self.velocity_tolerance or off:
            self.moved = True

    def set_detections(self, det: Detections, stamp: float) -> None:
        """Take a detection message's boxes (captured at ``stamp``)."""
        self.detections, self.detections_stamp = det, stamp
        self.moved, self._boxes_pose = False, self._pose

    def boxes_for(self, image_stamp: float, hold_s: float) -> Detections:
        """The boxes to draw on a camera frame captured at ``image_stamp``: the latest ones
        unless the camera moved since or they are more than ``hold_s`` older than it."""
        if self.moved or not image_stamp - self.detections_stamp <= hold_s:
            return Detections.empty()
        return self.detections


class FrameViewer(Protocol):
    """What gets the drawn frames besides the video (the live view)."""

    @property
    def active(self) -> bool:
        """Whether someone looks now."""
        ...

    def offer(self, frame: np.ndarray) -> None:
        """Take the newest drawn frame, (H, W, 3) BGR uint8."""
        ...


class _NoVideo:
    """The sink when only the view gets the frames: writes nothing."""

    def write(self, frame: np.ndarray, repeat: int = 1) -> None:
        """Discard the frame."""

    def close(self) -> None:
        """No file to finish."""


class LiveVideo:
    """Draw the newest camera frame with its :class:`Overlay` and encode it, on a thread of
    its own (never on the executor), one frame per ``1 / cfg.video_fps`` s of the run.

    The frames follow a :class:`~saccade_ros.run.video.FrameSchedule` that starts at ``t0``:
    a slot that comes before the first camera frame shows a placeholder ("waiting for the
    camera") of the video's size; a slot when no new camera frame came, or that passed while
    drawing, repeats the last frame. So ``frames / video_fps`` is the run's duration, and
    every frame has the size of the first (the belief panel is laid out from the grid in
    ``cfg``, :func:`~saccade_ros.run.frames.belief_panel_size`).

    Parameters
    ----------
    run_dir : path
        Gets ``video.mp4`` (or ``video.gif``) and, at :meth:`close`, ``frame.png``: the frame
        with the most detection score (plus one with a belief) drawn after the first 3 s.
    cfg : ReportConfig
    overlay : Overlay
    status : LiveStatus
        Its mode and fixation go in the caption.
    t0 : float
        The run's start (``clock`` s): the first slot and the caption's zero.
    decode : callable
        Serialized image -> (pixels, encoding); raises on a bad message.
    logger : rclpy logger
    clock : callable
        Now in s (wall clock; a fake one in tests).
    record : bool
        Write the video and frame.png; False only draws, for ``view``.
    view : FrameViewer, optional
        Gets every drawn frame (the live view, ``saccade_ros.run.view.ViewServer``); without
        ``record``, frames are drawn only while it is ``active``.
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
        clock: Callable[[], float] = time.time,
        record: bool = True,
        view: FrameViewer | None = None,
    ) -> None:
        self.cfg = cfg
        self.sink = VideoSink(run_dir / "video", cfg.video_fps) if record else _NoVideo()
        self.record = record
        self.view = view
        self.schedule = FrameSchedule(cfg.video_fps, t0)
        self.frame_png = run_dir / "frame.png"
        self._overlay = overlay
        self._status = status
        self._t0 = t0
        self._decode = decode
        self._logger = logger
        self._clock = clock
        self._best_frame_score = -1.0
        self._best_frame: np.ndarray | None = None
        self._frame: np.ndarray | None = None  # the last frame written
        self._latest: tuple[bytes, float] | None = None
        self._drawn: tuple[bytes, float] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="video", daemon=True)

    def offer(self, data: bytes, stamp: float = math.nan) -> None:
        """Hand over the newest serialized image and its stamp; the video thread picks it up."""
        self._latest = (data, stamp)

    def start(self) -> None:
        """Start the video thread."""
        self._thread.start()

    def close(self) -> Path | None:
        """Stop the thread, fill the slots up to now, finish the file and write frame.png;
        return the video's path (None without frames)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)
        if self._frame is not None:
            self.sink.write(self._frame, self.schedule.take(self._clock()))
        if self._best_frame is not None and self.record:
            cv2.imwrite(str(self.frame_png), self._best_frame, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        return self.sink.close()

    def _loop(self) -> None:
        timeout = 0.0
        while not self._stop.wait(timeout):
            try:
                written = self.tick()
            except Exception as exc:  # never let the video take the run down
                written = 0
                self._logger.warn(f"video frame failed: {exc}", throttle_duration_sec=5.0)
            # until the next slot; a period while there is nothing to write yet
            wait = self.schedule.next_at() - self._clock()
            timeout = max(0.0, wait) if written else 1.0 / self.cfg.video_fps

    def tick(self) -> int:
        """Fill the slots that are due: draw the newest camera frame if a new one came,
        write it into the newest slot and the previous frame into the others; return the
        number of frames written. Before the first camera frame nothing is written (the
        slots wait and get placeholders once the video's size is known)."""
        if not self.record and not (self.view is not None and self.view.active):
            return 0  # nobody looks: draw nothing
        if not self.schedule.due(self._clock()):
            return 0
        latest, new = self._latest, None
        if latest is not None and latest is not self._drawn:
            self._drawn = latest
            new = self.draw(*latest)
        if new is None and self._frame is None:
            return 0
        n = self.schedule.take(self._clock())  # the slots that passed while drawing too
        if new is None:
            self.sink.write(self._frame, n)
            return n
        previous = self._frame if self._frame is not None else self._placeholder(new)
        self.sink.write(previous, n - 1)
        self.sink.write(new)
        self._frame = new
        return n

    def draw(self, data: bytes, stamp: float = math.nan) -> np.ndarray | None:
        """One video frame from a serialized image (rgb8, bgr8 or mono8; None for another
        encoding or an undecodable message); remembers the best for frame.png."""
        try:
            img, enc = self._decode(data)
        except Exception as exc:
            self._logger.warn(f"cannot decode image: {exc}", throttle_duration_sec=5.0)
            return None
        if enc == "rgb8":
            img = img[..., ::-1]
        elif enc not in ("bgr8", "mono8"):
            return None
        now = self._clock()
        o, s = self._overlay, self._status
        trail = np.array(list(o.trail), np.float64).reshape(-1, 2)
        caption = f"t={now - self._t0:5.1f}s  {s.mode}  fix {s.fixation}"
        det, belief = o.boxes_for(stamp, self.cfg.box_hold_s), o.belief
        frame = compose_frame(
            img, det, belief, trail, self.cfg, caption, o.truth, labels=COCO_LABELS
        )
        score = float(det.score.sum()) + (belief is not None)
        if score > self._best_frame_score and now - self._t0 > 3.0:
            self._best_frame_score, self._best_frame = score, frame
        if self.view is not None:
            self.view.offer(frame)
        return frame

    def _placeholder(self, like: np.ndarray) -> np.ndarray:
        """A frame of ``like``'s size for the slots before the first camera frame."""
        frame = np.full_like(like, 24)
        cv2.putText(
            frame,
            "waiting for the camera",
            (12, frame.shape[0] // 2),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (200, 200, 200),
            1,
            cv2.LINE_AA,
        )
        return frame
