"""camera_driver with driver=locobot, ros2_control interface, against a probe playing the robot."""

from __future__ import annotations

import pytest

from harness import NodeProcess
from saccade_ros.ros import msgs, qos

pytest.importorskip("rclpy")

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

MODULE = "saccade_ros.nodes.camera_driver"
ARGS = [
    "--ros-args",
    "-p",
    "driver:=locobot",
    "-p",
    "locobot.command_interface:=ros2_control",
    "-p",
    "frame_rate:=10.0",
    "-p",
    "tilt_min:=-1.0",
    "-p",
    "tilt_max:=1.309",
]
JOINTS = [
    "wheel_left_joint",
    "wheel_right_joint",
    "waist",
    "shoulder",
    "elbow",
    "forearm_roll",
    "wrist_angle",
    "wrist_rotate",
    "gripper",
    "left_finger",
    "right_finger",
    "pan",
    "tilt",
]


class FakeLocobot:
    """The robot side on the probe: joint states at 20 Hz, RealSense-like rgb8 images at
    10 Hz, and a camera controller that reaches a commanded target 0.4 s later."""

    def __init__(self, probe):
        self.probe = probe
        self.pan, self.tilt = 0.1, -0.05
        self.target = None
        self.commands: list[list[float]] = []
        self.image_stamps: list[float] = []
        sensor = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.js_pub = probe.publisher("/locobot/joint_states", JointState, 10)
        self.img_pub = probe.publisher("/locobot/camera/color/image_raw", Image, sensor)
        probe.node.create_subscription(
            Float64MultiArray, "/locobot/camera_controller/commands", self._on_cmd, 10
        )
        probe.node.create_timer(0.05, self._tick)
        probe.node.create_timer(0.1, self._image)
        rng = np.random.default_rng(3)
        self.image = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)

    def now(self) -> float:
        return self.probe.node.get_clock().now().nanoseconds * 1e-9

    def _on_cmd(self, msg: Float64MultiArray) -> None:
        self.commands.append(list(msg.data))
        self.target = (list(msg.data), self.now() + 0.4)

    def _tick(self) -> None:
        if self.target is not None and self.now() >= self.target[1]:
            (self.pan, self.tilt), self.target = self.target[0], None
        moving = self.target is not None
        msg = JointState()
        msg.header = msgs.make_header(self.now())
        msg.name = JOINTS
        msg.position = [0.0] * 11 + [self.pan, self.tilt]
        msg.velocity = [0.0] * 11 + ([0.5, 0.5] if moving else [0.0, 0.0])
        self.js_pub.publish(msg)

    def _image(self) -> None:
        t = self.now()
        self.image_stamps.append(round(t, 6))
        self.img_pub.publish(msgs.image_to_msg(self.image, "rgb8", msgs.make_header(t, "cam")))


def _settled_at(msg: JointState, pan: float) -> bool:
    s = msgs.pan_tilt_from_joint_state(msg)
    return s.pan == pan and not s.moving


def _cmd(pan: float, tilt: float) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = ["pan", "tilt"]
    msg.points = [JointTrajectoryPoint(positions=[pan, tilt])]
    return msg


def test_images_joints_and_commands_flow_between_robot_and_saccade_topics(probe, node_env):
    robot = FakeLocobot(probe)
    images = probe.subscribe("image_raw", Image, qos.image_qos(depth=10))
    joints = probe.subscribe("joint_states", JointState, qos.STATE_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    cmd_pub = probe.publisher("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
    with NodeProcess(MODULE, ARGS, env=node_env) as node:
        assert probe.wait_for_publishers("joint_states", timeout=20.0), node.output()
        assert probe.spin_until(lambda: len(images) >= 3 and len(diags) >= 2, 20.0), node.output()
        # joint_states: the robot's pan/tilt picked out of all its joints, not moving
        state = msgs.pan_tilt_from_joint_state(joints[-1])
        assert (state.pan, state.tilt, state.moving) == (0.1, -0.05, False)
        # image_raw: the robot's picture, unchanged, with the camera's capture stamp
        array, encoding = msgs.image_from_msg(images[-1])
        assert encoding == "rgb8" and np.array_equal(array, robot.image)
        assert round(msgs.stamp_to_sec(images[-1].header.stamp), 6) in robot.image_stamps
        d = msgs.diagnostics_from_msg(diags[-1])["saccade/camera_driver: camera"]
        assert d["driver"] == "locobot" and d["robot_state"] == "ok", d
        assert d["command_interface"] == "ros2_control"

        assert probe.wait_for_subscribers(cmd_pub, timeout=10.0)
        cmd_pub.publish(_cmd(0.5, 2.0))  # tilt beyond the URDF's 1.309: clamped
        assert probe.spin_until(lambda: len(robot.commands) >= 1, 10.0), node.output()
        assert robot.commands[0] == pytest.approx([0.5, 1.309])
        n = len(joints)
        assert probe.spin_until(
            lambda: any(msgs.pan_tilt_from_joint_state(m).moving for m in joints[n:]), 5.0
        )
        assert probe.spin_until(lambda: _settled_at(joints[-1], 0.5), 5.0)
        assert "locobot bridge" in node.output()
        assert node.stop() == 0, node.output()


def test_in_process_the_bridge_lives_in_the_drivers_context_and_namespace(probe, domain_id):
    """As in the orchestrator's --single-process mode: camera_driver on a shared executor.

    The helper node must use camera_driver's own context (here not the default one, which
    this process never initialises) and namespace, and its data must reach camera_driver.
    """
    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.parameter import Parameter

    from saccade_ros.cameras.locobot import LOCOBOT_LIMITS
    from saccade_ros.nodes.camera_driver import CameraDriverNode

    robot = FakeLocobot(probe)
    joints = probe.subscribe("/agent/joint_states", JointState, qos.STATE_QOS)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    executor = MultiThreadedExecutor(num_threads=2, context=ctx)
    node = None
    try:
        node = CameraDriverNode(
            context=ctx,
            namespace="/agent",
            parameter_overrides=[
                Parameter("driver", value="locobot"),
                Parameter("locobot.command_interface", value="ros2_control"),
            ],
        )
        executor.add_node(node)
        bridge = node.camera
        assert bridge.node.context is ctx and bridge.node.get_namespace() == "/agent"
        # the driver's defaults for the common parameters: URDF limits, the TF frame
        assert bridge.limits == LOCOBOT_LIMITS
        assert node.get_parameter("frame_id").value == "locobot/camera_color_optical_frame"

        def robot_pan_seen() -> bool:
            executor.spin_once(timeout_sec=0.02)
            return any(msgs.pan_tilt_from_joint_state(m).pan == robot.pan for m in joints)

        assert probe.spin_until(robot_pan_seen, 15.0)
    finally:
        if node is not None:
            node.destroy_node()  # closes the bridge: its thread and helper node
        executor.shutdown(timeout_sec=2.0)
        rclpy.try_shutdown(context=ctx)
    assert not bridge._thread.is_alive()
