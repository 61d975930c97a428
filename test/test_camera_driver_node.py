"""camera_driver over real DDS in its own process: rates, stamps, moves, bad commands."""

from __future__ import annotations

import json
import math
import time

import pytest

from harness import NodeProcess
from saccade_ros.ros import msgs, qos

pytest.importorskip("rclpy")

import itertools

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import CompressedImage, Image, JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

MODULE = "saccade_ros.nodes.camera_driver"
STATUS = "saccade/camera_driver: camera"  # its status on /diagnostics
# small frames and a fast start keep the test light; speeds make a move last ~0.5 s
ARGS = [
    "--ros-args",
    "-p", "width:=160", "-p", "height:=120", "-p", "frame_rate:=10.0",
    "-p", "pan_speed:=2.0", "-p", "tilt_speed:=1.0", "-p", "latency:=0.05",
]  # fmt: skip


def _started(node: NodeProcess, probe, topic: str = "joint_states") -> None:
    assert probe.wait_for_publishers(topic, timeout=20.0), node.output()


def test_streams_images_and_joint_states_with_capture_stamps(probe, node_env):
    images = probe.subscribe("image_raw", Image, qos.image_qos(depth=10))
    joints = probe.subscribe("joint_states", JointState, qos.STATE_QOS)
    truth = probe.subscribe("sim/ground_truth", String, qos.STATE_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    with NodeProcess(MODULE, ARGS, env=node_env) as node:
        _started(node, probe)
        assert probe.spin_until(lambda: len(images) >= 2 and len(diags) >= 1, 20.0), node.output()
        n_img, n_js = len(images), len(joints)
        t0 = time.monotonic()
        probe.spin_for(2.0)
        dt = time.monotonic() - t0
        img_rate, js_rate = (len(images) - n_img) / dt, (len(joints) - n_js) / dt
        assert node.stop() == 0, node.output()
    assert 7.0 <= img_rate <= 12.0, img_rate
    assert js_rate >= 20.0, js_rate
    img = images[-1]
    array, encoding = msgs.image_from_msg(img)
    assert array.shape == (120, 160, 3) and encoding == "bgr8"
    assert img.header.frame_id == "camera_optical_frame"
    stamps = [msgs.stamp_to_sec(m.header.stamp) for m in images]
    assert all(b > a for a, b in itertools.pairwise(stamps)), stamps
    # the sim captures on a 10 Hz grid: stamps are capture times, a multiple of 0.1 s apart
    gaps = [round((b - a) / 0.1, 6) for a, b in itertools.pairwise(stamps)]
    assert all(abs(g - round(g)) < 1e-3 for g in gaps), gaps
    state = msgs.pan_tilt_from_joint_state(joints[-1])
    assert (state.pan, state.tilt, state.moving) == (0.0, 0.0, False)
    # one ground-truth message per frame, with the frame's stamp
    doc = json.loads(truth[-1].data)
    assert set(doc) == {"stamp", "pan", "tilt", "scene_t", "targets"}
    assert 0.0 <= doc["scene_t"] < 30.0  # the scenario's clock: s since the first frame
    assert {json.loads(m.data)["stamp"] for m in truth} & set(stamps)
    (person,) = doc["targets"]
    assert person["class"] == "person" and person["in_view"] is False  # 40° left of the view
    d = msgs.diagnostics_from_msg(diags[-1])[STATUS]
    for key in ("driver", "state", "pan", "tilt", "moving", "frame_rate_hz", "commands",
                "rejected_commands"):  # fmt: skip
        assert key in d
    assert d["driver"] == "sim" and d["state"] == "streaming"


def test_compressed_images_are_encoded_only_while_someone_subscribes(probe, node_env):
    from saccade_ros.compressed_image import decode_image

    images = probe.subscribe("image_raw", Image, qos.image_qos(depth=10))
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    args = [*ARGS, "-p", "publish_compressed:=true", "-p", "jpeg_quality:=90"]
    with NodeProcess(MODULE, args, env=node_env) as node:
        _started(node, probe, "image_raw/compressed")
        # frames flow, nobody takes the JPEGs: none is encoded
        assert probe.spin_until(lambda: len(images) >= 5 and len(diags) >= 2, 20.0), node.output()
        idle = msgs.diagnostics_from_msg(diags[-1])[STATUS]["compressed_frames"]
        jpegs = probe.subscribe("image_raw/compressed", CompressedImage, qos.image_qos(depth=10))
        assert probe.spin_until(lambda: len(jpegs) >= 3, 20.0), node.output()
        n = len(diags)
        assert probe.spin_until(lambda: len(diags) > n, 5.0)
        busy = msgs.diagnostics_from_msg(diags[-1])[STATUS]["compressed_frames"]
        assert node.stop() == 0, node.output()
    assert idle == "0" and int(busy) >= 3, (idle, busy)
    stamps = {msgs.stamp_to_sec(m.header.stamp) for m in images}
    for msg in jpegs:
        assert msg.format == "bgr8; jpeg compressed bgr8"
        assert msg.header.frame_id == "camera_optical_frame"
        image, encoding = decode_image(msg.data, msg.format)
        assert image.shape == (120, 160, 3) and encoding == "bgr8"
    assert {msgs.stamp_to_sec(m.header.stamp) for m in jpegs} & stamps


def _cmd(names, positions) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(names)
    msg.points = [] if positions is None else [JointTrajectoryPoint(positions=list(positions))]
    return msg


def test_command_moves_then_settles_at_the_clamped_target(probe, node_env):
    joints = probe.subscribe("joint_states", JointState, qos.STATE_QOS)
    truth = probe.subscribe("sim/ground_truth", String, qos.STATE_QOS)
    pub = probe.publisher("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
    states = []

    def settled_at(pan: float, tilt: float):
        def done() -> bool:
            states.extend(msgs.pan_tilt_from_joint_state(m) for m in joints[len(states) :])
            return (
                any(s.moving for s in states)
                and not states[-1].moving
                and (states[-1].pan, states[-1].tilt) == pytest.approx((pan, tilt), abs=1e-9)
            )

        return done

    with NodeProcess(MODULE, ARGS, env=node_env) as node:
        _started(node, probe)
        assert probe.wait_for_subscribers(pub, timeout=20.0)
        # the one_person target is at pan 40° (0.698 rad), tilt 4°: look at it
        pub.publish(msgs.pan_tilt_cmd_to_msg(0.7, 0.07, 0.0))
        assert probe.spin_until(settled_at(0.7, 0.07), 10.0), node.output()
        probe.spin_for(0.3)
        seen = json.loads(truth[-1].data)
        n_first = len(states)
        # then a target beyond both limits: clamped to pan 90°, tilt 30°
        pub.publish(msgs.pan_tilt_cmd_to_msg(5.0, 5.0, 0.0))
        assert probe.spin_until(settled_at(math.pi / 2, math.pi / 6), 10.0), node.output()
        probe.spin_for(0.3)
        assert node.stop() == 0
        out = node.output()
    assert seen["pan"] == pytest.approx(0.7) and seen["targets"][0]["in_view"] is True
    assert seen["targets"][0]["box"] is not None
    moving = [s for s in states if s.moving]
    assert moving and all(abs(s.pan_velocity) <= 2.0 + 1e-9 for s in moving)
    assert any(s.moving for s in states[n_first:])
    assert all(-math.pi / 2 - 1e-9 <= s.pan <= math.pi / 2 + 1e-9 for s in states)
    assert all(-math.pi / 6 - 1e-9 <= s.tilt <= math.pi / 6 + 1e-9 for s in states)
    assert "clamped" in out


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (_cmd(["yaw", "pitch"], [0.5, 0.1]), "joint_names"),
        (_cmd(["pan", "tilt"], [math.nan, 0.1]), "non-finite"),
        (_cmd(["pan", "tilt"], None), "no points"),
    ],
)
def test_malformed_commands_warn_and_do_not_move(probe, node_env, msg, reason):
    joints = probe.subscribe("joint_states", JointState, qos.STATE_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    pub = probe.publisher("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
    with NodeProcess(MODULE, ARGS, env=node_env) as node:
        _started(node, probe)
        assert probe.wait_for_subscribers(pub, timeout=20.0)
        pub.publish(msg)
        assert node.wait_for_output("ignoring pan_tilt_cmd", 10.0), node.output()
        n = len(joints)
        probe.spin_until(lambda: len(diags) >= 2, 5.0)
        probe.spin_for(0.5)
        assert node.alive(), node.output()
        assert node.stop() == 0
        out = node.output()
    assert reason in out
    after = [msgs.pan_tilt_from_joint_state(m) for m in joints[n:]]
    assert after and all(s.pan == 0.0 and s.tilt == 0.0 and not s.moving for s in after)
    d = msgs.diagnostics_from_msg(diags[-1])[STATUS]
    assert d["rejected_commands"] == "1" and d["commands"] == "0"


def test_bad_parameters_fail_at_start_with_the_parameter_name(node_env):
    cases = [
        (["-p", "driver:=webcam"], "driver must be one of"),
        (["-p", "scenario:=no_such_world"], "unknown scenario 'no_such_world'"),
        (["-p", "pan_speed:=-1.0"], "pan_speed"),
        (["-p", "width:=wide"], "parameter width = 'wide' is a string: allowed is an int"),
        (["-p", "frame_rate:=500.0"], "parameter frame_rate = 500.0 is out of range"),
    ]
    for extra, text in cases:
        with NodeProcess(MODULE, ["--ros-args", *extra], env=node_env) as node:
            node.proc.wait(timeout=30)
            assert node.proc.returncode == 2, node.output()
            assert text in node.output(), node.output()


def test_a_registered_driver_gets_its_own_parameters_and_no_ground_truth(monkeypatch, domain_id):
    """The factory contract the hardware drivers plug into, in-process with a fake driver."""
    import sys
    import types

    import rclpy
    from rclpy.parameter import Parameter

    from saccade_ros.cameras import registry
    from saccade_ros.cameras.base import JointLimits, PanTiltState
    from saccade_ros.nodes.camera_driver import CameraDriverNode
    from saccade_ros.params_spec import ParamSpec

    built = {}

    class FakeCamera:
        limits = JointLimits(-1.0, 1.0, -0.5, 0.5)

        def read_frame(self, now):
            return None

        def read_state(self, now):
            return PanTiltState(0.0, 0.0, now)

        def command(self, pan, tilt, now):
            built.setdefault("commands", []).append((pan, tilt))

        def close(self):
            built["closed"] = True

    def make_camera(params):
        built["params"] = dict(params)
        return FakeCamera()

    module = types.ModuleType("fake_camera_driver")
    module.PARAMETERS = (ParamSpec("host", "localhost", "device address"),)
    module.COMMON_DEFAULTS = {"pan_speed": 0.5, "latency": 0.4, "tilt_max": 0.25}
    module.make_camera = make_camera
    monkeypatch.setitem(sys.modules, "fake_camera_driver", module)
    monkeypatch.setitem(registry.DRIVERS, "fake", "fake_camera_driver")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        node = CameraDriverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("driver", value="fake"),
                Parameter("fake.host", value="10.0.0.7"),
                Parameter("latency", value=0),  # an integer for a float parameter is fine
            ],
        )
        try:
            assert built["params"]["fake.host"] == "10.0.0.7"
            assert built["params"]["latency"] == 0.0 and built["params"]["width"] == 640
            # the driver's defaults for common parameters; an explicit value still wins
            assert built["params"]["pan_speed"] == 0.5 and built["params"]["tilt_max"] == 0.25
            assert node.get_parameter("pan_speed").value == 0.5
            assert node.get_namespace() == "/saccade" and node.get_name() == "camera_driver"
            topics = [n for n, _ in node.get_publisher_names_and_types_by_node(
                "camera_driver", "/saccade")]  # fmt: skip
            assert "/saccade/sim/ground_truth" not in topics
            assert node.get_parameter("fake.host").value == "10.0.0.7"
            assert node.get_parameter("latency").value == 0.0  # declared as the double
        finally:
            node.destroy_node()
        assert built["closed"]
    finally:
        rclpy.try_shutdown(context=ctx)
