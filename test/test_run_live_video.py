"""The run video while the run goes (cli/live_video.py): real time on a fake clock, one
frame size from the first frame on, boxes only while they match the view."""

from __future__ import annotations

import cv2
import numpy as np

from saccade_ros.cli.live_video import LiveVideo, Overlay
from saccade_ros.cli.status import LiveStatus
from saccade_ros.detections import Detections
from saccade_ros.run.report import ReportConfig


class FakeClock:
    """Now, in s; ``advance`` moves it on (what drawing and waiting cost)."""

    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


def test_live_video_keeps_real_time_and_one_frame_size_on_a_fake_clock(tmp_path):
    """The video lasts as long as the run: slots before the first camera frame get a
    placeholder, slots that pass while drawing falls behind repeat the last frame, frames
    faster than the video's rate are dropped; every frame has frame.png's size, belief or
    not (the belief panel is laid out from the grid)."""
    clock = FakeClock(1000.0)
    cfg = ReportConfig(grid_k=9, grid_l=4)
    drawn: list[bytes] = []
    draw_s = [0.0]

    def decode(data: bytes):
        drawn.append(data)
        clock.advance(draw_s[0])  # drawing this frame takes this long
        return np.full((480, 640, 3), 100, np.uint8), "bgr8"

    class Logger:
        def warn(self, message, *, throttle_duration_sec):
            raise AssertionError(message)

    overlay = Overlay()
    video = LiveVideo(tmp_path, cfg, overlay, LiveStatus(), clock.t, decode, Logger(),
                      clock=clock)  # fmt: skip
    assert video.tick() == 0  # no camera frame yet: nothing written
    clock.advance(2.34)  # the nodes start; the first camera frame comes 2.34 s in
    video.offer(b"first", clock.t)
    assert video.tick() == 24 and video.sink.frames == 24  # 23 placeholders + the frame
    t, i = clock.t, 0
    while clock.t < t + 2.0:  # the camera at 30 Hz, the video at 10 fps: frames dropped
        clock.advance(1 / 30)
        i += 1
        video.offer(b"cam%d" % i, clock.t)
        if clock.t >= video.schedule.next_at():
            video.tick()
    assert 19 <= len(drawn) - 1 <= 21  # one drawn per slot, not 60
    overlay.belief = np.full((4, 9), 0.5, np.float32)
    draw_s[0] = 0.45  # drawing falls behind: 0.45 s a frame
    for _ in range(6):
        video.offer(b"slow", clock.t)
        video.tick()
        clock.advance(0.01)
    clock.advance(3.0)  # the camera stops; the run goes on for 3 s more
    video.tick()
    clock.advance(0.5)
    run_s = clock.t - 1000.0
    path = video.close()
    assert abs(video.sink.frames / cfg.video_fps - run_s) <= 0.1 + 1e-9, (video.sink.frames, run_s)
    png = cv2.imread(str(tmp_path / "frame.png"))
    assert png.shape == (360, 480 + 810, 3)  # 640x480 at 360 px high, beside 9:4 blocks
    cap = cv2.VideoCapture(str(path))
    n = 0
    while n < 1000:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == png.shape, n
        n += 1
    cap.release()
    assert n == video.sink.frames


def test_video_boxes_are_drawn_until_the_camera_moves():
    overlay = Overlay(velocity_tolerance=0.02, settle_tolerance=0.01)
    overlay.add_joint_state(0.3, 0.0)
    box = Detections(np.array([[0.1, 0.1, 0.5, 0.9]]), np.array([0.9]), np.array([0]))
    overlay.set_detections(box, 10.0)
    assert len(overlay.boxes_for(10.2, hold_s=1.0)) == 1
    assert len(overlay.boxes_for(11.5, hold_s=1.0)) == 0  # too old for that frame
    overlay.add_joint_state(0.305, 0.0, speed=0.01)  # noise, not a move
    assert len(overlay.boxes_for(10.3, hold_s=1.0)) == 1
    overlay.add_joint_state(0.35, 0.0, speed=1.0)  # the camera pans away
    assert len(overlay.boxes_for(10.4, hold_s=1.0)) == 0
    overlay.set_detections(box, 10.8)  # boxes from a frame after the move
    assert len(overlay.boxes_for(10.9, hold_s=1.0)) == 1
    overlay.add_joint_state(0.5, 0.0)  # moved without reported velocity
    assert len(overlay.boxes_for(11.0, hold_s=1.0)) == 0
