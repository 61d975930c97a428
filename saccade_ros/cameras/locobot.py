"""LoCoBot WX250s pan/tilt camera, ROS-free: joint filtering, URDF limits, commands as plain data.

The robot side is the Interbotix stack: the RealSense colour image, ``/locobot/joint_states``
carrying every joint of the robot (wheels, arm, gripper, ``pan``, ``tilt``), and one of two
command interfaces:

- ``interbotix`` (the real robot, ``xs_sdk``): ``interbotix_xs_msgs/JointGroupCommand``
  ``{name: camera, cmd: [pan, tilt]}`` on ``/locobot/commands/joint_group``;
- ``ros2_control`` (the Gazebo / ros2_control simulation): a ``JointGroupPositionController``
  taking ``std_msgs/Float64MultiArray`` ``data: [pan, tilt]`` on
  ``/locobot/camera_controller/commands``.

This module holds everything that needs no ROS: :class:`LocobotCamera` is a
``PanTiltCamera`` fed by the bridge (``saccade_ros/ros/locobot_bridge.py``) with images and
joint samples, and emitting commands through a callback as :class:`GroupCommand` /
:class:`ArrayCommand` values that the bridge turns into messages.

Conventions: the Interbotix pan/tilt URDF already matches DESIGN.md (pan about +z, positive
= counter-clockwise seen from above; tilt positive = camera pointing down), so angles pass
through unchanged. Limits from the URDF: pan ±pi/2, tilt -pi/2..1.309 rad.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from saccade_ros.cameras.base import Frame, JointLimits, PanTiltState

#: Joint limits of the WX250s LoCoBot pan/tilt (interbotix_xslocobot_descriptions URDF).
LOCOBOT_LIMITS = JointLimits(
    pan_min=-math.pi / 2, pan_max=math.pi / 2, tilt_min=-math.pi / 2, tilt_max=1.309
)

INTERBOTIX = "interbotix"
ROS2_CONTROL = "ros2_control"
COMMAND_INTERFACES = (INTERBOTIX, ROS2_CONTROL)


@dataclass(frozen=True)
class LocobotConfig:
    """Settings of the LoCoBot pan/tilt driver.

    Attributes
    ----------
    image_topic : str
        RealSense colour image. realsense-ros 4.x names it
        ``/locobot/camera/camera/color/image_raw`` (the camera name doubled).
    joint_states_topic : str
        The robot's joint states (all joints; filtered to ``pan_joint``/``tilt_joint``).
    command_interface : str
        ``interbotix`` (real robot) or ``ros2_control`` (Gazebo simulation).
    group_command_topic, group_name : str
        Interbotix joint-group command topic and group (``camera``).
    controller_command_topic : str
        ros2_control ``JointGroupPositionController`` command topic.
    pan_joint, tilt_joint : str
        Joint names in ``joint_states`` (``pan``, ``tilt`` on the WX250s LoCoBot).
    limits : JointLimits
        Command limits; default the URDF limits. Narrower is fine, wider is refused.
    position_tolerance : float
        rad; the camera counts as moving while it is farther than this from its target.
    velocity_threshold : float
        rad/s; or while a joint turns faster than this.
    move_timeout : float
        s after a command after which a target that is still not reached stops counting
        as a move (the arm or a collision may block it); the driver reports it.
    state_timeout : float
        s without a joint sample after which the state is reported stale.
    use_header_stamp : bool
        Stamp frames with the image header (capture time, default) rather than arrival.
    """

    image_topic: str = "/locobot/camera/color/image_raw"
    joint_states_topic: str = "/locobot/joint_states"
    command_interface: str = INTERBOTIX
    group_command_topic: str = "/locobot/commands/joint_group"
    group_name: str = "camera"
    controller_command_topic: str = "/locobot/camera_controller/commands"
    pan_joint: str = "pan"
    tilt_joint: str = "tilt"
    limits: JointLimits = LOCOBOT_LIMITS
    position_tolerance: float = 0.02
    velocity_threshold: float = 0.02
    move_timeout: float = 5.0
    state_timeout: float = 1.0
    use_header_stamp: bool = True

    def __post_init__(self) -> None:
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(
                f"command_interface must be one of {COMMAND_INTERFACES}, got "
                f"{self.command_interface!r} (interbotix = real robot, ros2_control = Gazebo)"
            )
        for name in (
            "image_topic",
            "joint_states_topic",
            "group_command_topic",
            "controller_command_topic",
            "group_name",
            "pan_joint",
            "tilt_joint",
        ):
            if not getattr(self, name):
                raise ValueError(f"{name} must not be empty")
        if self.pan_joint == self.tilt_joint:
            raise ValueError(f"pan_joint and tilt_joint must differ, both are {self.pan_joint!r}")
        u = LOCOBOT_LIMITS
        lim = self.limits
        tol = 1e-3  # rad: "1.5708" in a YAML file means the URDF's pi/2
        if (
            lim.pan_min < u.pan_min - tol
            or lim.pan_max > u.pan_max + tol
            or lim.tilt_min < u.tilt_min - tol
            or lim.tilt_max > u.tilt_max + tol
        ):
            raise ValueError(
                f"limits {lim} exceed the WX250s URDF limits (pan ±{u.pan_max:.4f}, tilt "
                f"{u.tilt_min:.4f}..{u.tilt_max:.4f} rad); narrow pan_min/pan_max/tilt_min/"
                "tilt_max"
            )
        # Rounded values within the tolerance: use the URDF's exact limits.
        object.__setattr__(
            self,
            "limits",
            JointLimits(
                max(lim.pan_min, u.pan_min),
                min(lim.pan_max, u.pan_max),
                max(lim.tilt_min, u.tilt_min),
                min(lim.tilt_max, u.tilt_max),
            ),
        )
        checks = {
            "position_tolerance": (self.position_tolerance, 1e-4, 0.5),
            "velocity_threshold": (self.velocity_threshold, 1e-4, 5.0),
            "move_timeout": (self.move_timeout, 0.1, 60.0),
            "state_timeout": (self.state_timeout, 0.05, 60.0),
        }
        for name, (value, lo, hi) in checks.items():
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value}")


@dataclass(frozen=True)
class JointSample:
    """Pan/tilt picked out of one joint-states message (rad, rad/s; velocity NaN if absent)."""

    pan: float
    tilt: float
    pan_velocity: float
    tilt_velocity: float
    stamp: float


def select_pan_tilt(
    names: Sequence[str],
    positions: Sequence[float],
    velocities: Sequence[float],
    stamp: float,
    pan_joint: str = "pan",
    tilt_joint: str = "tilt",
) -> JointSample | None:
    """Filter a robot-wide joint state down to pan/tilt.

    Returns None when the message does not mention both joints (the Interbotix stack may
    publish partial joint states, e.g. only the gripper). Raises ``ValueError`` with the
    reason for malformed messages: positions shorter than names, non-finite positions.
    """
    try:
        i, j = list(names).index(pan_joint), list(names).index(tilt_joint)
    except ValueError:
        return None
    if len(positions) != len(names):
        raise ValueError(
            f"joint_states has {len(names)} names but {len(positions)} positions; "
            "the publisher is broken"
        )
    pan, tilt = float(positions[i]), float(positions[j])
    if not (math.isfinite(pan) and math.isfinite(tilt)):
        raise ValueError(f"joint_states gives non-finite pan/tilt ({pan}, {tilt})")
    if len(velocities) == len(names):
        vp, vt = float(velocities[i]), float(velocities[j])
    else:
        vp = vt = math.nan  # velocities are optional in sensor_msgs/JointState
    return JointSample(pan, tilt, vp, vt, float(stamp))


@dataclass(frozen=True)
class GroupCommand:
    """``interbotix_xs_msgs/JointGroupCommand`` as data: ``name`` and ``cmd = (pan, tilt)``."""

    topic: str
    name: str
    cmd: tuple[float, float]


@dataclass(frozen=True)
class ArrayCommand:
    """``std_msgs/Float64MultiArray`` as data: ``data = (pan, tilt)`` in controller order."""

    topic: str
    data: tuple[float, float]


Command = GroupCommand | ArrayCommand


def build_command(config: LocobotConfig, pan: float, tilt: float) -> Command:
    """The command for an absolute target, clamped into the limits (never outside them)."""
    if not (math.isfinite(pan) and math.isfinite(tilt)):
        raise ValueError(f"target must be finite, got pan={pan}, tilt={tilt}")
    pan, tilt = config.limits.clamp(pan, tilt)
    if config.command_interface == INTERBOTIX:
        return GroupCommand(config.group_command_topic, config.group_name, (pan, tilt))
    return ArrayCommand(config.controller_command_topic, (pan, tilt))


class LocobotCamera:
    """``PanTiltCamera`` for the LoCoBot, fed by a ROS bridge; thread-safe.

    Parameters
    ----------
    config : LocobotConfig
    send : callable
        ``send(command)`` publishes a :class:`GroupCommand` / :class:`ArrayCommand`.
    """

    def __init__(self, config: LocobotConfig, send: Callable[[Command], None]) -> None:
        self.config = config
        self.limits: JointLimits = config.limits
        self._send = send
        self._lock = threading.Lock()
        self._frame: Frame | None = None
        self._frame_fresh = False
        self._sample: JointSample | None = None
        self._target: tuple[float, float] | None = None
        self._target_time = -math.inf
        self.frames = 0
        self.samples = 0
        self.commands = 0
        self.bad_messages = 0
        self.timeouts = 0
        self.last_problem = ""

    # -- from the bridge -----------------------------------------------------------------
    def on_frame(self, frame: Frame) -> None:
        """A new colour image arrived."""
        with self._lock:
            self._frame, self._frame_fresh = frame, True
            self.frames += 1

    def on_joint_state(
        self,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float],
        stamp: float,
    ) -> bool:
        """A joint-states message arrived; returns whether it carried pan/tilt.

        Raises ``ValueError`` (counted in ``bad_messages``) for a malformed message.
        """
        try:
            sample = select_pan_tilt(
                names, positions, velocities, stamp, self.config.pan_joint, self.config.tilt_joint
            )
        except ValueError as err:
            with self._lock:
                self.bad_messages += 1
                self.last_problem = str(err)
            raise
        if sample is None:
            return False
        with self._lock:
            self._sample = sample
            self.samples += 1
        return True

    # -- PanTiltCamera -------------------------------------------------------------------
    def read_frame(self, now: float) -> Frame | None:
        """Newest image not returned yet, or None."""
        with self._lock:
            if not self._frame_fresh:
                return None
            self._frame_fresh = False
            return self._frame

    def read_state(self, now: float) -> PanTiltState:
        """Measured pan/tilt; ``moving`` from joint speed and distance to the target.

        Before the first joint sample the state is (0, 0) and ``moving`` (unknown), so the
        planner waits. ``stamp`` is the sample's stamp.
        """
        c = self.config
        with self._lock:
            s = self._sample
            if s is None:
                return PanTiltState(0.0, 0.0, now, moving=True)
            vp = 0.0 if math.isnan(s.pan_velocity) else s.pan_velocity
            vt = 0.0 if math.isnan(s.tilt_velocity) else s.tilt_velocity
            moving = abs(vp) > c.velocity_threshold or abs(vt) > c.velocity_threshold
            target = self._target
            if target is not None:
                far = max(abs(target[0] - s.pan), abs(target[1] - s.tilt))
                if far <= c.position_tolerance:
                    self._target = None  # reached
                elif now - self._target_time < c.move_timeout:
                    moving = True
                else:
                    self._target = None
                    self.timeouts += 1
                    self.last_problem = (
                        f"pan/tilt did not reach target ({target[0]:.3f}, {target[1]:.3f}) rad "
                        f"within {c.move_timeout:g} s (at {s.pan:.3f}, {s.tilt:.3f}); check that "
                        "the xs_sdk / controller is running and the joints are torqued on"
                    )
        return PanTiltState(s.pan, s.tilt, s.stamp, vp, vt, moving)

    def command(self, pan: float, tilt: float, now: float) -> None:
        """Publish an absolute target (clamped into the limits)."""
        cmd = build_command(self.config, pan, tilt)
        target = cmd.cmd if isinstance(cmd, GroupCommand) else cmd.data
        with self._lock:
            self._target, self._target_time = target, now
            self.commands += 1
        self._send(cmd)

    def close(self) -> None:
        """Nothing to release (the bridge owns the subscriptions)."""

    # -- health --------------------------------------------------------------------------
    def diagnostics(self, now: float) -> dict[str, Any]:
        """Key/values for the node's diagnostics."""
        with self._lock:
            s, f = self._sample, self._frame
            fields: dict[str, Any] = {
                "command_interface": self.config.command_interface,
                "robot_frames": self.frames,
                "robot_joint_samples": self.samples,
                "robot_commands": self.commands,
                "robot_bad_messages": self.bad_messages,
                "robot_move_timeouts": self.timeouts,
                "robot_problem": self.last_problem,
            }
        fields["robot_joint_state_age_s"] = -1.0 if s is None else round(now - s.stamp, 3)
        fields["robot_frame_age_s"] = -1.0 if f is None else round(now - f.stamp, 3)
        if s is None:
            fields["robot_state"] = (
                f"waiting for {self.config.pan_joint}/{self.config.tilt_joint} "
                f"on {self.config.joint_states_topic}"
            )
        elif now - s.stamp > self.config.state_timeout:
            fields["robot_state"] = f"stale: no joint state for {now - s.stamp:.1f} s"
        elif f is None:
            fields["robot_state"] = f"waiting for images on {self.config.image_topic}"
        else:
            fields["robot_state"] = "ok"
        return fields


def locobot_config_from_params(params: Mapping[str, Any]) -> LocobotConfig:
    """Build a ``LocobotConfig`` from plain parameter values (names: docs/parameters.md)."""
    d = LocobotConfig()
    return LocobotConfig(
        image_topic=str(params.get("image_topic", d.image_topic)),
        joint_states_topic=str(params.get("joint_states_topic", d.joint_states_topic)),
        command_interface=str(params.get("command_interface", d.command_interface)),
        group_command_topic=str(params.get("group_command_topic", d.group_command_topic)),
        group_name=str(params.get("group_name", d.group_name)),
        controller_command_topic=str(
            params.get("controller_command_topic", d.controller_command_topic)
        ),
        pan_joint=str(params.get("pan_joint", d.pan_joint)),
        tilt_joint=str(params.get("tilt_joint", d.tilt_joint)),
        limits=JointLimits(
            float(params.get("pan_min", d.limits.pan_min)),
            float(params.get("pan_max", d.limits.pan_max)),
            float(params.get("tilt_min", d.limits.tilt_min)),
            float(params.get("tilt_max", d.limits.tilt_max)),
        ),
        position_tolerance=float(params.get("position_tolerance", d.position_tolerance)),
        velocity_threshold=float(params.get("velocity_threshold", d.velocity_threshold)),
        move_timeout=float(params.get("move_timeout", d.move_timeout)),
        state_timeout=float(params.get("state_timeout", d.state_timeout)),
        use_header_stamp=bool(params.get("use_header_stamp", d.use_header_stamp)),
    )
