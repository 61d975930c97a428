"""The standard outputs beside the documented ones, on plain data: camera_info and the FOV
rule, Detection2DArray, ImageMarker, the head's TF and URDF, diagnostics names."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace
from xml.etree import ElementTree

import numpy as np
import pytest

from saccade_ros.cameras.sim import _BODY_TO_OPTICAL, PinholeModel, rotation
from saccade_ros.detections import Detections
from saccade_ros.kinematics import (
    HeadFrames,
    axis_angle_quaternion,
    joint_transforms,
    optical_transform,
)
from saccade_ros.pinhole import fov_from_intrinsics, intrinsics_from_fov
from saccade_ros.planning.fov import (
    ADOPT,
    CAMERA_INFO,
    MISMATCH,
    PARAMETERS,
    SAME,
    CameraFov,
    FovChoice,
)
from saccade_ros.ros import msgs

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / "urdf" / "pan_tilt.urdf"


# --- camera_info -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "w, h, hfov_deg, vfov_deg", [(640, 480, 60, 45), (1280, 720, 90, 59), (17, 16, 5, 120)]
)
def test_intrinsics_match_the_simulated_camera_and_invert_to_the_fov(w, h, hfov_deg, vfov_deg):
    hfov, vfov = math.radians(hfov_deg), math.radians(vfov_deg)
    k = intrinsics_from_fov(w, h, hfov, vfov)
    # the sim renders with its own K: camera_info must describe exactly that camera
    np.testing.assert_allclose(np.reshape(k.K, (3, 3)), PinholeModel(w, h, hfov, vfov).K)
    assert fov_from_intrinsics(w, h, k.fx, k.fy) == pytest.approx((hfov, vfov), abs=1e-12)


def test_camera_info_round_trip_and_an_uncalibrated_one_is_refused():
    header = msgs.make_header(12.5, "camera_optical_frame")
    info = msgs.camera_info_to_msg(640, 480, math.radians(60), math.radians(45), header)
    assert info.header == header and (info.width, info.height) == (640, 480)
    assert info.distortion_model == "plumb_bob" and list(info.d) == [0.0] * 5
    fx, cx, fy, cy = info.k[0], info.k[2], info.k[4], info.k[5]
    assert list(info.p) == pytest.approx([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0])
    assert (cx, cy) == (319.5, 239.5)
    w, h, hfov, vfov = msgs.fov_from_camera_info(info)
    assert (w, h) == (640, 480)
    assert (hfov, vfov) == pytest.approx((math.radians(60), math.radians(45)))
    info.k = [0.0] * 9  # what an uncalibrated camera publishes
    with pytest.raises(msgs.MessageError, match="focal length fx"):
        msgs.fov_from_camera_info(info)
    with pytest.raises(ValueError, match="hfov"):
        intrinsics_from_fov(640, 480, 0.0, 1.0)


# --- the planner's field of view ---------------------------------------------------------

P = (math.radians(60), math.radians(45))
OTHER = CameraFov(640, 480, math.radians(70), math.radians(50))
AGREES = CameraFov(640, 480, *P)


def test_first_camera_info_before_the_first_decision_is_adopted():
    c = FovChoice(*P)
    assert c.source == PARAMETERS and c.describe() == "parameters (no camera_info)"
    assert c.offer(OTHER) == ADOPT and c.source == PARAMETERS  # until the grid is rebuilt
    c.adopted(OTHER)
    assert (c.source, c.hfov, c.vfov) == (CAMERA_INFO, OTHER.hfov, OTHER.vfov)
    assert c.offer(OTHER) == SAME and not c.mismatch
    assert c.describe() == "camera_info (640x480)"


def test_an_agreeing_camera_info_becomes_the_source_without_a_rebuild():
    c = FovChoice(*P)
    assert c.offer(AGREES) == SAME and c.source == CAMERA_INFO


def test_after_the_first_decision_a_disagreeing_camera_info_is_only_reported():
    c = FovChoice(*P)
    assert c.offer(AGREES) == SAME
    c.lock()
    assert c.offer(OTHER) == MISMATCH and c.mismatch
    assert (c.hfov, c.vfov) == P  # the grid stays
    assert "restart the planner" in c.describe()
    assert c.offer(AGREES) == SAME and not c.mismatch


def test_a_late_camera_info_after_a_decision_on_the_parameters():
    c = FovChoice(*P)
    c.lock()
    assert c.offer(AGREES) == SAME and c.source == PARAMETERS
    assert c.describe() == "parameters (camera_info came after the first decision)"


def test_a_refused_field_of_view_is_not_tried_again():
    c = FovChoice(*P)
    assert c.offer(OTHER) == ADOPT
    c.refuse("parameters fov_w/fov_h: FOV wider than the grid")
    assert c.offer(OTHER) == MISMATCH and c.source == PARAMETERS
    assert "refused" in c.describe()


def test_waiting_for_camera_info_is_bounded():
    c = FovChoice(*P, wait=2.0, start=10.0)
    assert c.waiting(11.0) and not c.waiting(12.0)
    assert not FovChoice(*P).waiting(0.0)  # wait 0: decide at once
    c.offer(AGREES)
    assert not c.waiting(11.0)  # a camera_info came: no more waiting
    with pytest.raises(ValueError, match="wait"):
        FovChoice(*P, wait=-1.0)


# --- detections as vision_msgs and image markers ----------------------------------------

DET = Detections(
    np.array([[0.1, 0.2, 0.5, 0.6], [np.nan, 0, 1, 1], [0.5, -0.1, 1.2, 0.4]], np.float32),
    np.array([0.9, 0.8, 0.7], np.float32),
    np.array([0, 0, 2], np.int32),
)


def _stand_in():
    """A module with Detection2DArray-shaped classes, as vision_msgs.msg has."""

    def ns(**fields):
        return lambda: SimpleNamespace(**{k: v() for k, v in fields.items()})

    point = ns(x=float, y=float)
    pose = ns(position=point, theta=float)
    bbox = ns(center=pose, size_x=float, size_y=float)
    hypothesis = ns(class_id=str, score=float)
    return SimpleNamespace(
        Detection2DArray=ns(header=object, detections=list),
        Detection2D=ns(header=object, results=list, bbox=bbox, id=str),
        ObjectHypothesisWithPose=ns(hypothesis=hypothesis, pose=object),
    )


def _vision_module():
    pytest.importorskip("vision_msgs", reason="scripts/build_test_interfaces.sh builds it")
    from vision_msgs import msg

    return msg


@pytest.mark.parametrize("module", [_stand_in, _vision_module], ids=["stand-in", "vision_msgs"])
def test_detection2d_array_in_pixels_with_class_names(module):
    header = msgs.make_header(3.25, "camera_optical_frame")
    out = msgs.detection2d_array_to_msg(DET, header, 200, 100, module(), {0: "person"})
    assert out.header == header
    first, third = out.detections  # the NaN row is left out
    assert first.header == header
    assert (first.bbox.center.position.x, first.bbox.center.position.y) == pytest.approx((60, 40))
    assert (first.bbox.size_x, first.bbox.size_y, first.bbox.center.theta) == pytest.approx(
        (80, 40, 0)
    )
    (h,) = first.results
    assert (h.hypothesis.class_id, h.hypothesis.score) == ("person", pytest.approx(0.9))
    # clipped to the image; a class without a name is its id
    assert (third.bbox.center.position.x, third.bbox.size_x) == pytest.approx((150, 100))
    assert (third.bbox.center.position.y, third.bbox.size_y) == pytest.approx((20, 40))
    assert third.results[0].hypothesis.class_id == "2"


def test_markers_are_one_line_list_of_closed_boxes_in_pixels():
    header = msgs.make_header(3.25, "camera_optical_frame")
    m = msgs.detection_markers_to_msg(DET, header, 200, 100)
    assert m.header == header and (m.ns, m.id) == ("detections", 0)
    assert m.type == m.LINE_LIST and m.action == m.ADD and m.scale == 2.0
    pts = np.array([(p.x, p.y) for p in m.points])
    assert pts.shape == (16, 2)  # two valid boxes, four segments of two points each
    np.testing.assert_allclose(
        pts[:8],
        [[20, 20], [100, 20], [100, 20], [100, 60], [100, 60], [20, 60], [20, 60], [20, 20]],
        atol=1e-4,
    )
    empty = msgs.detection_markers_to_msg(Detections.empty(), header, 200, 100)
    assert empty.points == [] and empty.action == empty.ADD  # clears the previous boxes


# --- the head's TF and URDF ---------------------------------------------------------------


def _matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))  # fmt: skip
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx  # URDF: fixed-axis roll, pitch, yaw


def _axis_angle(axis, angle) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _urdf_optical_in_base(pan: float, tilt: float) -> tuple[np.ndarray, list[str]]:
    """Walk urdf/pan_tilt.urdf from its root to the optical frame (an independent reading)."""
    root = ElementTree.parse(URDF).getroot()
    joints = {j.find("parent").get("link"): j for j in root.findall("joint")}
    link, r, chain = root.find("link").get("name"), np.eye(3), []
    angles = {"pan": pan, "tilt": tilt}
    while link in joints:
        j = joints[link]
        origin = j.find("origin")
        r = r @ _rpy(*map(float, origin.get("rpy").split()))
        if j.get("type") == "revolute":
            r = r @ _axis_angle(
                list(map(float, j.find("axis").get("xyz").split())), angles[j.get("name")]
            )
        chain.append(link)
        link = j.find("child").get("link")
    return r, [*chain, link]


@pytest.mark.parametrize("pan, tilt", [(0.0, 0.0), (0.7, 0.3), (-1.2, -0.4)])
def test_tf_chain_equals_the_urdf_and_the_simulated_camera(pan, tilt):
    frames = HeadFrames()
    moving = joint_transforms(pan, tilt, frames)
    static = optical_transform(frames)
    chain = [t.parent for t in (*moving, static)] + [static.child]
    r = _matrix(moving[0].rotation) @ _matrix(moving[1].rotation) @ _matrix(static.rotation)
    urdf_r, urdf_chain = _urdf_optical_in_base(pan, tilt)
    assert chain == urdf_chain == ["pan_tilt_base", "pan_link", "tilt_link", "camera_optical_frame"]
    np.testing.assert_allclose(r, urdf_r, atol=1e-6)
    # the sim renders the optical frame at rotation(pan, tilt) @ body->optical^T
    np.testing.assert_allclose(r, rotation(pan, tilt) @ _BODY_TO_OPTICAL.T, atol=1e-12)
    # tilt positive = the optical axis points down
    if tilt > 0:
        assert r[:, 2][2] < 0


def test_urdf_joint_names_are_the_joint_states_names_and_it_is_installed():
    root = ElementTree.parse(URDF).getroot()
    movable = [j.get("name") for j in root.findall("joint") if j.get("type") != "fixed"]
    assert movable == [msgs.PAN_JOINT, msgs.TILT_JOINT]
    assert 'glob("urdf/*.urdf")' in (REPO / "setup.py").read_text()


def test_head_frames_are_checked():
    with pytest.raises(ValueError, match="four different"):
        HeadFrames(base="same", pan="same")
    with pytest.raises(ValueError, match="leading"):
        HeadFrames(base="/world")
    with pytest.raises(ValueError, match="axis"):
        axis_angle_quaternion("w", 1.0)


def _tf_module():
    pytest.importorskip("tf2_msgs", reason="scripts/build_test_interfaces.sh builds it")
    from tf2_msgs import msg

    return msg


def _tf_stand_in():
    return SimpleNamespace(TFMessage=lambda: SimpleNamespace(transforms=[]))


@pytest.mark.parametrize("module", [_tf_stand_in, _tf_module], ids=["stand-in", "tf2_msgs"])
def test_tf_message_carries_the_transforms_stamped(module):
    out = msgs.transforms_to_msg(joint_transforms(0.5, 0.1, HeadFrames()), 4.5, module())
    pan, tilt = out.transforms
    assert (pan.header.frame_id, pan.child_frame_id) == ("pan_tilt_base", "pan_link")
    assert (tilt.header.frame_id, tilt.child_frame_id) == ("pan_link", "tilt_link")
    assert msgs.stamp_to_sec(pan.header.stamp) == 4.5
    q = pan.transform.rotation
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0, 0, math.sin(0.25), math.cos(0.25)))


def _installed_hash(package: str, name: str) -> str:
    share = Path(sys.prefix) / "share" / package / "msg" / f"{name}.json"
    if not share.is_file():
        pytest.skip(f"{package} is not installed in {sys.prefix}")
    return json.loads(share.read_text())["type_hashes"][0]["hash_string"]


def test_the_test_copy_of_tf2_msgs_is_the_real_type():
    """Same RIHS01 hash as Jazzy's tf2_msgs (the rosbags type store): the test copy built
    from test/interfaces/ talks to a real ROS graph's /tf."""
    from rosbags.typesys import Stores, get_typestore

    real = get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage")
    assert _installed_hash("tf2_msgs", "TFMessage") == real


def test_the_test_copy_of_vision_msgs_has_the_upstream_hash():
    """vision_msgs 4.1.1 (Jazzy)'s Detection2DArray hash, computed by rosbags from the
    upstream .msg definitions."""
    assert _installed_hash("vision_msgs", "Detection2DArray") == (
        "RIHS01_214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968"
    )


# --- diagnostics ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "ns, expected",
    [("/saccade", "saccade/aif_planner: planner"), ("/", "aif_planner: planner"),
     ("/robot/head", "robot/head/aif_planner: planner")],
)  # fmt: skip
def test_diagnostic_status_names_group_under_the_node(ns, expected):
    assert msgs.diagnostic_status_name(ns, "aif_planner", "planner") == expected
    assert msgs.DIAGNOSTICS_TOPIC == "/diagnostics"
