"""Tests for the run report: metrics on synthetic samples, video frames, MP4/GIF, summary PNG."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from saccade_ros.detections import Detections
from saccade_ros.run.report import (
    CommandSample,
    DetectionSample,
    JointSample,
    PlannerSample,
    ReportConfig,
    RunSamples,
    TargetTruth,
    TruthSample,
    VideoSink,
    box_iou,
    command_latencies,
    compose_frame,
    first_detections,
    pan_tilt_to_grid_xy,
    saccade_count,
    truth_from_json,
    view_fractions,
    write_report,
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


def test_truth_json_parses_and_rejects_garbage():
    ts = truth_from_json(
        '{"stamp": 1.5, "pan": 0.1, "tilt": 0.2, "targets": [{"id": "a", "class": "person",'
        ' "pan": 0.3, "tilt": 0.0, "in_view": true, "box": [0.1, 0.2, 0.3, 0.4]}]}'
    )
    assert ts.stamp == 1.5 and ts.targets[0].box == (0.1, 0.2, 0.3, 0.4)
    with pytest.raises(ValueError, match="malformed ground truth"):
        truth_from_json('{"pan": 0}')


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


def test_empty_run_still_writes_a_report(tmp_path):
    m = write_report(RunSamples(t0=0.0, t_end=1.0), CFG, tmp_path)
    assert m["saccades"] == 0 and m["final_coverage"] is None
    assert m["latency"]["image_to_command_ms"]["median"] is None
    assert (tmp_path / "summary.png").exists()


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


def test_bad_config_is_explained():
    with pytest.raises(ValueError, match="pan_min < pan_max"):
        ReportConfig(pan_min=1.0, pan_max=0.0)
    with pytest.raises(ValueError, match="match_iou"):
        ReportConfig(match_iou=0.0)
    assert math.isfinite(ReportConfig().centre_fraction)
