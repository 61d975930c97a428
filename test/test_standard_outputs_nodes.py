"""The standard outputs over real DDS: camera_info beside image_raw, the head's TF,
Detection2DArray and image markers beside detections, the planner's FOV from camera_info,
and every node's status on /diagnostics."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from perception_models import end2end_model
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
from test_aif_planner_node import FakeCamera, detections, node_args
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import ImageMarker

from harness import NodeProcess
from saccade_ros.ros import msgs, qos

tf2_msgs = pytest.importorskip("tf2_msgs.msg", reason="scripts/build_test_interfaces.sh")
vision_msgs = pytest.importorskip("vision_msgs.msg", reason="scripts/build_test_interfaces.sh")

CAMERA = "saccade_ros.nodes.camera_driver"
CAMERA_ARGS = [
    "--ros-args", "-p", "width:=160", "-p", "height:=120", "-p", "frame_rate:=10.0",
    "-p", "pan_speed:=2.0", "-p", "latency:=0.0",
]  # fmt: skip


def _stamp(msg) -> float:
    return msgs.stamp_to_sec(msg.header.stamp)


def _status(diags: list, name: str) -> dict[str, str]:
    for d in reversed(diags):
        found = msgs.diagnostics_from_msg(d).get(name)
        if found is not None:
            return found
    return {}


def test_camera_driver_publishes_camera_info_tf_and_diagnostics(probe, node_env):
    images = probe.subscribe("image_raw", Image, qos.image_qos(depth=10))
    infos = probe.subscribe("camera_info", CameraInfo, qos.image_qos(depth=10))
    joints = probe.subscribe("joint_states", JointState, qos.STATE_QOS)
    tf = probe.subscribe("/tf", tf2_msgs.TFMessage, qos.TF_QOS)
    tf_static = probe.subscribe("/tf_static", tf2_msgs.TFMessage, qos.TF_STATIC_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    cmd_pub = probe.publisher("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
    status = "saccade/camera_driver: camera"
    with NodeProcess(CAMERA, CAMERA_ARGS, env=node_env) as node:
        assert probe.wait_for_publishers("camera_info", timeout=20.0), node.output()
        assert probe.spin_until(
            lambda: len(infos) >= 3 and tf and tf_static and _status(diags, status), 20.0
        ), node.output()
        assert probe.wait_for_subscribers(cmd_pub, timeout=10.0), node.output()
        cmd = JointTrajectory(joint_names=["pan", "tilt"])
        cmd.points = [JointTrajectoryPoint(positions=[0.5, 0.0])]

        def turned() -> bool:
            cmd_pub.publish(cmd)
            return bool(tf) and tf[-1].transforms[0].transform.rotation.z > 0.24

        assert probe.spin_until(turned, 10.0), node.output()
        assert node.stop() == 0, node.output()
    # camera_info: one per frame, the frame's own header, K from 160x120 and 60 x 45 degrees
    by_stamp = {_stamp(m): m.header.frame_id for m in images}
    for info in infos:
        assert by_stamp.get(_stamp(info)) == info.header.frame_id == "camera_optical_frame"
    _, _, hfov, vfov = msgs.fov_from_camera_info(infos[-1])
    assert (infos[-1].width, infos[-1].height) == (160, 120)
    assert (hfov, vfov) == pytest.approx((math.radians(60), math.radians(45)))
    # /tf: base -> pan -> tilt at the joint states' stamps; /tf_static: tilt -> optical
    pan_tf, tilt_tf = tf[-1].transforms
    assert (pan_tf.header.frame_id, pan_tf.child_frame_id) == ("pan_tilt_base", "pan_link")
    assert (tilt_tf.header.frame_id, tilt_tf.child_frame_id) == ("pan_link", "tilt_link")
    assert _stamp(pan_tf) in {_stamp(j) for j in joints}
    q = pan_tf.transform.rotation
    assert 2 * math.atan2(q.z, q.w) == pytest.approx(0.5, abs=1e-6)  # settled at pan 0.5
    (optical,) = tf_static[-1].transforms
    assert (optical.header.frame_id, optical.child_frame_id) == (
        "tilt_link",
        "camera_optical_frame",
    )
    r = optical.transform.rotation
    assert (r.x, r.y, r.z, r.w) == pytest.approx((-0.5, 0.5, -0.5, 0.5))
    # /diagnostics, named for the aggregator, with the device as hardware_id
    hardware = {s.hardware_id for d in diags for s in d.status if s.name == status}
    assert hardware == {"sim"}
    d = _status(diags, status)
    assert d["tf"] == "pan_tilt_base -> pan_link -> tilt_link -> camera_optical_frame"


def test_detector_publishes_detection2d_array_and_markers_with_the_image_header(
    probe, node_env, tmp_path
):
    # 200x100 image on a 64x64 input: the box is x 0.1..0.5, y 0.1..0.6 of the image
    model = end2end_model(tmp_path / "tiny.onnx", [[6.4, 19.2, 32.0, 35.2, 0.9, 0]])
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    arrays = probe.subscribe("detections_2d", vision_msgs.Detection2DArray, qos.DETECTIONS_QOS)
    markers = probe.subscribe("detections_markers", ImageMarker, qos.DETECTIONS_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    params = {"backend": "onnx", "model_path": model, "threads": 1,
              "image_reliability": "reliable", "diagnostics_period": 0.3}  # fmt: skip
    args = ["--ros-args", *(a for k, v in params.items() for a in ("-p", f"{k}:={v}"))]
    status = "saccade/yolo_detector: detector"
    header = msgs.make_header(7.0, "camera_optical_frame")
    with NodeProcess("saccade_ros.nodes.yolo_detector", args, env=node_env) as node:
        assert probe.wait_for_subscribers(pub, 1, 20.0), node.output()
        for topic in ("detections_2d", "detections_markers"):
            assert probe.wait_for_publishers(topic, 1, 20.0), node.output()
        probe.spin_for(0.5)
        frame = np.zeros((100, 200, 3), np.uint8)
        pub.publish(msgs.image_to_msg(frame, "rgb8", header))
        assert probe.spin_until(
            lambda: dets and arrays and markers and _status(diags, status), 15
        ), node.output()
        assert node.stop() == 0, node.output()
    assert dets[0].header == arrays[0].header == markers[0].header == header
    (d,) = arrays[0].detections
    assert d.header == header
    assert (d.bbox.center.position.x, d.bbox.center.position.y) == pytest.approx(
        (60.0, 35.0), abs=1e-3
    )
    assert (d.bbox.size_x, d.bbox.size_y) == pytest.approx((80.0, 50.0), abs=1e-3)
    (h,) = d.results
    assert (h.hypothesis.class_id, h.hypothesis.score) == ("person", pytest.approx(0.9))
    m = markers[0]
    assert m.type == ImageMarker.LINE_LIST and len(m.points) == 8
    xs, ys = {round(p.x, 3) for p in m.points}, {round(p.y, 3) for p in m.points}
    assert (xs, ys) == ({20.0, 100.0}, {10.0, 60.0})
    assert _status(diags, status)["detections_2d"] == "on"


def test_planner_takes_the_field_of_view_from_camera_info_and_warns_when_it_changes(
    probe, node_env
):
    cam = FakeCamera(probe, start=(0.05, 0.1))
    det_pub = probe.publisher("detections", PointCloud2, qos.DETECTIONS_QOS)
    info_pub = probe.publisher("camera_info", CameraInfo, qos.image_qos())
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    status = "saccade/aif_planner: planner"

    def info(hfov: float, vfov: float) -> CameraInfo:
        return msgs.camera_info_to_msg(640, 480, hfov, vfov, msgs.make_header(time.time()))

    def diag() -> dict[str, str]:
        return _status(diags, status)

    # parameters: hfov 0.6, vfov 0.4 on a 6 x 4 grid of 0.3 x 0.2 rad blocks (FOV 2 x 2);
    # the camera says 0.9 x 0.6 (FOV 3 x 3). The first decision waits for camera_info.
    args = node_args(camera_info_wait=30.0)
    with NodeProcess("saccade_ros.nodes.aif_planner", args, env=node_env) as node:
        assert probe.wait_for_subscribers(det_pub, timeout=20), node.output()
        assert probe.wait_for_subscribers(info_pub, timeout=20), node.output()
        assert probe.spin_until(lambda: cam.settled_for(0.3), timeout=10), node.output()

        def held() -> bool:
            det_pub.publish(detections(time.time()))
            return int(diag().get("ignored_waiting_camera_info", "0")) > 0

        assert probe.spin_until(held, timeout=10), (node.output(), diag())
        assert diag()["fov_source"] == "parameters (no camera_info)"

        def adopted() -> bool:
            info_pub.publish(info(0.9, 0.6))
            return diag().get("fov_source") == "camera_info (640x480)"

        assert probe.spin_until(adopted, timeout=10), (node.output(), diag())
        assert float(diag()["hfov"]) == pytest.approx(0.9, abs=1e-4)
        assert "field of view from camera_info: grid 6x4" in node.output()
        assert "FOV 3x3" in node.output()

        def decided() -> bool:
            if cam.settled_for(0.2):
                det_pub.publish(detections(time.time()))
            return int(diag().get("decisions", "0")) >= 1

        assert probe.spin_until(decided, timeout=15), (node.output(), diag())

        def warned() -> bool:
            info_pub.publish(info(0.6, 0.4))
            return diag().get("_level") == "1" and "restart the planner" in diag()["fov_source"]

        assert probe.spin_until(warned, timeout=10), (node.output(), diag())
        assert float(diag()["hfov"]) == pytest.approx(0.9, abs=1e-4)  # the grid is kept
        assert "[camera_info_mismatch]" in node.output()
        assert node.stop() == 0, node.output()
    hardware = {s.hardware_id for d in diags for s in d.status if s.name == status}
    assert hardware == {"none"}
