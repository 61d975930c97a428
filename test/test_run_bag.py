"""Tests for the MCAP bag writer/reader: round trip, and an independent reader agrees."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import yaml
from rosbags.typesys import Stores, get_typestore

with warnings.catch_warnings():  # mcap_ros2.reader warns about mcap_ros1 on import
    warnings.simplefilter("ignore", DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

from saccade_ros.run.bag import (
    BagMessage,
    BagWriter,
    OfferedQos,
    bag_paths,
    bag_topics,
    read_bag,
    write_bag,
)

TS = get_typestore(Stores.ROS2_JAZZY)


def _joint_state(t: float, pan: float, tilt: float) -> bytes:
    Time = TS.types["builtin_interfaces/msg/Time"]
    Header = TS.types["std_msgs/msg/Header"]
    JointState = TS.types["sensor_msgs/msg/JointState"]
    sec = int(t)
    msg = JointState(
        header=Header(stamp=Time(sec=sec, nanosec=int((t - sec) * 1e9)), frame_id="base"),
        name=["pan", "tilt"],
        position=np.array([pan, tilt], dtype=np.float64),
        velocity=np.zeros(2, dtype=np.float64),
        effort=np.zeros(0, dtype=np.float64),
    )
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def _string(text: str) -> bytes:
    String = TS.types["std_msgs/msg/String"]
    return bytes(TS.serialize_cdr(String(data=text), "std_msgs/msg/String"))


def _messages() -> list[BagMessage]:
    out = []
    for i in range(5):
        t = 1000.0 + 0.1 * i
        out.append(
            BagMessage(
                "/saccade/joint_states",
                "sensor_msgs/msg/JointState",
                int(t * 1e9),
                _joint_state(t, 0.1 * i, -0.05 * i),
            )
        )
        out.append(
            BagMessage(
                "/saccade/sim/ground_truth",
                "std_msgs/msg/String",
                int(t * 1e9) + 5,
                _string(f'{{"stamp": {t}}}'),
            )
        )
    return out


def test_bag_paths_keep_the_requested_mcap_name(tmp_path):
    assert bag_paths(tmp_path / "run.mcap") == (tmp_path / "run", tmp_path / "run" / "run.mcap")
    assert bag_paths(tmp_path / "bag") == (tmp_path / "bag", tmp_path / "bag" / "bag.mcap")


def test_round_trip_keeps_bytes_order_and_types(tmp_path):
    msgs = _messages()
    bag_dir = write_bag(tmp_path / "run.mcap", msgs)
    assert (bag_dir / "metadata.yaml").exists() and (bag_dir / "run.mcap").exists()
    for where in (tmp_path / "run.mcap", bag_dir, bag_dir / "run.mcap"):
        back = list(read_bag(where))
        assert back == sorted(msgs, key=lambda m: m.timestamp_ns)
    assert bag_topics(bag_dir) == {
        "/saccade/joint_states": "sensor_msgs/msg/JointState",
        "/saccade/sim/ground_truth": "std_msgs/msg/String",
    }
    only = list(read_bag(bag_dir, topics=["/saccade/sim/ground_truth"]))
    assert len(only) == 5 and {m.topic for m in only} == {"/saccade/sim/ground_truth"}


def test_metadata_names_mcap_storage_and_type_hashes(tmp_path):
    bag_dir = write_bag(tmp_path / "b", _messages())
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["version"] == 9
    assert meta["message_count"] == 10
    topics = {
        t["topic_metadata"]["name"]: t["topic_metadata"] for t in meta["topics_with_message_count"]
    }
    # The hash rclpy reports for sensor_msgs/msg/JointState on Jazzy.
    assert topics["/saccade/joint_states"]["type_description_hash"] == (
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
    )


def test_independent_reader_decodes_what_we_wrote(tmp_path):
    write_bag(tmp_path / "run.mcap", _messages())
    decoded = list(read_ros2_messages(str(tmp_path / "run" / "run.mcap")))
    joints = [m for m in decoded if m.channel.topic == "/saccade/joint_states"]
    assert len(joints) == 5
    assert list(joints[3].ros_msg.name) == ["pan", "tilt"]
    assert joints[3].ros_msg.position[0] == pytest.approx(0.3)
    assert joints[3].ros_msg.header.frame_id == "base"
    assert joints[3].log_time_ns == int(1000.3 * 1e9)
    texts = [m.ros_msg.data for m in decoded if m.channel.topic == "/saccade/sim/ground_truth"]
    assert texts[0] == '{"stamp": 1000.0}'


def test_rclpy_serialised_bytes_survive_the_round_trip(tmp_path):
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2, PointField

    pc = PointCloud2(height=1, width=2, point_step=8, row_step=16, is_dense=True)
    pc.fields = [PointField(name="x1", offset=0, datatype=PointField.FLOAT32, count=1)]
    pc.data = bytes(range(16))
    raw = serialize_message(pc)
    write_bag(tmp_path / "pc", [BagMessage("/d", "sensor_msgs/msg/PointCloud2", 1, raw)])
    (back,) = read_bag(tmp_path / "pc")
    assert deserialize_message(back.data, PointCloud2) == pc


def test_offered_qos_is_stored_for_ros2_bag_play(tmp_path):
    with BagWriter(tmp_path / "q") as w:
        w.add_topic(
            "/img", "sensor_msgs/msg/Image", [OfferedQos("best_effort", "volatile", "keep_last", 1)]
        )
        w.write("/img", 1, _string("x"))  # bytes are not checked against the type
    meta = yaml.safe_load((tmp_path / "q" / "metadata.yaml").read_text())
    (topic,) = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    (qos,) = topic["topic_metadata"]["offered_qos_profiles"]
    assert (qos["reliability"], qos["history"], qos["depth"]) == ("best_effort", "keep_last", 1)
    with pytest.raises(ValueError, match="unknown QoS policy"):
        OfferedQos(reliability="sometimes").to_rosbags()


def test_errors_say_what_to_do(tmp_path):
    with BagWriter(tmp_path / "x") as w:
        with pytest.raises(ValueError, match="not in the ROS 2 Jazzy type store"):
            w.add_topic("/a", "no_pkg/msg/Nope")
        w.add_topic("/a", "std_msgs/msg/String")
        with pytest.raises(ValueError, match="already recorded as"):
            w.add_topic("/a", "sensor_msgs/msg/Image")
        with pytest.raises(KeyError, match="add_topic"):
            w.write("/b", 0, b"")
    with pytest.raises(FileExistsError, match="already exists"):
        BagWriter(tmp_path / "x")
    with pytest.raises(FileNotFoundError, match="no bag"):
        list(read_bag(tmp_path / "missing.mcap"))
