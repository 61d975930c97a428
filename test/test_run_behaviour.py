"""run/behaviour.py on synthetic samples: re-finding, false boxes, holds, the ceiling row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.run.behaviour import (
    behaviour_metrics,
    false_boxes,
    hit_stamps,
    longest_hold_s,
    refind_times,
    row_fraction,
)
from saccade_ros.run.report import ReportConfig
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    RunSamples,
    TargetTruth,
    TruthSample,
)

CFG = ReportConfig()
BOX = (0.4, 0.3, 0.6, 0.7)


def dets(stamp: float, *boxes) -> DetectionSample:
    xyxy = np.array(boxes, np.float32).reshape(-1, 4)
    n = len(xyxy)
    return DetectionSample(stamp, stamp + 0.1, Detections(xyxy, np.full(n, 0.9, np.float32),
                                                          np.zeros(n, np.int64)))  # fmt: skip


def truth(stamp: float, in_view: bool = True, box=BOX) -> TruthSample:
    tg = TargetTruth("p", "person", 0.0, 0.0, in_view, box if in_view else None)
    return TruthSample(stamp, 0.0, 0.0, (tg,))


def test_refind_counts_losses_after_the_first_detection():
    stamps = np.arange(10.0)
    in_view = np.array([1, 1, 0, 0, 1, 1, 0, 1, 0, 0], bool)
    r = refind_times(stamps, in_view, np.array([1.0, 5.0]))
    # losses at 2 (re-found at 5 after 3 s) and at 6 and 8 (never re-found)
    assert r == {"losses": 3, "refound": 1, "refind_s": [3.0]}
    assert refind_times(stamps, in_view, np.array([]))["losses"] == 0  # never found: no loss


def test_hits_match_boxes_to_the_nearest_truth():
    tr = [truth(0.0), truth(1.0, in_view=False)]
    d = [dets(0.05, BOX), dets(0.1, (0.0, 0.0, 0.1, 0.1)), dets(1.0, BOX), dets(5.0, BOX)]
    assert hit_stamps(tr, d, CFG)["p"].tolist() == [0.05]


def test_false_boxes_are_split_by_motion():
    tr = [truth(0.6), truth(1.2)]
    joints = [JointSample(0.0, 0.0, 0, False), JointSample(0.3, 0.0, 0, False),
              JointSample(0.5, 0.2, 0, True, 1.0), JointSample(0.7, 0.4, 0, True, 1.0),
              JointSample(0.9, 0.4, 0, False), JointSample(1.3, 0.4, 0, False)]  # fmt: skip
    d = [
        dets(0.6, BOX, (0.0, 0.0, 0.1, 0.1)),  # moving: one real, one ghost
        dets(1.2, (0.8, 0.8, 0.9, 0.9)),  # still: a false box
    ]
    assert false_boxes(d, tr, joints, CFG) == {
        "boxes_moving": 2,
        "ghost_boxes": 1,
        "false_boxes_still": 1,
    }


def test_longest_hold_runs_to_the_end_of_the_run():
    cmds = [CommandSample(0.0, 0.1, 0.0), CommandSample(1.0, 0.1, 0.0),  # re-sent: no saccade
            CommandSample(2.0, 0.5, 0.0), CommandSample(3.0, 0.9, 0.0)]  # fmt: skip
    assert longest_hold_s(cmds, 10.0, 1e-3) == 7.0
    assert longest_hold_s(cmds, 3.5, 1e-3) == 2.0
    assert longest_hold_s([], 3.5, 1e-3) == 0.0


def test_ceiling_row_and_the_whole_summary():
    g = GridGeometry.from_fov(-math.pi / 2, math.pi / 2, -math.pi / 6, math.pi / 6,
                              math.radians(60), math.radians(45))  # fmt: skip
    up = g.fixation_angles(0)
    down = g.fixation_angles(g.num_blocks - 1)
    joints = [JointSample(t, *(up if t < 3 else down)) for t in range(4)]
    assert row_fraction(joints, g, 0) == 0.75
    assert math.isnan(row_fraction([], g))
    frames = [t / 15 for t in range(30)]
    s = RunSamples(
        t0=0.0,
        t_end=60.0,
        truth=[truth(t) for t in frames],
        detections=[dets(1.0, BOX)],
        joints=joints,
        commands=[CommandSample(0.5, *up)],
        image_stamps=frames,
    )
    b = behaviour_metrics(s, CFG, g)
    assert b["people"]["p"]["time_to_find_s"] == 1.0
    assert b["people"]["p"]["in_view_s"] == pytest.approx(2.0)
    assert b["people_found"] == b["people_total"] == 1
    assert b["saccades_per_min"] == 1.0 and b["longest_hold_s"] == 59.5
