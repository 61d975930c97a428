"""Live tuning: dynamic parameters on running nodes (``ros/params.py`` add_live_update).

The cores first (a retuned detector, a reconfigured planner agent, the sim at a new frame
rate), then each node over real DDS, set from a separate client node with rclpy's
``AsyncParameterClient`` (the SetParameters service ``ros2 param set`` calls): a valid set
takes effect, an out-of-range value, a wrong type and a read-only parameter are refused with
the reason, and nothing changed after a refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest
import skimage.data

from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.model import MODES, PlannerConfig, build_model

ASTRONAUT = np.ascontiguousarray(skimage.data.astronaut()[:, :, ::-1])  # one person, bgr8


# -- cores -----------------------------------------------------------------------------------


def test_a_retuned_detector_decodes_with_the_new_threshold_and_refuses_a_reload():
    from dataclasses import replace

    from saccade_ros.perception.detector import Detector, DetectorConfig

    detector = Detector(DetectorConfig(classes=("person",)))
    score = float(detector.detect(ASTRONAUT, "bgr8")[0].score[0])  # the packaged SSD: ~0.9
    strict = replace(detector.config, score_threshold=min(1.0, score + 0.05))
    detector.retune(strict)
    assert len(detector.detect(ASTRONAUT, "bgr8")[0]) == 0
    assert detector.config is strict and detector.decode.score_threshold == strict.score_threshold
    detector.retune(replace(strict, score_threshold=0.1, classes=()))
    assert len(detector.detect(ASTRONAUT, "bgr8")[0]) == 1 and detector.class_ids == ()
    with pytest.raises(ValueError, match="class 'car' is not one of the model's classes"):
        detector.decoding_for(replace(strict, classes=("car",)))
    with pytest.raises(ValueError, match="input_size cannot change on a loaded detector"):
        detector.decoding_for(replace(strict, input_size=320))
    assert detector.decode.score_threshold == 0.1  # a refusal changed nothing


def _steps(agent: Agent, n: int) -> None:
    rng = np.random.default_rng(3)
    for _ in range(n):
        conf = (rng.random(agent.geometry.num_cells) > 0.7) * 0.9
        agent.step(agent.target, conf)


def test_a_reconfigured_agent_keeps_its_belief_and_decides_with_the_new_model():
    geo = GridGeometry.from_fov(-1.0, 1.0, -0.4, 0.4, 0.6, 0.45, cells_across=3)
    agent = Agent(geo, PlannerConfig(mode="search", hit_rate=0.9, false_alarm_rate=0.05))
    _steps(agent, 5)
    belief, decisions, seen = agent.belief.copy(), agent.decisions, agent.seen.copy()
    new = PlannerConfig(mode="track", hit_rate=0.8, false_alarm_rate=0.1, saccade_cost=0.5)
    agent.reconfigure(new)
    assert agent.config is new and agent.model.config is new and agent.backend.model is agent.model
    np.testing.assert_array_equal(agent.belief, belief)
    assert agent.decisions == decisions and np.array_equal(agent.seen, seen)
    assert agent.model.llr_object == pytest.approx(build_model(geo, new).llr_object)
    # the next decision is the one an agent built with the new config takes from this belief
    twin = Agent(geo, new)
    for name in set(Agent.LEARNED) & set(vars(agent)):
        value = getattr(agent, name)
        setattr(twin, name, value.copy() if isinstance(value, np.ndarray) else value)
    twin._rng = np.random.default_rng(0)
    agent._rng = np.random.default_rng(0)
    conf = np.zeros(geo.num_cells)
    assert agent.step(agent.target, conf) == twin.step(twin.target, conf)
    np.testing.assert_allclose(agent.belief, twin.belief)


@pytest.mark.skipif("hunt" not in MODES, reason="the planner has no hunt mode")
def test_a_reconfigured_agent_in_the_same_mode_keeps_its_held_target():
    geo = GridGeometry.from_fov(-1.0, 1.0, -0.4, 0.4, 0.6, 0.45, cells_across=3)
    agent = Agent(geo, PlannerConfig(mode="hunt", hit_rate=0.9, false_alarm_rate=0.05))
    conf = np.zeros(geo.num_cells)
    conf[geo.centre_cell] = 0.95
    for i in range(6):
        agent.step(agent.target, conf, 0.1 * i)
    assert agent.held is not None
    held = agent.held
    agent.reconfigure(PlannerConfig(mode="hunt", hit_rate=0.9, false_alarm_rate=0.05, hold_time=2))
    assert agent.held == held and agent.submode == "track" and agent.config.hold_time == 2.0
    agent.reconfigure(PlannerConfig(mode="search"))  # a new mode: nothing held
    assert agent.held is None and agent.submode == "search"
    agent.reconfigure(PlannerConfig(mode="hunt"))  # hunt starts searching
    assert agent.held is None and agent.submode == "search"


def test_the_sim_takes_a_new_frame_rate_from_its_last_frame():
    from saccade_ros.cameras.sim import SimCameraConfig, SimPanTiltCamera

    cam = SimPanTiltCamera.from_scenario(
        "one_person", SimCameraConfig(frame_rate=10.0), seed=1
    )  # fmt: skip
    stamps = []
    for t in np.arange(100.0, 100.35, 0.01):
        frame = cam.read_frame(float(t))
        if frame is not None:
            stamps.append(frame.stamp)
    cam.set_frame_rate(2.0)
    assert cam.read_frame(100.5) is None  # one new period after the last frame (100.3)
    later = [cam.read_frame(t) for t in (100.8, 101.3, 101.31, 101.8)]
    assert stamps == pytest.approx([100.0, 100.1, 100.2, 100.3])
    assert [f.stamp if f else None for f in later] == pytest.approx([100.8, 101.3, None, 101.8])
    with pytest.raises(ValueError, match="frame_rate must be in"):
        cam.set_frame_rate(500.0)
    assert cam.config.frame_rate == 2.0


# -- nodes over DDS ---------------------------------------------------------------------------


class Params:
    """The probe's parameter client of one remote node (its SetParameters service)."""

    def __init__(self, probe, node: str) -> None:
        from rclpy.parameter_client import AsyncParameterClient

        self.probe = probe
        self.client = AsyncParameterClient(probe.node, f"/saccade/{node}")

    def ready(self, proc) -> None:
        assert self.probe.spin_until(lambda: self.client.services_are_ready(), 60), proc.output()

    def _wait(self, future):
        assert self.probe.spin_until(future.done, 30), "no answer from the parameter service"
        return future.result()

    def set(self, **values):
        """Set each value (one service call, each set on its own); the results."""
        from rclpy.parameter import Parameter

        future = self.client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        return self._wait(future).results

    def set_one(self, name: str, value):
        (result,) = self.set(**{name: value})
        return result

    def get(self, *names: str) -> dict:
        from rclpy.parameter import parameter_value_to_python

        values = self._wait(self.client.get_parameters(list(names))).values
        return {n: _plain(parameter_value_to_python(v)) for n, v in zip(names, values, strict=True)}


def _plain(value):
    return list(value) if isinstance(value, list | tuple) or hasattr(value, "tolist") else value


def _refused(result, *words: str) -> None:
    assert not result.successful, result
    for w in words:
        assert w in result.reason, result.reason


def _args(**kw) -> list[str]:
    out = ["--ros-args"]
    for k, v in kw.items():
        out += ["-p", f"{k}:={v}"]
    return out


def test_detector_takes_score_threshold_classes_and_debug_image_live(probe, node_env):
    from sensor_msgs.msg import Image, PointCloud2

    from harness import NodeProcess
    from saccade_ros.ros import msgs, qos

    images = probe.publisher("image_raw", Image, qos.image_qos())
    dets = probe.subscribe("detections", PointCloud2, qos.DETECTIONS_QOS)
    debug = probe.subscribe("debug_image", Image, qos.image_qos())
    params = Params(probe, "yolo_detector")

    def detections_at(t: float) -> int:
        """Send a frame stamped ``t``; the number of detections published for it."""
        images.publish(msgs.image_to_msg(ASTRONAUT, "bgr8", msgs.make_header(t, "camera")))
        stamped = lambda: [m for m in dets if msgs.stamp_to_sec(m.header.stamp) == t]  # noqa: E731
        assert probe.spin_until(lambda: stamped(), 30), (t, node.output())
        return len(msgs.detections_from_msg(stamped()[0]))

    args = _args(image_reliability="reliable", skip_moving_frames="false")
    with NodeProcess("saccade_ros.nodes.yolo_detector", args, env=node_env) as node:
        assert probe.wait_for_subscribers(images, 1, 60), node.output()
        params.ready(node)
        probe.spin_for(0.5)
        assert detections_at(10.0) == 1  # the person, score ~0.9
        assert params.set_one("score_threshold", 0.95).successful
        assert detections_at(11.0) == 0
        _refused(
            params.set_one("score_threshold", 1.5),
            "parameter score_threshold = 1.5 is out of range: allowed is a double in [0, 1]",
        )
        _refused(params.set_one("score_threshold", "high"), "= 'high' is a string")
        _refused(
            params.set_one("classes", ["car"]),
            "classes = ['car'] refused: class 'car' is not one of the model's classes",
        )
        _refused(params.set_one("model_path", "other.onnx"), "read-only parameter: model_path")
        assert params.get("score_threshold", "classes", "model_path") == {
            "score_threshold": 0.95, "classes": ["person"], "model_path": "",
        }  # fmt: skip
        assert detections_at(12.0) == 0  # nothing changed
        # an integer for the double, and the debug image turned on
        assert all(r.successful for r in params.set(score_threshold=0, publish_debug_image=True))
        assert params.get("score_threshold") == {"score_threshold": 0.0}
        assert probe.wait_for_publishers("debug_image", 1, 30), node.output()
        probe.spin_for(0.5)
        assert detections_at(13.0) >= 1  # the person, and at 0 whatever the SSD guesses
        assert probe.spin_until(lambda: debug, 20), node.output()
        assert msgs.stamp_to_sec(debug[-1].header.stamp) == 13.0
        assert node.stop() == 0
    out = node.output()
    assert "parameters set: score_threshold = 0.95 (was 0.5)" in out, out
    assert "parameters set: publish_debug_image = true (was false)" in out, out


def test_planner_switches_mode_live_and_refuses_what_its_model_cannot_take(probe, node_env):
    from diagnostic_msgs.msg import DiagnosticArray

    from harness import NodeProcess
    from saccade_ros.ros import msgs, qos

    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    params = Params(probe, "aif_planner")

    def mode() -> str:
        st = [msgs.diagnostics_from_msg(d).get("saccade/aif_planner: planner") for d in diags]
        st = [s for s in st if s]
        return st[-1]["mode"] if st else ""

    def mode_becomes(want: str) -> bool:
        n = len(diags)  # a status published after the set
        return probe.spin_until(lambda: len(diags) > n + 1 and mode() == want, 20)

    args = _args(mode="search", diagnostics_period=0.2)
    with NodeProcess("saccade_ros.nodes.aif_planner", args, env=node_env) as node:
        params.ready(node)
        assert mode_becomes("search"), node.output()
        assert params.set_one("mode", "track").successful
        assert mode_becomes("track"), diags[-1:]
        _refused(params.set_one("mode", "wander"), "parameter mode = 'wander' is not one of")
        _refused(
            params.set_one("false_alarm_rate", 1.0),  # in its range, but not below hit_rate
            "false_alarm_rate = 1.0 refused:",
            "hit_rate (1.0) must exceed false_alarm_rate (1.0)",
        )
        _refused(params.set_one("hit_rate", 1.5), "parameter hit_rate = 1.5 is out of range")
        _refused(params.set_one("preference", "high"), "parameter preference = 'high' is a string")
        _refused(params.set_one("grid_k", 5), "read-only parameter: grid_k")
        assert params.get("mode", "false_alarm_rate", "hit_rate", "preference", "grid_k") == {
            "mode": "track", "false_alarm_rate": 0.0, "hit_rate": 1.0, "preference": 24.0,
            "grid_k": 0,
        }  # fmt: skip
        # several at once, an int for a double among them
        assert all(r.successful for r in params.set(hit_rate=0.9, saccade_cost=1, mode="search"))
        assert mode_becomes("search"), diags[-1:]
        assert params.get("saccade_cost", "hit_rate") == {"saccade_cost": 1.0, "hit_rate": 0.9}
        assert node.stop() == 0
    out = node.output()
    assert "parameters set: mode = 'track' (was 'search')" in out, out
    assert "parameters set: saccade_cost = 1.0 (was 0.0)" in out, out


def test_camera_takes_new_rates_live(probe, node_env):
    from sensor_msgs.msg import Image

    from harness import NodeProcess
    from saccade_ros.ros import msgs, qos

    images = probe.subscribe("image_raw", Image, qos.image_qos(depth=10))
    params = Params(probe, "camera_driver")

    def stamps_from(n: int) -> list[float]:
        return [msgs.stamp_to_sec(m.header.stamp) for m in images[n:]]

    args = _args(frame_rate=10.0, width=160, height=120, publish_ground_truth="false",
                 publish_tf="false")  # fmt: skip
    with NodeProcess("saccade_ros.nodes.camera_driver", args, env=node_env) as node:
        params.ready(node)
        assert probe.spin_until(lambda: len(images) >= 4, 30), node.output()
        assert params.set_one("frame_rate", 2).successful  # an int for the double
        n = len(images)
        assert probe.spin_until(lambda: len(stamps_from(n)) >= 3, 30), node.output()
        new = stamps_from(n)
        _refused(
            params.set_one("frame_rate", 500.0),
            "parameter frame_rate = 500.0 is out of range: allowed is a double in [0.1, 240]",
        )
        _refused(params.set_one("driver", "tapo"), "read-only parameter: driver")
        assert params.set_one("joint_state_rate", 100.0).successful
        assert params.get("frame_rate", "joint_state_rate") == {
            "frame_rate": 2.0, "joint_state_rate": 100.0,
        }  # fmt: skip
        assert node.stop() == 0
    # the sim's capture times: on the 10 Hz schedule, then the 2 Hz one (a frame may be
    # skipped when the loaded machine falls behind, never re-timed)
    gaps = np.diff(new[1:])  # the first may still be one of the 10 Hz frames
    assert all(math.isclose(g / 0.5, round(g / 0.5), abs_tol=1e-3) and g > 0.4 for g in gaps), new
    out = node.output()
    assert "parameters set: frame_rate = 2.0 (was 10.0)" in out, out
    assert "parameters set: joint_state_rate = 100.0 (was 30.0)" in out, out


def test_camera_re_creates_its_timers(domain_id):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from saccade_ros.nodes.camera_driver import CameraDriverNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        node = CameraDriverNode(
            context=ctx, parameter_overrides=[Parameter("publish_ground_truth", value=False)]
        )
        try:
            frame, joint = node._frame_timer, node._joint_timer
            ok = node.set_parameters_atomically(
                [Parameter("frame_rate", value=5.0), Parameter("joint_state_rate", value=50)]
            )
            assert ok.successful, ok.reason
            assert node._frame_timer is not frame and node._joint_timer is not joint
            assert node._frame_timer.timer_period_ns == 100_000_000  # polled at 2 x 5 Hz
            assert node._joint_timer.timer_period_ns == 20_000_000
            assert node.camera.config.frame_rate == 5.0 and node.config.joint_state_rate == 50.0
            refused = node.set_parameters([Parameter("joint_state_rate", value=5.0)])[0]
            assert not refused.successful and "is out of range" in refused.reason
            assert node._joint_timer.timer_period_ns == 20_000_000
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
