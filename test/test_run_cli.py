"""Tests for the saccade-agent / saccade-replay command-line plumbing (no DDS)."""

from __future__ import annotations

import io
import math
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from saccade_ros.cli.agent import (
    NODES,
    check_remaps,
    image_reliability,
    monitor_remaps,
    planner_joints,
    remap_ros_args,
    report_config_from_params,
    run,
    selected_nodes,
)
from saccade_ros.cli.environment import (
    ISOLATED_DOMAIN_IDS,
    child_env,
    default_ros_env,
    free_domain_id,
)
from saccade_ros.cli.live_video import LiveVideo, Overlay
from saccade_ros.cli.monitor import planner_sample, raw_header_stamp
from saccade_ros.cli.planner_replay import find_topic
from saccade_ros.cli.playback import ReplayPlan, select_topics
from saccade_ros.cli.status import LiveStatus, RecentDetections, StatusLine
from saccade_ros.profiles import (
    NODE_NAMES,
    ProfileError,
    find_profile,
    load_params_file,
    merge_params,
    node_params,
    parse_override,
)
from saccade_ros.run.report import ReportConfig


def test_profiles_resolve_by_name_and_path(tmp_path):
    assert find_profile("sim").name == "sim.yaml"
    f = tmp_path / "mine.yaml"
    f.write_text("/**/aif_planner:\n  ros__parameters:\n    mode: track\n")
    assert find_profile(str(f)) == f
    with pytest.raises(ProfileError, match=r"known profiles: .*sim"):
        find_profile("nope")
    with pytest.raises(ProfileError, match="does not exist"):
        find_profile(str(tmp_path / "missing.yaml"))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("aif_planner.mode:=track", ("aif_planner", "mode", "track")),
        ("camera_driver.rate_hz:=15", ("camera_driver", "rate_hz", 15)),
        ("seed:=3", (None, "seed", 3)),
        ("qos.depth:=[1, 2]", (None, "qos.depth", [1, 2])),
        ("yolo_detector.model_path:=", ("yolo_detector", "model_path", "")),
    ],
)
def test_key_value_overrides(text, expected):
    assert parse_override(text) == expected


def test_bad_overrides_say_how_to_write_them():
    with pytest.raises(ProfileError, match="key:=value"):
        parse_override("aif_planner.mode=track")
    with pytest.raises(ProfileError, match="empty name"):
        parse_override(":=3")


def test_merge_profile_file_and_key_values(tmp_path):
    base = {"/**/aif_planner": {"ros__parameters": {"mode": "search", "K": 8}}}
    extra = tmp_path / "extra.yaml"
    extra.write_text(yaml.safe_dump({"/**/aif_planner": {"ros__parameters": {"K": 12}}}))
    merged = merge_params(base, [str(extra), "aif_planner.mode:=track", "seed:=4"])
    assert node_params(merged, "aif_planner") == {"mode": "track", "K": 12, "seed": 4}
    assert node_params(merged, "camera_driver") == {"seed": 4}
    assert base["/**/aif_planner"]["ros__parameters"]["mode"] == "search"  # not mutated


def test_parameter_files_in_the_wrong_format_are_rejected(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("aif_planner:\n  mode: track\n")
    with pytest.raises(ProfileError, match="ros__parameters"):
        load_params_file(f)


def test_report_grid_range_comes_from_the_planner_params():
    params = {"/**/aif_planner": {"ros__parameters": {"pan_min": -1.0, "pan_max": 1.0}}}
    cfg = report_config_from_params(params)
    assert (cfg.pan_min, cfg.pan_max) == (-1.0, 1.0)


def test_raw_header_stamp_reads_cdr_little_and_big_endian():
    le = b"\x00\x01\x00\x00" + struct.pack("<iI", 12, 500_000_000) + b"\x00" * 8
    be = b"\x00\x00\x00\x00" + struct.pack(">iI", 12, 250_000_000) + b"\x00" * 8
    assert raw_header_stamp(le) == pytest.approx(12.5)
    assert raw_header_stamp(be) == pytest.approx(12.25)
    with pytest.raises(ValueError, match="too short"):
        raw_header_stamp(b"\x00\x01")


def test_status_line_shows_the_live_figures():
    s = LiveStatus("7", 0.1, -0.05, 9.5, 2.0, 3.0, 41.2, 5, 24, "search")
    line = s.line(12.0, 1)
    for part in (
        "fix    7",
        "+5.7/ -2.9deg",
        "perception  9.5Hz",
        "decisions  3.0Hz",
        "H  41.2bit",
        "covered 5/24",
        "restarts 1",
        "search",
    ):
        assert part in line
    assert "\n" not in line


def test_planner_diagnostics_become_a_sample_and_the_status():
    values = {
        "mode": "track",
        "fixation_block": "4",
        "decisions": "12",
        "decision_rate_hz": "2.5",
        "belief_entropy_bits": "x",
        "num_blocks": "36",
    }
    p = planner_sample(values, arrival=3.0)
    assert (p.mode, p.fixation_block, p.decisions, p.num_blocks) == ("track", 4, 12, 36)
    assert p.decision_rate_hz == 2.5 and math.isnan(p.belief_entropy_bits)
    assert p.blocks_covered == 0
    assert planner_sample({"rate_hz": "15"}, arrival=3.0) is None  # not the planner's status
    s = LiveStatus()
    s.show_planner(p)
    assert (s.mode, s.fixation, s.covered, s.num_blocks) == ("track", "4", 0, 36)
    s.show_planner(planner_sample({"decisions": "0"}, arrival=4.0))
    assert s.fixation == "-"


def test_perception_rates_count_the_last_window_only():
    recent = RecentDetections()
    for t, boxes in ((0.0, 9), (6.0, 1), (8.0, 2), (10.0, 0)):
        recent.add(t, boxes)
    assert recent.rates(now=10.0, window_s=5.0) == (3 / 5.0, 3 / 5.0)
    assert RecentDetections().rates(now=1.0, window_s=5.0) == (0.0, 0.0)


def test_status_line_prints_whole_lines_when_not_on_a_terminal():
    out = io.StringIO()
    status = StatusLine(out)
    assert not status.tty and status.default_interval() == 5.0
    status.show("one")
    status.end()
    status.show("two")
    assert out.getvalue() == "one\ntwo\n"


def test_live_video_draws_frames_and_keeps_the_best_as_frame_png(tmp_path):
    overlay = Overlay()
    for pan in (0.0, 0.0005, 0.1):
        overlay.add_pose(pan, 0.0)
    assert list(overlay.trail) == [(0.0, 0.0), (0.1, 0.0)]  # a 0.5 mrad step is no new pose
    warnings: list[str] = []

    class Logger:
        def warn(self, message, *, throttle_duration_sec):
            warnings.append(message)

    def decode(data: bytes):
        if data == b"bad":
            raise ValueError("not an image")
        return np.full((48, 64, 3), 90, np.uint8), data.decode()

    now = [105.0]
    video = LiveVideo(tmp_path, ReportConfig(), overlay, LiveStatus(), 100.0, decode, Logger(),
                      clock=lambda: now[0])  # fmt: skip
    for data in (b"bgr8", b"rgb8", b"yuv422", b"bad"):  # yuv422: not drawn, bad: not decoded
        if data == b"rgb8":
            overlay.belief = np.full((3, 4), 1 / 12, np.float32)
        video.offer(data, now[0])
        video.tick()
        now[0] += 0.1
    assert warnings == ["cannot decode image: not an image"]
    path = video.close()
    # 5 s of placeholder before the first camera frame, then one frame per 0.1 s
    assert video.sink.frames == 55 and path is not None and path.stat().st_size > 0
    assert (tmp_path / "frame.png").stat().st_size > 0


def test_bad_arguments_exit_2_with_a_message(tmp_path, capsys):
    assert run(["--profile", "nope", "--run-dir", str(tmp_path)]) == 2
    assert "unknown profile" in capsys.readouterr().err
    assert run(["--duration", "-1", "--run-dir", str(tmp_path)]) == 2
    assert run(["--nodes", "yolo_detector,planner", "--run-dir", str(tmp_path)]) == 2
    assert "camera_driver,yolo_detector,aif_planner" in capsys.readouterr().err
    assert run(["--camera", "external", "--nodes", "camera_driver", "--run-dir", "x"]) == 2
    assert run(["--remap", "image_raw=/cam", "--run-dir", str(tmp_path)]) == 2
    assert "FROM:=TO" in capsys.readouterr().err


def test_replay_timing_plan():
    ns = [1_000_000_000, 1_500_000_000, 3_000_000_000]
    assert ReplayPlan().offsets(ns) == pytest.approx([0.0, 0.5, 2.0])
    assert ReplayPlan(rate=2.0).offsets(ns) == pytest.approx([0.0, 0.25, 1.0])
    assert ReplayPlan(fast=True).offsets(ns) == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="--rate"):
        ReplayPlan(rate=0.0)


def test_replay_topic_selection():
    bag = ["/rosout", "/saccade/image_raw", "/saccade/joint_states"]
    assert select_topics(bag, None, ["/rosout"]) == ["/saccade/image_raw", "/saccade/joint_states"]
    assert select_topics(bag, ["/saccade/image_raw"], []) == ["/saccade/image_raw"]
    with pytest.raises(ValueError, match="not in the bag"):
        select_topics(bag, ["/x"], [])
    types = {"/a/detections": "sensor_msgs/msg/PointCloud2", "/rosout": "rcl_interfaces/msg/Log"}
    assert find_topic(types, "detections", "sensor_msgs/msg/PointCloud2") == "/a/detections"
    with pytest.raises(ValueError, match="exactly one"):
        find_topic(types, "joint_states", "sensor_msgs/msg/JointState")


def test_default_ros_env_fills_only_what_is_missing(tmp_path):
    env = default_ros_env({"PATH": "/bin"}, log_dir=tmp_path / "log")
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] == "0"  # what ROS uses when it is unset
    assert default_ros_env({"ROS_DOMAIN_ID": ""})["ROS_DOMAIN_ID"] == "0"
    assert env["ROS_LOG_DIR"] == str(tmp_path / "log")
    user = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7", "ROS_LOG_DIR": "/x"}
    assert default_ros_env(user, log_dir=tmp_path) == user
    isolated = default_ros_env(user, isolated=True)
    assert int(isolated["ROS_DOMAIN_ID"]) in ISOLATED_DOMAIN_IDS
    assert isolated["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"  # only the domain changes


def test_isolated_picks_a_domain_whose_ports_nobody_binds():
    # domain d's participants bind UDP ports 7400 + 250 d .. 7649 + 250 d
    busy = {7400 + 250 * d + 10 for d in ISOLATED_DOMAIN_IDS if d != 42}
    assert {free_domain_id(busy) for _ in range(20)} == {42}
    assert free_domain_id(busy | {7400 + 250 * 42 + 249}) in ISOLATED_DOMAIN_IDS  # none free
    assert free_domain_id() in ISOLATED_DOMAIN_IDS  # this machine's /proc/net/udp


def test_nodes_and_camera_select_what_is_started():
    names = lambda *a: [n for n, _, _ in selected_nodes(*a)]  # noqa: E731
    assert names(None, "driver") == ["camera_driver", "yolo_detector", "aif_planner"]
    assert names(None, "external") == ["yolo_detector", "aif_planner"]
    assert names("aif_planner, yolo_detector", "driver") == ["yolo_detector", "aif_planner"]
    assert names("yolo_detector", "external") == ["yolo_detector"]
    for bad in ("", "yolo_detector,yolo_detector", "camera"):
        with pytest.raises(ValueError, match="--nodes"):
            selected_nodes(bad, "driver")
    with pytest.raises(ValueError, match="--camera external"):
        selected_nodes("camera_driver,aif_planner", "external")


def test_remaps_reach_every_node_and_the_monitor_without_node_prefixes():
    rules = ["image_raw:=/my_cam/image_raw", "aif_planner:pan_tilt_cmd:=/my_robot/cmd"]
    assert check_remaps(rules) == rules
    assert remap_ros_args(rules) == ["--ros-args", "-r", rules[0], "-r", rules[1]]
    assert remap_ros_args([]) == []
    assert monitor_remaps(rules) == ["image_raw:=/my_cam/image_raw", "pan_tilt_cmd:=/my_robot/cmd"]
    for bad in ("image_raw", "image_raw:=", "a b:=c", "__ns:=/x", "yolo_detector:__node:=d"):
        with pytest.raises(ValueError, match="--remap"):
            check_remaps([bad])


def test_the_monitor_follows_the_camera_and_the_planners_joint_names():
    sim = {"/**/camera_driver": {"ros__parameters": {"image_reliability": "reliable"}}}
    assert image_reliability(sim, NODES) == "reliable"
    assert image_reliability(sim, NODES[1:]) == "best_effort"  # an external camera
    assert planner_joints({}) == ("pan", "tilt")
    head = {"/**/aif_planner": {"ros__parameters": {"pan_joint": "head_pan"}}}
    assert planner_joints(head) == ("head_pan", "tilt")


def test_only_the_image_publisher_gets_the_shared_memory_profile():
    from saccade_ros.resources import DDS_PROFILE_VARS

    base = {"ROS_DOMAIN_ID": "7"}
    cam = child_env("camera_driver", base)
    profile = Path(cam["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert profile.name == "fastdds_shm.xml" and profile.is_file()
    assert cam["FASTDDS_DEFAULT_PROFILES_FILE"] == str(profile)
    for other in ("yolo_detector", "aif_planner"):
        assert not set(DDS_PROFILE_VARS) & set(child_env(other, base))
    # a profile the user chose is kept
    mine = child_env("camera_driver", dict(base, FASTRTPS_DEFAULT_PROFILES_FILE="/my.xml"))
    assert mine["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/my.xml"
    assert "FASTDDS_DEFAULT_PROFILES_FILE" not in mine


def test_overrides_can_name_every_node_the_agent_starts():
    assert tuple(name for name, _, _ in NODES) == NODE_NAMES
