"""JPEG encode/decode of camera frames (saccade_ros/compressed_image.py), no ROS."""

from __future__ import annotations

import numpy as np
import pytest
import skimage.data

from saccade_ros.compressed_image import decode_image, encode_jpeg
from saccade_ros.perception.preprocess import ImageError


def astronaut_bgr() -> np.ndarray:
    return np.ascontiguousarray(skimage.data.astronaut()[:, :, ::-1])


@pytest.mark.parametrize(
    ("encoding", "convert", "target"),
    [
        ("bgr8", lambda bgr: bgr, "bgr8"),
        ("rgb8", lambda bgr: bgr[:, :, ::-1], "bgr8"),
        ("bgra8", lambda bgr: np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)]), "bgr8"),
        ("mono8", lambda bgr: bgr[:, :, 1], "mono8"),
    ],
)
def test_a_frame_comes_back_close_to_itself_in_bgr_or_grey(encoding, convert, target):
    bgr = astronaut_bgr()
    data, fmt = encode_jpeg(np.ascontiguousarray(convert(bgr)), encoding, 90)
    assert data[:2] == b"\xff\xd8" and fmt == f"{encoding}; jpeg compressed {target}"
    image, decoded = decode_image(data, fmt)
    assert decoded == target
    expected = bgr[:, :, 1] if target == "mono8" else bgr
    assert image.shape == expected.shape
    assert np.abs(image.astype(int) - expected).mean() < 4.0


def test_a_lower_quality_gives_fewer_bytes():
    bgr = astronaut_bgr()
    sizes = [len(encode_jpeg(bgr, "bgr8", q)[0]) for q in (50, 80, 95)]
    assert sizes == sorted(sizes) and sizes[0] < sizes[-1] / 2, sizes


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"", "empty compressed image"),
        (b"not a jpeg at all" * 10, "that OpenCV cannot decode"),
        (b"\xff\xd8\xff\xe0" + b"\x00" * 64, "that OpenCV cannot decode"),
    ],
    ids=["empty", "garbage", "jpeg_header_only"],
)
def test_undecodable_bytes_raise_an_image_error_naming_the_format(data, match):
    with pytest.raises(ImageError, match=match) as err:
        decode_image(data, "bgr8; jpeg compressed bgr8")
    assert "jpeg compressed" in str(err.value) or not data


def test_a_cut_jpeg_is_rejected_or_decodes_to_the_full_size():
    data, _ = encode_jpeg(astronaut_bgr(), "bgr8", 80)
    try:
        image, _ = decode_image(data[: len(data) // 3])
    except ImageError:
        return
    assert image.shape == (512, 512, 3)  # libjpeg may fill the missing rows; never a wrong size


def test_bad_frames_and_qualities_are_refused():
    with pytest.raises(ImageError, match=r"quality must be in 1\.\.100"):
        encode_jpeg(astronaut_bgr(), "bgr8", 0)
    with pytest.raises(ImageError):
        encode_jpeg(np.zeros((4, 4, 3), np.uint8), "rgb16")
