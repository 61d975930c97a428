"""``saccade-agent --record``: every topic of the graph, as raw CDR bytes, into a bag."""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState, PointCloud2
from std_msgs.msg import Float32MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from saccade_ros.ros import qos
from saccade_ros.run.bag import BagWriter, OfferedQos

#: The agent's own topics (relative names), their types and the QoS their nodes publish
#: with; None for the camera's image, whose reliability is a camera_driver parameter.
AGENT_TOPICS: tuple[tuple[str, type, QoSProfile | None], ...] = (
    ("image_raw", Image, None),
    ("joint_states", JointState, qos.STATE_QOS),
    ("sim/ground_truth", String, qos.STATE_QOS),
    ("detections", PointCloud2, qos.DETECTIONS_QOS),
    ("debug_image", Image, qos.image_qos("reliable", 1)),
    ("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS),
    ("belief", Image, qos.BELIEF_QOS),
    ("belief_grid", Float32MultiArray, qos.BELIEF_QOS),
    ("/diagnostics", DiagnosticArray, qos.DIAGNOSTICS_QOS),
)


class BagRecorder:
    """Subscribe raw, through ``node``, to every topic in the graph and write the bytes into
    ``bag`` with their receive time.

    The agent's own topics (:data:`AGENT_TOPICS`) are subscribed at once, with the QoS its
    nodes publish with (``image_reliability`` is camera_driver's), so the bag holds them from
    their first message; other topics are found by graph discovery every 0.5 s. Discovery
    alone would subscribe up to 0.5 s after the first messages, and a planner-only replay of
    such a bag cannot reproduce the decisions taken on the frames whose joint states it lacks.
    """

    def __init__(self, node: Node, bag: BagWriter, image_reliability: str) -> None:
        self.node = node
        self.bag = bag
        self._group = MutuallyExclusiveCallbackGroup()
        self._recorded: dict[str, object] = {}
        self._unsupported: set[str] = set()
        self._qos_best_effort = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._qos_reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self._record_agent_topics(qos.image_qos(image_reliability, 1))
        node.create_timer(0.5, self.discover, callback_group=self._group)
        self.discover()

    def _record_agent_topics(self, image_qos: QoSProfile) -> None:
        for name, cls, offered in AGENT_TOPICS:
            offered = offered or image_qos
            topic = self.node.resolve_topic_name(name)
            msgtype = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
            register = (msgtype, [OfferedQos.of(offered)])
            self._subscribe(topic, cls, offered.reliability == ReliabilityPolicy.RELIABLE, register)

    def discover(self) -> None:
        """Subscribe the graph's topics not recorded yet (one type each, known to the bag)."""
        log = self.node.get_logger()
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._recorded or topic in self._unsupported or len(types) != 1:
                continue
            msgtype = types[0]
            if not self.bag.supports(msgtype):
                self._unsupported.add(topic)
                log.warn(f"not recording {topic}: unknown type {msgtype}")
                continue
            try:
                pkg, _, name = msgtype.split("/")
                cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
            except (ImportError, AttributeError, ValueError):
                self._unsupported.add(topic)
                log.warn(f"not recording {topic}: cannot import {msgtype}")
                continue
            pubs = self.node.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            offered = [OfferedQos.of(p.qos_profile) for p in pubs]
            try:
                self.bag.add_topic(topic, msgtype, offered)
            except ValueError:
                self.bag.add_topic(topic, msgtype)
            self._subscribe(topic, cls, reliable)

    def _subscribe(
        self,
        topic: str,
        cls: type,
        reliable: bool,
        register: tuple[str, list[OfferedQos]] | None = None,
    ) -> None:
        self._recorded[topic] = self.node.create_subscription(
            cls,
            topic,
            self._writer(topic, register),
            self._qos_reliable if reliable else self._qos_best_effort,
            raw=True,
            callback_group=self._group,
        )

    def _writer(
        self, topic: str, register: tuple[str, list[OfferedQos]] | None
    ) -> Callable[[bytes], None]:
        """The callback writing ``topic``'s messages; with ``register`` (type, offered QoS)
        it also adds the topic to the bag on its first message."""
        pending = [register] if register else []

        def write(data: bytes) -> None:
            if pending:
                self.bag.add_topic(topic, *pending.pop())
            self.bag.write(topic, time.time_ns(), data)

        return write
