"""LoCoBot pan/tilt logic without ROS: joint filtering, URDF limits, commands, moving state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saccade_ros.cameras.base import Frame, JointLimits
from saccade_ros.cameras.locobot import (
    LOCOBOT_LIMITS,
    ArrayCommand,
    GroupCommand,
    LocobotCamera,
    LocobotConfig,
    build_command,
    locobot_config_from_params,
    select_pan_tilt,
)

# What /locobot/joint_states carries on a WX250s LoCoBot (base wheels, arm, gripper, camera).
NAMES = [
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


def positions(pan: float, tilt: float) -> list[float]:
    return [0.1] * 11 + [pan, tilt]


def test_pan_tilt_are_picked_from_the_robot_wide_joint_states():
    s = select_pan_tilt(NAMES, positions(0.3, -0.2), [0.0] * 11 + [0.5, -0.1], 12.5)
    assert (s.pan, s.tilt, s.pan_velocity, s.tilt_velocity, s.stamp) == (0.3, -0.2, 0.5, -0.1, 12.5)
    # Velocities are optional in JointState: absent -> NaN, not an error.
    assert math.isnan(select_pan_tilt(NAMES, positions(0, 0), [], 0.0).pan_velocity)
    # A partial message without the camera joints is not for us.
    assert select_pan_tilt(["gripper"], [0.01], [], 0.0) is None


@pytest.mark.parametrize(
    ("pos", "match"),
    [
        ([0.0] * 5, "13 names but 5 positions"),
        ([0.0] * 11 + [math.nan, 0.0], "non-finite"),
    ],
)
def test_malformed_joint_states_are_rejected_with_the_reason(pos, match):
    with pytest.raises(ValueError, match=match):
        select_pan_tilt(NAMES, pos, [], 0.0)


def test_urdf_limits():
    assert LOCOBOT_LIMITS.pan_min == pytest.approx(-math.pi / 2)
    assert LOCOBOT_LIMITS.pan_max == pytest.approx(math.pi / 2)
    assert LOCOBOT_LIMITS.tilt_min == pytest.approx(-math.pi / 2)
    assert LOCOBOT_LIMITS.tilt_max == pytest.approx(1.309)


@pytest.mark.parametrize("interface", ["interbotix", "ros2_control"])
def test_commands_for_both_interfaces_never_leave_the_limits(interface):
    cfg = LocobotConfig(command_interface=interface)
    inside = build_command(cfg, 0.4, 0.6)
    outside = build_command(cfg, 3.0, -3.0)
    if interface == "interbotix":
        assert inside == GroupCommand("/locobot/commands/joint_group", "camera", (0.4, 0.6))
        assert outside.cmd == (pytest.approx(math.pi / 2), pytest.approx(-math.pi / 2))
    else:
        assert inside == ArrayCommand("/locobot/camera_controller/commands", (0.4, 0.6))
        assert outside.data == (pytest.approx(math.pi / 2), pytest.approx(-math.pi / 2))
    with pytest.raises(ValueError, match="finite"):
        build_command(cfg, math.nan, 0.0)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"command_interface": "moveit"}, "command_interface must be one of"),
        ({"limits": JointLimits(-2.0, 2.0, -0.5, 0.5)}, "exceed the WX250s URDF limits"),
        ({"pan_joint": "tilt"}, "must differ"),
        ({"image_topic": ""}, "image_topic must not be empty"),
        ({"move_timeout": 0.0}, "move_timeout"),
    ],
)
def test_bad_config_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        LocobotConfig(**kw)


def test_rounded_urdf_limits_are_accepted_as_the_urdf_values():
    cfg = LocobotConfig(limits=JointLimits(-1.5708, 1.5708, -1.5708, 1.309))
    assert cfg.limits == LOCOBOT_LIMITS


def test_config_from_params_narrows_limits():
    cfg = locobot_config_from_params(
        {
            "command_interface": "ros2_control",
            "tilt_min": -0.5,
            "tilt_max": 1.0,
            "image_topic": "/locobot/camera/camera/color/image_raw",
        }
    )
    assert cfg.limits.tilt_min == -0.5 and cfg.limits.pan_max == pytest.approx(math.pi / 2)
    assert cfg.image_topic.endswith("camera/camera/color/image_raw")


def test_camera_reports_moving_until_the_target_is_reached():
    sent = []
    cam = LocobotCamera(
        LocobotConfig(command_interface="ros2_control", move_timeout=2.0), send=sent.append
    )
    assert cam.read_state(0.0).moving  # nothing measured yet: unknown, so "moving"
    cam.on_joint_state(NAMES, positions(0.0, 0.0), [0.0] * 13, 10.0)
    assert not cam.read_state(10.0).moving
    cam.command(0.5, 0.2, 10.0)
    assert sent == [ArrayCommand("/locobot/camera_controller/commands", (0.5, 0.2))]
    cam.on_joint_state(NAMES, positions(0.0, 0.0), [0.0] * 13, 10.05)
    assert cam.read_state(10.05).moving  # commanded, not started: still moving
    cam.on_joint_state(NAMES, positions(0.25, 0.1), [0.0] * 11 + [1.0, 0.4], 10.3)
    s = cam.read_state(10.3)
    assert s.moving and (s.pan, s.tilt, s.pan_velocity) == (0.25, 0.1, 1.0)
    cam.on_joint_state(NAMES, positions(0.495, 0.2), [0.0] * 13, 10.6)
    s = cam.read_state(10.6)
    assert not s.moving and s.stamp == 10.6  # within the 0.02 rad tolerance


def test_unreached_target_times_out_with_advice():
    cam = LocobotCamera(LocobotConfig(move_timeout=1.0), send=lambda c: None)
    cam.on_joint_state(NAMES, positions(0.0, 0.0), [], 0.0)
    cam.command(1.0, 0.0, 0.0)
    assert cam.read_state(0.5).moving
    assert not cam.read_state(1.5).moving  # blocked joint: stop waiting
    diag = cam.diagnostics(1.5)
    assert diag["robot_move_timeouts"] == 1 and "xs_sdk" in diag["robot_problem"]


def test_frames_are_handed_out_once_and_diagnostics_say_what_is_missing():
    cam = LocobotCamera(LocobotConfig(), send=lambda c: None)
    assert cam.diagnostics(0.0)["robot_state"].startswith("waiting for pan/tilt")
    cam.on_joint_state(NAMES, positions(0.0, 0.0), [], 1.0)
    assert cam.diagnostics(1.1)["robot_state"].startswith("waiting for images")
    img = np.zeros((4, 6, 3), np.uint8)
    cam.on_frame(Frame(img, 1.2, "rgb8"))
    assert cam.read_frame(1.3).stamp == 1.2 and cam.read_frame(1.3) is None
    assert cam.diagnostics(1.3)["robot_state"] == "ok"
    assert cam.diagnostics(5.0)["robot_state"].startswith("stale")
    with pytest.raises(ValueError):
        cam.on_joint_state(NAMES, [0.0], [], 2.0)
    assert cam.diagnostics(2.0)["robot_bad_messages"] == 1
