"""The offline SSD person detector on scikit-image's sample images, and its text graph cache."""

from __future__ import annotations

import numpy as np
import pytest
import skimage.data

from saccade_ros.perception import ssd
from saccade_ros.perception.detector import Detector, DetectorConfig


@pytest.fixture(scope="module")
def detector(tmp_path_factory) -> Detector:
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("cache")))
    try:
        yield Detector(DetectorConfig(backend="ssd", score_threshold=0.5, classes=("person",)))
    finally:
        mp.undo()


def sample(name: str) -> tuple[np.ndarray, str]:
    img = np.asarray(getattr(skimage.data, name)())
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    return img, "mono8" if img.ndim == 2 else "rgb8"


@pytest.mark.parametrize(("name", "min_score"), [("astronaut", 0.85), ("camera", 0.95)])
def test_people_are_found(detector, name, min_score):
    img, enc = sample(name)
    result, _ = detector.detect(img, enc)
    assert len(result) == 1, result
    assert result.score[0] >= min_score
    assert detector.names[int(result.class_id[0])] == "person"
    # The person fills most of the frame height in both images.
    x1, y1, x2, y2 = result.xyxy[0]
    assert y2 - y1 > 0.6 and 0.0 <= x1 < x2 <= 1.0


@pytest.mark.parametrize(
    "name", ["coffee", "chelsea", "rocket", "horse", "hubble_deep_field", "page", "coins"]
)
def test_no_false_positives(detector, name):
    img, enc = sample(name)
    result, _ = detector.detect(img, enc)
    assert len(result) == 0, (name, result)


def test_bgr_input_gives_the_same_result(detector):
    img, _ = sample("astronaut")
    rgb, _ = detector.detect(img, "rgb8")
    bgr, _ = detector.detect(np.ascontiguousarray(img[:, :, ::-1]), "bgr8")
    np.testing.assert_allclose(rgb.xyxy, bgr.xyxy, atol=1e-5)


def test_text_graph_is_generated_once_and_cached(tmp_path):
    pb = ssd.packaged_model_path()
    path, nc = ssd.text_graph_path(pb, cache_dir=tmp_path)
    assert nc == 1 and path.parent == tmp_path
    text = path.read_text()
    assert text.count('op: "PriorBox"') == 6 and 'op: "DetectionOutput"' in text
    assert 'op: "Const"' in text and "Preprocessor/" not in text
    mtime = path.stat().st_mtime_ns
    again, _ = ssd.text_graph_path(pb, cache_dir=tmp_path)
    assert again == path and again.stat().st_mtime_ns == mtime


def test_anchor_boxes_of_the_lowest_layer():
    widths, heights = ssd.SsdAnchors().boxes(0)
    np.testing.assert_allclose(widths, [30.0, 60 * np.sqrt(2), 60 * np.sqrt(0.5)])
    np.testing.assert_allclose(heights, [30.0, 60 / np.sqrt(2), 60 / np.sqrt(0.5)])
    assert len(ssd.SsdAnchors().boxes(5)[0]) == 6


def test_wrong_graph_is_a_clear_error():
    with pytest.raises(ssd.ModelError, match="not an SSD with 6 convolutional box predictors"):
        ssd.ssd_text_graph('node {\n  name: "x"\n  op: "Placeholder"\n}\n')


def test_missing_pb_file(tmp_path):
    with pytest.raises(ssd.ModelError, match=r"missing\.pb does not exist"):
        Detector(DetectorConfig(backend="ssd", model_path=str(tmp_path / "missing.pb")))
