"""The yolo_detector node as its own process over real DDS: frames in, detections out, bad input."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import skimage.data
from diagnostic_msgs.msg import DiagnosticArray
from perception_models import constant_model, end2end_model, int8_qdq_model
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CompressedImage, Image, PointCloud2

from harness import NodeProcess
from saccade_ros.nodes.yolo_detector import PARAMETERS, settings_from_parameters
from saccade_ros.params_spec import ParamError, defaults, resolve
from saccade_ros.process_tuning import set_frame_memory
from saccade_ros.ros import msgs, qos

MODULE = "saccade_ros.nodes.yolo_detector"
STATUS = "saccade/yolo_detector: detector"


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """One user cache for the module, so the SSD text graph is generated once."""
    return str(tmp_path_factory.mktemp("xdg_cache"))


@pytest.fixture
def env(node_env, cache_dir):
    node_env["XDG_CACHE_HOME"] = cache_dir
    return node_env


def params(**kw) -> list[str]:
    """The node's arguments. Frames are subscribed reliable unless a test says otherwise:
    the probe's frames go as UDP fragments (no shared-memory profile), and a test that sends
    one frame must not lose it (the node's default, best effort, has its own test)."""
    kw.setdefault("image_reliability", "reliable")
    args = ["--ros-args"]
    for k, v in kw.items():
        args += ["-p", f"{k}:={v}"]
    return args


def image_msg(array: np.ndarray, encoding: str, t: float) -> Image:
    return msgs.image_to_msg(array, encoding, msgs.make_header(t, "camera_optical"))


def wait_ready(
    node: NodeProcess, probe, pub, timeout: float = 20.0, outputs: tuple[str, ...] = ()
) -> None:
    """Wait until the node subscribes our images and, for each topic in ``outputs``, until
    its publisher is discovered (the node only draws debug images for a subscriber)."""
    assert probe.wait_for_subscribers(pub, 1, timeout), node.output()
    for topic in outputs:
        assert probe.wait_for_publishers(topic, 1, timeout), node.output()
    if outputs:
        probe.spin_for(0.5)  # discovery is seen from both ends within a few ms of each other


def latest_status(diags: list) -> dict[str, str]:
    assert diags, "no diagnostics received"
    return msgs.diagnostics_from_msg(diags[-1])[STATUS]


def test_frames_in_detections_out_with_the_same_stamp(probe, env):
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    debug = probe.subscribe("debug_image", Image, qos.image_qos())
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    args = params(publish_debug_image="true", diagnostics_period=0.5)
    with NodeProcess(MODULE, args, env=env) as node:
        wait_ready(node, probe, pub, outputs=("debug_image",))
        astronaut = np.ascontiguousarray(skimage.data.astronaut()[:, :, ::-1])  # as bgr8
        pub.publish(image_msg(astronaut, "bgr8", 100.25))
        assert probe.spin_until(lambda: len(dets) >= 1, 20), node.output()
        pub.publish(image_msg(skimage.data.coffee(), "rgb8", 101.5))
        assert probe.spin_until(lambda: len(dets) >= 2 and len(debug) >= 2, 20), node.output()
        assert probe.spin_until(lambda: diags and latest_status(diags)["frames"] == "2", 5), (
            [msgs.diagnostics_from_msg(d) for d in diags[-2:]],
            node.output(),
        )
        status = latest_status(diags)
        assert node.stop() == 0
    person, nothing = (msgs.detections_from_msg(m) for m in dets[:2])
    assert msgs.stamp_to_sec(dets[0].header.stamp) == pytest.approx(100.25)
    assert dets[0].header.frame_id == "camera_optical"
    assert len(person) == 1 and person.class_id[0] == 0 and person.score[0] > 0.85
    assert msgs.stamp_to_sec(dets[1].header.stamp) == pytest.approx(101.5)
    assert len(nothing) == 0
    assert msgs.stamp_to_sec(debug[0].header.stamp) == pytest.approx(100.25)
    assert (debug[0].height, debug[0].width, debug[0].encoding) == (512, 512, "bgr8")
    for key in (
        "backend",
        "providers",
        "frames",
        "dropped",
        "rate_hz",
        "latency_ms_median",
        "latency_ms_p90",
        "detections_last",
    ):
        assert key in status, status
    assert status["backend"] == "ssd" and status["detections_last"] == "0"
    assert float(status["latency_ms_median"]) > 0 and status["_level"] == "0"
    # The latency's parts: each measured, none longer than the whole.
    parts = ("wait", "preprocess", "inference", "postprocess")
    part_ms = [float(status[f"{name}_ms_median"]) for name in parts]
    assert all(0 <= ms <= float(status["latency_ms_p90"]) for ms in part_ms), status
    assert part_ms[1] > 0 and part_ms[2] > 0, status  # letterbox and inference take time


def opencv_mappings(pid: int) -> list[str]:
    """Files of OpenCV (the cv2 module, libopencv, its bundled libraries) mapped by ``pid``."""
    lines = Path(f"/proc/{pid}/maps").read_text().splitlines()
    paths = {line.split(maxsplit=5)[-1] for line in lines if len(line.split()) == 6}
    return sorted(p for p in paths if "cv2" in p or "opencv" in p.lower())


def test_onnx_backend_maps_boxes_to_the_original_image(probe, env, tmp_path):
    # 200x100 image on a 64x64 input: scale 0.32, 16 rows of padding on top.
    model = end2end_model(tmp_path / "tiny.onnx", [[6.4, 19.2, 32.0, 35.2, 0.9, 0]])
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    args = params(backend="onnx", model_path=str(model), threads=1)
    with NodeProcess(MODULE, args, env=env) as node:
        wait_ready(node, probe, pub)
        pub.publish(image_msg(np.zeros((100, 200, 3), np.uint8), "rgb8", 7.0))
        assert probe.spin_until(lambda: len(dets) >= 1, 15), node.output()
        pub.publish(image_msg(np.zeros((100, 200, 3), np.uint8), "bgr8", 8.0))
        assert probe.spin_until(lambda: len(dets) >= 2, 15), node.output()
        # An ONNX node without debug_image never loads OpenCV (~16 MB of peak RSS).
        assert opencv_mappings(node.proc.pid) == [], node.output()
        assert node.stop() == 0
    det = msgs.detections_from_msg(dets[0])
    np.testing.assert_allclose(det.xyxy, [[0.1, 0.1, 0.5, 0.6]], atol=1e-5)
    assert msgs.stamp_to_sec(dets[0].header.stamp) == pytest.approx(7.0)


def test_an_int8_model_on_uint8_grey_levels_runs_on_stock_onnxruntime(probe, env, tmp_path):
    rows = [[6.4, 19.2, 32.0, 35.2, 0.9, 0]]
    model = int8_qdq_model(tmp_path / "int8.onnx", layers=2, input_hw=(64, 64), rows=rows)
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    args = params(backend="onnx", model_path=str(model), threads=1, diagnostics_period=0.3)
    with NodeProcess(MODULE, args, env=env) as node:
        wait_ready(node, probe, pub)
        pub.publish(image_msg(np.zeros((100, 200, 3), np.uint8), "rgb8", 7.0))
        assert probe.spin_until(lambda: len(dets) >= 1, 15), node.output()
        assert probe.spin_until(lambda: diags and latest_status(diags)["frames"] == "1", 5)
        status = latest_status(diags)
        out = node.output()
        assert node.stop() == 0
    np.testing.assert_allclose(
        msgs.detections_from_msg(dets[0]).xyxy, [[0.1, 0.1, 0.5, 0.6]], atol=1e-5
    )
    assert status["providers"] == "CPUExecutionProvider", status
    assert "input=64x64 uint8" in out, out


def bad_frames() -> list[tuple[str, Image]]:
    good = image_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", 1.0)
    unsupported = image_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", 1.0)
    unsupported.encoding = "rgb16"
    short = image_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", 2.0)
    short.data = bytes(short.data)[:-7]
    empty = image_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", 3.0)
    empty.height, empty.width, empty.step, empty.data = 0, 0, 0, b""
    narrow_step = image_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", 4.0)
    narrow_step.step = 30
    return [
        ("unsupported image encoding 'rgb16'", unsupported),
        ("image data has 593 bytes, expected", short),
        ("empty image", empty),
        ("image step 30 < width 20", narrow_step),
        ("", good),
    ]


def feed_one_at_a_time(node, probe, pub, messages, dets, diags) -> tuple[dict[str, str], str]:
    """Publish ``messages`` one at a time (none replaced by the next), wait for the first
    detections and a diagnostics message after them; stop the node (exit 0, it was alive)
    and return its latest status and its output."""
    for msg in messages:
        pub.publish(msg)
        probe.spin_for(0.3)
    assert probe.spin_until(lambda: len(dets) >= 1, 10), node.output()
    probe.spin_for(0.7)
    status = latest_status(diags)
    out = node.output()
    assert node.alive()
    assert node.stop() == 0
    return status, out


def test_bad_frames_are_rejected_clearly_and_the_node_keeps_working(probe, env, tmp_path):
    model = end2end_model(tmp_path / "tiny.onnx", [[0, 0, 32, 32, 0.9, 0]])
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    args = params(backend="onnx", model_path=str(model), threads=1, diagnostics_period=0.3)
    frames = bad_frames()
    for i, (_, msg) in enumerate(frames):
        msg.header.stamp = msgs.sec_to_stamp(10.0 + i)
    with NodeProcess(MODULE, args, env=env) as node:
        wait_ready(node, probe, pub)
        status, out = feed_one_at_a_time(node, probe, pub, [m for _, m in frames], dets, diags)
    # Only the good frame produced a message: no empty "nothing there" for bad frames.
    assert len(dets) == 1 and msgs.stamp_to_sec(dets[0].header.stamp) == pytest.approx(14.0)
    for text, _ in frames[:-1]:
        assert text in out, (text, out)
    assert status["rejected"] == "4" and status["frames"] == "1" and status["_level"] == "1"
    assert "Traceback" not in out


def test_bytes_that_are_not_an_image_are_rejected_and_the_node_keeps_working(probe, env, tmp_path):
    model = end2end_model(tmp_path / "tiny.onnx", [[0, 0, 32, 32, 0.9, 0]])
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    args = params(backend="onnx", model_path=str(model), threads=1)
    good = serialize_message(image_msg(np.zeros((24, 32, 3), np.uint8), "rgb8", 21.0))
    with NodeProcess(MODULE, args, env=env) as node:
        wait_ready(node, probe, pub)
        pub.publish(good[:40])  # a truncated frame, as a broken bridge or recorder might send
        probe.spin_for(0.3)
        pub.publish(good)
        assert probe.spin_until(lambda: len(dets) >= 1, 10), node.output()
        out = node.output()
        assert node.stop() == 0
    assert [msgs.stamp_to_sec(m.header.stamp) for m in dets] == [21.0]
    assert "40 bytes that are not a serialized sensor_msgs/Image" in out
    assert "Traceback" not in out


def jpeg_msg(array: np.ndarray, encoding: str, t: float, quality: int = 90) -> CompressedImage:
    from saccade_ros.compressed_image import encode_jpeg

    data, fmt = encode_jpeg(array, encoding, quality)
    return CompressedImage(header=msgs.make_header(t, "camera_optical"), format=fmt, data=data)


def test_compressed_transport_finds_what_raw_finds_on_the_same_frame(probe, env):
    astronaut = np.ascontiguousarray(skimage.data.astronaut()[:, :, ::-1])  # as bgr8
    raw_pub = probe.publisher("/raw/image_raw", Image, qos.image_qos())
    jpeg_pub = probe.publisher("/jpeg/image_raw/compressed", CompressedImage, qos.image_qos())
    raw_dets = probe.subscribe("/raw/detections", PointCloud2, qos.DETECTIONS_QOS)
    jpeg_dets = probe.subscribe("/jpeg/detections", PointCloud2, qos.DETECTIONS_QOS)
    # reliable: a 512x512 raw frame goes as fragmented UDP, which best-effort may lose
    raw_args = [*params(image_reliability="reliable"), "-r", "__ns:=/raw"]
    jpeg_args = [*params(image_reliability="reliable", transport="compressed"), "-r", "__ns:=/jpeg"]
    with (
        NodeProcess(MODULE, raw_args, env=env) as raw,
        NodeProcess(MODULE, jpeg_args, env=env) as jp,
    ):
        wait_ready(raw, probe, raw_pub, outputs=("/raw/detections",))
        wait_ready(jp, probe, jpeg_pub, outputs=("/jpeg/detections",))
        raw_pub.publish(image_msg(astronaut, "bgr8", 30.5))
        jpeg_pub.publish(jpeg_msg(astronaut, "bgr8", 30.5, quality=80))  # the default
        assert probe.spin_until(lambda: raw_dets and jpeg_dets, 30), (raw.output(), jp.output())
        assert raw.stop() == 0 and jp.stop() == 0
    (r,), (j,) = raw_dets, jpeg_dets
    assert (
        msgs.stamp_to_sec(j.header.stamp)
        == pytest.approx(30.5)
        == msgs.stamp_to_sec(r.header.stamp)
    )
    assert j.header.frame_id == r.header.frame_id == "camera_optical"
    a, b = msgs.detections_from_msg(r), msgs.detections_from_msg(j)
    assert len(a) == len(b) == 1 and b.class_id[0] == a.class_id[0] == 0
    np.testing.assert_allclose(b.xyxy, a.xyxy, atol=0.02)
    assert abs(float(b.score[0]) - float(a.score[0])) < 0.05, (a.score, b.score)


def test_a_corrupt_jpeg_is_rejected_and_the_node_keeps_working(probe, env, tmp_path):
    model = end2end_model(tmp_path / "tiny.onnx", [[0, 0, 32, 32, 0.9, 0]])
    pub = probe.publisher("image_raw/compressed", CompressedImage, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    args = params(
        backend="onnx", model_path=str(model), threads=1, transport="compressed",
        diagnostics_period=0.3,
    )  # fmt: skip
    good = jpeg_msg(np.full((48, 64, 3), 90, np.uint8), "bgr8", 12.0)
    cut = CompressedImage(header=msgs.make_header(10.0, "c"), format=good.format)
    cut.data = bytes(good.data)[:30]  # a JPEG cut short, as a lossy link might leave it
    empty = CompressedImage(header=msgs.make_header(11.0, "c"), format="jpeg")
    with NodeProcess(MODULE, args, env=env) as node:
        wait_ready(node, probe, pub, outputs=("detections",))
        status, out = feed_one_at_a_time(node, probe, pub, [cut, empty, good], dets, diags)
    assert [msgs.stamp_to_sec(m.header.stamp) for m in dets] == [12.0]
    assert "30 bytes of compressed image (format 'bgr8; jpeg compressed bgr8')" in out, out
    assert "empty compressed image" in out, out
    assert status["rejected"] == "2" and status["frames"] == "1" and status["_level"] == "1"
    assert "Traceback" not in out


def corrupt(tmp_path):
    path = tmp_path / "corrupt.onnx"
    path.write_bytes(b"\x08\x07not an onnx model" * 8)
    return path


@pytest.mark.parametrize(
    ("make_model", "expected"),
    [
        (lambda tmp: tmp / "missing.onnx", "missing.onnx does not exist"),
        (corrupt, "could not load ONNX model"),
        (
            lambda tmp: constant_model(tmp / "weird.onnx", np.zeros((1, 7, 7, 7), np.float32)),
            "unknown output layout [1, 7, 7, 7]",
        ),
    ],
    ids=["missing", "corrupt", "unknown_layout"],
)
def test_model_problems_are_reported_at_start_up_without_crashing(
    probe, env, tmp_path, make_model, expected
):
    model = make_model(tmp_path)
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    args = params(backend="onnx", model_path=str(model), diagnostics_period=0.3)
    with NodeProcess(MODULE, args, env=env) as node:
        assert node.wait_for_output(expected, 15), node.output()
        wait_ready(node, probe, pub)
        pub.publish(image_msg(np.zeros((10, 20, 3), np.uint8), "rgb8", 1.0))
        assert probe.spin_until(lambda: len(diags) >= 2, 5)
        probe.spin_for(0.3)
        status = latest_status(diags)
        assert node.alive(), node.output()
        assert node.stop() == 0
    assert dets == []
    assert status["_level"] == "2" and expected in status["_message"]
    assert str(model.name) in status["_message"]


def test_incompatible_qos_is_a_clear_warning(probe, env, tmp_path):
    model = end2end_model(tmp_path / "tiny.onnx", [[0, 0, 32, 32, 0.9, 0]])
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = probe.publisher("image_raw", Image, best_effort)
    args = params(backend="onnx", model_path=str(model), image_reliability="reliable")
    with NodeProcess(MODULE, args, env=env) as node:
        assert node.wait_for_output("detector ready", 15), node.output()
        probe.spin_for(0.5)
        assert node.wait_for_output("offers QoS incompatible", 10), node.output()
        assert "image_reliability:=best_effort" in node.output()
        assert pub.get_subscription_count() == 0
        assert node.stop() == 0


def test_by_default_best_effort_and_reliable_cameras_both_match(probe, env):
    assert defaults(PARAMETERS)["image_reliability"] == "best_effort"
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    pubs = [probe.publisher("image_raw", Image, q) for q in (best_effort, qos.image_qos())]
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    small = np.ascontiguousarray(skimage.data.astronaut()[::4, ::4])  # 48 KB: one datagram
    with NodeProcess(MODULE, ["--ros-args", "-p", "threads:=1"], env=env) as node:
        for i, pub in enumerate(pubs):
            wait_ready(node, probe, pub)

            def sent_and_detected(pub=pub, t=200.0 + i) -> bool:  # best effort: resend
                pub.publish(image_msg(small, "rgb8", t))
                return any(msgs.stamp_to_sec(m.header.stamp) == t for m in dets)

            assert probe.spin_until(sent_and_detected, 20), node.output()
        assert "incompatible" not in node.output()
        assert node.stop() == 0


def test_only_the_newest_frame_is_processed(probe, env):
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    frame = np.ascontiguousarray(skimage.data.astronaut())
    with NodeProcess(MODULE, params(threads=1), env=env) as node:
        wait_ready(node, probe, pub)
        for i in range(15):  # a burst much faster than the detector (~30 ms a frame)
            pub.publish(image_msg(frame, "rgb8", 50.0 + i))
        assert probe.spin_until(
            lambda: any(msgs.stamp_to_sec(m.header.stamp) == pytest.approx(64.0) for m in dets),
            20,
        ), node.output()
        probe.spin_for(0.5)
        assert node.stop() == 0
    stamps = [msgs.stamp_to_sec(m.header.stamp) for m in dets]
    assert stamps == sorted(stamps) and len(stamps) < 15


def test_invalid_parameter_fails_at_start_up_naming_it(env):
    with NodeProcess(MODULE, params(image_reliability="sometimes"), env=env) as node:
        node.proc.wait(timeout=20)
        out = node.output()
    assert node.proc.returncode == 2, out
    assert "parameter image_reliability" in out and "Traceback" not in out


SHM_PROFILE = Path(__file__).resolve().parents[1] / "config" / "fastdds_shm.xml"
_NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_shm_profile_is_a_loopback_only_shared_memory_profile():
    root = ElementTree.parse(SHM_PROFILE).getroot()
    transports = {
        t.findtext("f:transport_id", namespaces=_NS): t
        for t in root.findall("f:transport_descriptors/f:transport_descriptor", _NS)
    }
    kinds = {tid: t.findtext("f:type", namespaces=_NS) for tid, t in transports.items()}
    assert sorted(kinds.values()) == ["SHM", "UDPv4"]
    shm = next(t for t in transports.values() if t.findtext("f:type", namespaces=_NS) == "SHM")
    # Two 1280x720 bgr8 frames in flight (the reliable writer keeps the last one) must fit.
    assert int(shm.findtext("f:segment_size", namespaces=_NS)) >= 2 * 1280 * 720 * 3
    udp = next(t for t in transports.values() if t.findtext("f:type", namespaces=_NS) == "UDPv4")
    allowed = [a.text for a in udp.findall("f:interfaceWhiteList/f:address", _NS)]
    assert allowed == ["127.0.0.1"]  # nothing leaves the machine
    (participant,) = root.findall("f:participant", _NS)
    assert participant.get("is_default_profile") == "true"
    rtps = participant.find("f:rtps", _NS)
    used = [t.text for t in rtps.findall("f:userTransports/f:transport_id", _NS)]
    assert sorted(used) == sorted(transports)
    assert rtps.findtext("f:useBuiltinTransports", namespaces=_NS) == "false"


def test_node_with_the_shm_profile_publishes_large_images_over_shared_memory(probe, env):
    env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(SHM_PROFILE))
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(SHM_PROFILE)
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    debug = probe.subscribe("debug_image", Image, qos.image_qos())
    frame = np.ascontiguousarray(
        np.resize(skimage.data.astronaut()[:, :, ::-1], (480, 640, 3))
    )  # 0.9 MB: larger than Fast DDS's default 512 KB shared-memory segment
    with NodeProcess(MODULE, params(publish_debug_image="true"), env=env) as node:
        wait_ready(node, probe, pub, outputs=("debug_image",))
        for i in range(3):
            pub.publish(image_msg(frame, "bgr8", 200.0 + i))
            assert probe.spin_until(lambda n=i: len(debug) > n, 20), node.output()
        segments = shm_segments_mb(node.proc.pid)
        assert node.stop() == 0
    assert [msgs.stamp_to_sec(m.header.stamp) for m in dets] == [200.0, 201.0, 202.0]
    assert (debug[-1].height, debug[-1].width) == (480, 640)
    if segments is not None:  # Linux: the profile's 8 MB segment is the node's own
        assert max(segments) >= 8.0, segments


def shm_segments_mb(pid: int) -> list[float] | None:
    """Sizes (MB) of the Fast DDS shared-memory segments mapped by ``pid`` (None: no /proc)."""
    maps = Path(f"/proc/{pid}/maps")
    if not maps.exists():
        return None
    sizes = []
    for line in maps.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 6 and parts[5].startswith("/dev/shm/fastrtps_") and "port" not in parts[5]:
            lo, hi = (int(x, 16) for x in parts[0].split("-"))
            sizes.append((hi - lo) / 2**20)
    return sizes


FRAME_MEMORY_PROBE = (
    "import resource, sys, numpy as np\n"
    "from saccade_ros.process_tuning import set_frame_memory\n"
    "set_frame_memory(sys.argv[1])\n"
    "def rss():\n"
    "    return int(next(l for l in open('/proc/self/status') if l.startswith('VmRSS'))"
    ".split()[1])\n"
    "def frame():\n"  # a node's frame: the received bytes and a middleware copy, both freed
    "    a = np.ones(2764800, np.uint8); b = np.ones(2764800, np.uint8); del a, b\n"
    "frame(); frame()\n"
    "faults, before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, rss()\n"
    "for _ in range(5):\n"
    "    frame()\n"
    "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults, rss() - before)\n"
)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_frame_memory_modes_trade_page_faults_for_resident_memory():
    faults, grown = {}, {}
    for mode in ("reuse", "release", "glibc"):
        done = subprocess.run(
            [sys.executable, "-c", FRAME_MEMORY_PROBE, mode],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        f, kib = done.stdout.split()
        faults[mode], grown[mode] = int(f), int(kib)
    pages = 2 * 2764800 // 4096  # one frame's two buffers
    # reuse: the freed pages serve the next frame; glibc's default trims them away each
    # frame and faults them in again (what cost the 720p node ~3.5 ms a frame); release
    # returns them too, by design.
    assert faults["reuse"] < 0.1 * 5 * pages, faults
    assert faults["glibc"] > 0.8 * 5 * pages and faults["release"] > 0.8 * 5 * pages, faults
    assert grown["release"] < 1024, grown  # KiB still resident after the last free


def test_frame_memory_parameter_is_checked():
    assert settings_from_parameters(defaults(PARAMETERS)).frame_memory == "reuse"
    with pytest.raises(ParamError, match="parameter frame_memory = 'keep' is not one of"):
        resolve(PARAMETERS, {"frame_memory": "keep"})
    with pytest.raises(ValueError, match="frame_memory must be one of"):
        set_frame_memory("keep")


def test_cpu_affinity_parameter_is_checked():
    values = defaults(PARAMETERS)
    assert settings_from_parameters(values).cpu_affinity == ()
    usable = sorted(os.sched_getaffinity(0))
    chosen = settings_from_parameters({**values, "cpu_affinity": [usable[-1], usable[-1]]})
    assert chosen.cpu_affinity == (usable[-1],)
    with pytest.raises(ValueError, match="parameter cpu_affinity: CPUs \\[4096\\] do not exist"):
        settings_from_parameters({**values, "cpu_affinity": [4096]})
    with pytest.raises(ValueError, match="parameter cpu_affinity: CPUs \\[-1\\] do not exist"):
        settings_from_parameters({**values, "cpu_affinity": [-1]})


def thread_cpus(pid: int) -> dict[str, str]:
    """Thread id -> the CPUs it may run on (``Cpus_allowed_list`` of its status)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/status") as f:
            line = next(ln for ln in f if ln.startswith("Cpus_allowed_list"))
        out[tid] = line.split(":", 1)[1].strip()
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread affinity: Linux")
def test_cpu_affinity_pins_every_thread_of_the_node(probe, env):
    """All threads, the middleware's and the worker's included, and the frames still flow."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one usable CPU: pinned and unpinned threads look the same")
    cpu = max(os.sched_getaffinity(0))
    pub = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    with NodeProcess(MODULE, params(cpu_affinity=f"[{cpu}]"), env=env) as node:
        wait_ready(node, probe, pub)
        pub.publish(image_msg(skimage.data.coffee(), "rgb8", 7.0))
        assert probe.spin_until(lambda: len(dets) >= 1, 20), node.output()
        cpus = thread_cpus(node.proc.pid)
        assert node.stop() == 0
    assert len(cpus) > 3 and set(cpus.values()) == {str(cpu)}, cpus
