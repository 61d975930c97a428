"""Run video writing: MP4 and GIF round trips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from saccade_ros.run.video import FrameSchedule, VideoSink


@pytest.mark.parametrize("prefer", ["mp4", "gif"])
def test_video_round_trip(tmp_path, prefer):
    sink = VideoSink(tmp_path / "run", fps=10, prefer=prefer)
    rng = np.random.default_rng(0)
    for i in range(12):
        f = np.zeros((120, 200, 3), np.uint8)
        f[:, : 10 * (i + 1)] = 255
        f[0, 0] = rng.integers(0, 255, 3)
        sink.write(f)
    path = sink.close()
    assert path is not None and path.stat().st_size > 0
    if prefer == "mp4":
        assert path.suffix == ".mp4"
        cap = cv2.VideoCapture(str(path))
        assert cap.get(cv2.CAP_PROP_FRAME_COUNT) == 12
        n = 0
        last = None
        while n < 100:
            ok, fr = cap.read()
            if not ok:
                break
            last, n = fr, n + 1
        cap.release()
        assert n == 12 and last.shape == (120, 200, 3)
        assert last[:, :115].mean() > 200 and last[:, 125:].mean() < 50  # the 12th frame
    else:
        import imageio.v3 as iio

        frames = iio.imread(path, index=None)
        assert path.suffix == ".gif" and frames.shape[0] == 12


def test_frame_schedule_gives_one_frame_per_slot_of_the_clock():
    s = FrameSchedule(fps=10, start=100.0)
    assert s.due(99.0) == 0 and s.next_at() == 100.0
    assert s.take(100.0) == 1  # slot 0 begins at the start
    assert s.take(100.05) == 0 and s.next_at() == pytest.approx(100.1)
    assert s.take(100.1) == 1
    assert s.take(100.75) == 6  # fell behind: slots 2..7 at once (the caller repeats frames)
    assert s.take(100.75) == 0
    assert s.take(103.0) == 23 and s.taken == 31
    assert 3.0 <= s.taken / s.fps <= 3.0 + 1 / s.fps + 1e-9  # the run, within one slot
    with pytest.raises(ValueError, match="fps"):
        FrameSchedule(fps=0, start=0.0)


def test_repeated_frames_are_written_and_counted(tmp_path):
    sink = VideoSink(tmp_path / "run", fps=10)
    sink.write(np.zeros((64, 96, 3), np.uint8), 3)
    sink.write(np.zeros((64, 96, 3), np.uint8), 0)
    path = sink.close()
    assert sink.frames == 3
    assert cv2.VideoCapture(str(path)).get(cv2.CAP_PROP_FRAME_COUNT) == 3
