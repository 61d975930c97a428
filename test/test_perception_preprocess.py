"""Letterbox preprocessing: every encoding, exact geometry, padding, no in-place edits."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from saccade_ros.perception.preprocess import ImageError, letterbox, resize_linear, to_rgb

RNG = np.random.default_rng(1)
RGB = RNG.integers(0, 256, (48, 64, 3), dtype=np.uint8)


def encode(rgb: np.ndarray, encoding: str) -> np.ndarray:
    """Make the raw array a camera would send in ``encoding``."""
    if encoding == "rgb8":
        return rgb.copy()
    if encoding in ("bgr8", "8UC3"):
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if encoding == "rgba8":
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2RGBA)
    if encoding == "bgra8":
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGRA)
    if encoding == "mono8":
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    raise AssertionError(encoding)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "8UC3"])
def test_colour_encodings_give_the_same_rgb_tensor(encoding):
    raw = encode(RGB, encoding)
    before = raw.copy()
    tensor, info = letterbox(raw, encoding, (64, 64))
    np.testing.assert_array_equal(raw, before)
    assert tensor.shape == (1, 3, 64, 64) and tensor.dtype == np.float32
    assert tensor.flags["C_CONTIGUOUS"]
    # 64x48 fits at scale 1: 8 rows of padding on top and bottom, image untouched between.
    assert info.scale == (1.0, 1.0) and info.pad == (0, 8)
    np.testing.assert_allclose(tensor[0, :, 8:56, :].transpose(1, 2, 0) * 255, RGB, atol=1e-3)
    np.testing.assert_allclose(tensor[0, :, :8, :], 114 / 255, atol=1e-6)
    np.testing.assert_allclose(tensor[0, :, 56:, :], 114 / 255, atol=1e-6)


def test_mono8_becomes_three_equal_channels():
    grey = encode(RGB, "mono8")
    tensor, _ = letterbox(grey, "mono8", (64, 64))
    np.testing.assert_allclose(tensor[0, 0], tensor[0, 2])
    np.testing.assert_allclose(tensor[0, 1, 8:56] * 255, grey, atol=1e-3)


@pytest.mark.parametrize(
    ("encoding", "luma_slot"), [("yuv422", 1), ("uyvy", 1), ("yuyv", 0), ("yuv422_yuy2", 0)]
)
def test_yuv422_layouts(encoding, luma_slot):
    # Neutral chroma (128) and a luma ramp: the right byte order gives a grey ramp; the wrong
    # one reads luma as chroma and gives colours.
    luma = np.tile(np.linspace(16, 235, 64).astype(np.uint8), (48, 1))
    packed = np.full((48, 64, 2), 128, np.uint8)
    packed[..., luma_slot] = luma
    rgb = to_rgb(packed, encoding)
    assert rgb.shape == (48, 64, 3)
    assert np.abs(rgb.astype(int) - rgb[..., :1]).max() <= 1  # grey
    assert rgb[0, 0, 0] <= 2 and rgb[0, -1, 0] >= 253  # studio-range luma -> full range
    assert np.all(np.diff(rgb[0, :, 1].astype(int)) >= 0)
    flat = packed.reshape(48, 128)  # the (H, 2W) form is accepted too
    np.testing.assert_array_equal(to_rgb(flat, encoding), rgb)
    tensor, info = letterbox(packed, encoding, (64, 64))
    assert tensor.shape == (1, 3, 64, 64) and info.orig_size == (48, 64)


def test_geometry_wide_image_and_stride_alignment():
    img = np.zeros((720, 1280, 3), np.uint8)
    tensor, info = letterbox(img, "bgr8", (630, 630))  # rounded up to 640
    assert tensor.shape == (1, 3, 640, 640)
    assert info.input_size == (640, 640) and info.scale == (0.5, 0.5) and info.pad == (0, 140)
    # Corners of the original land on the corners of the resized area and map back exactly.
    back = info.to_original(np.array([[0, 140, 640, 500]], np.float32))
    np.testing.assert_allclose(back, [[0, 0, 1, 1]])


def test_stretch_mode_has_no_padding():
    tensor, info = letterbox(
        RGB, "rgb8", (30, 30), stride=1, keep_ratio=False, mean=127.5, scale=1 / 127.5
    )
    assert tensor.shape == (1, 3, 30, 30) and info.pad == (0, 0)
    assert tensor.min() >= -1.0 and tensor.max() <= 1.0


@pytest.mark.parametrize(
    ("image", "encoding", "message"),
    [
        (RGB, "rgb16", "unsupported image encoding 'rgb16'"),
        (np.zeros((0, 64, 3), np.uint8), "rgb8", "empty image"),
        (RGB[:, :, :2], "rgb8", r"must have shape \(H, W, 3\)"),
        (RGB, "mono8", r"must have shape \(H, W\)"),
        (RGB.astype(np.float32), "rgb8", "must be uint8"),
        (np.zeros((4, 5, 2), np.uint8), "yuv422", "W even"),
        ([[1, 2]], "rgb8", "numpy array"),
    ],
)
def test_bad_images_are_clear_errors(image, encoding, message):
    with pytest.raises(ImageError, match=message):
        letterbox(image, encoding, (64, 64))


def opencv_letterbox(rgb: np.ndarray, size: tuple[int, int], keep_ratio: bool) -> np.ndarray:
    """The reference: cv2.resize (INTER_LINEAR) + cv2.copyMakeBorder(114), as (H, W, 3) uint8."""
    h, w = rgb.shape[:2]
    th, tw = size
    r = min(th / h, tw / w)
    nw, nh = (
        (max(1, min(tw, round(w * r))), max(1, min(th, round(h * r)))) if keep_ratio else (tw, th)
    )
    out = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    top, left = (th - nh) // 2, (tw - nw) // 2
    return cv2.copyMakeBorder(
        out, top, th - nh - top, left, tw - nw - left, cv2.BORDER_CONSTANT, value=(114,) * 3
    )


@pytest.mark.parametrize(
    ("wh", "size", "keep_ratio"),
    [
        ((1280, 720), (640, 640), True),  # Tapo HD: exactly 2x down
        ((1920, 1080), (640, 640), True),  # 3x down
        ((1000, 700), (640, 640), True),  # an arbitrary factor
        ((160, 120), (320, 320), True),  # up-sampling
        ((1280, 720), (300, 300), False),  # the SSD's stretch to 300x300
    ],
)
@pytest.mark.parametrize("encoding", ["bgr8", "rgba8", "mono8"])
def test_resize_is_within_one_grey_level_of_opencv(wh, size, keep_ratio, encoding):
    rgb = cv2.resize(RGB, wh, interpolation=cv2.INTER_NEAREST)  # blocky: sharp edges
    rgb = (rgb.astype(np.int16) + RNG.integers(-20, 21, rgb.shape)).clip(0, 255).astype(np.uint8)
    raw = encode(rgb, encoding)
    ref_rgb = cv2.cvtColor(raw, cv2.COLOR_GRAY2RGB) if encoding == "mono8" else rgb
    tensor, _ = letterbox(
        raw, encoding, size, keep_ratio=keep_ratio, stride=1 if not keep_ratio else 32
    )
    ref = opencv_letterbox(ref_rgb, size, keep_ratio).transpose(2, 0, 1)[None] / 255.0
    diff = np.abs(tensor - ref) * 255
    assert diff.max() <= 1.5, diff.max()
    assert diff.mean() <= 0.5, diff.mean()  # ~0.25 of it: OpenCV rounds to uint8, we do not


def test_resize_linear_keeps_flat_regions_and_shape():
    grey = np.full((7, 9), 200, np.uint8)
    out = resize_linear(grey, (4, 5))
    assert out.shape == (4, 5) and out.dtype == np.float32
    np.testing.assert_allclose(out, 200.0)
    with pytest.raises(ValueError, match="uint8"):
        resize_linear(grey.astype(np.float32), (4, 5))


def test_preprocessing_rgb_bgr_mono_never_imports_opencv():
    code = (
        "import sys, numpy as np\n"
        "from saccade_ros.perception.preprocess import letterbox\n"
        "for enc, img in [('bgr8', np.zeros((720, 1280, 3), np.uint8)),"
        " ('mono8', np.zeros((480, 640), np.uint8)), ('rgba8', np.zeros((9, 7, 4), np.uint8))]:\n"
        "    letterbox(img, enc, (640, 640))\n"
        "assert 'cv2' not in sys.modules, 'cv2 was imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_out_buffer_is_reused_when_it_fits_and_ignored_otherwise():
    img = encode(RGB, "bgr8")
    fresh, _ = letterbox(img, "bgr8", (64, 64))
    buf = np.full((1, 3, 64, 64), -7.0, np.float32)  # stale content must be overwritten
    tensor, _ = letterbox(img, "bgr8", (64, 64), out=buf)
    assert tensor is buf
    np.testing.assert_array_equal(tensor, fresh)
    wrong = np.zeros((1, 3, 32, 32), np.float32)
    tensor, _ = letterbox(img, "bgr8", (64, 64), out=wrong)
    assert tensor is not wrong and tensor.shape == (1, 3, 64, 64)
    np.testing.assert_array_equal(tensor, fresh)


@pytest.mark.parametrize(
    ("wh", "exact"),
    [((1280, 720), True), ((1920, 1080), True), ((640, 480), True), ((1000, 700), False)],
)
@pytest.mark.parametrize("encoding", ["bgr8", "mono8"])
def test_uint8_tensor_is_opencvs_uint8_letterbox(wh, exact, encoding):
    """uint8 grey levels for INT8 models: rounded like OpenCV's uint8 resize, padding 114."""
    rgb = cv2.resize(RGB, wh, interpolation=cv2.INTER_NEAREST)
    rgb = (rgb.astype(np.int16) + RNG.integers(-20, 21, rgb.shape)).clip(0, 255).astype(np.uint8)
    raw = encode(rgb, encoding)
    ref_rgb = cv2.cvtColor(raw, cv2.COLOR_GRAY2RGB) if encoding == "mono8" else rgb
    tensor, info = letterbox(raw, encoding, (640, 640), dtype=np.uint8)
    assert tensor.dtype == np.uint8 and tensor.shape == (1, 3, 640, 640)
    ref = opencv_letterbox(ref_rgb, (640, 640), True).transpose(2, 0, 1)[None]
    diff = np.abs(tensor.astype(np.int16) - ref)
    if exact:  # 2x, 3x and 1x: OpenCV's fixed point and ours agree to the level
        assert diff.max() == 0
    else:  # OpenCV has 11-bit weights, we have 8: off by a level at some pixels
        assert diff.max() <= 2 and diff.mean() <= 0.3, (diff.max(), diff.mean())
    # The same geometry as the float tensor, and the same values to within the rounding.
    ftensor, finfo = letterbox(raw, encoding, (640, 640))
    assert finfo == info
    assert np.abs(ftensor * 255 - tensor).max() <= 0.5 + 1e-3


@pytest.mark.parametrize(
    "wh", [(1280, 720), (480, 640), (1000, 700)]
)  # pads above/below, at the sides
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_reused_buffer_gets_fresh_padding(wh, dtype):
    """Only the padding is filled, so every band of it must overwrite the last frame's pixels."""
    img = encode(cv2.resize(RGB, wh, interpolation=cv2.INTER_AREA), "bgr8")
    fresh, info = letterbox(img, "bgr8", (640, 640), dtype=dtype)
    assert info.pad != (0, 0)
    stale = np.full((1, 3, 640, 640), 3, dtype)
    tensor, _ = letterbox(img, "bgr8", (640, 640), dtype=dtype, out=stale)
    assert tensor is stale
    np.testing.assert_array_equal(tensor, fresh)
    left, top = info.pad
    pad = 114 if dtype == np.uint8 else np.float32(114 / 255)
    assert np.all(tensor[0, :, :top] == pad) and np.all(tensor[0, :, :, :left] == pad)


def test_uint8_out_buffer_and_bad_dtype():
    img = encode(RGB, "bgr8")
    fresh, _ = letterbox(img, "bgr8", (64, 64), dtype=np.uint8)
    buf = np.full((1, 3, 64, 64), 7, np.uint8)
    tensor, _ = letterbox(img, "bgr8", (64, 64), dtype=np.uint8, out=buf)
    assert tensor is buf
    np.testing.assert_array_equal(tensor, fresh)
    floats = np.zeros((1, 3, 64, 64), np.float32)  # wrong dtype for this call: not used
    tensor, _ = letterbox(img, "bgr8", (64, 64), dtype=np.uint8, out=floats)
    assert tensor is not floats and tensor.dtype == np.uint8
    with pytest.raises(ValueError, match="float32 or uint8"):
        letterbox(img, "bgr8", (64, 64), dtype=np.float16)
