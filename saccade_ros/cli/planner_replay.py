"""``saccade-replay --planner-only``: a bag's detections and joint states through the
planner core, without a ROS graph (rclpy only deserialises the recorded messages)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from saccade_ros.params_spec import defaults
from saccade_ros.run.bag import BagDamage, bag_topics, read_bag, undecodable_damage


@dataclass(frozen=True)
class Decision:
    """One planner decision during a planner-only replay."""

    stamp: float
    fixation: int
    target: int
    pan: float
    tilt: float

    def line(self) -> str:
        """The printed form (stable, so two replays can be compared with ``diff``)."""
        return (
            f"{self.stamp:.6f} fixation {self.fixation:3d} -> target {self.target:3d} "
            f"pan {self.pan:+.6f} tilt {self.tilt:+.6f}"
        )


def find_topic(types: dict[str, str], suffix: str, msgtype: str) -> str:
    """The bag topic ending in ``/suffix`` with type ``msgtype`` (e.g. /saccade/detections)."""
    cands = [t for t, ty in types.items() if t.rsplit("/", 1)[-1] == suffix and ty == msgtype]
    if len(cands) != 1:
        raise ValueError(
            f"need exactly one {msgtype} topic named */{suffix} in the bag, found {cands}; "
            f"bag topics: {sorted(types)}"
        )
    return cands[0]


def planner_replay(
    path: str | Path,
    params: dict,
    on_damage: Callable[[BagDamage], None] = lambda d: None,
) -> Iterator[Decision]:
    """Run the bag's detections and joint states through the planner core, deterministically;
    yield each decision as it is taken.

    Each detection message goes through
    :meth:`EvidencePipeline.process <saccade_ros.planning.evidence.EvidencePipeline.process>`,
    the very core ``aif_planner``'s detection callback calls: clean-up, the timing rule, the
    agent's update at the pose of capture, the clamped command for the chosen block. Messages
    are taken in recorded order; "now" for the staleness test is the recorded receive time,
    so the result depends only on the bag and the parameters. Messages the node would
    reject are skipped, as the node skips them; bytes that do not deserialise at all and
    damaged parts of the bag are skipped too and passed to ``on_damage``.

    Parameters
    ----------
    path : path
        The bag.
    params : dict
        aif_planner parameter values (the profile's, plus overrides); missing ones take the
        node's defaults.
    on_damage : callable, optional
        Told about each skipped undecodable message and each damaged place of the bag.
    """
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState, PointCloud2

    from saccade_ros.nodes import aif_planner
    from saccade_ros.planning.evidence import EvidencePipeline
    from saccade_ros.ros import msgs

    values = defaults(aif_planner.PARAMETERS)
    unknown = sorted(set(params) - set(values))
    if unknown:
        raise ValueError(f"unknown aif_planner parameters {unknown}")
    values.update(params)
    geometry, planner_cfg, timing, settings = aif_planner.configs_from_parameters(values)
    core = EvidencePipeline(geometry, planner_cfg, timing, settings.limits)

    types = bag_topics(path)
    det_topic = find_topic(types, "detections", "sensor_msgs/msg/PointCloud2")
    js_topic = find_topic(types, "joint_states", "sensor_msgs/msg/JointState")
    for m in read_bag(path, [det_topic, js_topic], on_damage):
        try:
            msg = deserialize_message(m.data, JointState if m.topic == js_topic else PointCloud2)
        except Exception as exc:  # rclpy raises RMWError (a RuntimeError) for broken bytes
            on_damage(undecodable_damage(m, exc))
            continue
        try:
            if m.topic == js_topic:
                core.add_joint_state(
                    msgs.pan_tilt_from_joint_state(msg, settings.pan_joint, settings.tilt_joint)
                )
                continue
            stamp = msgs.checked_stamp_to_sec(msg.header.stamp, "detections")
            det = msgs.detections_from_msg(msg)
        except msgs.MessageError:
            continue
        result = core.process(det, stamp, m.timestamp_ns * 1e-9)
        if result.decided:
            yield Decision(stamp, result.fixation, result.target, *result.command)
