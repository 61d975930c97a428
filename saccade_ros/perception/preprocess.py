"""Image preprocessing for the detectors: any camera encoding -> letterboxed RGB NCHW tensor.

Pure numpy except the YUV 4:2:2 conversions, which import OpenCV on first use: a node with
an ONNX model fed rgb8/bgr8/mono8 frames never loads OpenCV (~16 MB of peak RSS).
"""

from __future__ import annotations

from dataclasses import dataclass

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
#: YUV layouts -> name of the OpenCV conversion code (looked up when OpenCV is imported).
_YUV_CODES = {
    "yuv422": "COLOR_YUV2RGB_UYVY",
    "uyvy": "COLOR_YUV2RGB_UYVY",
    "yuv422_yuy2": "COLOR_YUV2RGB_YUYV",
    "yuyv": "COLOR_YUV2RGB_YUYV",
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
        import cv2  # only YUV needs OpenCV; imported on first use

        h, w = _yuv_hw(image)
        packed = np.ascontiguousarray(image).reshape(h, w, 2)
        return cv2.cvtColor(packed, getattr(cv2, _YUV_CODES[encoding]))
    return np.ascontiguousarray(_rgb_view(image, encoding))


def _rgb_view(image: np.ndarray, encoding: str) -> np.ndarray:
    """An RGB view (no copy) of a checked rgb8/bgr8/rgba8/bgra8/mono8 image, shape (H, W, 3|1).

    mono8 stays one channel (shape (H, W, 1)); callers broadcast it to three.
    """
    if encoding == "mono8":
        return image[:, :, None] if image.ndim == 2 else image[:, :, :1]
    if encoding in ("bgr8", "bgra8"):
        return image[:, :, 2::-1]
    return image[:, :, :3]


#: Bits of the fixed-point bilinear weights (OpenCV uses 11 with int32; 8 keeps uint16).
_WEIGHT_BITS = 8
_ONE = 1 << _WEIGHT_BITS
#: Output rows resized per strip (bounds the temporaries: 32 rows of 1280x3 uint16 = 0.25 MB,
#: which stay in L2; 16 and 64 were slower at 1280x720 -> 640 here).
_STRIP_ROWS = 32


def _axis_taps(src: int, dst: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear taps along one axis, placed as ``cv2.INTER_LINEAR`` does (half-pixel centres).

    Returns
    -------
    i0, i1 : array, shape (dst,), intp
        Source indices of the two taps, clamped to the image.
    w1 : array, shape (dst,), uint16
        Fixed-point weight of ``i1`` in ``0.._ONE`` (``i0`` gets ``_ONE - w1``).
    """
    f = (np.arange(dst, dtype=np.float64) + 0.5) * (src / dst) - 0.5
    i0 = np.floor(f)
    w1 = f - i0
    w1[i0 < 0] = 0.0
    i0 = np.clip(i0, 0, src - 1).astype(np.intp)
    w1[i0 >= src - 1] = 0.0
    i1 = np.minimum(i0 + 1, src - 1)
    return i0, i1, np.rint(w1 * _ONE).astype(np.uint16)


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice when it is an arithmetic progression (a view: no gathered copy)."""
    if index.size == 1:
        return slice(int(index[0]), int(index[0]) + 1)
    step = int(index[1] - index[0]) if index.size > 1 else 0
    if step > 0 and np.all(np.diff(index) == step):
        return slice(int(index[0]), int(index[-1]) + 1, step)
    return index


def _strip_of(taps: slice | np.ndarray, index: np.ndarray, r0: int, r1: int):
    """Source rows of output rows ``r0:r1``: a slice of the slice ``taps`` when that is what
    :func:`_as_slice` made of ``index``, else the indices themselves."""
    if isinstance(taps, slice):
        step = taps.step or 1
        return slice(taps.start + r0 * step, taps.start + (r1 - 1) * step + 1, step)
    return index[r0:r1]


def _resize_planes(
    image: np.ndarray,
    size: tuple[int, int],
    channels: tuple[int, ...],
    out: np.ndarray,
    gain: float,
) -> None:
    """Bilinear resize of a uint8 (H, W, C) image into planes ``out[k] = channel channels[k]``.

    Fixed point, in strips of output rows: vertical pass first on whole rows (rounded back to
    8 bits, as OpenCV does), then horizontal per output plane (at exactly 2x down: each pixel
    plus its right neighbour, summed once on the whole interleaved rows, where the loop is
    contiguous, and each plane reads every second sum of its channel), written into ``out``, a
    (K, height, width) view: float32 gets ``gain * value`` (``gain`` folds the normalisation
    into the same pass, not rounded), uint8 gets ``value`` rounded to the nearest grey level
    (``gain`` is not used).
    """
    h, w, c = image.shape
    nh, nw = size
    flat = np.ascontiguousarray(image).reshape(h, w * c)  # long inner loops below
    y0, y1, wy = _axis_taps(h, nh)
    x0, x1, wx = _axis_taps(w, nw)
    half = _ONE // 2
    x_half = bool(np.all(wx == half))  # exact 2x down: the mean of two columns
    x_copy = not wx.any()  # same width, or an odd integer factor: source columns
    y_mode = "copy" if nh == h or not wy.any() else "blend"  # odd factor: source rows
    if y_mode == "blend" and np.all(wy == half) and (x_half or x_copy):
        y_mode = "sum"  # exact 2x down: the sum of two rows, <= 510
    unit = 2 if y_mode == "sum" else 1  # rows hold unit * (grey level)
    integer = out.dtype == np.uint8
    # Column taps per output plane; slices (strided views, no gather) when regular, e.g. 2x.
    cols = [(_as_slice(x0 * c + ch), _as_slice(x1 * c + ch)) for ch in channels]
    # Strips of output rows: the temporaries stay small (no frame-sized blocks) and in cache,
    # and are allocated once per call, not per strip (a block above glibc's mmap threshold,
    # 128 KiB by default, costs fresh pages each time it is allocated).
    strip = min(_STRIP_ROWS, nh)
    rows_buf = np.empty((strip, w * c), np.uint16) if y_mode != "copy" else None
    pairs_buf = np.empty((strip, (w - 1) * c), np.uint16) if x_half else None
    rows0, rows1 = _as_slice(y0), _as_slice(y1)  # slices when regular (e.g. 2x): views
    for r0 in range(0, nh, strip):
        r1 = min(nh, r0 + strip)
        i0, i1 = _strip_of(rows0, y0, r0, r1), _strip_of(rows1, y1, r0, r1)
        if rows_buf is None:
            rows = flat[i0]
        else:
            rows = rows_buf[: r1 - r0]
            if y_mode == "sum":
                np.add(flat[i0], flat[i1], out=rows, dtype=np.uint16)
            else:
                wy1 = wy[r0:r1, None]
                np.multiply(flat[i0], _ONE - wy1, out=rows)  # at most 255 * 256
                rows += flat[i1] * wy1
                rows += half
                rows >>= _WEIGHT_BITS  # back to 0..255 (kept uint16: the products below fit)
        if pairs_buf is not None:  # each pixel plus its right neighbour, for all planes at once
            pairs = pairs_buf[: r1 - r0]
            np.add(rows[:, :-c], rows[:, c:], out=pairs, dtype=np.uint16)  # <= 4 * 255
            if integer:
                pairs += np.uint16(unit)  # the rounding (+ div / 2) of every plane
        for k, (c0, c1) in enumerate(cols):
            left = rows[:, c0]
            if x_copy:
                plane, div = left, unit
            elif x_half:
                plane, div = pairs[:, c0], 2 * unit  # a strided view: column 2j of plane k
            else:
                plane = left * (_ONE - wx)
                plane += rows[:, c1] * wx
                div = _ONE
            if integer:  # round half up: + div / 2, then >> log2(div) (div is a power of 2)
                if div > 1:
                    if x_copy:  # plane is a view of rows: add into a new array
                        plane = plane + np.uint16(div // 2)
                    elif not x_half:  # plane is this plane's own temporary (x_half: done)
                        plane += np.uint16(div // 2)  # <= 255 * 256 + 128: fits uint16
                    # shift and narrow in one pass, straight into the tensor
                    np.right_shift(plane, div.bit_length() - 1, out=out[k, r0:r1], casting="unsafe")
                else:
                    np.copyto(out[k, r0:r1], plane, casting="unsafe")
            else:
                np.multiply(plane, np.float32(gain / div), out=out[k, r0:r1], casting="unsafe")


def _channel_order(encoding: str) -> tuple[int, ...]:
    """Source channel of each RGB output plane (one plane for mono8, broadcast later)."""
    if encoding == "mono8":
        return (0,)
    return (2, 1, 0) if encoding in ("bgr8", "bgra8") else (0, 1, 2)


def resize_linear(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear resize with ``cv2.INTER_LINEAR``'s sampling, in numpy (no OpenCV).

    Parameters
    ----------
    image : array, shape (H, W, C) or (H, W), uint8
    size : tuple (height, width)
        Output size in pixels.

    Returns
    -------
    resized : array, shape (height, width, C) or (height, width), float32
        Not rounded; within about one grey level of ``cv2.resize(..., cv2.INTER_LINEAR)``.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"resize_linear needs a uint8 image, got {image.dtype}")
    if image.ndim not in (2, 3) or image.size == 0:
        raise ValueError(f"resize_linear needs a non-empty (H, W[, C]) image, got {image.shape}")
    src = image[:, :, None] if image.ndim == 2 else image
    planes = np.empty((src.shape[2], *size), np.float32)
    _resize_planes(src, size, tuple(range(src.shape[2])), planes, 1.0)
    return planes[0] if image.ndim == 2 else planes.transpose(1, 2, 0)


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
    dtype: type = np.float32,
    out: np.ndarray | None = None,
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
        Pixel normalisation ``(pixel - mean) * scale`` of a float32 tensor; the default gives
        [0, 1]. Not used for uint8.
    dtype : numpy dtype, float32 or uint8
        float32: normalised values, not rounded. uint8: the grey levels themselves, rounded
        to the nearest level (as OpenCV's uint8 resize gives), padding ``pad_value``: the
        input of an INT8 model whose input quantisation is ``pixel / 255`` with zero point 0
        (``scripts/export_yolo.py --int8``), a quarter of the bytes and no conversion.
    out : array, shape (1, 3, H_in, W_in), of ``dtype``, C-contiguous, optional
        Written and returned instead of a new array when its shape and dtype match (a
        detector reuses one buffer, so a frame costs no fresh pages); ignored otherwise.

    Returns
    -------
    tensor : array, shape (1, 3, H_in, W_in), ``dtype``, C-contiguous
        ``out`` or a new array.
    info : LetterboxInfo
        How to map boxes back to the original image.
    """
    check_image(image, encoding)
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.uint8):
        raise ValueError(f"letterbox makes float32 or uint8 tensors, not {dtype}")
    integer = dtype == np.uint8
    encoding = _ALIASES.get(encoding, encoding)
    th, tw = (align_to_stride(int(s), stride) for s in input_size)
    h, w = image_size(image, encoding)
    if keep_ratio:
        r = min(th / h, tw / w)
        nw, nh = max(1, min(tw, round(w * r))), max(1, min(th, round(h * r)))
    else:
        nw, nh = tw, th
    left, top = (tw - nw) // 2, (th - nh) // 2
    # Resize in the frame's own channel layout (whole contiguous rows), picking and
    # reordering channels per output plane, straight into the padded NCHW tensor;
    # normalised in place. YUV is converted to RGB first.
    if encoding in _YUV_CODES:
        image, encoding = to_rgb(image, encoding), "rgb8"
    fits = (
        out is not None
        and out.shape == (1, 3, th, tw)
        and out.dtype == dtype
        and out.flags["C_CONTIGUOUS"]
        and out.flags["WRITEABLE"]
    )
    tensor = out if fits else np.empty((1, 3, th, tw), dtype)
    pad = pad_value if integer else (pad_value - mean) * scale
    for band in (  # only the padding: the inner part is written below
        tensor[0, :, :top],
        tensor[0, :, top + nh :],
        tensor[0, :, top : top + nh, :left],
        tensor[0, :, top : top + nh, left + nw :],
    ):
        band.fill(pad)
    inner = tensor[0, :, top : top + nh, left : left + nw]
    order = _channel_order(encoding)
    if (nw, nh) != (w, h):
        src = image[:, :, None] if image.ndim == 2 else image
        planes = inner[: len(order)]
        _resize_planes(src, (nh, nw), order, planes, scale)
        if len(order) == 1:
            inner[1:] = inner[:1]
    else:
        chw = _rgb_view(image, encoding).transpose(2, 0, 1)  # mono's one channel broadcasts
        if integer:
            inner[...] = chw
        else:
            np.multiply(chw, np.float32(scale), out=inner, casting="unsafe")
    if mean and not integer:
        inner -= np.float32(mean * scale)
    info = LetterboxInfo(
        orig_size=(h, w), input_size=(th, tw), scale=(nw / w, nh / h), pad=(left, top)
    )
    return tensor, info
