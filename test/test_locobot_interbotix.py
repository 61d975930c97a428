"""LoCoBot Interbotix path: missing interbotix_xs_msgs fails clearly; a stand-in class is used."""

from __future__ import annotations

import math
import sys
import time
import types

import pytest

from harness import NodeProcess

pytest.importorskip("rclpy")

import numpy as np
import rclpy
from sensor_msgs.msg import JointState

from saccade_ros.cameras.locobot import LocobotConfig
from saccade_ros.ros import locobot_bridge, msgs


class JointGroupCommand:
    """Stand-in for interbotix_xs_msgs/JointGroupCommand (string name, float64[] cmd)."""

    def __init__(self) -> None:
        self.name = ""
        self.cmd: list[float] = []


class RecordingPublisher:
    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.sent: list = []

    def publish(self, msg) -> None:
        self.sent.append(msg)


def test_missing_interbotix_package_stops_camera_driver_with_advice(node_env):
    args = ["--ros-args", "-p", "driver:=locobot"]  # command_interface defaults to interbotix
    with NodeProcess("saccade_ros.nodes.camera_driver", args, env=node_env) as node:
        deadline = time.monotonic() + 30.0
        while node.alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        code = node.proc.wait(timeout=5)
        out = node.output()
    assert code == 2, out
    assert "interbotix_xs_msgs is not importable" in out
    assert "source ~/interbotix_ws/install/setup.bash" in out
    assert "command_interface: ros2_control" in out


@pytest.fixture
def stand_in(monkeypatch):
    """Inject a stand-in interbotix_xs_msgs package; record what is published with it."""
    pkg = types.ModuleType("interbotix_xs_msgs")
    mod = types.ModuleType("interbotix_xs_msgs.msg")
    mod.JointGroupCommand = JointGroupCommand
    pkg.msg = mod
    monkeypatch.setitem(sys.modules, "interbotix_xs_msgs", pkg)
    monkeypatch.setitem(sys.modules, "interbotix_xs_msgs.msg", mod)
    publishers: list[RecordingPublisher] = []
    real = locobot_bridge._create_publisher

    def create(node, msg_type, topic, qos_profile):
        if msg_type is JointGroupCommand:  # no typesupport for a stand-in: record instead
            publishers.append(RecordingPublisher(topic))
            return publishers[-1]
        return real(node, msg_type, topic, qos_profile)

    monkeypatch.setattr(locobot_bridge, "_create_publisher", create)
    return publishers


def test_interbotix_commands_use_the_runtime_imported_message(stand_in, probe, domain_id):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    bridge = locobot_bridge.LocobotBridge(LocobotConfig(), context=ctx)
    try:
        (pub,) = stand_in
        assert pub.topic == "/locobot/commands/joint_group"
        # the robot publishes its joint states over DDS; the bridge filters pan/tilt
        js_pub = probe.publisher("/locobot/joint_states", JointState, 10)
        assert probe.wait_for_subscribers(js_pub, timeout=10.0)
        msg = JointState()
        msg.header = msgs.make_header(5.0)
        msg.name = ["waist", "pan", "tilt", "gripper"]
        msg.position = [0.3, -0.4, 0.2, 0.01]
        deadline = time.monotonic() + 10.0
        while bridge.camera.samples == 0 and time.monotonic() < deadline:
            js_pub.publish(msg)
            probe.spin_for(0.1)
        state = bridge.read_state(5.0)
        assert (state.pan, state.tilt, state.stamp) == (-0.4, 0.2, 5.0)

        bridge.command(1.0, 0.3, 5.0)
        bridge.command(-5.0, 5.0, 5.1)  # outside the URDF limits: clamped
        assert [m.name for m in pub.sent] == ["camera", "camera"]
        assert pub.sent[0].cmd == [1.0, 0.3]
        assert pub.sent[1].cmd == [pytest.approx(-math.pi / 2), pytest.approx(1.309)]
        assert bridge.read_state(5.2).moving  # not there yet
        assert bridge.diagnostics(5.2)["command_interface"] == "interbotix"
    finally:
        bridge.close()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize(
    ("encoding", "channels", "out"),
    [("rgb8", 3, "rgb8"), ("bgra8", 4, "bgr8"), ("mono8", 1, "mono8"), ("yuv422", 2, "bgr8")],
)
def test_colour_images_become_frames(encoding, channels, out):
    shape = (4, 6) if channels == 1 else (4, 6, channels)
    img = np.full(shape, 128, np.uint8)
    frame = locobot_bridge.frame_from_image(
        msgs.image_to_msg(img, encoding, msgs.make_header(1.5)), 1.5
    )
    assert frame.encoding == out and frame.stamp == 1.5
    assert frame.image.shape[:2] == (4, 6)
    assert frame.image.ndim == (2 if out == "mono8" else 3)
