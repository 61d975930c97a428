"""draw_detections: boxes drawn on a copy, invalid rows skipped, any view of an image accepted."""

from __future__ import annotations

import numpy as np

from saccade_ros.detections import Detections
from saccade_ros.drawing import draw_detections


def test_boxes_are_drawn_on_a_copy_and_invalid_rows_are_skipped():
    rgb = np.full((120, 160, 3), 50, np.uint8)
    det = Detections(
        np.array([[0.25, 0.25, 0.75, 0.75], [0.9, 0.9, 0.1, 0.1], [np.nan, 0, 1, 1]]),
        np.array([0.9, 0.8, 0.7]),
        np.array([0, 1, 2]),
    )
    out = draw_detections(rgb[..., ::-1], det, {0: "person"})  # RGB reversed to BGR: a view
    assert out.shape == rgb.shape and out.flags.c_contiguous
    assert (rgb == 50).all()  # the input is untouched
    y = round(0.25 * 119)
    assert out[y, 80, 1] == 255 and out[y, 80, 0] == 0  # the valid box's top edge, green
    # the unordered and the NaN rows are not drawn: the far corners stay as they were
    assert (out[110:, 150:] == 50).all() and (out[:8, 140:] == 50).all()


def test_no_detections_give_the_image_back_unchanged():
    img = np.random.default_rng(0).integers(0, 255, (32, 48, 3), dtype=np.uint8)
    out = draw_detections(img, Detections.empty())
    assert out is not img and np.array_equal(out, img)
