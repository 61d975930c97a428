"""Named QoS profiles for every topic of the package (one place to read or change them)."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}


def image_qos(reliability: str = "reliable", depth: int = 1) -> QoSProfile:
    """Images: keep the newest ``depth`` frames (sensor-data style).

    The camera publishes ``reliable``: a reliable publisher serves both reliable and
    best-effort subscriptions, so any viewer can connect.
    """
    if reliability not in RELIABILITY:
        raise ValueError(f"reliability must be one of {sorted(RELIABILITY)}, got {reliability!r}")
    if depth < 1:
        raise ValueError(f"QoS depth must be >= 1, got {depth}")
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=RELIABILITY[reliability],
        durability=DurabilityPolicy.VOLATILE,
    )


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


STATE_QOS = _reliable(10)  # joint_states
DETECTIONS_QOS = _reliable(10)  # detections
COMMAND_QOS = _reliable(10)  # pan_tilt_cmd
BELIEF_QOS = _reliable(1)  # belief, belief_grid
DIAGNOSTICS_QOS = _reliable(10)  # diagnostics
DETECTION_OUTPUTS_QOS = _reliable(10)  # detections_2d, detections_markers
CAMERA_INFO_SUB_QOS = image_qos("best_effort", 1)  # camera_info at the planner: any publisher
# /tf and /tf_static as tf2_ros publishes them: dynamic volatile, static latched
TF_QOS = _reliable(100)
TF_STATIC_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
