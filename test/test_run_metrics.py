"""Run metrics on synthetic samples: first detections, view fractions, saccades, latencies."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from saccade_ros.detections import Detections
from saccade_ros.run.metrics import (
    box_iou,
    command_latencies,
    compute_metrics,
    first_detections,
    ghost_boxes,
    saccade_count,
    view_fractions,
)
from saccade_ros.run.report import ReportConfig, write_report
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    PlannerSample,
    RunSamples,
    TargetTruth,
    TruthSample,
)

CFG = ReportConfig()


PERSON_BOX = (0.4, 0.3, 0.6, 0.9)


def _det(*boxes, cls=0) -> Detections:
    if not boxes:
        return Detections.empty()
    return Detections(np.array(boxes), np.full(len(boxes), 0.9), np.full(len(boxes), cls))


def _truth(t: float, in_view: bool, box=PERSON_BOX) -> TruthSample:
    person = TargetTruth("p1", "person", 0.2, 0.1, in_view, box if in_view else None)
    cat = TargetTruth("cat", "chelsea", -0.5, 0.0, False, None)
    return TruthSample(t, 0.0, 0.0, (person, cat))


def _samples() -> RunSamples:
    """10 s run: the person comes into view at 3 s, is detected from 4 s, centred from 5 s."""
    s = RunSamples(t0=100.0, t_end=110.0)
    for i in range(101):
        t = 100.0 + 0.1 * i
        in_view = t >= 103.0
        box = PERSON_BOX if t >= 105.0 else (0.8, 0.3, 0.95, 0.9)
        s.truth.append(_truth(t, in_view, box))
        s.joints.append(JointSample(t, 0.0, 0.0))
        s.image_stamps.append(t)
        if i % 2 == 0:
            det = _det(box) if t >= 104.0 else _det()
            s.detections.append(DetectionSample(t, t + 0.05, det))
    for i, pan in enumerate([0.0, 0.3, 0.3, 0.6, 0.6, 0.6]):
        s.commands.append(CommandSample(100.5 + i, pan, 0.0))
    for i in range(10):
        s.planner.append(PlannerSample(100.0 + i + 1, "search", i, i, 1.0, 10.0 - i, i + 1, 10))
    return s


def test_iou_table():
    a = np.array([[0, 0, 1, 1], [0, 0, 0.5, 0.5]])
    b = np.array([[0, 0, 1, 1], [2, 2, 3, 3]])
    assert box_iou(a, b) == pytest.approx(np.array([[1.0, 0.0], [0.25, 0.0]]))


def test_first_detection_needs_an_overlapping_box_in_view():
    s = _samples()
    res = first_detections(s.truth, s.detections, CFG, s.t0)
    assert res["p1"]["first_in_view_s"] == pytest.approx(3.0)
    assert res["p1"]["time_to_first_detection_s"] == pytest.approx(4.0)
    assert res["cat"]["first_in_view_s"] is None and res["cat"]["first_detected_s"] is None


def test_detections_of_a_wrong_class_or_place_do_not_count():
    s = _samples()
    wrong_place = [
        DetectionSample(d.stamp, d.arrival, _det((0.0, 0.0, 0.1, 0.1))) for d in s.detections
    ]
    assert first_detections(s.truth, wrong_place, CFG, s.t0)["p1"]["first_detected_s"] is None
    only_class_5 = ReportConfig(target_class_ids=(5,))
    res = first_detections(s.truth, s.detections, only_class_5, s.t0)
    assert res["p1"]["first_detected_s"] is None


def test_view_and_centred_fractions():
    fr = view_fractions(_samples().truth, CFG)
    assert fr["p1"]["in_view_fraction"] == pytest.approx(71 / 101, abs=1e-3)
    assert fr["p1"]["centred_fraction"] == pytest.approx(51 / 101, abs=1e-3)
    assert fr["p1"]["centred_fraction_last_5s"] == 1.0
    assert fr["cat"] == {
        "in_view_fraction": 0.0,
        "centred_fraction": 0.0,
        "centred_fraction_last_5s": 0.0,
    }


def test_saccades_count_only_real_moves():
    cmds = [CommandSample(t, p, 0.0) for t, p in enumerate([0.0, 0.0, 0.2, 0.2 + 1e-5, -0.1])]
    assert saccade_count(cmds) == 3
    assert saccade_count([]) == 0


def test_latency_uses_newest_detection_before_each_command():
    dets = [DetectionSample(1.0, 1.1, _det()), DetectionSample(2.0, 2.1, _det())]
    cmds = [CommandSample(0.5, 0, 0), CommandSample(1.2, 0, 0, 1.15), CommandSample(2.4, 0, 0)]
    lat = command_latencies(dets, cmds)
    assert lat["image_to_command_ms"]["n"] == 2
    assert lat["image_to_command_ms"]["median"] == pytest.approx(300.0)
    assert lat["detection_to_command_ms"]["max"] == pytest.approx(300.0)
    assert lat["image_to_detection_ms"]["median"] == pytest.approx(100.0)
    assert lat["image_to_command_stamp_ms"]["n"] == 1
    assert lat["image_to_command_stamp_ms"]["median"] == pytest.approx(150.0)


def test_metrics_json_fields(tmp_path):
    s = _samples()
    m = write_report(s, CFG, tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["saccades"] == m["saccades"] == 3
    assert m["last_frame_s"] == pytest.approx(10.0)
    assert m["time_to_first_target_detection_s"] == pytest.approx(4.0)
    assert m["final_coverage"] == 1.0
    assert m["coverage_over_time"][0] == [1.0, 0.1]
    assert m["rates_hz"]["perception"] == pytest.approx(5.0)
    assert m["rates_hz"]["camera"] == pytest.approx(10.0)
    assert m["final_belief_entropy_bits"] == 1.0
    img = cv2.imread(str(tmp_path / "summary.png"))
    assert img is not None and img.shape[0] > 400


def test_ghost_boxes_are_the_boxes_of_frames_captured_while_moving():
    # still at pan 0 until 2.0 s, panning at 1 rad/s until 2.5 s, still afterwards
    joints = []
    for i in range(150):
        t = 100.0 + i * 0.02
        moving = 102.0 < t < 102.5
        pan = min(max(t - 102.0, 0.0), 0.5)
        joints.append(JointSample(t, pan, 0.0, moving, 1.0 if moving else 0.0))
    two = _det(PERSON_BOX, (0.1, 0.1, 0.2, 0.2))
    dets = [
        DetectionSample(101.0, 101.05, two),  # still: published rightly
        DetectionSample(102.2, 102.25, two),  # moving: 2 ghosts
        DetectionSample(102.3, 102.35, _det()),  # moving but empty: nothing to count
        DetectionSample(102.55, 102.6, _det(PERSON_BOX)),  # within the dwell after the move
        DetectionSample(102.9, 102.95, _det(PERSON_BOX)),  # settled again
        DetectionSample(99.0, 99.05, _det(PERSON_BOX)),  # before any joint state: unknown
    ]
    assert ghost_boxes(dets, joints, CFG) == 3
    # without velocities the drift over the dwell window tells the same
    still_speeds = [JointSample(j.stamp, j.pan, j.tilt) for j in joints]
    assert ghost_boxes(dets, still_speeds, CFG) == 3
    assert ghost_boxes(dets, [], CFG) == 0
    assert compute_metrics(_samples(), CFG)["ghost_boxes"] == 0  # a still camera: none
