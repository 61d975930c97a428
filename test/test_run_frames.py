"""Run video frames: the grid mapping, the boxes and the belief peak where they belong."""

from __future__ import annotations

import numpy as np
import pytest

from saccade_ros.detections import Detections
from saccade_ros.run.frames import belief_panel_size, compose_frame, pan_tilt_to_grid_xy
from saccade_ros.run.report import ReportConfig

CFG = ReportConfig(grid_k=6, grid_l=3)  # the 3 x 6 beliefs below


def _det(*boxes, cls=0) -> Detections:
    if not boxes:
        return Detections.empty()
    return Detections(np.array(boxes), np.full(len(boxes), 0.9), np.full(len(boxes), cls))


def test_grid_mapping_follows_the_conventions():
    cfg = ReportConfig(pan_min=-1, pan_max=1, tilt_min=-0.5, tilt_max=0.5)
    xy = pan_tilt_to_grid_xy(np.array([1.0, -1.0, 0.0]), np.array([-0.5, 0.5, 0.0]), cfg)
    # highest pan is the left column, lowest tilt (pointing up) the top row
    assert xy == pytest.approx(np.array([[0, 0], [1, 1], [0.5, 0.5]]))


def test_frame_shows_boxes_and_the_belief_peak():
    img = np.full((240, 320, 3), 128, np.uint8)
    belief = np.zeros((3, 6))
    belief[0, 5] = 1.0  # top-right block: lowest tilt, lowest pan
    traj = np.array([[0.0, 0.0], [-1.4, -0.7]])
    frame = compose_frame(img, _det((0.25, 0.25, 0.75, 0.75)), belief, traj, CFG, "t=1")
    assert frame.shape[0] == CFG.panel_height and frame.shape[1] % 2 == 0
    cam_w = round(320 * CFG.panel_height / 240)
    assert frame.shape[1] >= cam_w + 2 * CFG.panel_height
    # the box's top edge is green in the camera half
    y = round(0.25 * (CFG.panel_height - 1))
    row = frame[y - 2 : y + 3, cam_w // 2]
    assert (row[:, 1] > 200).any() and (row[:, 0] < 80).any()
    right = frame[:, cam_w:].astype(int)
    bw = right.shape[1]
    hot = right[CFG.panel_height // 6, bw - bw // 12].sum()
    cold = right[CFG.panel_height // 2, bw // 12].sum()
    assert hot > cold + 200


def test_every_frame_has_one_size_whether_a_belief_arrived_or_not():
    cfg = ReportConfig(grid_k=9, grid_l=4)
    img = np.full((480, 640, 3), 128, np.uint8)
    traj = np.zeros((0, 2))
    before = compose_frame(img, _det(), None, traj, cfg)
    after = compose_frame(img, _det(), np.full((4, 9), 0.5), traj, cfg)
    odd = compose_frame(img, _det(), np.full((3, 6), 0.5), traj, cfg)  # drawn into the panel
    assert before.shape == after.shape == odd.shape == (360, 480 + 810, 3)
    assert belief_panel_size(cfg) == (810, 360)
    assert belief_panel_size(ReportConfig()) == (360, 360)  # grid unknown: square


def test_report_config_needs_both_grid_sides():
    with pytest.raises(ValueError, match="grid_k and grid_l"):
        ReportConfig(grid_k=9)
