"""The LoCoBot driver of camera_driver (``driver: locobot``): the ROS side of the WX250s pan/tilt.

Registered in ``saccade_ros.cameras.registry`` under ``locobot``; only ``camera_driver``
uses it. ``make_camera(params, context, namespace)`` builds a :class:`LocobotBridge`: a small
helper node (``locobot_bridge``, in camera_driver's context and namespace, spun by its own
executor thread, so it works the same beside a standalone camera_driver and inside the
orchestrator's ``--single-process`` executor) that

- subscribes the RealSense colour image (``locobot.image_topic``, default
  ``/locobot/camera/color/image_raw``) and ``/locobot/joint_states`` (all robot joints,
  filtered to ``pan``/``tilt``), and
- publishes pan/tilt targets either as ``interbotix_xs_msgs/JointGroupCommand``
  ``{name: camera, cmd: [pan, tilt]}`` on ``/locobot/commands/joint_group`` (real robot,
  ``locobot.command_interface: interbotix``) or as ``std_msgs/Float64MultiArray``
  ``[pan, tilt]`` on ``/locobot/camera_controller/commands`` (Gazebo / ros2_control).

``interbotix_xs_msgs`` exists only in the Interbotix workspace on the robot, so it is
imported when the driver starts, with a clear error if it is missing. All logic lives in
:mod:`saccade_ros.cameras.locobot`; this module only converts messages.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray

from saccade_ros.cameras.base import Frame, JointLimits, PanTiltState
from saccade_ros.cameras.locobot import (
    COMMAND_INTERFACES,
    INTERBOTIX,
    LOCOBOT_LIMITS,
    ArrayCommand,
    Command,
    GroupCommand,
    LocobotCamera,
    LocobotConfig,
    locobot_config_from_params,
)
from saccade_ros.params_spec import ParamSpec
from saccade_ros.ros import msgs, qos

_D = LocobotConfig()

#: Registry contract: ``make_camera`` receives camera_driver's rclpy context and namespace.
USES_ROS = True

#: camera_driver's common parameters with LoCoBot defaults (registry ``COMMON_DEFAULTS``):
#: the URDF limits, the RealSense D435 colour stream and its TF frame. The robot's own
#: robot_state_publisher already publishes the head's TF, so camera_driver does not.
COMMON_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "frame_id": "locobot/camera_color_optical_frame",
        "frame_rate": 30.0,
        "hfov": 1.2043,
        "vfov": 0.7330,
        "pan_min": LOCOBOT_LIMITS.pan_min,
        "pan_max": LOCOBOT_LIMITS.pan_max,
        "tilt_min": LOCOBOT_LIMITS.tilt_min,
        "tilt_max": LOCOBOT_LIMITS.tilt_max,
        "publish_ground_truth": False,
        "publish_tf": False,
    }
)

#: The driver's own parameters, declared by camera_driver as ``locobot.<name>``.
PARAMETERS = (
    ParamSpec(
        "image_topic",
        _D.image_topic,
        "RealSense colour topic (realsense-ros 4.x: /locobot/camera/camera/color/image_raw)",
    ),
    ParamSpec("joint_states_topic", _D.joint_states_topic, "robot joint states"),
    ParamSpec(
        "command_interface",
        _D.command_interface,
        "interbotix (real robot, JointGroupCommand) or ros2_control (Gazebo, Float64MultiArray)",
        choices=COMMAND_INTERFACES,
    ),
    ParamSpec("group_command_topic", _D.group_command_topic, "Interbotix joint-group topic"),
    ParamSpec("group_name", _D.group_name, "Interbotix joint group of the pan/tilt"),
    ParamSpec(
        "controller_command_topic",
        _D.controller_command_topic,
        "ros2_control JointGroupPositionController command topic",
    ),
    ParamSpec("pan_joint", _D.pan_joint, "pan joint name in joint_states"),
    ParamSpec("tilt_joint", _D.tilt_joint, "tilt joint name in joint_states"),
    ParamSpec(
        "position_tolerance", _D.position_tolerance, "rad, 'moving' while farther from the target"
    ),
    ParamSpec(
        "velocity_threshold", _D.velocity_threshold, "rad/s, 'moving' while a joint is faster"
    ),
    ParamSpec("move_timeout", _D.move_timeout, "s, give up waiting for a target after"),
    ParamSpec("state_timeout", _D.state_timeout, "s without joint states = stale"),
    ParamSpec("use_header_stamp", _D.use_header_stamp, "stamp frames with the image header time"),
    ParamSpec(
        "image_reliability",
        "best_effort",
        "colour image subscription QoS reliability",
        choices=tuple(qos.RELIABILITY),
    ),
)

#: Sensor-style QoS for robot topics: best effort matches reliable and best-effort publishers.
_SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT
)


def load_group_command_type() -> type:
    """Import ``interbotix_xs_msgs.msg.JointGroupCommand`` (only on the robot).

    Raises
    ------
    ValueError
        When the package is missing, saying how to fix it.
    """
    try:
        return importlib.import_module("interbotix_xs_msgs.msg").JointGroupCommand
    except (ImportError, AttributeError) as exc:
        raise ValueError(
            "locobot.command_interface is 'interbotix' but interbotix_xs_msgs is not "
            f"importable ({exc}). On the robot, source the Interbotix workspace first "
            "(source ~/interbotix_ws/install/setup.bash) so that ROS finds it; in the Gazebo "
            "simulation set locobot.command_interface: ros2_control"
        ) from exc


def command_to_message(cmd: Command, group_type: type | None) -> Any:
    """Turn a plain command into its ROS message (``group_type`` for the Interbotix one)."""
    if isinstance(cmd, GroupCommand):
        if group_type is None:
            raise ValueError("no JointGroupCommand type loaded")
        msg = group_type()
        msg.name = cmd.name
        msg.cmd = [float(cmd.cmd[0]), float(cmd.cmd[1])]
        return msg
    if isinstance(cmd, ArrayCommand):
        return Float64MultiArray(data=[float(cmd.data[0]), float(cmd.data[1])])
    raise TypeError(f"unknown command {cmd!r}")


def frame_from_image(msg: Image, stamp: float) -> Frame:
    """Convert a colour image to a ``Frame`` (rgb8/bgr8/mono8 pass through; others converted).

    Raises ``msgs.MessageError`` for an unsupported or malformed image.
    """
    image, encoding = msgs.image_from_msg(msg)
    if encoding in ("rgb8", "bgr8", "mono8"):
        return Frame(image=image, stamp=stamp, encoding=encoding)
    if encoding in ("rgba8", "bgra8"):
        return Frame(image=image[:, :, :3], stamp=stamp, encoding=encoding[:3] + "8")
    if encoding == "8UC1":
        return Frame(image=image, stamp=stamp, encoding="mono8")
    if encoding == "8UC3":
        return Frame(image=image, stamp=stamp, encoding="bgr8")
    import cv2

    code = cv2.COLOR_YUV2BGR_UYVY if encoding in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUYV
    return Frame(image=cv2.cvtColor(image, code), stamp=stamp, encoding="bgr8")


def _create_publisher(node: Any, msg_type: type, topic: str, qos_profile: Any) -> Any:
    """``node.create_publisher`` (a seam: tests replace it for a stand-in message class)."""
    return node.create_publisher(msg_type, topic, qos_profile)


class LocobotBridge:
    """ROS I/O for :class:`LocobotCamera`; a ``PanTiltCamera`` for camera_driver.

    Parameters
    ----------
    config : LocobotConfig
    image_reliability : str
        QoS reliability of the colour image subscription.
    context : rclpy.context.Context, optional
        The context to live in (camera_driver passes its own; None = the default context).
    namespace : str
        Namespace of the helper node (camera_driver passes its own).
    group_command_type : type, optional
        The JointGroupCommand class; default imported from ``interbotix_xs_msgs`` when
        ``command_interface`` is ``interbotix``.
    """

    def __init__(
        self,
        config: LocobotConfig,
        image_reliability: str = "best_effort",
        context: Any = None,
        group_command_type: type | None = None,
        namespace: str = "/saccade",
    ) -> None:
        if not rclpy.ok(context=context):
            raise ValueError(
                "the locobot driver runs inside camera_driver: rclpy must be initialised"
            )
        self.config = config
        group_type = None
        if config.command_interface == INTERBOTIX:
            group_type = group_command_type or load_group_command_type()
        self._group_type = group_type
        self.camera = LocobotCamera(config, send=self._send)
        self.limits: JointLimits = self.camera.limits
        self.node = rclpy.create_node("locobot_bridge", namespace=namespace, context=context)
        if group_type is not None:
            self._pub = _create_publisher(
                self.node, group_type, config.group_command_topic, qos.COMMAND_QOS
            )
        else:
            self._pub = _create_publisher(
                self.node, Float64MultiArray, config.controller_command_topic, qos.COMMAND_QOS
            )
        self.node.create_subscription(
            Image, config.image_topic, self._on_image, qos.image_qos(image_reliability, 1)
        )
        self.node.create_subscription(
            JointState, config.joint_states_topic, self._on_joint_state, _SENSOR_QOS
        )
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="locobot-bridge", daemon=True)
        self._thread.start()
        self.node.get_logger().info(
            f"locobot bridge: images {config.image_topic}, joints {config.joint_states_topic}, "
            f"commands {config.command_interface} -> "
            f"{config.group_command_topic if group_type else config.controller_command_topic}"
        )

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except (ExternalShutdownException, KeyboardInterrupt):
            pass

    def _now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    # -- callbacks: convert, hand to the core -------------------------------------------
    def _on_image(self, msg: Image) -> None:
        stamp = msgs.stamp_to_sec(msg.header.stamp) if self.config.use_header_stamp else 0.0
        if stamp <= 0.0:
            stamp = self._now()  # unstamped images: arrival time
        try:
            frame = frame_from_image(msg, stamp)
        except msgs.MessageError as exc:
            self.node.get_logger().warning(
                f"ignoring image on {self.config.image_topic}: {exc}", throttle_duration_sec=2.0
            )
            return
        self.camera.on_frame(frame)

    def _on_joint_state(self, msg: JointState) -> None:
        stamp = msgs.stamp_to_sec(msg.header.stamp)
        if stamp <= 0.0:
            stamp = self._now()
        try:
            self.camera.on_joint_state(msg.name, msg.position, msg.velocity, stamp)
        except ValueError as exc:
            self.node.get_logger().warning(
                f"ignoring {self.config.joint_states_topic}: {exc}", throttle_duration_sec=2.0
            )

    def _send(self, cmd: Command) -> None:
        self._pub.publish(command_to_message(cmd, self._group_type))

    # -- PanTiltCamera -------------------------------------------------------------------
    def read_frame(self, now: float) -> Frame | None:
        """Newest colour image not returned yet."""
        return self.camera.read_frame(now)

    def read_state(self, now: float) -> PanTiltState:
        """Measured pan/tilt from the robot's joint states."""
        return self.camera.read_state(now)

    def command(self, pan: float, tilt: float, now: float) -> None:
        """Send an absolute target to the robot (clamped into the URDF limits)."""
        self.camera.command(pan, tilt, now)

    def diagnostics(self, now: float) -> dict[str, Any]:
        """Core health plus ``_level``/``_message`` for camera_driver's diagnostics."""
        fields = self.camera.diagnostics(now)
        ok = fields["robot_state"] == "ok"
        fields["_level"] = 0 if ok else 1
        fields["_message"] = fields["robot_problem"] or ("" if ok else fields["robot_state"])
        return fields

    def close(self) -> None:
        """Stop the executor thread and destroy the helper node."""
        self._executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=3.0)
        self.node.destroy_node()


def make_camera(
    params: Mapping[str, Any], context: Any = None, namespace: str = "/saccade"
) -> LocobotBridge:
    """Build the LoCoBot driver from camera_driver parameters (registry contract).

    ``context`` and ``namespace`` are camera_driver's (``USES_ROS``), so the helper node runs
    in the same rclpy context: a test's own context or the orchestrator's single process.

    The common ``pan_min`` .. ``tilt_max`` parameters narrow the URDF limits; values beyond
    the URDF are refused with a ``ValueError`` naming them.
    """
    values = {k.split(".", 1)[1]: v for k, v in params.items() if k.startswith("locobot.")}
    for name in ("pan_min", "pan_max", "tilt_min", "tilt_max"):
        if name in params:
            values[name] = params[name]
    try:
        config = locobot_config_from_params(values)
    except ValueError as exc:
        text = str(exc)
        first = text.split(" ", 1)[0]
        if first in {p.name for p in PARAMETERS}:
            text = f"parameter locobot.{text}"
        raise ValueError(f"locobot driver: {text}") from None
    reliability = str(values.get("image_reliability", "best_effort"))
    if reliability not in qos.RELIABILITY:
        raise ValueError(
            f"parameter locobot.image_reliability must be one of {sorted(qos.RELIABILITY)}, "
            f"got {reliability!r}"
        )
    return LocobotBridge(
        config, image_reliability=reliability, context=context, namespace=namespace
    )
