"""Read a serialized ``sensor_msgs/Image`` (CDR bytes) without building the Python message.

rclpy turns every received Image into a C struct and then into a Python object, copying the
pixels twice. A subscription created with ``raw=True`` hands over the serialized bytes
instead; :func:`image_from_cdr` reads the few scalar fields and returns the pixels as a
zero-copy view of those bytes (~0.5 ms less per 1280x720 frame in ``yolo_detector`` on the
2-core Xeon here; docs/perception.md, *Node latency*).

Only plain CDR with the ``sensor_msgs/Image`` layout is read here: encapsulation
``CDR_BE``/``CDR_LE`` (XCDR1, what rmw_fastrtps and rmw_cyclonedds send) and
``PLAIN_CDR2_BE``/``LE`` (the same bytes for this type, which has no 8-byte field). Anything
else, or a buffer whose fields do not add up exactly, goes to rclpy's own deserializer, so
an unusual middleware costs speed, never correctness.

:func:`compressed_image_from_cdr` reads a ``sensor_msgs/CompressedImage`` (header, format,
data) the same way, for the detector's ``transport: compressed``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from saccade_ros.ros.msgs import MessageError

# encapsulation id (big-endian uint16 in the first two bytes) -> struct byte order
_ENCAPSULATIONS = {0x0000: ">", 0x0001: "<", 0x0006: ">", 0x0007: "<"}


@dataclass(frozen=True)
class RawImage:
    """The fields of a ``sensor_msgs/Image``, ``data`` a view of the serialized bytes.

    It has the attribute names of the message, so :func:`saccade_ros.ros.msgs.image_from_msg`
    and the node read either.
    """

    header: Header
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: memoryview


@dataclass(frozen=True)
class RawCompressedImage:
    """The fields of a ``sensor_msgs/CompressedImage``, ``data`` a view of the serialized bytes."""

    header: Header
    format: str
    data: memoryview


class _Reader:
    """Sequential CDR reads; offsets align relative to the body (after the 4-byte prefix)."""

    def __init__(self, buf: memoryview, order: str) -> None:
        self.buf = buf
        self.order = order
        self.pos = 4

    def _align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def _word(self, code: str) -> int:
        self._align(4)
        end = self.pos + 4
        if end > len(self.buf):
            raise ValueError("truncated")
        (value,) = struct.unpack_from(self.order + code, self.buf, self.pos)
        self.pos = end
        return value

    def u32(self) -> int:
        return self._word("I")

    def i32(self) -> int:
        return self._word("i")

    def u8(self) -> int:
        if self.pos >= len(self.buf):
            raise ValueError("truncated")
        self.pos += 1
        return self.buf[self.pos - 1]

    def string(self) -> str:
        n = self.u32()  # length including the terminating NUL
        end = self.pos + n
        if n == 0 or end > len(self.buf) or self.buf[end - 1] != 0:
            raise ValueError("bad string")
        text = bytes(self.buf[self.pos : end - 1]).decode("utf-8")
        self.pos = end
        return text

    def octets(self) -> memoryview:
        n = self.u32()
        end = self.pos + n
        if end > len(self.buf):
            raise ValueError("truncated")
        view = self.buf[self.pos : end]
        self.pos = end
        return view


def _reader(buf: memoryview) -> _Reader:
    if len(buf) < 4:
        raise ValueError("too short")
    order = _ENCAPSULATIONS.get((buf[0] << 8) | buf[1])
    if order is None:
        raise ValueError("encapsulation")
    return _Reader(buf, order)


def _header(r: _Reader) -> Header:
    sec, nanosec = r.i32(), r.u32()
    frame_id = r.string()
    if nanosec >= 1_000_000_000:
        raise ValueError("nanosec")
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _check_end(r: _Reader) -> None:
    if len(r.buf) - r.pos > 3 or any(r.buf[r.pos :]):  # at most the padding to a 4-byte end
        raise ValueError("trailing bytes")


def _read_plain(buf: memoryview) -> RawImage:
    r = _reader(buf)
    header = _header(r)
    height, width = r.u32(), r.u32()
    encoding = r.string()
    is_bigendian = r.u8()
    step = r.u32()
    data = r.octets()
    _check_end(r)
    return RawImage(header, height, width, encoding, is_bigendian, step, data)


def _read_plain_compressed(buf: memoryview) -> RawCompressedImage:
    r = _reader(buf)
    header = _header(r)
    fmt = r.string()
    data = r.octets()
    _check_end(r)
    return RawCompressedImage(header, fmt, data)


def _read(serialized: bytes, fast, msg_type: type, convert):
    """``fast`` (an in-place reader) on the bytes, else rclpy's deserializer and ``convert``."""
    try:
        return fast(memoryview(serialized))
    except (ValueError, UnicodeDecodeError, struct.error):
        pass
    try:  # the middleware's own reading, for anything the fast path does not cover
        msg = deserialize_message(bytes(serialized), msg_type)
    except Exception as exc:  # rclpy raises bare RuntimeError/TypeError for bad bytes
        raise MessageError(
            f"{len(serialized)} bytes that are not a serialized sensor_msgs/{msg_type.__name__}"
            f" ({exc})"
        ) from exc
    return convert(msg)


def image_from_cdr(serialized: bytes) -> RawImage:
    """Read a serialized ``sensor_msgs/Image``.

    Raises
    ------
    MessageError
        The bytes are not an Image in any encoding rclpy can read either (the text says so).
    """
    return _read(
        serialized,
        _read_plain,
        Image,
        lambda msg: RawImage(
            msg.header,
            int(msg.height),
            int(msg.width),
            msg.encoding,
            int(msg.is_bigendian),
            int(msg.step),
            memoryview(msg.data).cast("B"),
        ),
    )


def compressed_image_from_cdr(serialized: bytes) -> RawCompressedImage:
    """Read a serialized ``sensor_msgs/CompressedImage``; ``data`` is a view of the bytes.

    Raises
    ------
    MessageError
        The bytes are not a CompressedImage in any encoding rclpy can read either.
    """
    return _read(
        serialized,
        _read_plain_compressed,
        CompressedImage,
        lambda msg: RawCompressedImage(msg.header, msg.format, memoryview(msg.data).cast("B")),
    )
