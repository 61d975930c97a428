"""The agent's monitor node: it collects the run's samples from the agent's topics, keeps the
live status, and drives the video (:mod:`~saccade_ros.cli.live_video`) and, with a bag, the
recorder (:mod:`~saccade_ros.cli.recorder`). At the end it writes the report."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image, JointState, PointCloud2
from std_msgs.msg import Float32MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from saccade_ros.cli.live_video import FrameViewer, LiveVideo, Overlay
from saccade_ros.cli.recorder import BagRecorder
from saccade_ros.cli.status import LiveStatus, RecentDetections
from saccade_ros.ros import msgs, qos
from saccade_ros.run.bag import BagWriter
from saccade_ros.run.report import ReportConfig, write_report
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    PlannerSample,
    RunSamples,
    truth_from_json,
)


def raw_header_stamp(data: bytes) -> float:
    """Header stamp (s) of a CDR-serialised message whose first field is a std_msgs/Header."""
    if len(data) < 12:
        raise ValueError(f"message too short for a header ({len(data)} bytes)")
    fmt = "<iI" if data[1] == 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec + nsec * 1e-9


def planner_sample(values: Mapping[str, str], arrival: float) -> PlannerSample | None:
    """The planner's figures from one diagnostic status's key/values; None when the status
    is not the planner's (it has neither ``decisions`` nor ``fixation_block``)."""
    if "decisions" not in values and "fixation_block" not in values:
        return None
    return PlannerSample(
        arrival=arrival,
        mode=values.get("mode", ""),
        fixation_block=_int(values.get("fixation_block"), -1),
        decisions=_int(values.get("decisions"), 0),
        decision_rate_hz=_float(values.get("decision_rate_hz")),
        belief_entropy_bits=_float(values.get("belief_entropy_bits")),
        blocks_covered=_int(values.get("blocks_covered"), 0),
        num_blocks=_int(values.get("num_blocks"), 0),
    )


def _int(v: str | None, default: int) -> int:
    try:
        return int(float(v))
    except (TypeError, ValueError):
        return default


def _float(v: str | None) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _decode_image(data: bytes) -> tuple[np.ndarray, str]:
    return msgs.image_from_msg(deserialize_message(data, Image))


class MonitorNode(Node):
    """Collects what the report needs and keeps the live status; optionally records.

    Parameters
    ----------
    cfg : ReportConfig
    run_dir : path
        The run folder: the video, frame.png, metrics.json and summary.png go here.
    namespace : str
        The agent's namespace (the node is ``<namespace>/saccade_agent``).
    bag : BagWriter, optional
        Record every topic of the graph into it (:class:`~saccade_ros.cli.recorder.BagRecorder`).
    video : bool
        Write the video while the run goes (:class:`~saccade_ros.cli.live_video.LiveVideo`).
    image_reliability : str
        The reliability ``image_raw`` is subscribed (and recorded) with: camera_driver's, so
        that its images are recorded from the first one, or ``best_effort`` for a camera
        the agent does not start.
    joints : (str, str)
        The pan and tilt joint names in ``joint_states`` and ``pan_tilt_cmd`` (aif_planner's
        ``pan_joint``, ``tilt_joint``).
    view : FrameViewer, optional
        The live view (:class:`~saccade_ros.run.view.ViewServer`): gets the video's frames,
        drawn for it alone while someone looks when ``video`` is off.
    name : str
        The node's name (``saccade-view`` runs one beside an agent's).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``cli_args`` carries the agent's remappings).
    """

    def __init__(
        self,
        cfg: ReportConfig,
        run_dir: Path,
        namespace: str,
        bag: BagWriter | None = None,
        video: bool = True,
        image_reliability: str = "reliable",
        joints: tuple[str, str] = (msgs.PAN_JOINT, msgs.TILT_JOINT),
        view: FrameViewer | None = None,
        name: str = "saccade_agent",
        **kwargs: Any,
    ) -> None:
        super().__init__(name, namespace=namespace, **kwargs)
        self.cfg = cfg
        self.joints = joints
        self.run_dir = run_dir
        self.samples = RunSamples(t0=time.time())
        self.status = LiveStatus()
        self.overlay = Overlay(
            velocity_tolerance=cfg.velocity_tolerance, settle_tolerance=cfg.settle_tolerance
        )
        self._recent = RecentDetections()
        self.video = (
            LiveVideo(
                run_dir,
                cfg,
                self.overlay,
                self.status,
                self.samples.t0,
                _decode_image,
                self.get_logger(),
                record=video,
                view=view,
            )
            if video or view is not None
            else None
        )
        group = MutuallyExclusiveCallbackGroup()
        for cls, topic, callback, profile, raw in (
            (Image, "image_raw", self._on_image, qos.image_qos(image_reliability, 1), True),
            (PointCloud2, "detections", self._on_detections, qos.DETECTIONS_QOS, False),
            (JointTrajectory, "pan_tilt_cmd", self._on_cmd, qos.COMMAND_QOS, False),
            (JointState, "joint_states", self._on_joints, qos.STATE_QOS, False),
            (Float32MultiArray, "belief_grid", self._on_belief, qos.BELIEF_QOS, False),
            (String, "sim/ground_truth", self._on_truth, qos.STATE_QOS, False),
            (DiagnosticArray, msgs.DIAGNOSTICS_TOPIC, self._on_diag, qos.DIAGNOSTICS_QOS, False),
        ):
            self.create_subscription(cls, topic, callback, profile, raw=raw, callback_group=group)
        self.recorder = BagRecorder(self, bag, image_reliability) if bag is not None else None
        if self.video is not None:
            self.video.start()

    # -- callbacks: convert, note the sample, update the status ---------------------------
    def _on_image(self, data: bytes) -> None:
        try:
            stamp = raw_header_stamp(data)
        except ValueError as exc:
            self.get_logger().warn(f"bad image: {exc}", throttle_duration_sec=5.0)
            return
        self.samples.image_stamps.append(stamp)
        if self.video is not None:
            self.video.offer(data, stamp)

    def _on_detections(self, msg: PointCloud2) -> None:
        now = time.time()
        try:
            det = msgs.detections_from_msg(msg)
        except msgs.MessageError as exc:
            self.get_logger().warn(f"bad detections: {exc}", throttle_duration_sec=5.0)
            return
        stamp = msgs.stamp_to_sec(msg.header.stamp)
        self.samples.detections.append(DetectionSample(stamp, now, det))
        self.overlay.set_detections(det, stamp)
        self._recent.add(now, len(det))

    def _on_cmd(self, msg: JointTrajectory) -> None:
        try:
            pan, tilt = msgs.pan_tilt_from_cmd(msg, *self.joints)
        except msgs.MessageError as exc:
            self.get_logger().warn(f"bad command: {exc}", throttle_duration_sec=5.0)
            return
        stamp = msgs.stamp_to_sec(msg.header.stamp)
        self.samples.commands.append(
            CommandSample(time.time(), pan, tilt, stamp if stamp > 0 else math.nan)
        )

    def _on_joints(self, msg: JointState) -> None:
        try:
            st = msgs.pan_tilt_from_joint_state(msg, *self.joints)
        except msgs.MessageError as exc:
            self.get_logger().warn(f"bad joint state: {exc}", throttle_duration_sec=5.0)
            return
        speed = max(abs(st.pan_velocity), abs(st.tilt_velocity))
        self.samples.joints.append(JointSample(st.stamp, st.pan, st.tilt, st.moving, speed))
        self.status.pan, self.status.tilt = st.pan, st.tilt
        self.overlay.add_joint_state(st.pan, st.tilt, speed)

    def _on_belief(self, msg: Float32MultiArray) -> None:
        dims = [d.size for d in msg.layout.dim]
        data = np.asarray(msg.data, np.float32)
        if len(dims) != 2 or dims[0] * dims[1] != data.size:
            self.get_logger().warn(
                f"belief_grid layout {dims} does not match {data.size} values",
                throttle_duration_sec=5.0,
            )
            return
        self.overlay.belief = data.reshape(dims)

    def _on_truth(self, msg: String) -> None:
        try:
            truth = truth_from_json(msg.data)
        except ValueError as exc:
            self.get_logger().warn(str(exc), throttle_duration_sec=5.0)
            return
        self.overlay.truth = truth
        self.samples.truth.append(truth)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.time()
        # /diagnostics is shared by the whole graph: only this namespace's statuses
        ns = self.get_namespace().strip("/")
        for name, values in msgs.diagnostics_from_msg(msg).items():
            if ns and not name.startswith(f"{ns}/"):
                continue
            p = planner_sample(values, now)
            if p is not None:
                self.samples.planner.append(p)
                self.status.show_planner(p)

    # -- what the agent asks ---------------------------------------------------------------
    def live_status(self, window_s: float = 5.0) -> LiveStatus:
        """The status with perception rates over the last ``window_s`` seconds."""
        s = self.status
        s.perception_hz, s.boxes_per_s = self._recent.rates(time.time(), window_s)
        return s

    def finish(self) -> dict:
        """Close the video and write metrics.json and summary.png; return the metrics."""
        self.samples.t_end = time.time()
        video = self.video.close() if self.video is not None else None
        metrics = write_report(self.samples, self.cfg, self.run_dir)
        metrics["video"] = None if video is None else video.name
        return metrics
