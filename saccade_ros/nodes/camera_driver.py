"""The camera_driver node: frames and joint states from a pan/tilt device, pan/tilt commands to it.

Topics (relative names, default namespace ``/saccade``):

- publishes ``image_raw`` (sensor_msgs/Image, ``image_qos``; header.stamp = capture time,
  frame_id = ``frame_id``), with ``publish_compressed`` also ``image_raw/compressed``
  (sensor_msgs/CompressedImage, JPEG, same header, encoded only while someone subscribes),
  ``joint_states`` (sensor_msgs/JointState, joints ``pan``/``tilt``,
  positions + velocities, ``joint_state_rate``), ``camera_info`` (sensor_msgs/CameraInfo,
  the pinhole K of each frame from its size and ``hfov``/``vfov``, the frame's header),
  ``/diagnostics`` (1 Hz, status ``<ns>/camera_driver: camera``), with tf2_msgs installed
  and ``publish_tf`` ``/tf`` (the pan and tilt links, with each joint state) and
  ``/tf_static`` (the optical frame), and, for the sim driver only, ``sim/ground_truth``
  (std_msgs/String JSON, one per frame, for metrics only);
- subscribes ``pan_tilt_cmd`` (trajectory_msgs/JointTrajectory, absolute targets; clamped to
  the device limits; malformed commands are counted, warned about and ignored).

The device comes from ``saccade_ros.cameras.registry`` by the read-only ``driver`` parameter.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from saccade_ros.cameras import registry
from saccade_ros.cameras.sim import truth_document
from saccade_ros.kinematics import HeadFrames, joint_transforms, optical_transform
from saccade_ros.params_spec import ParamSpec
from saccade_ros.ros import msgs, qos
from saccade_ros.ros.params import add_live_update, declare_all
from saccade_ros.ros.pylog import forward_to_ros, stop_forwarding
from saccade_ros.ros.runner import run_node

try:  # optional: one apt package on a ROS install, not on PyPI
    from tf2_msgs import msg as tf2_msgs
except ImportError:  # pragma: no cover - depends on the install
    tf2_msgs = None

NODE_NAME = "camera_driver"
#: The Python logger of every driver module (RTSP reader, Tapo pan/tilt, ...).
DRIVER_LOGGER = "saccade_ros.cameras"

#: Every common parameter (read-only, as the device is opened at start-up, but the two rates:
#: a running node re-creates its timers, and a sim captures at the new rate). The defaults are
#: the sim's; a driver may change some (``COMMON_DEFAULTS``) and adds its own (``PARAMETERS``),
#: see ``saccade_ros.cameras.registry``; ``driver`` is declared first, as it selects them.
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "driver", "sim", "device driver: sim, tapo or locobot (saccade_ros.cameras.registry)"
    ),
    ParamSpec(
        "frame_id", "camera_optical_frame", "frame_id of image_raw (the camera optical frame)"
    ),
    ParamSpec(
        "frame_rate",
        15.0,
        "Hz, rate of image_raw (the sim captures at exactly this rate; a hardware camera's"
        " stream is polled at twice it)",
        range=(0.1, 240.0),
        read_only=False,
    ),
    ParamSpec(
        "joint_state_rate",
        30.0,
        "Hz, rate of joint_states",
        range=(20.0, 1000.0),
        read_only=False,
    ),
    ParamSpec(
        "image_reliability", "reliable", "image_raw QoS reliability", choices=tuple(qos.RELIABILITY)
    ),
    ParamSpec("image_depth", 1, "image_raw QoS history depth", range=(1, None)),
    ParamSpec(
        "publish_compressed",
        False,
        "also publish image_raw/compressed (JPEG, for a detector on another machine); encoded"
        " only while someone subscribes",
    ),
    ParamSpec("jpeg_quality", 80, "JPEG quality of image_raw/compressed", range=(1, 100)),
    ParamSpec("width", 640, "image width, px"),
    ParamSpec("height", 480, "image height, px"),
    ParamSpec("hfov", math.radians(60.0), "rad, horizontal field of view"),
    ParamSpec("vfov", math.radians(45.0), "rad, vertical field of view"),
    ParamSpec("pan_min", -math.pi / 2, "rad, lowest pan (pan positive = camera turns left)"),
    ParamSpec("pan_max", math.pi / 2, "rad, highest pan"),
    ParamSpec("tilt_min", -math.pi / 6, "rad, lowest tilt (tilt positive = camera points down)"),
    ParamSpec("tilt_max", math.pi / 6, "rad, highest tilt"),
    ParamSpec("pan_speed", math.radians(120.0), "rad/s, maximum pan speed"),
    ParamSpec("tilt_speed", math.radians(90.0), "rad/s, maximum tilt speed"),
    ParamSpec("latency", 0.05, "s, delay from a command to the start of the move"),
    ParamSpec("initial_pan", 0.0, "rad, start pan (clamped to the limits)"),
    ParamSpec("initial_tilt", 0.0, "rad, start tilt (clamped to the limits)"),
    ParamSpec("scenario", "one_person", "sim: scenario name (config/scenarios) or YAML path"),
    ParamSpec("seed", -1, "sim: world seed; -1 uses the scenario's seed"),
    ParamSpec("exposure", 0.02, "sim: s, shutter time; frames taken while moving blur over it"),
    ParamSpec("publish_ground_truth", True, "sim: publish sim/ground_truth (for metrics only)"),
    ParamSpec(
        "publish_tf",
        True,
        "publish the head's TF (base_frame -> pan_frame -> tilt_frame -> frame_id) on /tf and"
        " /tf_static when tf2_msgs is installed; false when robot_state_publisher or the robot"
        " does it",
    ),
    ParamSpec("base_frame", "pan_tilt_base", "TF: the fixed frame the pan joint turns in"),
    ParamSpec("pan_frame", "pan_link", "TF: the link the pan joint turns (child of base_frame)"),
    ParamSpec("tilt_frame", "tilt_link", "TF: the link the tilt joint turns (parent of frame_id)"),
)

_WARN_PERIOD = 2.0  # s, throttle of per-message warnings
DIAGNOSTIC_COMPONENT = "camera"  # status "<ns>/camera_driver: camera"


def _head_frames(values: Any) -> HeadFrames:
    """The TF frame ids from the parameters; checked only when ``publish_tf`` is on."""
    names = [str(values[k]) for k in ("base_frame", "pan_frame", "tilt_frame", "frame_id")]
    if not values["publish_tf"]:
        return HeadFrames()
    try:
        return HeadFrames(*names)
    except ValueError as exc:
        raise ValueError(f"parameters base_frame/pan_frame/tilt_frame/frame_id: {exc}") from exc


@dataclass(frozen=True)
class CameraDriverConfig:
    """The node's resolved settings; ``params`` is everything, as the driver receives it."""

    driver: str
    frame_id: str
    frame_rate: float
    joint_state_rate: float
    image_reliability: str
    image_depth: int
    publish_ground_truth: bool
    params: MappingProxyType
    publish_compressed: bool = False
    jpeg_quality: int = 80
    hfov: float = math.radians(60.0)
    vfov: float = math.radians(45.0)
    publish_tf: bool = True
    frames: HeadFrames = field(default_factory=HeadFrames)


class CameraDriverNode(Node):
    """Publishes a pan/tilt device's frames and joint states and forwards its commands.

    Parameters
    ----------
    node_name : str
    **kwargs
        Passed to ``rclpy.node.Node`` (``namespace`` defaults to ``/saccade``;
        ``parameter_overrides``, ``context``, ...).

    Raises
    ------
    ValueError
        At start-up, for an invalid parameter (named in the message) or driver.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/saccade")
        super().__init__(node_name, **kwargs)
        self.config = self._declare_parameters()
        cfg = self.config
        # the drivers' own log lines (RTSP, pan/tilt) through this node's logger and /rosout
        self._log_bridge = forward_to_ros(DRIVER_LOGGER, self.get_logger())
        try:
            self.camera = registry.make_camera(
                cfg.driver, cfg.params, context=self.context, namespace=self.get_namespace()
            )
        except BaseException:
            stop_forwarding(DRIVER_LOGGER, self._log_bridge)
            raise
        self._truth = (
            getattr(self.camera, "ground_truth", None) if cfg.publish_ground_truth else None
        )
        self._scene_time = getattr(self.camera, "scene_time", None)
        self._image_pub = self.create_publisher(
            Image, "image_raw", qos.image_qos(cfg.image_reliability, cfg.image_depth)
        )
        self._compressed_pub = None
        self._encode_jpeg = None
        if cfg.publish_compressed:
            from saccade_ros.compressed_image import encode_jpeg  # OpenCV: only when asked for

            self._encode_jpeg = encode_jpeg
            self._compressed_pub = self.create_publisher(
                CompressedImage,
                "image_raw/compressed",
                qos.image_qos(cfg.image_reliability, cfg.image_depth),
            )
        self._compressed_frames = 0
        # camera_info beside image_raw, same header and QoS (image_transport's pairing)
        self._info_pub = self.create_publisher(
            CameraInfo, "camera_info", qos.image_qos(cfg.image_reliability, cfg.image_depth)
        )
        self._joint_pub = self.create_publisher(JointState, "joint_states", qos.STATE_QOS)
        self._tf_pub = None
        self.tf_state = self._start_tf()
        self._diag_pub = self.create_publisher(
            DiagnosticArray, msgs.DIAGNOSTICS_TOPIC, qos.DIAGNOSTICS_QOS
        )
        self._diag_name = msgs.diagnostic_status_name(
            self.get_namespace(), self.get_name(), DIAGNOSTIC_COMPONENT
        )
        host = str(cfg.params.get(f"{cfg.driver}.host", "")).strip()
        self._hardware_id = f"{cfg.driver} {host}" if host else cfg.driver
        self._truth_pub = (
            self.create_publisher(String, "sim/ground_truth", qos.STATE_QOS)
            if callable(self._truth)
            else None
        )
        self.create_subscription(JointTrajectory, "pan_tilt_cmd", self._on_command, qos.COMMAND_QOS)
        self._commands = 0
        self._rejected = 0
        self._frames: deque[float] = deque(maxlen=512)  # wall times of published frames
        self._last_error = ""
        self._last_state = None
        # poll the device at twice the frame rate: a frame waits at most half a period
        self._frame_timer = self.create_timer(0.5 / cfg.frame_rate, self._on_frame_timer)
        self._joint_timer = self.create_timer(1.0 / cfg.joint_state_rate, self._on_joint_timer)
        self.create_timer(1.0, self._on_diagnostics_timer)
        lim = self.camera.limits
        shown = {k: v for k, v in cfg.params.items() if "password" not in k.lower()}
        self.get_logger().info(
            f"camera_driver: driver={cfg.driver} limits pan [{lim.pan_min:.3f}, {lim.pan_max:.3f}]"
            f" tilt [{lim.tilt_min:.3f}, {lim.tilt_max:.3f}] rad;"
            f" ground truth {'on' if self._truth_pub else 'off'}; parameters {shown}"
        )
        add_live_update(self, self._specs, self._retune)

    # -- parameters ------------------------------------------------------------------------

    def _declare_parameters(self) -> CameraDriverConfig:
        driver = declare_all(self, PARAMETERS[:1])["driver"]
        # the common parameters with the driver's defaults (a Tapo's range, speeds, ...), then
        # the driver's own as <driver>.<name>; raises for an unknown driver
        self._specs = (PARAMETERS[0], *registry.node_parameters(driver, PARAMETERS[1:]))
        values = {"driver": driver, **declare_all(self, self._specs[1:])}
        return CameraDriverConfig(
            driver=driver,
            frame_id=str(values["frame_id"]),
            frame_rate=float(values["frame_rate"]),
            joint_state_rate=float(values["joint_state_rate"]),
            image_reliability=str(values["image_reliability"]),
            image_depth=int(values["image_depth"]),
            publish_ground_truth=bool(values["publish_ground_truth"]),
            hfov=float(values["hfov"]),
            vfov=float(values["vfov"]),
            publish_tf=bool(values["publish_tf"]),
            frames=_head_frames(values),
            params=MappingProxyType(values),
            publish_compressed=bool(values["publish_compressed"]),
            jpeg_quality=int(values["jpeg_quality"]),
        )

    def _retune(self, changes: dict[str, Any]):
        """``add_live_update``'s apply: the config with the new rates, and the swap that
        re-creates the changed timers (the sim also captures at the new frame rate)."""
        old = self.config
        values = {**old.params, **changes}
        new = replace(
            old,
            frame_rate=float(values["frame_rate"]),
            joint_state_rate=float(values["joint_state_rate"]),
            params=MappingProxyType(values),
        )

        def swap() -> None:
            self.config = new
            if new.frame_rate != old.frame_rate:
                set_frame_rate = getattr(self.camera, "set_frame_rate", None)
                if callable(set_frame_rate):
                    set_frame_rate(new.frame_rate)
                self.destroy_timer(self._frame_timer)
                self._frame_timer = self.create_timer(0.5 / new.frame_rate, self._on_frame_timer)
            if new.joint_state_rate != old.joint_state_rate:
                self.destroy_timer(self._joint_timer)
                self._joint_timer = self.create_timer(
                    1.0 / new.joint_state_rate, self._on_joint_timer
                )

        return swap

    # -- callbacks -------------------------------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_frame_timer(self) -> None:
        now = self._now()
        try:
            frame = self.camera.read_frame(now)
        except Exception as exc:  # a device error must never kill the node
            self._last_error = f"read_frame failed: {exc}"
            self.get_logger().error(self._last_error, throttle_duration_sec=_WARN_PERIOD)
            return
        if frame is None:
            return
        header = msgs.make_header(frame.stamp, self.config.frame_id)
        try:
            image_msg = msgs.image_to_msg(frame.image, frame.encoding, header)
        except msgs.MessageError as exc:
            self._last_error = f"driver produced a bad frame: {exc}"
            self.get_logger().error(self._last_error, throttle_duration_sec=_WARN_PERIOD)
            return
        self._image_pub.publish(image_msg)
        self._publish_camera_info(image_msg)
        self._frames.append(time.monotonic())
        self._last_error = ""
        pub = self._compressed_pub
        if pub is not None and pub.get_subscription_count() > 0:
            self._publish_compressed(frame.image, frame.encoding, header)
        if self._truth_pub is not None:
            self._publish_truth(frame.stamp)

    def _publish_compressed(self, image, encoding: str, header) -> None:
        try:
            data, fmt = self._encode_jpeg(image, encoding, self.config.jpeg_quality)
        except ValueError as exc:  # ImageError: a frame OpenCV cannot encode
            self._last_error = f"JPEG encoding failed: {exc}"
            self.get_logger().error(self._last_error, throttle_duration_sec=_WARN_PERIOD)
            return
        self._compressed_pub.publish(CompressedImage(header=header, format=fmt, data=data))
        self._compressed_frames += 1

    def _publish_camera_info(self, image_msg: Image) -> None:
        """The pinhole CameraInfo of this frame (its size, hfov/vfov), with its header."""
        cfg = self.config
        try:
            info = msgs.camera_info_to_msg(
                image_msg.width, image_msg.height, cfg.hfov, cfg.vfov, image_msg.header
            )
        except ValueError as exc:  # hfov/vfov outside (0, pi): no CameraInfo, frames go on
            self.get_logger().error(
                f"no camera_info: {exc} (parameters hfov/vfov)", throttle_duration_sec=10.0
            )
            return
        self._info_pub.publish(info)

    def _start_tf(self) -> str:
        """Publishers for /tf (the joints, with each joint state) and /tf_static (the optical
        frame, once, latched); returns the state diagnostics report as ``tf``."""
        if not self.config.publish_tf:
            return "off (publish_tf false)"
        if tf2_msgs is None:
            self.get_logger().info(
                "no TF published: tf2_msgs is not installed (apt install ros-jazzy-tf2-msgs)"
            )
            return "off (tf2_msgs not installed)"
        frames = self.config.frames
        self._tf_pub = self.create_publisher(tf2_msgs.TFMessage, "/tf", qos.TF_QOS)
        self._tf_static_pub = self.create_publisher(
            tf2_msgs.TFMessage, "/tf_static", qos.TF_STATIC_QOS
        )
        self._tf_static_pub.publish(
            msgs.transforms_to_msg([optical_transform(frames)], self._now(), tf2_msgs)
        )
        return f"{frames.base} -> {frames.pan} -> {frames.tilt} -> {frames.optical}"

    def _publish_truth(self, stamp: float) -> None:
        try:
            state = self.camera.read_state(stamp)
            scene_t = self._scene_time(stamp) if self._scene_time is not None else None
            doc = truth_document(stamp, state.pan, state.tilt, self._truth(stamp), scene_t)
        except Exception as exc:  # metrics only: never let it stop the frames
            self.get_logger().error(
                f"ground truth failed: {exc}", throttle_duration_sec=_WARN_PERIOD
            )
            return
        self._truth_pub.publish(String(data=json.dumps(doc)))

    def _on_joint_timer(self) -> None:
        try:
            state = self.camera.read_state(self._now())
        except Exception as exc:
            self._last_error = f"read_state failed: {exc}"
            self.get_logger().error(self._last_error, throttle_duration_sec=_WARN_PERIOD)
            return
        self._last_state = state
        self._joint_pub.publish(msgs.joint_state_to_msg(state))
        if self._tf_pub is not None:
            moving = joint_transforms(state.pan, state.tilt, self.config.frames)
            self._tf_pub.publish(msgs.transforms_to_msg(moving, state.stamp, tf2_msgs))

    def _on_command(self, msg: JointTrajectory) -> None:
        try:
            pan, tilt = msgs.pan_tilt_from_cmd(msg)
        except msgs.MessageError as exc:
            self._rejected += 1
            self.get_logger().warning(
                f"ignoring pan_tilt_cmd: {exc}", throttle_duration_sec=_WARN_PERIOD
            )
            return
        lim = self.camera.limits
        cpan, ctilt = lim.clamp(pan, tilt)
        if (cpan, ctilt) != (pan, tilt):
            self.get_logger().warning(
                f"pan_tilt_cmd ({pan:.3f}, {tilt:.3f}) rad is outside the limits pan"
                f" [{lim.pan_min:.3f}, {lim.pan_max:.3f}] tilt [{lim.tilt_min:.3f},"
                f" {lim.tilt_max:.3f}]; clamped to ({cpan:.3f}, {ctilt:.3f})",
                throttle_duration_sec=_WARN_PERIOD,
            )
        try:
            self.camera.command(cpan, ctilt, self._now())
        except Exception as exc:
            self._rejected += 1
            self._last_error = f"command failed: {exc}"
            self.get_logger().error(self._last_error, throttle_duration_sec=_WARN_PERIOD)
            return
        self._commands += 1

    def frame_rate_hz(self) -> float:
        """Published frames per second over the last two seconds."""
        now = time.monotonic()
        recent = [t for t in self._frames if now - t <= 2.0]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)

    def _on_diagnostics_timer(self) -> None:
        rate = self.frame_rate_hz()
        s = self._last_state
        if self._last_error:
            level, state = 2, "error"
            message = self._last_error
        elif rate <= 0.0:
            level, state, message = 1, "no frames", "no frames from the device in the last 2 s"
        else:
            level, state, message = 0, "streaming", f"{rate:.1f} frames/s"
        values = {
            "driver": self.config.driver,
            "state": state,
            "pan": float(s.pan) if s else math.nan,
            "tilt": float(s.tilt) if s else math.nan,
            "moving": bool(s.moving) if s else False,
            "frame_rate_hz": float(rate),
            "commands": self._commands,
            "rejected_commands": self._rejected,
            "tf": self.tf_state,
            "compressed_frames": self._compressed_frames,
        }
        level, message = self._merge_device_diagnostics(values, level, message)
        self._diag_pub.publish(
            msgs.diagnostics_to_msg(
                self._now(), [(self._diag_name, level, message, values)], self._hardware_id
            )
        )

    def _merge_device_diagnostics(
        self, values: dict[str, Any], level: int, message: str
    ) -> tuple[int, str]:
        """Add a hardware driver's optional ``diagnostics(now) -> dict`` (tapo, locobot).

        Its ``_level``/``_message`` raise the status when worse; its other keys are added
        without replacing the node's own.
        """
        device = getattr(self.camera, "diagnostics", None)
        if not callable(device):
            return level, message
        try:
            extra = dict(device(self._now()))
        except Exception as exc:  # a device error must never kill the node
            extra = {"_level": 1, "_message": f"device diagnostics failed: {exc}"}
        dlevel, dmessage = int(extra.pop("_level", 0)), str(extra.pop("_message", ""))
        for key, value in extra.items():
            values.setdefault(key, value)
        if dlevel > level:
            return dlevel, dmessage
        return level, message

    def destroy_node(self) -> None:
        """Release the device, then the node."""
        try:
            self.camera.close()
        finally:
            stop_forwarding(DRIVER_LOGGER, self._log_bridge)
            super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the node until Ctrl-C; exits 2 when the configuration is invalid (as every node),
    3 when the device does not answer at start-up (``OSError``, the driver contract)."""
    sys.exit(
        run_node(CameraDriverNode, NODE_NAME, args, (ValueError, ParameterException), (OSError,))
    )


if __name__ == "__main__":
    main()
