"""yolo_detector and frames captured while the camera moves (skip_moving_frames), over real
DDS: with joint states saying "moving" no detections (and no debug image) are published for
those frames, counted skipped_moving; publishing resumes once the camera is still; without
joint states every frame is published and the diagnostics say they are not checked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skimage.data
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Image, JointState, PointCloud2

from harness import NodeProcess
from saccade_ros.cameras.base import PanTiltState
from saccade_ros.nodes.yolo_detector import PARAMETERS, settings_from_parameters
from saccade_ros.params_spec import defaults
from saccade_ros.planning.timing import JOINT_NAME_PARAMETERS, SETTLE_PARAMETERS
from saccade_ros.ros import msgs, qos

MODULE = "saccade_ros.nodes.yolo_detector"
STATUS = "saccade/yolo_detector: detector"
CONFIG = Path(__file__).resolve().parents[1] / "config"


def args(**kw) -> list[str]:
    """The node's arguments; frames subscribed reliable (a 512x512 frame goes as UDP
    fragments, which best effort may lose, and each test frame must arrive)."""
    kw = {"diagnostics_period": 0.2, "publish_debug_image": "true",
          "image_reliability": "reliable", **kw}  # fmt: skip
    out = ["--ros-args"]
    for k, v in kw.items():
        out += ["-p", f"{k}:={v}"]
    return out


def status(diags: list) -> dict[str, str]:
    return msgs.diagnostics_from_msg(diags[-1])[STATUS] if diags else {}


def astronaut(t: float) -> Image:
    """A frame with one person in it (bgr8), stamped ``t``."""
    pixels = np.ascontiguousarray(skimage.data.astronaut()[:, :, ::-1])
    return msgs.image_to_msg(pixels, "bgr8", msgs.make_header(t, "camera_optical"))


def stamps(received: list) -> list[float]:
    return [round(msgs.stamp_to_sec(m.header.stamp), 3) for m in received]


class Rig:
    """The probe's side: images, joint states, and what the detector publishes."""

    def __init__(self, probe) -> None:
        self.probe = probe
        self.images = probe.publisher("image_raw", Image, qos.image_qos())
        self.joints = probe.publisher("joint_states", JointState, qos.STATE_QOS)
        self.dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
        self.debug = probe.subscribe("debug_image", Image, qos.image_qos())
        self.diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
        self.sent_states = 0

    def ready(self, node: NodeProcess, joint_states: bool) -> None:
        assert self.probe.wait_for_subscribers(self.images, 1, 20), node.output()
        if joint_states:
            assert self.probe.wait_for_subscribers(self.joints, 1, 20), node.output()
        assert self.probe.wait_for_publishers("debug_image", 1, 20), node.output()
        self.probe.spin_for(0.5)  # discovery is seen from both ends within a few ms

    def states(
        self, t0: float, t1: float, pan0: float, pan1: float, speed: float, names=None
    ) -> None:
        """Joint states every 50 ms over [t0, t1], pan ramping from pan0 to pan1; wait until
        the detector has taken all of them (its diagnostics count them). ``names``: the pan
        and tilt joints' names, sent after an unrelated joint (default: pan, tilt only)."""
        n = round((t1 - t0) / 0.05) + 1
        for i in range(n):
            t = t0 + i * 0.05
            pan = pan0 + (pan1 - pan0) * i / max(n - 1, 1)
            msg = msgs.joint_state_to_msg(PanTiltState(pan, 0.0, t, speed, 0.0))
            if names is not None:
                msg.name = ["gripper", *names]
                msg.position = [0.3, *msg.position]
                msg.velocity = [0.0, *msg.velocity]
            self.joints.publish(msg)
            self.probe.spin_for(0.01)  # paced: the subscription keeps the last 10
        self.sent_states += n
        want = str(self.sent_states)
        assert self.probe.spin_until(lambda: status(self.diags).get("joint_states") == want, 10), (
            status(self.diags),
            want,
        )

    def frame(self, t: float, published: bool) -> None:
        """Send a frame stamped ``t``; wait for its detections, or for it to be skipped."""
        before = status(self.diags).get("skipped_moving", "0")
        self.images.publish(astronaut(t))
        if published:
            done = lambda: round(t, 3) in stamps(self.dets)  # noqa: E731
        else:
            done = lambda: status(self.diags).get("skipped_moving", "0") != before  # noqa: E731
        assert self.probe.spin_until(done, 20), (t, stamps(self.dets), status(self.diags))


def test_frames_captured_while_moving_are_not_published_and_publishing_resumes(probe, node_env):
    rig = Rig(probe)
    with NodeProcess(MODULE, args(), env=node_env) as node:
        rig.ready(node, joint_states=True)
        rig.states(1000.0, 1000.5, 0.0, 0.0, 0.0)  # still
        rig.frame(1000.45, published=True)
        rig.states(1000.55, 1001.0, 0.0, 0.45, 1.0)  # panning at 1 rad/s
        rig.frame(1000.8, published=False)
        rig.frame(1000.95, published=False)
        rig.states(1001.05, 1001.6, 0.45, 0.45, 0.0)  # still again
        rig.frame(1001.1, published=False)  # within the dwell time after the move
        rig.frame(1001.5, published=True)
        probe.spin_for(0.5)  # nothing else comes
        st = status(rig.diags)
        assert node.stop() == 0
    assert stamps(rig.dets) == [1000.45, 1001.5]
    assert all(len(msgs.detections_from_msg(m)) == 1 for m in rig.dets)  # the person
    # no debug image for a moving frame (the first still one may come before the node has
    # discovered the probe's debug_image subscription: drawn only for a subscriber)
    assert stamps(rig.debug)[-1:] == [1001.5] and set(stamps(rig.debug)) <= {1000.45, 1001.5}
    assert st["skipped_moving"] == "3" and st["frames"] == "2" and st["unchecked"] == "0", st
    assert st["motion_filter"] == "on" and st["_level"] == "0" and st["_message"] == "ok", st
    assert "frames captured while moving are not published" in node.output()


def test_the_joint_names_are_parameters_as_in_the_planner(probe, node_env):
    """A driver whose joints are called head_pan/head_tilt (beside others): with the same
    pan_joint/tilt_joint as the planner, the detector reads them and skips moving frames."""
    rig = Rig(probe)
    with NodeProcess(
        MODULE, args(pan_joint="head_pan", tilt_joint="head_tilt"), env=node_env
    ) as node:
        rig.ready(node, joint_states=True)
        names = ("head_pan", "head_tilt")
        rig.states(50.0, 50.5, 0.0, 0.0, 0.0, names=names)
        rig.frame(50.45, published=True)
        rig.states(50.55, 51.0, 0.0, 0.45, 1.0, names=names)
        rig.frame(50.8, published=False)
        st = status(rig.diags)
        assert node.stop() == 0
    assert stamps(rig.dets) == [50.45]
    assert st["joint_states_rejected"] == "0" and st["motion_filter"] == "on", st


def test_without_joint_states_every_frame_is_published_and_diagnostics_say_so(probe, node_env):
    rig = Rig(probe)
    with NodeProcess(MODULE, args(), env=node_env) as node:
        rig.ready(node, joint_states=False)
        for t in (50.0, 50.1, 50.2):
            rig.frame(t, published=True)
        assert probe.spin_until(lambda: status(rig.diags).get("frames") == "3", 5)
        st = status(rig.diags)
        assert node.stop() == 0
    assert stamps(rig.dets) == [50.0, 50.1, 50.2] and stamps(rig.debug)[-2:] == [50.1, 50.2]
    assert st["skipped_moving"] == "0" and st["unchecked"] == "3", st
    assert st["motion_filter"] == "no joint_states received: frames are not checked", st
    assert st["_level"] == "0" and "moving frames are published" in st["_message"], st


def test_with_skip_moving_frames_off_moving_frames_are_published(probe, node_env):
    rig = Rig(probe)
    with NodeProcess(MODULE, args(skip_moving_frames="false"), env=node_env) as node:
        rig.ready(node, joint_states=False)  # the node does not subscribe joint_states
        for i in range(12):  # panning fast the whole time
            rig.joints.publish(
                msgs.joint_state_to_msg(PanTiltState(0.05 * i, 0.0, 70.0 + 0.05 * i, 1.0, 0.0))
            )
            probe.spin_for(0.01)
        rig.frame(70.5, published=True)
        st = status(rig.diags)
        assert node.stop() == 0
    assert stamps(rig.dets) == [70.5]
    assert st["motion_filter"] == "off (skip_moving_frames is false)", st


def test_settle_parameters_are_the_planners_and_are_checked():
    values = defaults(PARAMETERS)
    settings = settings_from_parameters(values)
    assert settings.skip_moving_frames is True
    assert (settings.timing.settle_tolerance, settings.timing.dwell_time) == (0.01, 0.15)
    with pytest.raises(ValueError, match="parameter dwell_time"):
        settings_from_parameters({**values, "dwell_time": -1.0})
    from saccade_ros.nodes.aif_planner import PARAMETERS as PLANNER

    planner = {p.name: p for p in PLANNER}
    for spec in (*SETTLE_PARAMETERS, *JOINT_NAME_PARAMETERS):
        assert planner[spec.name] == spec and spec in PARAMETERS
    with pytest.raises(ValueError, match="parameter pan_joint"):
        settings_from_parameters({**values, "pan_joint": "tilt"})


@pytest.mark.parametrize("profile", ["sim", "tapo", "locobot"])
def test_every_profile_gives_the_detector_the_planners_settle_rule(profile):
    doc = yaml.safe_load((CONFIG / f"{profile}.yaml").read_text())
    detector = doc["/**/yolo_detector"]["ros__parameters"]
    planner = doc["/**/aif_planner"]["ros__parameters"]
    for spec in SETTLE_PARAMETERS:
        assert detector.get(spec.name, spec.default) == planner.get(spec.name, spec.default), (
            spec.name
        )
