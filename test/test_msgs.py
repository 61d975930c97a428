"""The message helpers every node uses: round trips and the errors users see."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from saccade_ros.cameras.base import PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.ros import msgs


def _dets() -> Detections:
    return Detections(np.array([[0.1, 0.2, 0.3, 0.4], [0.5, 0.5, 0.9, 1.0]]), [0.9, 0.25], [0, 56])


def test_detections_round_trip_keeps_header_and_values():
    header = msgs.make_header(1700000000.25, "camera_optical")
    msg = msgs.detections_to_msg(_dets(), header)
    assert [f.name for f in msg.fields] == list(msgs.DETECTION_FIELDS)
    assert all(f.datatype == PointField.FLOAT32 for f in msg.fields)
    out = msgs.detections_from_msg(msg)
    np.testing.assert_array_equal(out.xyxy, _dets().xyxy)
    np.testing.assert_array_equal(out.score, _dets().score)
    np.testing.assert_array_equal(out.class_id, [0, 56])
    assert msgs.stamp_to_sec(msg.header.stamp) == pytest.approx(1700000000.25)
    assert msg.header.frame_id == "camera_optical"


def test_detections_empty_round_trip():
    msg = msgs.detections_to_msg(Detections.empty(), msgs.make_header(1.0))
    assert msg.width == 0
    assert len(msgs.detections_from_msg(msg)) == 0


def test_detections_decode_any_field_order_and_padding():
    # fields in another order with 4 bytes of padding per point, big-endian
    order = ["score", "class_id", "x1", "y1", "x2", "y2"]
    msg = PointCloud2()
    msg.height, msg.width, msg.point_step = 1, 1, 28
    msg.row_step, msg.is_bigendian = 28, True
    msg.fields = [
        PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, n in enumerate(order)
    ]
    row = np.array([0.7, 2, 0.1, 0.2, 0.3, 0.4, 0], dtype=">f4")
    msg.data = row.tobytes()
    out = msgs.detections_from_msg(msg)
    np.testing.assert_allclose(out.xyxy, [[0.1, 0.2, 0.3, 0.4]], rtol=1e-6)
    assert out.class_id.tolist() == [2]
    assert out.score[0] == pytest.approx(0.7)


def test_detections_missing_field_is_a_clear_error():
    msg = msgs.detections_to_msg(_dets(), msgs.make_header(1.0))
    msg.fields = [f for f in msg.fields if f.name != "score"]
    with pytest.raises(msgs.MessageError, match=r"lacks field.*score"):
        msgs.detections_from_msg(msg)


def test_detections_wrong_datatype_and_short_data_are_errors():
    msg = msgs.detections_to_msg(_dets(), msgs.make_header(1.0))
    msg.fields[0].datatype = PointField.FLOAT64
    with pytest.raises(msgs.MessageError, match="FLOAT32"):
        msgs.detections_from_msg(msg)
    msg = msgs.detections_to_msg(_dets(), msgs.make_header(1.0))
    msg.data = bytes(msg.data)[:-4]
    with pytest.raises(msgs.MessageError, match="bytes"):
        msgs.detections_from_msg(msg)


def test_detections_nan_passes_through_and_is_flagged_invalid():
    det = Detections(np.array([[np.nan, 0, 0.1, 0.1], [0.2, 0.2, 0.4, 0.4]]), [0.5, 0.6], [0, 0])
    out = msgs.detections_from_msg(msgs.detections_to_msg(det, msgs.make_header(1.0)))
    assert out.valid_mask().tolist() == [False, True]


def test_valid_mask_rejects_inverted_outside_and_bad_scores():
    det = Detections(
        np.array(
            [
                [0.1, 0.1, 0.2, 0.2],  # fine
                [0.5, 0.5, 0.4, 0.6],  # x2 < x1
                [1.2, 0.1, 1.5, 0.2],  # entirely right of the image
                [0.1, 0.1, 0.2, 0.2],  # score > 1
                [0.1, 0.1, np.inf, 0.2],  # inf
            ]
        ),
        [0.5, 0.5, 0.5, 1.5, 0.5],
        [0, 0, 0, 0, 0],
    )
    assert det.valid_mask().tolist() == [True, False, False, False, False]


def test_joint_state_round_trip_and_moving_flag():
    state = PanTiltState(pan=0.5, tilt=-0.2, stamp=12.0, pan_velocity=0.3)
    out = msgs.pan_tilt_from_joint_state(msgs.joint_state_to_msg(state))
    assert (out.pan, out.tilt, out.stamp, out.moving) == (0.5, -0.2, 12.0, True)
    still = msgs.pan_tilt_from_joint_state(
        msgs.joint_state_to_msg(PanTiltState(pan=0.1, tilt=0.0, stamp=1.0))
    )
    assert still.moving is False


def test_joint_state_other_joints_ignored_and_bad_ones_rejected():
    msg = JointState(name=["waist", "tilt", "pan"], position=[1.0, 0.2, -0.4])
    out = msgs.pan_tilt_from_joint_state(msg)
    assert (out.pan, out.tilt) == (-0.4, 0.2)
    with pytest.raises(msgs.MessageError, match="must name joints"):
        msgs.pan_tilt_from_joint_state(JointState(name=["head_pan", "tilt"], position=[0.0, 0.0]))
    with pytest.raises(msgs.MessageError, match="non-finite"):
        msgs.pan_tilt_from_joint_state(JointState(name=["pan", "tilt"], position=[math.nan, 0.0]))
    with pytest.raises(msgs.MessageError, match="positions"):
        msgs.pan_tilt_from_joint_state(JointState(name=["pan", "tilt"], position=[0.0]))


def test_joint_names_other_than_pan_and_tilt():
    msg = JointState(
        name=["gripper", "head_tilt", "head_pan"], position=[0.9, 0.2, -0.4], velocity=[1, 0, 0]
    )
    out = msgs.pan_tilt_from_joint_state(msg, "head_pan", "head_tilt")
    assert (out.pan, out.tilt, out.moving) == (-0.4, 0.2, False)  # the gripper's speed ignored
    with pytest.raises(msgs.MessageError, match=r"'pan' and 'tilt'.*pan_joint/tilt_joint"):
        msgs.pan_tilt_from_joint_state(msg)
    cmd = msgs.pan_tilt_cmd_to_msg(0.3, -0.1, 5.0, "head_pan", "head_tilt")
    assert list(cmd.joint_names) == ["head_pan", "head_tilt"]
    assert msgs.pan_tilt_from_cmd(cmd, "head_pan", "head_tilt") == (
        pytest.approx(0.3),
        pytest.approx(-0.1),
    )
    with pytest.raises(msgs.MessageError, match="joint_names"):
        msgs.pan_tilt_from_cmd(cmd)


def test_pan_tilt_cmd_round_trip_and_errors():
    assert msgs.pan_tilt_from_cmd(msgs.pan_tilt_cmd_to_msg(0.3, -0.1, 5.0)) == (
        pytest.approx(0.3),
        pytest.approx(-0.1),
    )
    swapped = JointTrajectory(
        joint_names=["tilt", "pan"], points=[JointTrajectoryPoint(positions=[0.2, 0.4])]
    )
    assert msgs.pan_tilt_from_cmd(swapped) == (pytest.approx(0.4), pytest.approx(0.2))
    with pytest.raises(msgs.MessageError, match="joint_names"):
        msgs.pan_tilt_from_cmd(JointTrajectory(joint_names=["a", "b"]))
    with pytest.raises(msgs.MessageError, match="no points"):
        msgs.pan_tilt_from_cmd(JointTrajectory(joint_names=["pan", "tilt"]))
    nan_cmd = JointTrajectory(
        joint_names=["pan", "tilt"], points=[JointTrajectoryPoint(positions=[math.nan, 0.0])]
    )
    with pytest.raises(msgs.MessageError, match="non-finite"):
        msgs.pan_tilt_from_cmd(nan_cmd)


@pytest.mark.parametrize(
    "encoding,shape", [("rgb8", (4, 6, 3)), ("mono8", (4, 6)), ("bgra8", (4, 6, 4))]
)
def test_image_round_trip(encoding, shape):
    arr = np.random.default_rng(0).integers(0, 255, size=shape, dtype=np.uint8)
    image, enc = msgs.image_from_msg(msgs.image_to_msg(arr, encoding, msgs.make_header(2.0)))
    assert enc == encoding
    np.testing.assert_array_equal(image, arr)


def test_image_with_row_padding_is_cropped():
    msg = Image(height=2, width=3, encoding="mono8", step=4)
    msg.data = bytes([1, 2, 3, 99, 4, 5, 6, 99])
    image, _ = msgs.image_from_msg(msg)
    assert image.tolist() == [[1, 2, 3], [4, 5, 6]]


@pytest.mark.parametrize(
    "kwargs,data,match",
    [
        (dict(height=2, width=2, encoding="rgb16", step=12), bytes(24), "unsupported"),
        (dict(height=2, width=2, encoding="rgb8", step=6), bytes(11), "bytes"),
        (dict(height=2, width=2, encoding="rgb8", step=4), bytes(8), "step"),
        (dict(height=0, width=0, encoding="rgb8", step=0), b"", "empty"),
    ],
)
def test_image_bad_input_is_a_clear_error(kwargs, data, match):
    msg = Image(**kwargs)
    msg.data = data
    with pytest.raises(msgs.MessageError, match=match):
        msgs.image_from_msg(msg)


def test_diagnostics_round_trip():
    msg = msgs.diagnostics_to_msg(3.0, [("aif_planner", 1, "no joint states", {"decisions": 4})])
    out = msgs.diagnostics_from_msg(msg)
    assert out["aif_planner"] == {"decisions": "4", "_level": "1", "_message": "no joint states"}


def test_sec_to_stamp_rounds_nanoseconds():
    stamp = msgs.sec_to_stamp(1.9999999999)
    assert (stamp.sec, stamp.nanosec) == (2, 0)
    with pytest.raises(msgs.MessageError):
        msgs.sec_to_stamp(math.nan)


def _one() -> Detections:
    return Detections(np.array([[0.1, 0.2, 0.3, 0.4]]), [0.9], [0])


def _cloud(**changes) -> PointCloud2:
    """A one-detection cloud (24 bytes) with some attributes replaced."""
    msg = msgs.detections_to_msg(_one(), msgs.make_header(1.0))
    for k, v in changes.items():
        setattr(msg, k, v)
    return msg


def _field(name: str, offset: int, datatype: int = PointField.FLOAT32) -> PointField:
    return PointField(name=name, offset=offset, datatype=datatype, count=1)


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(width=0), r"width 0 x height 1 = 0 points carries 24 bytes"),
        (dict(height=0), r"= 0 points carries 24 bytes"),
        (dict(width=2), r"row_step 24 < width 2"),
        (dict(row_step=48, data=bytes(48)), r"holds more than width 1 points"),
        (dict(data=bytes(48)), r"data has 48 bytes, expected row_step 24"),
        (
            dict(fields=[_field(n, 0 if n == "score" else 4 * i)
                         for i, n in enumerate(msgs.DETECTION_FIELDS)]),
            r"field 'x1' \(offset 0, 4 bytes\) overlaps field 'score' \(offset 0",
        ),
        (
            dict(fields=[*msgs._detection_fields(), _field("score", 20)]),
            r"names field\(s\) \['score'\] more than once",
        ),
        (
            dict(fields=[*msgs._detection_fields(), _field("extra", 18, PointField.FLOAT64)]),
            r"field 'score' \(offset 16, 4 bytes\) overlaps field 'extra' \(offset 18, 8 bytes\)",
        ),
    ],
)  # fmt: skip
def test_detections_layout_that_disagrees_with_the_data_is_rejected(changes, match):
    with pytest.raises(msgs.MessageError, match=match):
        msgs.detections_from_msg(_cloud(**changes))


def test_detections_extra_fields_and_short_row_padding_are_fine():
    msg = _cloud(point_step=28, row_step=30)
    msg.fields = [*msgs._detection_fields(), _field("track_id", 24, PointField.UINT32)]
    row = np.array([0.1, 0.2, 0.3, 0.4, 0.9, 0.0], "<f4").tobytes() + bytes(4 + 2)
    msg.data = row
    out = msgs.detections_from_msg(msg)
    np.testing.assert_allclose(out.xyxy, _one().xyxy)


def test_stamp_with_nanosec_of_a_second_or_more_is_rejected():
    js = msgs.joint_state_to_msg(PanTiltState(0.1, 0.2, 5.5))
    js.header.stamp.nanosec = 1_000_000_000
    with pytest.raises(msgs.MessageError, match=r"nanosec 1000000000 .*must be in"):
        msgs.pan_tilt_from_joint_state(js)
    js.header.stamp.nanosec = 999_999_999
    assert msgs.pan_tilt_from_joint_state(js).stamp == pytest.approx(6.0)
    header = msgs.make_header(3.0)
    header.stamp.nanosec = 4_000_000_000
    with pytest.raises(msgs.MessageError, match="detections stamp has nanosec 4000000000"):
        msgs.checked_stamp_to_sec(header.stamp, "detections")
