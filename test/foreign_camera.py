"""A stand-in for someone else's pan/tilt camera driver, for the tests of ``saccade-agent
--nodes yolo_detector,aif_planner`` against an existing graph.

It shares nothing with ``camera_driver`` but the simulated world it films (so that there is
a person to detect): its own absolute topic names, its own joint names and its own QoS.

- ``/my_cam/image_raw`` (sensor_msgs/Image, bgr8, 320x240, best effort, depth 1): the
  simulated room at the head's current pose, 15 Hz (a frame fits Fast DDS's default
  shared-memory segment, so none is lost to UDP fragments);
- ``/my_robot/joint_states`` (sensor_msgs/JointState, 30 Hz): ``gripper`` (an unrelated
  joint that never moves), ``head_tilt`` and ``head_pan``, in that order;
- ``/my_robot/head_cmd`` (trajectory_msgs/JointTrajectory): absolute targets naming
  ``head_pan`` and ``head_tilt``; anything else is counted as refused.

Run ``python test/foreign_camera.py --duration 60``; it stops on SIGINT/SIGTERM or after
``--duration`` s (always bounded) and prints ``foreign camera: N commands ...`` on exit.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from saccade_ros.cameras.sim import PinholeModel, SimCameraConfig, SimPanTiltCamera

IMAGE_TOPIC = "/my_cam/image_raw"
JOINT_TOPIC = "/my_robot/joint_states"
COMMAND_TOPIC = "/my_robot/head_cmd"
PAN, TILT, OTHER = "head_pan", "head_tilt", "gripper"


def _header(t: float, frame_id: str) -> Header:
    header = Header(frame_id=frame_id)
    header.stamp.sec = math.floor(t)
    header.stamp.nanosec = min(round((t - math.floor(t)) * 1e9), 999_999_999)
    return header


class ForeignCamera(Node):
    """The driver: frames and joint states on timers, commands moving the simulated head."""

    def __init__(self, scenario: str) -> None:
        super().__init__("my_head_driver")
        config = SimCameraConfig(camera=PinholeModel(width=320, height=240))
        self.camera = SimPanTiltCamera.from_scenario(scenario, config)
        self.commands = 0
        self.refused = 0
        self.frames = 0
        self.last_target: tuple[float, float] | None = None
        best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.image_pub = self.create_publisher(Image, IMAGE_TOPIC, best_effort)
        self.joint_pub = self.create_publisher(JointState, JOINT_TOPIC, 10)
        self.create_subscription(JointTrajectory, COMMAND_TOPIC, self._on_command, 10)
        self.create_timer(1.0 / 30.0, self._publish_joints)
        self.create_timer(1.0 / 60.0, self._publish_frame)

    def _publish_joints(self) -> None:
        s = self.camera.read_state(time.time())
        msg = JointState(header=_header(s.stamp, "my_robot_base"))
        msg.name = [OTHER, TILT, PAN]
        msg.position = [0.5, s.tilt, s.pan]
        msg.velocity = [0.0, s.tilt_velocity, s.pan_velocity]
        self.joint_pub.publish(msg)

    def _publish_frame(self) -> None:
        frame = self.camera.read_frame(time.time())
        if frame is None:
            return
        h, w = frame.image.shape[:2]
        msg = Image(header=_header(frame.stamp, "my_cam_optical"), height=h, width=w)
        msg.encoding, msg.is_bigendian, msg.step = "bgr8", 0, w * 3
        msg.data = frame.image.tobytes()
        self.image_pub.publish(msg)
        self.frames += 1

    def _on_command(self, msg: JointTrajectory) -> None:
        names = list(msg.joint_names)
        if sorted(names) != sorted([PAN, TILT]) or not msg.points:
            self.refused += 1
            self.get_logger().warning(f"refusing a command for joints {names}")
            return
        positions = msg.points[-1].positions
        target = (float(positions[names.index(PAN)]), float(positions[names.index(TILT)]))
        self.camera.command(*target, time.time())
        self.commands += 1
        if target != self.last_target:
            self.get_logger().info(f"target {PAN}={target[0]:+.3f} {TILT}={target[1]:+.3f}")
        self.last_target = target


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=120.0, help="stop after this many s")
    p.add_argument("--scenario", default="one_person", help="the simulated world it films")
    args = p.parse_args(argv)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = ForeignCamera(args.scenario)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print("foreign camera: publishing", IMAGE_TOPIC, JOINT_TOPIC, flush=True)
    deadline = time.monotonic() + args.duration
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        print(
            f"foreign camera: {node.commands} commands, {node.refused} refused, "
            f"{node.frames} frames",
            flush=True,
        )
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
