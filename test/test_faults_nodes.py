"""Smaller faults a user hits: detector diagnostics that recover, warnings throttled per problem,
Tapo credentials that stop the logins, driver logs through ROS, a camera that is not there yet."""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest
import test_cameras_rtsp
from diagnostic_msgs.msg import DiagnosticArray
from perception_models import end2end_model
from rtsp_server import RtspTestServer, ffmpeg_available, free_tcp_port
from sensor_msgs.msg import Image, PointCloud2

from harness import NodeProcess
from saccade_ros.cameras.rtsp import FAILED, RtspConfig, RtspReader
from saccade_ros.nodes.yolo_detector import REJECT_WINDOW_S, problem_key
from saccade_ros.ros import msgs, qos
from saccade_ros.ros.msgs import MessageError
from saccade_ros.ros.runner import DEVICE_UNAVAILABLE_EXIT
from saccade_ros.run.supervisor import ChildSpec, RestartPolicy, Supervisor

DETECTOR = "saccade_ros.nodes.yolo_detector"
CAMERA = "saccade_ros.nodes.camera_driver"
#: where the nodes publish diagnostics ("/diagnostics", the aggregator's, where defined)
DIAG_TOPIC = getattr(msgs, "DIAGNOSTICS_TOPIC", "diagnostics")
#: The FFmpeg test stream behind the RTSP test server (test_cameras_rtsp's module fixture).
stream = test_cameras_rtsp.source
needs_ffmpeg = pytest.mark.skipif(not ffmpeg_available(), reason="ffmpeg is not installed")


def frame(t: float, data_bytes: int | None = None) -> Image:
    msg = msgs.image_to_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", msgs.make_header(t, "cam"))
    if data_bytes is not None:
        msg.data = bytes(msg.data)[:data_bytes]
    return msg


def detector(tmp_path, env):
    model = end2end_model(tmp_path / "tiny.onnx", [[0, 0, 32, 32, 0.9, 0]])
    args = ["--ros-args", "-p", "backend:=onnx", "-p", f"model_path:={model}", "-p", "threads:=1"]
    args += ["-p", "diagnostics_period:=0.3", "-p", "image_reliability:=reliable"]
    return NodeProcess(DETECTOR, args, env=env)


def status(diags: list, node: str = "yolo_detector") -> dict[str, str]:
    """The newest diagnostics status of ``node`` (the status whose name contains it)."""
    for msg in reversed(diags):
        for name, values in msgs.diagnostics_from_msg(msg).items():
            if node in name:
                return values
    return {}


def test_detector_diagnostics_return_to_ok_after_a_window_of_good_frames(probe, node_env, tmp_path):
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    diags = probe.subscribe(DIAG_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    with detector(tmp_path, node_env) as node:
        assert probe.wait_for_subscribers(pub, 1, 30), node.output()
        pub.publish(frame(1.0, data_bytes=593))  # one rejected frame
        assert probe.spin_until(lambda: status(diags).get("_level") == "1", 10), node.output()
        warn = status(diags)
        t, deadline = 2.0, time.monotonic() + REJECT_WINDOW_S + 10
        while time.monotonic() < deadline and status(diags).get("_level") != "0":
            pub.publish(frame(t))  # good frames
            t += 0.2
            probe.spin_for(0.2)
        ok = status(diags)
        assert node.stop() == 0
    assert "1 frame(s) rejected in the last 5 s" in warn["_message"], warn
    assert "image data has 593 bytes" in warn["_message"], warn
    assert ok.get("_level") == "0", ok  # the recent window holds no rejection any more
    assert ok["rejected"] == "1" and ok["rejected_recent"] == "0", ok  # the total stays
    assert len(dets) >= 5


def test_the_warning_throttle_is_keyed_on_the_problem_not_the_geometry():
    short_a = MessageError("image data has 593 bytes, expected height 10 x step 60 = 600")
    short_b = MessageError("image data has 17 bytes, expected height 10 x step 60 = 600")
    other = MessageError("image is upside down")  # another fault of the same 20 x 10 frame
    assert problem_key(short_a) == problem_key(short_b)
    assert problem_key(short_a) != problem_key(other)


def test_two_different_problems_are_both_reported_and_a_repeat_is_not(probe, node_env, tmp_path):
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    with detector(tmp_path, node_env) as node:
        assert probe.wait_for_subscribers(pub, 1, 30), node.output()
        for i, msg in enumerate([frame(1.0, 593), frame(2.0, 301), frame(3.0)]):
            if i == 2:
                msg.encoding = "rgb16"  # a second problem, same 20 x 10 geometry
            pub.publish(msg)
            probe.spin_for(0.4)
        assert node.wait_for_output("unsupported image encoding 'rgb16'", 10), node.output()
        out = node.output()
        assert node.stop() == 0
    warnings = [line for line in out.splitlines() if "image rejected" in line]
    assert len(warnings) == 2, warnings  # 593 and 301 bytes short: one problem, one warning
    assert "593 bytes" in warnings[0] and "rgb16" in warnings[1]


@needs_ffmpeg
def test_wrong_rtsp_credentials_are_tried_once_then_never_again(stream):
    server = RtspTestServer(stream, free_tcp_port(), "cam", "right")
    server.start()
    cfg = RtspConfig(
        host="127.0.0.1",
        port=server.port,
        user="cam",
        password="wrong",
        open_timeout=3.0,
        backoff_initial=0.1,
        backoff_max=0.2,
        failing_after=2,
    )
    reader = RtspReader(cfg).start()
    try:
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and reader.status().state != FAILED:
            time.sleep(0.05)
        st = reader.status()
        logins = len([r for r in server.requests if r.startswith("DESCRIBE")])
        time.sleep(2.0)  # 10 backoff periods: a retrying reader would log in again
        later = len([r for r in server.requests if r.startswith("DESCRIBE")])
    finally:
        reader.close()
        server.close()
    assert st.state == FAILED, st
    assert "wrong RTSP credentials" in st.reason and "Not retrying" in st.reason
    assert "wrong" not in st.reason.replace("wrong RTSP", "")  # no password shown
    assert st.failures == 1 and later == logins, (logins, later, server.requests)


@needs_ffmpeg
def test_tapo_driver_logs_through_ros_and_reports_the_credentials_error(probe, node_env, stream):
    server = RtspTestServer(stream, free_tcp_port(), "cam", "right")
    server.start()
    node_env["TAPO_RTSP_PASSWORD"] = "wrong"
    args = ["--ros-args", "-p", "driver:=tapo", "-p", "tapo.host:=127.0.0.1"]
    args += ["-p", f"tapo.rtsp_port:={server.port}", "-p", "tapo.rtsp_user:=cam"]
    args += ["-p", "tapo.calibrate_on_start:=false"]
    diags = probe.subscribe(DIAG_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)

    def camera() -> dict[str, str]:
        return status(diags, "camera_driver")

    try:
        with NodeProcess(CAMERA, args, env=node_env) as node:
            assert probe.spin_until(lambda: camera().get("stream_state") == FAILED, 30), (
                node.output()
            )
            probe.spin_for(2.0)
            d = camera()
            out = node.output()
            assert node.stop() == 0, out
    finally:
        server.close()
    assert d["_level"] == "2" and "wrong RTSP credentials" in d["_message"], d
    lines = [line for line in out.splitlines() if "RTSP" in line or "Tapo:" in line]
    assert any("RTSP failed: wrong RTSP credentials" in line for line in lines), out
    # every driver line goes through the node's ROS logger: "[LEVEL] [time] [saccade.camera_driver]"
    assert lines and all(
        line.startswith("[") and "[saccade.camera_driver]: " in line for line in lines
    ), lines
    assert "wrong" not in out.replace("wrong RTSP", "")


def test_an_unreachable_camera_exits_3_and_says_so_not_invalid_configuration(node_env):
    port = free_tcp_port()  # nothing listens there
    args = ["--ros-args", "-p", "driver:=tapo", "-p", "tapo.host:=127.0.0.1"]
    args += ["-p", f"tapo.rtsp_port:={port}"]
    with NodeProcess(CAMERA, args, env=node_env) as node:
        deadline = time.monotonic() + 30
        while node.alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        out = node.output()
        assert node.stop() == DEVICE_UNAVAILABLE_EXIT, out
    assert "camera_driver cannot start: camera unreachable" in out, out
    assert "invalid configuration" not in out and "Traceback" not in out


def test_a_bad_camera_parameter_is_still_a_configuration_error(node_env):
    with NodeProcess(CAMERA, ["--ros-args", "-p", "driver:=nope"], env=node_env) as node:
        deadline = time.monotonic() + 30
        while node.alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        out = node.output()
        assert node.stop() == 2, out
    assert "camera_driver cannot start: invalid configuration" in out


def test_restart_policy_waits_for_a_device_by_time_and_for_crashes_by_count():
    p = RestartPolicy(max_failures=2, window_s=60.0, wait_exit_codes={3}, wait_for_s=120.0)
    times = [0.0, 5.0, 15.0, 30.0, 50.0, 70.0, 100.0]
    for n in range(1, len(times) + 1):  # exit 3: 7 failures in 100 s, all restarted
        assert p.decide(times[:n], n, times[n - 1], 3) is not None
    assert p.decide([*times, 121.0], 8, 121.0, 3) is None  # more than 120 s of failures
    assert p.decide(times[:3], 3, 15.0, 2) is None  # a crash (exit 2): the count rule
    assert p.decide([0.0, 1.0, 200.0], 1, 200.0, 3) is not None  # a new streak
    with pytest.raises(ValueError, match="wait_for_s"):
        RestartPolicy(wait_for_s=-1.0)


def _events_until(sup: Supervisor, done, timeout: float) -> list:
    events, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline and not done(events):
        events += sup.poll()
        time.sleep(0.02)
    return events


def test_supervisor_gives_a_missing_device_its_window_and_a_crash_its_count():
    policy = RestartPolicy(
        initial_backoff_s=0.05,
        max_backoff_s=0.2,
        max_failures=1,
        wait_exit_codes={3},
        wait_for_s=1.5,
    )
    specs = [
        ChildSpec("camera", (sys.executable, "-c", "raise SystemExit(3)"), policy=policy),
        ChildSpec("crasher", (sys.executable, "-c", "raise SystemExit(2)"), policy=policy),
    ]
    sup = Supervisor(specs, RestartPolicy())
    start = time.monotonic()
    sup.start()
    events = _events_until(sup, lambda ev: len([e for e in ev if e.kind == "gave_up"]) == 2, 30)
    sup.stop(remove_shm=False)
    gave_up = {e.name: (e, e.time - start) for e in events if e.kind == "gave_up"}
    assert set(gave_up) == {"camera", "crasher"}, [e.message for e in events]
    camera, camera_after = gave_up["camera"]
    assert camera_after >= 1.5 and sup.restarts("camera") >= 3
    assert "found no device for" in camera.message and "exit code 3" in camera.message
    assert sup.restarts("crasher") == 1  # the second failure within the window gives up
    waits = [e.message for e in events if e.kind == "restarting" and e.name == "camera"]
    assert all("no device yet; trying for up to 1.5 s" in m for m in waits), waits
