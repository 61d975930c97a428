"""Reading serialized Images and CompressedImages in place (ros/cdr.py) gives what rclpy's
deserializer gives."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CompressedImage, Image

from saccade_ros.ros import msgs
from saccade_ros.ros.cdr import compressed_image_from_cdr, image_from_cdr


def serialized(array, encoding="rgb8", frame_id="camera", t=12.5, step_pad=0) -> bytes:
    msg = msgs.image_to_msg(array, encoding, msgs.make_header(t, frame_id))
    if step_pad:  # rows padded past width x bpp, as some drivers send them
        rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
        padded = np.pad(rows, ((0, 0), (0, step_pad)), constant_values=7)
        msg.step += step_pad
        msg.data = padded.tobytes()
    return serialize_message(msg)


def big_endian(b: bytes) -> bytes:
    """The same Image as CDR_BE: byte-swap every 4-byte field, strings and data as they are."""
    le = deserialize_message(b, Image)
    out = bytearray(b"\x00\x00\x00\x00")

    def align():
        out.extend(b"\x00" * ((-(len(out) - 4)) % 4))

    def u32(v):
        align()
        out.extend(struct.pack(">I", v))

    def string(s):
        u32(len(s) + 1)
        out.extend(s.encode() + b"\x00")

    u32(le.header.stamp.sec)
    u32(le.header.stamp.nanosec)
    string(le.header.frame_id)
    u32(le.height)
    u32(le.width)
    string(le.encoding)
    out.append(le.is_bigendian)
    u32(le.step)
    u32(len(le.data))
    out.extend(bytes(le.data))
    return bytes(out)


def assert_same(raw, b: bytes):
    ref = deserialize_message(b, Image)
    assert raw.header == ref.header
    assert (raw.height, raw.width, raw.encoding, raw.step) == (
        ref.height,
        ref.width,
        ref.encoding,
        ref.step,
    )
    assert bytes(raw.data) == bytes(ref.data)


@pytest.mark.parametrize("frame_id", ["", "c", "ca", "cam", "camera_optical_frame"])
@pytest.mark.parametrize(
    ("shape", "encoding"),
    [((5, 7, 3), "bgr8"), ((4, 9), "mono8"), ((3, 5, 4), "rgba8"), ((2, 6, 2), "yuv422")],
)
def test_every_field_matches_rclpy_for_any_string_alignment(frame_id, shape, encoding):
    rng = np.random.default_rng(len(frame_id))
    b = serialized(rng.integers(0, 256, shape, dtype=np.uint8), encoding, frame_id)
    assert_same(image_from_cdr(b), b)


def test_padded_rows_and_the_image_view_decode_like_the_message():
    frame = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    b = serialized(frame, "rgb8", step_pad=3)
    raw = image_from_cdr(b)
    assert raw.step == 18
    image, encoding = msgs.image_from_msg(raw)
    assert encoding == "rgb8" and np.array_equal(image, frame)


def test_pixels_are_a_view_of_the_received_bytes_not_a_copy():
    b = serialized(np.full((720, 1280, 3), 9, np.uint8), "bgr8")
    raw = image_from_cdr(b)
    image, _ = msgs.image_from_msg(raw)
    assert np.shares_memory(image, np.frombuffer(b, np.uint8))


def test_big_endian_cdr_reads_the_same():
    b = serialized(np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3), "rgb8", "cam", t=3.25)
    raw = image_from_cdr(big_endian(b))
    assert_same(raw, b)
    assert raw.header.stamp.sec == 3 and raw.header.stamp.nanosec == 250_000_000


def test_an_empty_image_reads_as_empty_and_is_then_rejected_by_the_decoder():
    msg = Image(encoding="rgb8")
    raw = image_from_cdr(serialize_message(msg))
    assert (raw.height, raw.width, len(raw.data)) == (0, 0, 0)
    with pytest.raises(msgs.MessageError, match="empty image"):
        msgs.image_from_msg(raw)


@pytest.mark.parametrize(
    "damage",
    [lambda b: b"", lambda b: b[:3], lambda b: b[:40], lambda b: b[: len(b) // 2]],
    ids=["empty", "prefix_only", "cut_in_header", "cut_in_pixels"],
)
def test_bytes_that_are_not_an_image_raise_a_clear_error(damage):
    b = damage(serialized(np.zeros((6, 8, 3), np.uint8)))
    with pytest.raises(msgs.MessageError, match=f"{len(b)} bytes that are not a serialized"):
        image_from_cdr(b)


def test_an_encapsulation_not_read_in_place_still_reads_correctly():
    b = serialized(np.ones((2, 2, 3), np.uint8))
    other = b"\x00\x03" + b[2:]  # PL_CDR_LE: not read in place; rclpy reads the body anyway
    assert_same(image_from_cdr(other), b)


@pytest.mark.parametrize("frame_id", ["", "c", "cam", "camera_optical_frame"])
@pytest.mark.parametrize("fmt", ["", "bgr8; jpeg compressed bgr8", "png"])
@pytest.mark.parametrize("size", [0, 1, 5, 1000])
def test_a_compressed_image_reads_like_rclpy_reads_it(frame_id, fmt, size):
    data = bytes(np.random.default_rng(size).integers(0, 256, size, dtype=np.uint8))
    msg = CompressedImage(header=msgs.make_header(4.5, frame_id), format=fmt, data=data)
    b = serialize_message(msg)
    raw = compressed_image_from_cdr(b)
    assert (raw.header, raw.format, bytes(raw.data)) == (msg.header, fmt, data)
    if size:
        assert np.shares_memory(np.frombuffer(raw.data, np.uint8), np.frombuffer(b, np.uint8))


def test_bytes_that_are_not_a_compressed_image_raise_a_clear_error():
    b = serialize_message(CompressedImage(format="jpeg", data=b"\xff\xd8" * 50))
    with pytest.raises(msgs.MessageError, match="40 bytes that are not a serialized sensor_msgs"):
        compressed_image_from_cdr(b[:40])
