"""ROS 2 node ``aif_planner``: detections + joint states in, pan/tilt commands and belief out."""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2
from std_msgs.msg import Float32MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from saccade_ros.cameras.base import JointLimits
from saccade_ros.geometry import GridGeometry
from saccade_ros.params_spec import ParamSpec
from saccade_ros.planning.baselines import POLICIES, build_pipeline
from saccade_ros.planning.evidence import INVALID, REJECTED, StallMonitor
from saccade_ros.planning.fov import ADOPT, MISMATCH, CameraFov, FovChoice
from saccade_ros.planning.model import (
    ACTION_SELECTION,
    BACKENDS,
    MODES,
    TRACK_TARGETS,
    PlannerConfig,
)
from saccade_ros.planning.timing import (
    ACCEPTED,
    JOINT_NAME_PARAMETERS,
    MOVING,
    SETTLE_PARAMETERS,
    TimingConfig,
)
from saccade_ros.ros import msgs, qos
from saccade_ros.ros.params import add_live_update, declare_all
from saccade_ros.ros.runner import run_node

#: Every parameter in one place. The grid, backend, timing and topics are read-only (restart
#: to change); the model's (read_only=False) a running planner takes, its belief kept
#: (add_live_update). docs/parameters.md is generated from this tuple
#: (scripts/gen_param_docs.py).
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("pan_min", -math.pi / 2, "rad: lowest pan the planner may command (grid edge)"),
    ParamSpec("pan_max", math.pi / 2, "rad: highest pan the planner may command (grid edge)"),
    ParamSpec("tilt_min", -math.pi / 6, "rad: lowest tilt (camera up) the planner may command"),
    ParamSpec("tilt_max", math.pi / 6, "rad: highest tilt (camera down) the planner may command"),
    ParamSpec(
        "hfov",
        math.radians(60.0),
        "rad: camera horizontal field of view, used when no camera_info comes before the first"
        " decision",
    ),
    ParamSpec(
        "vfov",
        math.radians(45.0),
        "rad: camera vertical field of view, used when no camera_info comes before the first"
        " decision",
    ),
    ParamSpec(
        "camera_info_wait",
        0.0,
        "s after start the first decision waits for camera_info (0 = decide at once; the FOV of"
        " a camera_info that comes before the first decision is used either way)",
        range=(0.0, None),
    ),
    ParamSpec("grid_k", 0, "blocks along pan; 0 = range / (hfov / cells_across)", range=(0, None)),
    ParamSpec("grid_l", 0, "blocks along tilt; 0 = range / (vfov / cells_across)", range=(0, None)),
    ParamSpec(
        "cells_across", 3, "FOV cells across the image when grid_k/grid_l are 0", range=(1, None)
    ),
    ParamSpec("fov_w", 0, "FOV width in blocks; 0 = round(hfov / block width)", range=(0, None)),
    ParamSpec("fov_h", 0, "FOV height in blocks; 0 = round(vfov / block height)", range=(0, None)),
    ParamSpec(
        "mode",
        "search",
        "search (target anywhere in view), track (target centred) or hunt (search until "
        "found, then track; search again when lost)",
        choices=MODES,
        read_only=False,
    ),
    ParamSpec(
        "target_classes",
        [0],
        "detector class ids that count as the target (COCO 0 = person)",
        read_only=False,
    ),
    ParamSpec("backend", "numpy", "planning backend", choices=BACKENDS),
    ParamSpec(
        "policy",
        "aif",
        "who chooses where to look: aif = the active-inference planner; raster, "
        "centre_on_detection = the comparison policies of docs/function.md",
        choices=POLICIES,
    ),
    ParamSpec(
        "preference",
        24.0,
        "C: log-preference (nats) for seeing the target in a preferred cell",
        read_only=False,
    ),
    ParamSpec(
        "track_preference",
        24.0,
        "hunt: C (nats) for the held target centred; below a fresh view's information gain "
        "the camera glances at unexplored space",
        read_only=False,
    ),
    ParamSpec("prior_present", 0.5, "D: prior P(target present) per block, in (0, 1)"),
    ParamSpec(
        "hit_rate",
        1.0,
        "sensor model: P(detection | target present); 1 = the paper",
        range=(0.0, 1.0),
        read_only=False,
    ),
    ParamSpec(
        "false_alarm_rate",
        0.0,
        "sensor model: P(detection | absent); 0 = the paper",
        range=(0.0, 1.0),
        read_only=False,
    ),
    ParamSpec(
        "belief_decay",
        0.0,
        "per decision, fraction by which beliefs relax toward the prior, in [0, 1)",
        range=(0.0, 1.0),
        read_only=False,
    ),
    ParamSpec(
        "belief_relax_time",
        0.0,
        "s: time constant with which unseen blocks relax toward prior_present; 0 = never",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "target_speed",
        0.0,
        "rad/s: random-walk speed of a target along pan; belief spreads to neighbouring blocks",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "target_speed_tilt",
        0.0,
        "rad/s: random-walk speed of a target along tilt",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "evidence_time",
        0.0,
        "s: a frame counts as a full look this long after the previous one (less when "
        "sooner); 0 = every frame",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "planning_horizon",
        0.1,
        "s (> 0): elapsed time the policy evaluation predicts over (one decision ahead)",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "partial_visibility",
        False,
        "weight each block's evidence by its visible fraction at the pose of capture",
        read_only=False,
    ),
    ParamSpec(
        "persistent_position",
        False,
        "a target keeps its place in its block: re-seeing the same part adds only missed "
        "detections (partial_visibility)",
        read_only=False,
    ),
    ParamSpec(
        "edge_margin",
        0.0,
        "fraction of the image at each border where a target is cut off (partial_visibility)",
        range=(0.0, 0.49),
        read_only=False,
    ),
    ParamSpec(
        "found_threshold",
        0.9,
        "hunt: P(present) at which a block is a found target",
        range=(0.0, 1.0),
        read_only=False,
    ),
    ParamSpec(
        "lost_threshold",
        0.5,
        "hunt: the held target is lost when its belief is below this and it was not detected "
        "for hold_time",
        range=(0.0, 1.0),
        read_only=False,
    ),
    ParamSpec(
        "hold_time",
        0.0,
        "s: hunt keeps a held target this long after its last detection (missed frames)",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "hold_speed",
        0.0,
        "rad/s: hunt holds a target moving this fast twice as strongly (no glances away)",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "track_target",
        "first",
        "hunt: which found target to hold: first (found first), nearest, most_confident",
        choices=TRACK_TARGETS,
        read_only=False,
    ),
    ParamSpec(
        "fine_pointing",
        False,
        "while tracking, point at the target's detection instead of the block centre",
        read_only=False,
    ),
    ParamSpec(
        "pointing_deadband",
        0.08,
        "fraction of the image the target may drift from the commanded point before re-pointing",
        range=(0.0, 0.49),
        read_only=False,
    ),
    ParamSpec(
        "pointing_lead_time",
        0.0,
        "s: point where a tracked target will be this much later (its measured velocity)",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "saccade_cost",
        0.0,
        "nats per block of saccade length subtracted from -EFE",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec(
        "action_selection",
        "deterministic",
        "deterministic (argmax) or stochastic (softmax)",
        choices=ACTION_SELECTION,
        read_only=False,
    ),
    ParamSpec(
        "gamma",
        16.0,
        "policy precision for stochastic action selection (> 0)",
        range=(0.0, None),
        read_only=False,
    ),
    ParamSpec("seed", 0, "seed of the stochastic action sampler", range=(0, None)),
    *SETTLE_PARAMETERS,
    ParamSpec("max_stamp_age", 1.0, "s: detections older than this are stale and ignored"),
    ParamSpec(
        "max_joint_state_lag",
        0.25,
        "s: ignore detections this much newer than the last joint state",
    ),
    ParamSpec("joint_history_sec", 5.0, "s of joint-state history kept for stamp look-up"),
    ParamSpec(
        "joint_limit_tolerance",
        0.5,
        "rad: joint states further than this outside the pan/tilt limits are rejected",
        range=(0.0, None),
    ),
    ParamSpec(
        "max_joint_state_jump",
        1.0,
        "s (> 0): a joint state this much newer than the last is used once the next confirms it",
        range=(0.0, None),
    ),
    ParamSpec(
        "joint_state_reset_count",
        10,
        "out-of-order joint states in a row after which the joint-state history restarts",
        range=(1, None),
    ),
    ParamSpec(
        "decision_stall_sec",
        5.0,
        "s (> 0): diagnostics WARN after this long without a decision while detections arrive",
        range=(0.0, None),
    ),
    ParamSpec("command_period", 1.0, "s: re-send the current target when no decision was made"),
    *JOINT_NAME_PARAMETERS,
    ParamSpec("diagnostics_period", 1.0, "s between diagnostics messages"),
    ParamSpec("belief_block_px", 16, "pixels per block in the belief image", range=(0, None)),
    ParamSpec("warn_throttle_sec", 2.0, "s: minimum interval between warnings of one kind"),
)


DIAGNOSTIC_COMPONENT = "planner"  # status "<ns>/aif_planner: planner"
DIAGNOSTIC_HARDWARE_ID = "none"  # no device behind it (diagnostic_updater's convention)


@dataclass(frozen=True)
class NodeSettings:
    """The node's own (non-core) settings."""

    limits: JointLimits
    command_period: float
    diagnostics_period: float
    belief_block_px: int
    warn_throttle_sec: float
    decision_stall_sec: float = 5.0
    pan_joint: str = msgs.PAN_JOINT
    tilt_joint: str = msgs.TILT_JOINT
    policy: str = "aif"


def configs_from_parameters(
    p: Mapping[str, Any],
) -> tuple[GridGeometry, PlannerConfig, TimingConfig, NodeSettings]:
    """Turn parameter values into the frozen core configs.

    Raises
    ------
    ValueError
        Naming the offending parameter.
    """

    def positive(name: str) -> float:
        v = float(p[name])
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"parameter {name!r} must be finite and > 0, got {p[name]!r}")
        return v

    def count(name: str) -> int:
        v = int(p[name])
        if v < 0:
            raise ValueError(f"parameter {name!r} must be >= 0, got {v}")
        return v

    try:
        limits = JointLimits(
            float(p["pan_min"]), float(p["pan_max"]), float(p["tilt_min"]), float(p["tilt_max"])
        )
    except ValueError as e:
        raise ValueError(f"parameters pan_min/pan_max/tilt_min/tilt_max: {e}") from e
    hfov, vfov = positive("hfov"), positive("vfov")
    k, l_, across = count("grid_k"), count("grid_l"), count("cells_across")
    if across < 1:
        raise ValueError(f"parameter 'cells_across' must be >= 1, got {across}")
    geo = GridGeometry.from_fov(
        limits.pan_min,
        limits.pan_max,
        limits.tilt_min,
        limits.tilt_max,
        hfov,
        vfov,
        K=k or None,
        L=l_ or None,
        cells_across=across,
    )
    w, h = count("fov_w"), count("fov_h")
    if w or h:
        try:
            geo = GridGeometry(
                geo.pan_min, geo.pan_max, geo.tilt_min, geo.tilt_max, geo.K, geo.L,
                w or geo.W, h or geo.H, hfov, vfov,
            )  # fmt: skip
        except ValueError as e:
            raise ValueError(f"parameters fov_w/fov_h: {e}") from e
    try:
        planner = PlannerConfig(
            mode=str(p["mode"]),
            preference=float(p["preference"]),
            track_preference=float(p["track_preference"]),
            prior_present=float(p["prior_present"]),
            hit_rate=float(p["hit_rate"]),
            false_alarm_rate=float(p["false_alarm_rate"]),
            decay=float(p["belief_decay"]),
            relax_time=float(p["belief_relax_time"]),
            target_speed=float(p["target_speed"]),
            target_speed_tilt=float(p["target_speed_tilt"]),
            evidence_time=float(p["evidence_time"]),
            horizon=float(p["planning_horizon"]),
            partial_visibility=bool(p["partial_visibility"]),
            persistent_position=bool(p["persistent_position"]),
            edge_margin=float(p["edge_margin"]),
            found_threshold=float(p["found_threshold"]),
            lost_threshold=float(p["lost_threshold"]),
            hold_time=float(p["hold_time"]),
            hold_speed=float(p["hold_speed"]),
            track_target=str(p["track_target"]),
            fine_pointing=bool(p["fine_pointing"]),
            pointing_deadband=float(p["pointing_deadband"]),
            pointing_lead_time=float(p["pointing_lead_time"]),
            saccade_cost=float(p["saccade_cost"]),
            target_classes=tuple(int(c) for c in p["target_classes"]),
            action_selection=str(p["action_selection"]),
            gamma=float(p["gamma"]),
            seed=int(p["seed"]),
            backend=str(p["backend"]),
        )
    except ValueError as e:
        raise ValueError(
            f"planner parameter: {e} (decay is parameter 'belief_decay', relax_time "
            "'belief_relax_time', horizon 'planning_horizon')"
        ) from e
    try:
        timing = TimingConfig(
            settle_tolerance=float(p["settle_tolerance"]),
            velocity_tolerance=float(p["velocity_tolerance"]),
            dwell_time=float(p["dwell_time"]),
            max_age=float(p["max_stamp_age"]),
            history_duration=float(p["joint_history_sec"]),
            max_extrapolation=float(p["max_joint_state_lag"]),
            limit_tolerance=float(p["joint_limit_tolerance"]),
            max_jump=float(p["max_joint_state_jump"]),
            reset_after=int(p["joint_state_reset_count"]),
        )
    except ValueError as e:
        raise ValueError(
            f"timing parameter: {e} (parameters settle_tolerance, velocity_tolerance, "
            "dwell_time, max_stamp_age as max_age, joint_history_sec as history_duration, "
            "max_joint_state_lag as max_extrapolation, joint_limit_tolerance as "
            "limit_tolerance, max_joint_state_jump as max_jump, joint_state_reset_count as "
            "reset_after)"
        ) from e
    pan_joint, tilt_joint = str(p["pan_joint"]).strip(), str(p["tilt_joint"]).strip()
    if not pan_joint or not tilt_joint or pan_joint == tilt_joint:
        raise ValueError(
            f"parameters pan_joint/tilt_joint must be two different non-empty joint names, "
            f"got {p['pan_joint']!r} and {p['tilt_joint']!r}"
        )
    settings = NodeSettings(
        limits=limits,
        command_period=positive("command_period"),
        diagnostics_period=positive("diagnostics_period"),
        belief_block_px=max(1, count("belief_block_px")),
        warn_throttle_sec=float(p["warn_throttle_sec"]),
        decision_stall_sec=positive("decision_stall_sec"),
        pan_joint=pan_joint,
        tilt_joint=tilt_joint,
        policy=str(p["policy"]),
    )
    return geo, planner, timing, settings


def belief_image(belief: np.ndarray, geometry: GridGeometry, fixation: int, px: int) -> np.ndarray:
    """A viewable rgb8 heatmap of P(present), one block = ``px`` x ``px`` pixels.

    Black = 0, yellow-white = 1; the FOV of ``fixation`` is outlined in cyan.

    Returns
    -------
    image : array, shape (L*px, K*px, 3), uint8
    """
    p = np.clip(np.asarray(belief, np.float64).reshape(geometry.L, geometry.K), 0.0, 1.0)
    rgb = np.stack([np.sqrt(p), p, p**3], axis=-1)
    img = np.repeat(np.repeat((rgb * 255).astype(np.uint8), px, axis=0), px, axis=1)
    k, row = fixation % geometry.K, fixation // geometry.K
    k0 = max(k - (geometry.W - 1) // 2, 0)
    l0 = max(row - (geometry.H - 1) // 2, 0)
    k1 = min(k - (geometry.W - 1) // 2 + geometry.W, geometry.K)
    l1 = min(row - (geometry.H - 1) // 2 + geometry.H, geometry.L)
    y0, y1, x0, x1 = l0 * px, l1 * px - 1, k0 * px, k1 * px - 1
    cyan = np.array([0, 255, 255], np.uint8)
    img[y0, x0 : x1 + 1] = cyan
    img[y1, x0 : x1 + 1] = cyan
    img[y0 : y1 + 1, x0] = cyan
    img[y0 : y1 + 1, x1] = cyan
    return img


class AifPlannerNode(Node):
    """Active-inference planner: one decision per accepted detection message."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/saccade")
        super().__init__(kwargs.pop("node_name", "aif_planner"), **kwargs)
        values = declare_all(self, PARAMETERS)
        self._values = dict(values)  # the grid is rebuilt from them with camera_info's FOV
        self.geometry, self.planner_config, timing, self.settings = configs_from_parameters(values)
        self.fov = FovChoice(
            float(values["hfov"]),
            float(values["vfov"]),
            wait=float(values["camera_info_wait"]),
            start=time.monotonic(),
        )
        self.core = build_pipeline(
            self.settings.policy, self.geometry, self.planner_config, timing, self.settings.limits
        )
        self.agent, self.history = self.core.agent, self.core.history
        self._last_warn: dict[str, float] = {}
        self.counters = {
            "ignored_moving": 0,
            "ignored_stale": 0,
            "ignored_bad": 0,
            "rejected_rows": 0,
            "ignored_waiting_camera_info": 0,
        }
        self.stall = StallMonitor(self.settings.decision_stall_sec)
        self._decision_times: deque[float] = deque(maxlen=256)
        self._target: int | None = None
        self._command: tuple[float, float] | None = None  # (pan, tilt) rad, last sent
        self._last_cmd_time = -math.inf

        self.cmd_pub = self.create_publisher(JointTrajectory, "pan_tilt_cmd", qos.COMMAND_QOS)
        self.belief_pub = self.create_publisher(Image, "belief", qos.BELIEF_QOS)
        self.grid_pub = self.create_publisher(Float32MultiArray, "belief_grid", qos.BELIEF_QOS)
        self.diag_pub = self.create_publisher(
            DiagnosticArray, msgs.DIAGNOSTICS_TOPIC, qos.DIAGNOSTICS_QOS
        )
        self._diag_name = msgs.diagnostic_status_name(
            self.get_namespace(), self.get_name(), DIAGNOSTIC_COMPONENT
        )
        self.create_subscription(JointState, "joint_states", self._on_joint_state, qos.STATE_QOS)
        self.create_subscription(
            CameraInfo, "camera_info", self._on_camera_info, qos.CAMERA_INFO_SUB_QOS
        )
        self.create_subscription(PointCloud2, "detections", self._on_detections, qos.DETECTIONS_QOS)
        self.create_timer(min(0.25, self.settings.command_period / 2), self._on_command_timer)
        self.create_timer(self.settings.diagnostics_period, self._publish_diagnostics)
        c = self.planner_config
        self.get_logger().info(
            f"aif_planner: {self._grid_text()}; joints "
            f"{self.settings.pan_joint!r}/{self.settings.tilt_joint!r}; {c}; {timing}"
        )
        add_live_update(self, PARAMETERS, self._retune)

    def _retune(self, changes: dict[str, Any]):
        """``add_live_update``'s apply: the planner config with ``changes``, checked as at
        start-up (``PlannerConfig``'s own validation, e.g. false_alarm_rate < hit_rate), and
        the swap that gives it to the pipeline, the belief kept
        (:meth:`EvidencePipeline.reconfigure`). Parameter sets run in the node's default
        callback group, as its decisions do: never during one."""
        values = {**self._values, **changes}
        planner = configs_from_parameters(values)[1]  # ValueError names the parameter

        def swap() -> None:
            self.core.reconfigure(planner)
            self.planner_config, self._values = planner, values

        return swap

    def _grid_text(self) -> str:
        g = self.geometry
        return (
            f"grid {g.K}x{g.L} blocks of {math.degrees(g.block_pan):.1f}x"
            f"{math.degrees(g.block_tilt):.1f} deg, FOV {g.W}x{g.H}, pan [{g.pan_min:.3f}, "
            f"{g.pan_max:.3f}] tilt [{g.tilt_min:.3f}, {g.tilt_max:.3f}] rad, hfov "
            f"{g.hfov:.4f} vfov {g.vfov:.4f} rad from {self.fov.describe()}"
        )

    # --- helpers ------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _warn(self, kind: str, text: str) -> None:
        """A warning throttled per kind of problem, so one problem never hides another."""
        now = time.monotonic()
        if now - self._last_warn.get(kind, -math.inf) >= self.settings.warn_throttle_sec:
            self._last_warn[kind] = now
            self.get_logger().warning(f"[{kind}] {text}")

    def _send_command(self, command: tuple[float, float]) -> None:
        pan, tilt = command
        if not (math.isfinite(pan) and math.isfinite(tilt)):  # unreachable by construction
            self._warn("command", f"refusing non-finite command {pan}, {tilt}")
            return
        joints = self.settings.pan_joint, self.settings.tilt_joint
        self.cmd_pub.publish(msgs.pan_tilt_cmd_to_msg(pan, tilt, self._now(), *joints))
        self._command = (pan, tilt)
        self._last_cmd_time = time.monotonic()

    # --- callbacks ----------------------------------------------------------------------
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            state = msgs.pan_tilt_from_joint_state(
                msg, self.settings.pan_joint, self.settings.tilt_joint
            )
        except msgs.MessageError as e:
            self.counters["ignored_bad"] += 1
            self.stall.joint_state_rejected(str(e))
            self._warn("joint_states_undecodable", f"ignoring joint state: {e}")
            return
        resets = self.history.resets
        problem = self.core.add_joint_state(state)
        if self.history.resets != resets:
            self._warn("joint_states_reset", self.history.reset_reason)
        if problem:
            self.counters["ignored_bad"] += 1
            self.stall.joint_state_rejected(problem)
            self._warn("joint_states_rejected", f"ignoring joint state: {problem}")

    def _on_camera_info(self, msg: CameraInfo) -> None:
        try:
            fov = CameraFov(*msgs.fov_from_camera_info(msg))
        except msgs.MessageError as e:
            self._warn("camera_info_undecodable", f"ignoring camera_info: {e}")
            return
        action = self.fov.offer(fov)
        if action == ADOPT:
            self._adopt_fov(fov)
        elif action == MISMATCH:
            self._warn(
                "camera_info_mismatch",
                f"camera_info says hfov {fov.hfov:.4f}, vfov {fov.vfov:.4f} rad "
                f"({fov.width}x{fov.height}) but the grid was built for hfov "
                f"{self.fov.hfov:.4f}, vfov {self.fov.vfov:.4f} rad; the grid is kept "
                "(restart the planner to rebuild it from camera_info)",
            )

    def _adopt_fov(self, fov: CameraFov) -> None:
        """Rebuild the grid with the camera's field of view (before the first decision only:
        nothing was learned yet); the joint-state history is kept."""
        try:
            geo, planner, timing, settings = configs_from_parameters(
                {**self._values, "hfov": fov.hfov, "vfov": fov.vfov}
            )
        except ValueError as e:
            self.fov.refuse(str(e))
            self._warn("camera_info_refused", f"camera_info's field of view is unusable: {e}")
            return
        history = self.core.history
        self.core = build_pipeline(settings.policy, geo, planner, timing, settings.limits)
        self.core.history = history
        self.geometry, self.agent = geo, self.core.agent
        self._target = self._command = None  # the start fixation is chosen again
        self.fov.adopted(fov)
        self.get_logger().info(f"aif_planner: field of view from camera_info: {self._grid_text()}")

    def _on_detections(self, msg: PointCloud2) -> None:
        try:
            stamp = msgs.checked_stamp_to_sec(msg.header.stamp, "detections")
            det = msgs.detections_from_msg(msg)
        except msgs.MessageError as e:
            self.counters["ignored_bad"] += 1
            self.stall.detection(time.monotonic(), "undecodable", str(e))
            self._warn("detections_undecodable", f"ignoring detections message: {e}")
            return
        if self.fov.waiting(time.monotonic()):
            self.counters["ignored_waiting_camera_info"] += 1
            self._warn(
                "camera_info_wait",
                f"ignoring detections: waiting up to camera_info_wait={self.fov.wait:g} s for"
                " camera_info before the first decision",
            )
            return
        out = self.core.process(det, stamp, self._now())
        self.stall.detection(time.monotonic(), out.kind, out.reason)
        if out.kind == INVALID:
            self.counters["ignored_bad"] += 1
            self.counters["rejected_rows"] += out.cleaned.rejected
            self._warn("detections_invalid", f"ignoring detections: {out.reason}")
            return
        if out.cleaned.outside_image:
            self._warn(
                "detections_outside_image",
                "box coordinates outside [0, 1] (expected normalised image coordinates); "
                "using the part inside the image",
            )
        if out.kind == MOVING:
            self.counters["ignored_moving"] += 1
            self.get_logger().debug(f"ignoring frame: {out.reason}")
            return
        if out.kind == REJECTED:  # not expected after the clean-up; never crash on input
            self.counters["ignored_bad"] += 1
            self._warn("planner", f"ignoring detections the planner rejected: {out.reason}")
            return
        if out.kind != ACCEPTED:
            self.counters["ignored_stale"] += 1
            self._warn(out.kind, f"ignoring detections: {out.reason}")
            return
        self.fov.lock()  # the first decision fixes the grid's field of view
        self._target = out.target
        self._decision_times.append(time.monotonic())
        # the decision's own command (the block, or the tracked target's point); a held
        # command is re-sent by the timer, not on every frame
        changed = out.command != self._command
        if changed or time.monotonic() - self._last_cmd_time >= self.settings.command_period:
            self._send_command(out.command)
        self._publish_belief()

    def _on_command_timer(self) -> None:
        if self._target is None:
            start = self.core.start_target()
            if start is None:
                self._warn("no_joint_states", "waiting for joint_states before commanding")
                return
            # settle on the nearest grid fixation so the first frames are usable evidence
            self._target = start
            self._send_command(self.core.command_angles(start))
            return
        if self._command is not None and (
            time.monotonic() - self._last_cmd_time >= self.settings.command_period
        ):
            self._send_command(self._command)

    def _publish_belief(self) -> None:
        g, belief = self.geometry, self.agent.belief
        header = msgs.make_header(self._now(), "aif_belief")
        img = belief_image(belief, g, self.agent.fixation, self.settings.belief_block_px)
        self.belief_pub.publish(msgs.image_to_msg(img, "rgb8", header))
        grid = Float32MultiArray()
        grid.layout.dim = [
            MultiArrayDimension(label="tilt", size=g.L, stride=g.L * g.K),
            MultiArrayDimension(label="pan", size=g.K, stride=g.K),
        ]
        grid.data = belief.astype(np.float32).tolist()
        self.grid_pub.publish(grid)

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        recent = [t for t in self._decision_times if now - t <= 10.0]
        rate = 0.0
        if len(recent) >= 2:
            rate = (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)
        values = {
            "mode": self.planner_config.mode,
            "policy": self.settings.policy,
            "submode": self.agent.submode,
            "held_block": -1 if self.agent.held is None else int(self.agent.held),
            "targets_found": int(self.agent.found_blocks().size),
            "fixation_block": -1 if self._target is None else int(self._target),
            "decisions": int(self.agent.decisions),
            "decision_rate_hz": float(rate),
            "belief_entropy_bits": float(self.agent.entropy_bits()),
            "blocks_covered": int(self.agent.seen.sum()),
            "num_blocks": int(self.geometry.num_blocks),
            "ignored_moving": self.counters["ignored_moving"],
            "ignored_stale": self.counters["ignored_stale"],
            "ignored_bad": self.counters["ignored_bad"],
            "rejected_rows": self.counters["rejected_rows"],
            "joint_state_resets": int(self.history.resets),
            "ignored_waiting_camera_info": self.counters["ignored_waiting_camera_info"],
            "fov_source": self.fov.describe(),
            "hfov": float(self.geometry.hfov),
            "vfov": float(self.geometry.vfov),
        }
        level, text = 0, "planning"
        stalled = self.stall.stall(now)
        if stalled:
            level, text = 1, stalled
        elif self.history.latest is None:
            level, text = 1, "no joint states yet"
        elif self.fov.mismatch:
            level, text = 1, "camera_info disagrees with the grid's field of view"
        self.diag_pub.publish(
            msgs.diagnostics_to_msg(
                self._now(), [(self._diag_name, level, text, values)], DIAGNOSTIC_HARDWARE_ID
            )
        )
        # viewers that join late get the belief without waiting for the next decision
        self._publish_belief()


def main(args: list[str] | None = None) -> None:
    """Run the node until shut down; an invalid parameter exits 2 naming the parameter."""
    sys.exit(run_node(AifPlannerNode, "aif_planner", args))


if __name__ == "__main__":
    main()
