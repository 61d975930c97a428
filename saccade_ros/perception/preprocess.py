"""Image preprocessing for the detectors: any camera encoding -> letterboxed RGB NCHW float32."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: Encodings the detector accepts (sensor_msgs/Image names). ``yuv422`` is ROS's name for
#: UYVY; ``yuv422_yuy2`` is YUYV; ``8UC1``/``8UC3`` are read as mono8/bgr8 (as cv_bridge does).
SUPPORTED_ENCODINGS = (
    "rgb8",
    "bgr8",
    "mono8",
    "rgba8",
    "bgra8",
    "yuv422",
    "uyvy",
    "yuv422_yuy2",
    "yuyv",
    "8UC1",
    "8UC3",
)
_ALIASES = {"8UC1": "mono8", "8UC3": "bgr8"}

_CHANNELS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4}
_YUV_CODES = {
    "yuv422": cv2.COLOR_YUV2RGB_UYVY,
    "uyvy": cv2.COLOR_YUV2RGB_UYVY,
    "yuv422_yuy2": cv2.COLOR_YUV2RGB_YUYV,
    "yuyv": cv2.COLOR_YUV2RGB_YUYV,
}
_TO_RGB_CODES = {
    "bgr8": cv2.COLOR_BGR2RGB,
    "mono8": cv2.COLOR_GRAY2RGB,
    "rgba8": cv2.COLOR_RGBA2RGB,
    "bgra8": cv2.COLOR_BGRA2RGB,
}


class ImageError(ValueError):
    """An image that cannot be turned into a model input (wrong encoding, shape or dtype)."""


@dataclass(frozen=True)
class LetterboxInfo:
    """How an original image was mapped onto the model input, to map boxes back.

    A point ``(x, y)`` of the original image (pixels) lands at
    ``(x * scale[0] + pad[0], y * scale[1] + pad[1])`` in the model input.

    Attributes
    ----------
    orig_size : tuple (height, width)
        Original image size in pixels.
    input_size : tuple (height, width)
        Model input size in pixels.
    scale : tuple (sx, sy)
        Resize factors along x and y (equal up to rounding when the aspect ratio is kept).
    pad : tuple (left, top)
        Padding in model-input pixels before the resized image.
    """

    orig_size: tuple[int, int]
    input_size: tuple[int, int]
    scale: tuple[float, float]
    pad: tuple[int, int]

    def to_original(self, xyxy: np.ndarray) -> np.ndarray:
        """Map boxes from model-input pixels to normalised original-image coordinates.

        Parameters
        ----------
        xyxy : array, shape (N, 4)
            ``x1, y1, x2, y2`` in model-input pixels.

        Returns
        -------
        xyxy : array, shape (N, 4), float32
            In [0, 1] of the original image (clipped); a new array, the input is not edited.
        """
        xyxy = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
        h, w = self.orig_size
        offset = np.array([self.pad[0], self.pad[1], self.pad[0], self.pad[1]], np.float64)
        denom = np.array(
            [self.scale[0] * w, self.scale[1] * h, self.scale[0] * w, self.scale[1] * h],
            np.float64,
        )
        return np.clip((xyxy - offset) / denom, 0.0, 1.0).astype(np.float32)


def check_image(image: np.ndarray, encoding: str) -> None:
    """Raise :class:`ImageError` unless ``image`` is a non-empty uint8 array matching ``encoding``.

    Parameters
    ----------
    image : array, shape (H, W, C) or (H, W) for mono8, (H, W, 2) or (H, 2W) for YUV 4:2:2
    encoding : str
        One of :data:`SUPPORTED_ENCODINGS`.
    """
    if encoding not in SUPPORTED_ENCODINGS:
        raise ImageError(
            f"unsupported image encoding {encoding!r}; supported: {', '.join(SUPPORTED_ENCODINGS)}"
            " (configure the camera to publish one of these)"
        )
    encoding = _ALIASES.get(encoding, encoding)
    if not isinstance(image, np.ndarray):
        raise ImageError(f"image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise ImageError(f"empty image (shape {image.shape})")
    if image.dtype != np.uint8:
        raise ImageError(f"{encoding} image must be uint8, got {image.dtype}")
    if encoding in _YUV_CODES:
        ok = (image.ndim == 3 and image.shape[2] == 2) or (
            image.ndim == 2 and image.shape[1] % 4 == 0
        )
        if not ok or _yuv_hw(image)[1] % 2:
            raise ImageError(
                f"{encoding} image must have shape (H, W, 2) or (H, 2W) with W even,"
                f" got {image.shape}"
            )
        return
    c = _CHANNELS[encoding]
    if c == 1:
        ok = image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1)
    else:
        ok = image.ndim == 3 and image.shape[2] == c
    if not ok:
        expected = "(H, W)" if c == 1 else f"(H, W, {c})"
        raise ImageError(f"{encoding} image must have shape {expected}, got {image.shape}")


def _yuv_hw(image: np.ndarray) -> tuple[int, int]:
    if image.ndim == 3:
        return int(image.shape[0]), int(image.shape[1])
    return int(image.shape[0]), int(image.shape[1]) // 2


def image_size(image: np.ndarray, encoding: str) -> tuple[int, int]:
    """Return ``(height, width)`` in pixels of an image in ``encoding`` (already checked)."""
    if encoding in _YUV_CODES:
        return _yuv_hw(image)
    return int(image.shape[0]), int(image.shape[1])


def to_rgb(image: np.ndarray, encoding: str) -> np.ndarray:
    """Convert an image in any supported encoding to RGB.

    Parameters
    ----------
    image : array, see :func:`check_image`
    encoding : str

    Returns
    -------
    rgb : array, shape (H, W, 3), uint8
        A new array, or ``image`` itself (read-only use) when it already is rgb8.
    """
    check_image(image, encoding)
    encoding = _ALIASES.get(encoding, encoding)
    if encoding == "rgb8":
        return image
    if encoding in _YUV_CODES:
        h, w = _yuv_hw(image)
        packed = np.ascontiguousarray(image).reshape(h, w, 2)
        return cv2.cvtColor(packed, _YUV_CODES[encoding])
    src = image[:, :, 0] if image.ndim == 3 and encoding == "mono8" else image
    return cv2.cvtColor(np.ascontiguousarray(src), _TO_RGB_CODES[encoding])


def align_to_stride(size: int, stride: int = 32) -> int:
    """Round a model input side up to a multiple of ``stride``."""
    if size <= 0 or stride <= 0:
        raise ValueError(f"size and stride must be positive, got size={size}, stride={stride}")
    return int(-(-size // stride) * stride)


def letterbox(
    image: np.ndarray,
    encoding: str,
    input_size: tuple[int, int],
    *,
    stride: int = 32,
    pad_value: int = 114,
    keep_ratio: bool = True,
    mean: float = 0.0,
    scale: float = 1.0 / 255.0,
) -> tuple[np.ndarray, LetterboxInfo]:
    """Resize (keeping the aspect ratio) and pad an image to the model input, as NCHW RGB.

    Parameters
    ----------
    image : array, see :func:`check_image`
        Not edited.
    encoding : str
        One of :data:`SUPPORTED_ENCODINGS`.
    input_size : tuple (height, width)
        Model input size; each side is rounded up to a multiple of ``stride``.
    stride : int
        Network stride the input sides must be multiples of (32 for YOLO).
    pad_value : int
        Grey level of the padding (114, as Ultralytics trains with).
    keep_ratio : bool
        False stretches to the input size without padding (SSD's fixed-shape resizer).
    mean, scale : float
        Pixel normalisation ``(pixel - mean) * scale``; the default gives [0, 1].

    Returns
    -------
    tensor : array, shape (1, 3, H_in, W_in), float32, C-contiguous
    info : LetterboxInfo
        How to map boxes back to the original image.
    """
    check_image(image, encoding)
    encoding = _ALIASES.get(encoding, encoding)
    th, tw = (align_to_stride(int(s), stride) for s in input_size)
    h, w = image_size(image, encoding)
    if keep_ratio:
        r = min(th / h, tw / w)
        nw, nh = max(1, min(tw, round(w * r))), max(1, min(th, round(h * r)))
    else:
        nw, nh = tw, th
    left, top = (tw - nw) // 2, (th - nh) // 2
    # Reorder channels after resizing when that is a pure permutation (cheaper on the
    # smaller image); YUV and alpha layouts are converted first.
    if encoding in ("rgb8", "bgr8"):
        src, swap = image, encoding == "bgr8"
    else:
        src, swap = to_rgb(image, encoding), False
    if (nw, nh) != (w, h):
        resized = cv2.resize(src, (nw, nh), interpolation=cv2.INTER_LINEAR)
    else:
        resized = src
    if (nw, nh) != (tw, th):
        fill = (pad_value, pad_value, pad_value)
        canvas = cv2.copyMakeBorder(
            resized, top, th - nh - top, left, tw - nw - left, cv2.BORDER_CONSTANT, value=fill
        )
    else:
        canvas = resized
    chw = canvas.transpose(2, 0, 1)
    if swap:
        chw = chw[::-1]
    tensor = np.ascontiguousarray(chw[None], dtype=np.float32)  # always a new array
    if mean:
        tensor -= np.float32(mean)
    tensor *= np.float32(scale)
    info = LetterboxInfo(
        orig_size=(h, w), input_size=(th, tw), scale=(nw / w, nh / h), pad=(left, top)
    )
    return tensor, info
