"""Faults that must not stop aif_planner, reproduced over real DDS against the node process:
absurd joint angles, joint states from the future, a clock stepping back, invalid boxes and
clouds (docs/reliability.md lists the guarantees and these tests)."""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import Float32MultiArray
from test_aif_planner_node import cmd_ok, detections, last_diag, node_args
from trajectory_msgs.msg import JointTrajectory

from harness import NodeProcess
from saccade_ros.cameras.base import PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.ros import msgs, qos

NODE = "saccade_ros.nodes.aif_planner"
FUTURE = 2**31 - 1  # s: the largest builtin_interfaces/Time sec


class Rig:
    """The test plays a still camera (joint states at 50 Hz) and a detector (empty
    detections at 10 Hz, 30 ms older than the newest joint state), both on a clock that is
    ``time.time() + offset``, and collects the node's commands, belief and diagnostics."""

    def __init__(self, probe, pose=(0.05, 0.1)) -> None:
        self.probe = probe
        self.pose = pose
        self.offset = 0.0
        self.camera_on = self.detector_on = False
        self.js_pub = probe.publisher("joint_states", JointState, qos.STATE_QOS)
        self.det_pub = probe.publisher("detections", PointCloud2, qos.DETECTIONS_QOS)
        self.cmds = probe.subscribe("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
        self.grids = probe.subscribe("belief_grid", Float32MultiArray, qos.BELIEF_QOS)
        self.diags = probe.subscribe(msgs.DIAGNOSTICS_TOPIC, DiagnosticArray, qos.DIAGNOSTICS_QOS)
        probe.node.create_timer(0.02, self._camera_tick)
        probe.node.create_timer(0.1, self._detector_tick)

    def now(self) -> float:
        return time.time() + self.offset

    def joint_state(self, pan: float, tilt: float, stamp: float) -> None:
        self.js_pub.publish(msgs.joint_state_to_msg(PanTiltState(pan, tilt, stamp)))

    def _camera_tick(self) -> None:
        if self.camera_on:
            self.joint_state(*self.pose, self.now())

    def _detector_tick(self) -> None:
        if self.detector_on:
            self.det_pub.publish(detections(self.now() - 0.03))

    def start(self, node: NodeProcess) -> None:
        assert node.wait_for_output("aif_planner: grid", timeout=20), node.output()
        assert self.probe.wait_for_subscribers(self.js_pub, timeout=10), node.output()
        assert self.probe.wait_for_subscribers(self.det_pub, timeout=10), node.output()

    def diag(self) -> dict[str, str]:
        return last_diag(self.diags) if self.diags else {}

    def decisions(self) -> int:
        return int(self.diag().get("decisions", "0"))

    def wait_for_decisions(self, more_than: int, node: NodeProcess, timeout: float) -> bool:
        ok = self.probe.spin_until(lambda: self.decisions() > more_than, timeout=timeout)
        assert node.alive(), node.output()
        return ok

    def expect(self, node: NodeProcess, text: str, timeout: float = 5.0) -> None:
        """Spin (the camera and detector keep publishing) until the node printed ``text``."""
        found = self.probe.spin_until(lambda: text in node.output(), timeout=timeout)
        assert found, f"no {text!r} in:\n{node.output()}"
        assert node.alive(), node.output()


def test_absurd_joint_angles_are_rejected_and_never_kill_the_node(probe, node_env):
    rig = Rig(probe)
    with NodeProcess(NODE, node_args(), env=node_env) as node:
        rig.start(node)
        # a fresh node: the command timer sees only these (it died on 1e308 before)
        for pan, text in ((1e308, "pan 1e+308 rad"), (-1e308, "pan -1e+308 rad"),
                          (100.0, "pan 100 rad")):  # fmt: skip
            rig.joint_state(pan, 0.1, time.time())
            rig.expect(node, f"{text} is outside the joint limits [-0.9000, 0.9000] rad")
        probe.spin_for(0.6)  # two command-timer periods
        assert node.alive() and rig.cmds == [], node.output()
        # a running node: absurd states between good ones, detections arriving
        rig.camera_on = rig.detector_on = True
        assert rig.wait_for_decisions(0, node, timeout=10), node.output()
        seen = rig.decisions()
        for _ in range(3):
            for pan in (1e308, -1e308, 100.0):
                rig.joint_state(pan, 0.1, time.time())
                probe.spin_for(0.1)
        assert rig.wait_for_decisions(seen, node, timeout=5), node.output()
        assert int(rig.diag()["ignored_bad"]) >= 9
        assert rig.cmds and all(cmd_ok(c) for c in rig.cmds), [
            msgs.pan_tilt_from_cmd(c) for c in rig.cmds
        ]
        assert node.stop() == 0


def test_joint_states_from_the_future_never_stall_decisions(probe, node_env):
    rig = Rig(probe)
    with NodeProcess(NODE, node_args(), env=node_env) as node:
        rig.start(node)
        # the very first joint state comes from the future: the history restarts after
        # joint_state_reset_count (10) older ones, 0.2 s at 50 Hz
        rig.joint_state(*rig.pose, FUTURE)
        probe.spin_for(0.2)
        rig.camera_on = rig.detector_on = True
        rig.expect(node, "joint-state history restarted")
        assert rig.wait_for_decisions(0, node, timeout=5), node.output()
        # mid-run, one joint state from the future is held back and dropped: no pause
        seen = rig.decisions()
        rig.joint_state(*rig.pose, FUTURE)
        rig.expect(node, "held until a later stamp confirms it")
        assert rig.wait_for_decisions(seen + 3, node, timeout=3), node.output()
        assert rig.diag()["joint_state_resets"] == "1" and rig.diag()["_level"] == "0"
        assert node.stop() == 0


def test_a_clock_step_back_stalls_with_a_warning_then_decisions_resume(probe, node_env):
    rig = Rig(probe)
    # the camera's clock steps back 4 s (the planner's does not): joint states and
    # detections stay within max_stamp_age of the planner's clock; a reset count of 150
    # (3 s at 50 Hz, before the new clock catches up) makes the stall long enough for
    # diagnostics to escalate after decision_stall_sec
    args = node_args(
        max_stamp_age=6.0, joint_history_sec=7.0, joint_state_reset_count=150,
        decision_stall_sec=1.0,
    )  # fmt: skip
    with NodeProcess(NODE, args, env=node_env) as node:
        rig.start(node)
        rig.camera_on = rig.detector_on = True
        assert rig.wait_for_decisions(0, node, timeout=10), node.output()
        rig.offset = -4.0
        probe.spin_for(0.3)
        seen = rig.decisions()

        def warned() -> bool:
            return rig.diag().get("_level") == "1"

        assert probe.spin_until(warned, timeout=4), (node.output(), rig.diag())
        text = rig.diag()["_message"]
        assert text.startswith("no decision for "), text
        assert "while detections arrive" in text and "out_of_order" in text, text
        assert "joint state(s) rejected since the last decision" in text, text
        assert rig.decisions() == seen
        rig.expect(node, "the clock stepped back", timeout=5)
        assert rig.wait_for_decisions(seen, node, timeout=5), node.output()
        assert probe.spin_until(lambda: rig.diag().get("_level") == "0", timeout=3)
        assert rig.diag()["_message"] == "planning"
        assert node.stop() == 0


def one_box(x: float, score: float) -> Detections:
    return Detections(np.array([[x, 0.3, x + 0.1, 0.4]]), [score], [0])


def cloud(stamp: float, det: Detections, **changes) -> PointCloud2:
    msg = detections(stamp, det)
    for k, v in changes.items():
        setattr(msg, k, v)
    return msg


def invalid_clouds(stamp: float) -> list[tuple[PointCloud2, int, str]]:
    """(message, rows it rejects, warning text); 0 rows: the cloud itself is rejected."""
    two = Detections(np.array([[0.6, 0.3, 0.7, 0.4], [0.3, 0.3, 0.4, 0.4]]), [1.0, np.nan], [0, 0])
    field = PointField(name="score", offset=20, datatype=PointField.FLOAT32, count=1)
    aliased = [
        PointField(name=n, offset=0 if n == "score" else 4 * i, datatype=PointField.FLOAT32,
                   count=1)
        for i, n in enumerate(msgs.DETECTION_FIELDS)
    ]  # fmt: skip
    return [
        (cloud(stamp, one_box(0.3, math.nan)), 1, "1 of 1 detection row(s) rejected (1 non-fin"),
        (cloud(stamp, Detections([[310.0, 200.0, 330.0, 260.0]], [0.9], [0])), 1, "not normalised"),
        (cloud(stamp, two), 1, "1 of 2 detection row(s) rejected"),
        (cloud(stamp, one_box(0.3, 0.9), width=0), 0, "= 0 points carries 24 bytes"),
        (cloud(stamp, two, width=1, row_step=48), 0, "holds more than width 1 points"),
        (cloud(stamp, one_box(0.3, 0.9), fields=aliased), 0, "overlaps field 'score'"),
        (
            cloud(stamp, one_box(0.3, 0.9), fields=[*msgs._detection_fields(), field]),
            0,
            "['score'] more than once",
        ),
    ]  # fmt: skip


def test_invalid_boxes_and_clouds_never_move_the_belief(probe, node_env):
    rig = Rig(probe)
    with NodeProcess(NODE, node_args(), env=node_env) as node:
        rig.start(node)
        rig.camera_on = True
        assert probe.spin_until(lambda: len(rig.cmds) >= 1, timeout=10), node.output()
        probe.spin_for(0.3)  # settled
        # confirm a block: a person with score 1 (re-sent: the first may precede matching)
        for _ in range(5):
            rig.det_pub.publish(detections(rig.now() - 0.03, one_box(0.3, 1.0)))
            if rig.wait_for_decisions(0, node, timeout=1.0):
                break
        assert rig.decisions() == 1, (node.output(), rig.diag())
        assert probe.spin_until(lambda: rig.grids and max(rig.grids[-1].data) > 0.99, 3)
        belief = list(rig.grids[-1].data)
        for msg, rows, text in invalid_clouds(rig.now() - 0.03):
            bad, rejected = int(rig.diag()["ignored_bad"]), int(rig.diag()["rejected_rows"])
            n_grids = len(rig.grids)
            rig.det_pub.publish(msg)
            assert probe.spin_until(
                lambda b=bad: int(rig.diag()["ignored_bad"]) == b + 1, timeout=3
            ), (text, node.output())
            rig.expect(node, text)
            assert int(rig.diag()["rejected_rows"]) == rejected + rows, text
            assert probe.spin_until(lambda n=n_grids: len(rig.grids) > n, timeout=3)
            assert list(rig.grids[-1].data) == belief, text  # not learnt from
            assert rig.decisions() == 1
        assert node.output().count("skipping the whole message") >= 3
        assert node.stop() == 0
