"""aif_planner as a separate process over real DDS; the test plays camera and detector."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField
from std_msgs.msg import Float32MultiArray
from trajectory_msgs.msg import JointTrajectory

from harness import REPO, NodeProcess
from saccade_ros.cameras.base import PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.nodes.aif_planner import PARAMETERS, configs_from_parameters
from saccade_ros.params_spec import resolve
from saccade_ros.ros import msgs, qos

LIMITS = dict(pan_min=-0.9, pan_max=0.9, tilt_min=-0.2, tilt_max=0.6)
PARAMS = {
    **LIMITS,
    "hfov": 0.6,  # 6 x 4 blocks of 0.3 x 0.2 rad: FOV 2 x 2 blocks
    "vfov": 0.4,
    "grid_k": 6,
    "grid_l": 4,
    "dwell_time": 0.1,
    "max_stamp_age": 0.5,
    "command_period": 0.5,
    "warn_throttle_sec": 0.0,
    "diagnostics_period": 0.3,
}


def node_args(**extra):
    args = ["--ros-args"]
    for k, v in {**PARAMS, **extra}.items():
        args += ["-p", f"{k}:={v}"]
    return args


def cmd_ok(msg: JointTrajectory) -> bool:
    pan, tilt = msgs.pan_tilt_from_cmd(msg)
    return (
        math.isfinite(pan)
        and math.isfinite(tilt)
        and LIMITS["pan_min"] <= pan <= LIMITS["pan_max"]
        and LIMITS["tilt_min"] <= tilt <= LIMITS["tilt_max"]
    )


class FakeCamera:
    """Joint states at 50 Hz; moves toward the last command at 1.5 rad/s."""

    def __init__(self, probe, start=(0.0, 0.0), speed=1.5):
        self.probe = probe
        self.pan, self.tilt = start
        self.goal = start
        self.speed = speed
        self.moving = False
        self.settled_since = time.time()
        self.pub = probe.publisher("joint_states", JointState, qos.STATE_QOS)
        self.cmds = probe.subscribe("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
        self._seen = 0
        probe.node.create_timer(0.02, self._tick)

    def _tick(self):
        while self._seen < len(self.cmds):
            self.goal = msgs.pan_tilt_from_cmd(self.cmds[self._seen])
            self._seen += 1
        dp, dt = self.goal[0] - self.pan, self.goal[1] - self.tilt
        dist = math.hypot(dp, dt)
        step = self.speed * 0.02
        if dist > 1e-9:
            f = min(1.0, step / dist)
            self.pan += dp * f
            self.tilt += dt * f
            vp, vt = dp * f / 0.02, dt * f / 0.02
            self.settled_since = time.time()
        else:
            vp = vt = 0.0
        self.moving = dist > 1e-9
        state = PanTiltState(self.pan, self.tilt, time.time(), vp, vt, self.moving)
        self.pub.publish(msgs.joint_state_to_msg(state))

    def settled_for(self, seconds: float) -> bool:
        return not self.moving and time.time() - self.settled_since >= seconds


def detections(stamp: float, det: Detections | None = None) -> PointCloud2:
    det = Detections.empty() if det is None else det
    return msgs.detections_to_msg(det, msgs.make_header(stamp, "camera"))


def last_diag(diags):
    return msgs.diagnostics_from_msg(diags[-1])["saccade/aif_planner: planner"]


def test_search_step_and_timing_rule(probe, node_env):
    cam = FakeCamera(probe, start=(0.05, 0.1))
    det_pub = probe.publisher("detections", PointCloud2, qos.DETECTIONS_QOS)
    beliefs = probe.subscribe("belief", Image, qos.BELIEF_QOS)
    grids = probe.subscribe("belief_grid", Float32MultiArray, qos.BELIEF_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    with NodeProcess("saccade_ros.nodes.aif_planner", node_args(), env=node_env) as node:
        assert node.wait_for_output("aif_planner: grid 6x4", timeout=20), node.output()
        assert probe.wait_for_subscribers(det_pub, timeout=10), node.output()
        # the planner first settles the camera on the nearest grid fixation
        assert probe.spin_until(lambda: len(cam.cmds) >= 1, timeout=10), node.output()
        assert probe.spin_until(lambda: cam.settled_for(0.3), timeout=5)
        n_cmds = len(cam.cmds)

        def decided() -> bool:
            return bool(grids) and min(grids[-1].data) < 1e-6

        # The node's reader may match our writer a moment after our writer matched it (a
        # volatile sample sent in between is lost), so the frame is re-sent until a decision;
        # a copy still in flight then arrives while the camera moves and is ignored.
        for _ in range(5):
            det_pub.publish(detections(time.time()))
            if probe.spin_until(decided, timeout=1.0):
                break
        assert decided(), (node.output(), last_diag(diags) if diags else "no diagnostics")
        assert probe.spin_until(lambda: len(cam.cmds) > n_cmds, timeout=5)
        # a decision: the belief of the seen blocks dropped, the target moved elsewhere
        grid = grids[-1]
        assert [d.label for d in grid.layout.dim] == ["tilt", "pan"]
        assert [d.size for d in grid.layout.dim] == [4, 6]
        belief = np.array(grid.data).reshape(4, 6)
        assert belief.max() == 0.5 and (belief < 1e-6).sum() == 4  # a 2 x 2 FOV was seen
        assert beliefs, "no belief image"
        img, enc = msgs.image_from_msg(beliefs[-1])
        assert enc in ("rgb8", "mono8") and img.shape[:2] == (4 * 16, 6 * 16)
        new_goal = msgs.pan_tilt_from_cmd(cam.cmds[-1])
        assert new_goal != msgs.pan_tilt_from_cmd(cam.cmds[n_cmds - 1])
        # timing rule: a frame captured while the camera moves is ignored
        assert probe.spin_until(lambda: cam.moving, timeout=2)
        n_cmds = len(cam.cmds)
        det_pub.publish(detections(time.time()))
        probe.spin_for(0.3)
        assert probe.spin_until(
            lambda: len(diags) > 0 and int(last_diag(diags)["ignored_moving"]) >= 1, 3
        )
        d = last_diag(diags)
        assert d["decisions"] == "1" and d["mode"] == "search" and d["num_blocks"] == "24"
        # once settled, a frame is accepted again and the planner decides
        assert probe.spin_until(lambda: cam.settled_for(0.3), timeout=5)
        det_pub.publish(detections(time.time()))
        assert probe.spin_until(lambda: len(cam.cmds) > n_cmds, timeout=5), node.output()
        assert probe.spin_until(lambda: last_diag(diags)["decisions"] == "2", timeout=3)
        assert int(last_diag(diags)["blocks_covered"]) > 4
        # a lost command is recovered: the current target is re-sent without evidence
        n_cmds = len(cam.cmds)
        assert probe.spin_until(lambda: len(cam.cmds) >= n_cmds + 2, timeout=3)
        assert all(cmd_ok(c) for c in cam.cmds)
        assert node.alive()
        assert node.stop() == 0


def test_bad_input_warns_and_never_breaks_commands(probe, node_env):
    det_pub = probe.publisher("detections", PointCloud2, qos.DETECTIONS_QOS)
    js_pub = probe.publisher("joint_states", JointState, qos.STATE_QOS)
    cmds = probe.subscribe("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
    with NodeProcess("saccade_ros.nodes.aif_planner", node_args(), env=node_env) as node:
        assert node.wait_for_output("aif_planner: grid", timeout=20), node.output()
        assert probe.wait_for_subscribers(det_pub, timeout=10)
        assert probe.wait_for_subscribers(js_pub, timeout=10)

        def expect(text: str) -> None:
            assert node.wait_for_output(text, timeout=5), f"no {text!r} in:\n{node.output()}"
            assert node.alive(), node.output()

        # no joint states yet
        det_pub.publish(detections(time.time()))
        expect("no joint states received yet")
        assert cmds == []
        # unknown joint names; NaN joint position
        bad = JointState(name=["yaw", "pitch"], position=[0.0, 0.0])
        bad.header = msgs.make_header(time.time())
        js_pub.publish(bad)
        expect("must name joints 'pan' and 'tilt'")
        nan_js = JointState(name=["pan", "tilt"], position=[math.nan, 0.0])
        nan_js.header = msgs.make_header(time.time())
        js_pub.publish(nan_js)
        expect("non-finite pan")
        # a PointCloud2 without the expected fields
        cloud = PointCloud2(height=1, width=1, point_step=4, row_step=4, data=bytes(4))
        cloud.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)]
        det_pub.publish(cloud)
        expect("lacks field(s)")
        # now a still camera at 50 Hz
        t0 = time.time()
        probe.node.create_timer(
            0.02,
            lambda: js_pub.publish(msgs.joint_state_to_msg(PanTiltState(0.1, 0.1, time.time()))),
        )
        probe.spin_for(0.6)
        # NaN/inf fields and boxes outside [0, 1]
        weird = Detections(
            np.array(
                [[np.nan, 0.1, 0.2, 0.2], [0.1, 0.1, np.inf, 0.2], [-0.5, 1.2, 1.5, 1.8],
                 [0.4, 0.4, 0.6, 0.6]],
                np.float32,
            ),
            np.array([0.9, 0.9, 0.9, 0.7], np.float32),
            np.array([0, 0, 0, 0], np.int32),
        )  # fmt: skip
        det_pub.publish(detections(time.time() - 0.05, weird))
        expect("3 of 4 detection row(s) rejected")  # and the whole message skipped
        outside = Detections(np.array([[-0.2, 0.3, 0.5, 1.3]]), np.array([0.8]), np.array([0]))
        det_pub.publish(detections(time.time() - 0.04, outside))
        expect("outside [0, 1]")
        # out-of-order and stale stamps
        det_pub.publish(detections(time.time() - 0.3))
        expect("is not newer than the last accepted")
        det_pub.publish(detections(time.time() - 5.0))
        expect("s old (max_age")
        # an out-of-order joint state
        js_pub.publish(msgs.joint_state_to_msg(PanTiltState(0.1, 0.1, t0)))
        expect("out of order")
        probe.spin_for(0.5)
        assert node.alive(), node.output()
        assert cmds, "the planner never commanded despite accepted frames"
        assert all(cmd_ok(c) for c in cmds), [msgs.pan_tilt_from_cmd(c) for c in cmds]
        assert node.stop() == 0


@pytest.mark.parametrize(
    "profile, grid", [("sim", (9, 4, 3, 3)), ("tapo", (14, 3, 3, 3)), ("locobot", (8, 5, 3, 3))]
)
def test_profiles_configure_the_planner(profile, grid):
    params = yaml.safe_load((REPO / "config" / f"{profile}.yaml").read_text())
    # the node's own check: unknown names, types, ranges and choices
    values = resolve(PARAMETERS, params["/**/aif_planner"]["ros__parameters"])
    g, _, _, settings = configs_from_parameters(values)
    assert (g.K, g.L, g.W, g.H) == grid
    assert settings.limits.pan_min == g.pan_min and settings.limits.tilt_max == g.tilt_max


@pytest.mark.parametrize(
    "joints, error",
    [
        (("pan", "tilt"), None),
        (("head_pan", "head_tilt"), None),
        (("", "tilt"), "pan_joint/tilt_joint"),
        (("head", "head"), "pan_joint/tilt_joint"),
    ],
)
def test_joint_names_are_parameters(joints, error):
    values = resolve(PARAMETERS, {"pan_joint": joints[0], "tilt_joint": joints[1]})
    if error is not None:
        with pytest.raises(ValueError, match=error):
            configs_from_parameters(values)
        return
    settings = configs_from_parameters(values)[3]
    assert (settings.pan_joint, settings.tilt_joint) == joints


def test_node_loads_a_params_file(node_env):
    args = ["--ros-args", "--params-file", str(REPO / "config" / "tapo.yaml")]
    with NodeProcess("saccade_ros.nodes.aif_planner", args, env=node_env) as node:
        assert node.wait_for_output("grid 14x3 blocks", timeout=20), node.output()
        assert node.stop() == 0


@pytest.mark.parametrize(
    "override, expected",
    [
        (dict(belief_decay=1.5), "belief_decay"),
        (dict(grid_k=1.5), "parameter grid_k = 1.5 is a double: allowed is an int >= 0"),
        (dict(mode="patrol"), "parameter mode = 'patrol' is not one of the choices"),
    ],
)
def test_invalid_parameter_fails_at_startup_naming_it(node_env, override, expected):
    with NodeProcess("saccade_ros.nodes.aif_planner", node_args(**override), env=node_env) as node:
        deadline = time.monotonic() + 20
        while node.alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not node.alive()
        assert expected in node.output() and "invalid configuration" in node.output()
        assert "Traceback" not in node.output(), node.output()


def test_an_integer_for_a_double_is_accepted(node_env):
    args = node_args(preference=24)  # YAML 1 for 1.0
    with NodeProcess("saccade_ros.nodes.aif_planner", args, env=node_env) as node:
        assert node.wait_for_output("preference=24.0", timeout=20), node.output()
        assert node.stop() == 0


def test_repeated_bad_input_warns_once_per_throttle_period(probe, node_env):
    js_pub = probe.publisher("joint_states", JointState, qos.STATE_QOS)
    args = node_args(warn_throttle_sec=30.0)
    with NodeProcess("saccade_ros.nodes.aif_planner", args, env=node_env) as node:
        assert node.wait_for_output("aif_planner: grid", timeout=20), node.output()
        assert probe.wait_for_subscribers(js_pub, timeout=10)
        for _ in range(10):
            bad = JointState(name=["yaw", "pitch"], position=[0.0, 0.0])
            bad.header = msgs.make_header(time.time())
            js_pub.publish(bad)
            probe.spin_for(0.05)
        assert node.wait_for_output("must name joints", timeout=5), node.output()
        probe.spin_for(0.5)
        assert node.output().count("must name joints") == 1, node.output()
        # another kind of problem is not hidden by the first one's throttle
        cloud = PointCloud2(height=1, width=1, point_step=4, row_step=4, data=bytes(4))
        cloud.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)]
        det_pub = probe.publisher("detections", PointCloud2, qos.DETECTIONS_QOS)
        assert probe.wait_for_subscribers(det_pub, timeout=10)
        det_pub.publish(cloud)
        assert node.wait_for_output("lacks field(s)", timeout=5), node.output()
        assert node.alive() and node.stop() == 0


def test_the_policy_parameter_runs_a_comparison_policy_in_the_node(probe, node_env):
    # policy raster: the serpentine sweep, 0.5 s of still frames at each fixation, whatever
    # the detections say; the diagnostics name the policy
    from saccade_ros.planning.baselines import raster_order

    geometry, _, _, _ = configs_from_parameters(resolve(PARAMETERS, PARAMS))
    sweep = [geometry.fixation_angles(int(b)) for b in raster_order(geometry)[:3]]
    cam = FakeCamera(probe, start=sweep[0])
    det_pub = probe.publisher("detections", PointCloud2, qos.DETECTIONS_QOS)
    diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
    with NodeProcess(
        "saccade_ros.nodes.aif_planner", node_args(policy="raster"), env=node_env
    ) as node:
        assert node.wait_for_output("aif_planner: grid 6x4", timeout=20), node.output()
        assert probe.wait_for_subscribers(det_pub, timeout=10), node.output()

        def goals() -> list[tuple[float, float]]:
            out: list[tuple[float, float]] = []
            for c in cam.cmds:
                g = msgs.pan_tilt_from_cmd(c)
                if not out or max(abs(g[0] - out[-1][0]), abs(g[1] - out[-1][1])) > 1e-6:
                    out.append(g)
            return out

        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and len(goals()) < 3:  # a frame every 0.1 s
            det_pub.publish(detections(time.time()))
            probe.spin_for(0.1)
        got = np.array(goals()[:3])
        assert got.shape == (3, 2), (goals(), sweep, node.output())
        np.testing.assert_allclose(got, np.array(sweep), atol=1e-6)
        assert all(cmd_ok(c) for c in cam.cmds)
        assert probe.spin_until(lambda: bool(diags), timeout=5)
        assert last_diag(diags)["policy"] == "raster"
        assert node.stop() == 0
