"""JPEG frames for the ``image_raw/compressed`` transport: encode a camera frame, decode one.

The camera driver encodes (``publish_compressed``), the detector decodes (``transport:
compressed``); both go through OpenCV's ``imencode``/``imdecode``. The ``format`` string is
the one ROS 2's ``compressed_image_transport`` writes (``"bgr8; jpeg compressed bgr8"``), so
rqt_image_view, Foxglove and ``image_transport`` republishers read what the driver sends.
No ROS here: the message fields are plain bytes and a string.
"""

from __future__ import annotations

import cv2
import numpy as np

from saccade_ros.perception.preprocess import ImageError, check_image, to_rgb

#: Encodings sent as one grey channel; every other supported encoding is sent as BGR.
_MONO = frozenset({"mono8", "8UC1"})


def encode_jpeg(image: np.ndarray, encoding: str, quality: int = 80) -> tuple[bytes, str]:
    """Compress one frame to JPEG.

    Parameters
    ----------
    image : array, shape (H, W, C) or (H, W), uint8
        A frame in ``encoding`` (any encoding :func:`~saccade_ros.perception.preprocess.check_image`
        accepts: rgb8, bgr8, rgba8, bgra8, mono8, 8UC1, 8UC3, YUV 4:2:2).
    encoding : str
    quality : int
        JPEG quality, 1..100.

    Returns
    -------
    data : bytes
        The JPEG file.
    format : str
        ``"<encoding>; jpeg compressed bgr8"`` (``mono8`` for grey frames), as
        ``compressed_image_transport`` writes it.

    Raises
    ------
    ImageError
        An encoding or shape that is not a supported frame, or a quality outside 1..100.
    """
    if not 1 <= int(quality) <= 100:
        raise ImageError(f"JPEG quality must be in 1..100, got {quality}")
    check_image(image, encoding)
    if encoding in _MONO:
        pixels, target = (image if image.ndim == 2 else image[:, :, 0]), "mono8"
    elif encoding in ("bgr8", "8UC3"):
        pixels, target = image, "bgr8"
    else:
        pixels, target = to_rgb(image, encoding)[:, :, ::-1], "bgr8"
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(pixels), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:  # OpenCV reports no reason
        raise ImageError(f"OpenCV could not encode a {encoding} frame of shape {image.shape}")
    return buf.tobytes(), f"{encoding}; jpeg compressed {target}"


def decode_image(data: bytes | memoryview, format: str = "") -> tuple[np.ndarray, str]:
    """Decompress a ``sensor_msgs/CompressedImage`` payload (JPEG or PNG, 8 bit).

    Parameters
    ----------
    data : bytes-like
        The message's ``data``.
    format : str
        The message's ``format``; only named in errors (the bytes say what they are).

    Returns
    -------
    image : array, shape (H, W, 3) or (H, W), uint8
        A new array.
    encoding : str
        ``bgr8`` (colour) or ``mono8`` (grey).

    Raises
    ------
    ImageError
        Empty or undecodable bytes, or a decoded image that is not 8-bit grey or colour.
    """
    buf = np.frombuffer(data, np.uint8)
    what = f"{buf.size} bytes of compressed image (format {format!r})"
    if buf.size == 0:
        raise ImageError(f"empty compressed image (format {format!r})")
    image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ImageError(f"{what} that OpenCV cannot decode (not a complete JPEG or PNG)")
    if image.dtype != np.uint8:
        raise ImageError(f"{what} decode to {image.dtype} pixels; only 8-bit images are read")
    if image.ndim == 2:
        return image, "mono8"
    if image.shape[2] == 4:  # a PNG with alpha
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR), "bgr8"
    if image.shape[2] == 3:
        return image, "bgr8"
    raise ImageError(f"{what} decode to {image.shape[2]} channels; expected 1, 3 or 4")
