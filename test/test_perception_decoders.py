"""Decoders and letterbox un-mapping, checked exactly through real onnxruntime sessions."""

from __future__ import annotations

import numpy as np
import pytest
from perception_models import dense_model, end2end_model

from saccade_ros.perception import decoders
from saccade_ros.perception.decoders import DecodeConfig, LayoutError, OutputLayout
from saccade_ros.perception.detector import Detector, DetectorConfig
from saccade_ros.perception.engines import EngineConfig
from saccade_ros.perception.preprocess import LetterboxInfo

# A 200x100 (w x h) image on a 64x64 input: scale 0.32, resized 64x32, padded 16 rows on top.
IMAGE = np.full((100, 200, 3), 50, np.uint8)
S, TOP = 0.32, 16.0


def to_input(x1, y1, x2, y2):
    """Original-image pixels -> model-input pixels for IMAGE."""
    return [x1 * S, y1 * S + TOP, x2 * S, y2 * S + TOP]


def onnx_detector(path, **kw) -> Detector:
    cfg = dict(backend="onnx", model_path=str(path), score_threshold=0.25)
    cfg.update(kw)
    return Detector(DetectorConfig(**cfg, engine=EngineConfig(threads=1)))


def test_end2end_boxes_map_back_to_original_image(tmp_path):
    rows = [
        [*to_input(20, 10, 100, 60), 0.9, 0],  # person
        [*to_input(150, 0, 200, 100), 0.6, 2],  # car, touching the right edge
        [*to_input(0, 0, 10, 10), 0.1, 0],  # below the score threshold
        [0, 0, 0, 0, 0.0, 0],  # padding row
    ]
    det = onnx_detector(end2end_model(tmp_path / "e2e.onnx", rows))
    assert det.layout.kind == decoders.END2END
    assert det.names[0] == "person"
    before = IMAGE.copy()
    result, timings = det.detect(IMAGE, "rgb8")
    np.testing.assert_array_equal(IMAGE, before)  # input never edited
    np.testing.assert_allclose(
        result.xyxy, [[0.1, 0.1, 0.5, 0.6], [0.75, 0.0, 1.0, 1.0]], atol=1e-6
    )
    np.testing.assert_allclose(result.score, [0.9, 0.6], atol=1e-7)
    np.testing.assert_array_equal(result.class_id, [0, 2])
    assert timings.total_ms > 0


def test_end2end_class_filter_and_bgr_input(tmp_path):
    rows = [[*to_input(20, 10, 100, 60), 0.9, 0], [*to_input(150, 0, 200, 100), 0.6, 2]]
    det = onnx_detector(end2end_model(tmp_path / "e2e.onnx", rows), classes=("car",))
    result, _ = det.detect(IMAGE[:, :, ::-1].copy(), "bgr8")
    np.testing.assert_array_equal(result.class_id, [2])
    np.testing.assert_allclose(result.xyxy, [[0.75, 0.0, 1.0, 1.0]], atol=1e-6)


def test_unknown_class_name_is_a_clear_error(tmp_path):
    path = end2end_model(tmp_path / "e2e.onnx", [[0, 0, 1, 1, 0.9, 0]])
    with pytest.raises(ValueError, match="'giraffe' is not one of the model's classes"):
        onnx_detector(path, classes=("giraffe",))


def test_dense_layout_classwise_nms_and_unmapping(tmp_path):
    def col(x1, y1, x2, y2, scores):
        bx1, by1, bx2, by2 = to_input(x1, y1, x2, y2)
        return [(bx1 + bx2) / 2, (by1 + by2) / 2, bx2 - bx1, by2 - by1, *scores]

    cols = [
        col(20, 10, 100, 60, [0.9, 0.0, 0.0]),  # person, kept
        col(22, 10, 100, 60, [0.8, 0.0, 0.0]),  # same person, suppressed by NMS
        col(20, 10, 100, 60, [0.0, 0.0, 0.7]),  # same box, other class: kept (class-wise)
        col(150, 0, 200, 100, [0.0, 0.3, 0.0]),  # bicycle, kept
        col(0, 0, 10, 10, [0.2, 0.1, 0.0]),  # below threshold
        [np.nan, 10, 5, 5, 0.95, 0, 0],  # non-finite box: never a detection
    ]
    det = onnx_detector(dense_model(tmp_path / "dense.onnx", cols))
    assert det.layout == OutputLayout(decoders.DENSE, 3)
    result, _ = det.detect(IMAGE, "rgb8")
    np.testing.assert_allclose(
        result.xyxy, [[0.1, 0.1, 0.5, 0.6], [0.1, 0.1, 0.5, 0.6], [0.75, 0, 1, 1]], atol=1e-6
    )
    np.testing.assert_allclose(result.score, [0.9, 0.7, 0.3], atol=1e-7)
    np.testing.assert_array_equal(result.class_id, [0, 2, 1])


def test_dense_candidates_are_capped_before_nms():
    rng = np.random.default_rng(0)
    n = 5000
    xy = rng.uniform(0, 600, (n, 2))
    pred = np.concatenate([xy, np.full((n, 2), 4.0), rng.uniform(0.5, 1, (n, 1))], axis=1)
    info = LetterboxInfo((640, 640), (640, 640), (1.0, 1.0), (0, 0))
    cfg = DecodeConfig(score_threshold=0.25, max_candidates=50, max_detections=1000)
    result = decoders.decode_dense(pred.T[None].astype(np.float32), info, cfg)
    assert len(result) == 50
    # The 50 kept are the 50 best-scoring candidates.
    np.testing.assert_allclose(np.sort(result.score), np.sort(pred[:, 4])[-50:], rtol=1e-6)


def test_nms_keeps_highest_and_removes_overlaps():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30]], np.float32)
    keep = decoders.nms(boxes, np.array([0.5, 0.9, 0.4], np.float32), 0.5, 10)
    np.testing.assert_array_equal(keep, [1, 2])


@pytest.mark.parametrize(
    ("shape", "meta", "kind"),
    [
        ((1, 300, 6), {}, decoders.END2END),
        ((1, 300, 6), {"end2end": "True", "names": "{0: 'a'}"}, decoders.END2END),
        ((1, 84, 8400), {}, decoders.DENSE),
        (
            (1, 84, 8400),
            {"end2end": "False", "names": repr({i: str(i) for i in range(80)})},
            decoders.DENSE,
        ),
    ],
)
def test_layout_selection(shape, meta, kind):
    layout = decoders.select_layout(shape, decoders.parse_ultralytics_metadata(meta))
    assert layout.kind == kind


@pytest.mark.parametrize(
    ("shape", "meta", "message"),
    [
        ((1, 10), {}, "unknown output layout"),
        ((1, 5, 5, 5), {}, "unknown output layout"),
        ((2, 300, 6), {}, "unknown output layout"),
        ((1, 84, 8400), {"end2end": "True"}, "metadata says end2end"),
        ((1, 84, 8400), {"names": "{0: 'a', 1: 'b'}"}, "80 class rows but the metadata names 2"),
        ((1, 300, 6), {"task": "segment"}, "only 'detect'"),
    ],
)
def test_layout_errors(shape, meta, message):
    with pytest.raises(LayoutError, match=message):
        decoders.select_layout(shape, decoders.parse_ultralytics_metadata(meta))


def test_tflite_style_normalised_boxes_are_scaled_to_pixels():
    out = np.array([[[0.5, 0.25, 1.0, 0.5, 0.9, 1.0]]], np.float32)
    scaled = decoders.denormalise_boxes(out, OutputLayout(decoders.END2END, 0), (320, 640))
    np.testing.assert_allclose(scaled[0, 0], [320, 80, 640, 160, 0.9, 1.0])
    assert out[0, 0, 0] == 0.5  # input untouched
