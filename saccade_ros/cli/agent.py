"""``saccade-agent``: start camera, detector and planner, watch them, record, write a run folder."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import logging
import math
import os
import signal
import struct
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from saccade_ros.detections import Detections
from saccade_ros.profiles import (
    ProfileError,
    add_profile_arguments,
    load_profile,
    node_params,
)
from saccade_ros.resources import with_shm_dds_profile
from saccade_ros.run.bag import BagWriter, OfferedQos
from saccade_ros.run.frames import compose_frame
from saccade_ros.run.report import ReportConfig, write_report
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    PlannerSample,
    RunSamples,
    truth_from_json,
)
from saccade_ros.run.supervisor import (
    ChildSpec,
    RestartPolicy,
    Supervisor,
    default_ros_env,
    remove_stale_fastdds_shm,
    shm_files_of,
)
from saccade_ros.run.video import VideoSink

_log = logging.getLogger("saccade_agent")

#: The agent's nodes in start order: (node name, module, class in single-process mode).
NODES: tuple[tuple[str, str, str], ...] = (
    ("camera_driver", "saccade_ros.nodes.camera_driver", "CameraDriverNode"),
    ("yolo_detector", "saccade_ros.nodes.yolo_detector", "YoloDetectorNode"),
    ("aif_planner", "saccade_ros.nodes.aif_planner", "AifPlannerNode"),
)

#: Names drawn on the video for the detector's class ids (COCO; the SSD person model uses 0).
COCO_LABELS = {0: "person"}


def report_config_from_params(params: dict[str, Any]) -> ReportConfig:
    """The grid range for drawing, from the planner's (else the camera's) parameters."""
    kw: dict[str, float] = {}
    planner_defaults: dict[str, Any] = {}
    with contextlib.suppress(ImportError):
        from saccade_ros.nodes.aif_planner import PARAMETERS

        planner_defaults = {k: v[0] for k, v in PARAMETERS.items()}
    sources = (
        {**planner_defaults, **node_params(params, "aif_planner")},
        node_params(params, "camera_driver"),
    )
    for p in sources:
        for name in ("pan_min", "pan_max", "tilt_min", "tilt_max"):
            if name not in kw and isinstance(p.get(name), int | float):
                kw[name] = float(p[name])
    try:
        return ReportConfig(**kw)
    except ValueError:
        return ReportConfig()


# --- the monitor (ROS shell around samples.RunSamples) --------------------------------------
def raw_header_stamp(data: bytes) -> float:
    """Header stamp (s) of a CDR-serialised message whose first field is a std_msgs/Header."""
    if len(data) < 12:
        raise ValueError(f"message too short for a header ({len(data)} bytes)")
    fmt = "<iI" if data[1] == 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec + nsec * 1e-9


@dataclass
class LiveStatus:
    """What the one-line status shows."""

    fixation: str = "-"
    pan: float = math.nan
    tilt: float = math.nan
    perception_hz: float = 0.0
    boxes_per_s: float = 0.0
    decision_hz: float = math.nan
    entropy_bits: float = math.nan
    covered: int = 0
    num_blocks: int = 0
    mode: str = ""

    def line(self, elapsed: float, restarts: int) -> str:
        """Format the status line (no newline)."""
        pt = (
            f"{math.degrees(self.pan):+6.1f}/{math.degrees(self.tilt):+5.1f}deg"
            if math.isfinite(self.pan)
            else "-"
        )
        dec = f"{self.decision_hz:4.1f}Hz" if math.isfinite(self.decision_hz) else "-"
        ent = f"{self.entropy_bits:5.1f}bit" if math.isfinite(self.entropy_bits) else "-"
        cov = f"{self.covered}/{self.num_blocks}" if self.num_blocks else "-"
        return (
            f"[{elapsed:6.1f}s] {self.mode or '?':6s} fix {self.fixation:>4s} @ {pt} | "
            f"perception {self.perception_hz:4.1f}Hz det/s {self.boxes_per_s:4.1f} | "
            f"decisions {dec} | H {ent} | covered {cov} | restarts {restarts}"
        )


def make_monitor_node(
    cfg: ReportConfig,
    run_dir: Path,
    namespace: str,
    bag: BagWriter | None,
    video: bool = True,
    image_reliability: str = "reliable",
    **kwargs: Any,
):
    """Build the monitor node (imported lazily so the module loads without ROS installed).

    It records :class:`~saccade_ros.run.samples.RunSamples` from the agent's topics, keeps the
    :class:`LiveStatus`, writes the video while the run goes (``video``), and, with ``bag``,
    subscribes raw to every topic in the graph and writes the bytes into the bag. The agent's
    own topics are subscribed at once, with the QoS its nodes publish with
    (``image_reliability`` is camera_driver's), so the bag holds them from their first
    message; other topics are found by graph discovery every 0.5 s.
    """
    import rclpy  # noqa: F401  (ensures a clear error when ROS is missing)
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image, JointState, PointCloud2
    from std_msgs.msg import Float32MultiArray, String
    from trajectory_msgs.msg import JointTrajectory

    from saccade_ros.ros import msgs, qos

    class MonitorNode(Node):
        """Collects what the report needs and keeps the live status; optionally records."""

        def __init__(self) -> None:
            super().__init__("saccade_agent", namespace=namespace, **kwargs)
            self.cfg = cfg
            self.samples = RunSamples(t0=time.time())
            self.status = LiveStatus()
            self.video = VideoSink(run_dir / "video", cfg.video_fps) if video else None
            self.frame_png = run_dir / "frame.png"
            self._best_frame_score = -1.0
            self._latest_image: bytes | None = None
            self._last_det = Detections.empty()
            self._belief: np.ndarray | None = None
            self._truth = None
            self._trajectory: deque[tuple[float, float]] = deque(maxlen=200)
            self._det_times: deque[tuple[float, int]] = deque(maxlen=400)
            self._video_stop = threading.Event()
            self._video_thread: threading.Thread | None = None
            if self.video is not None:
                self._video_thread = threading.Thread(
                    target=self._video_loop, name="video", daemon=True
                )
            self.bag = bag
            group = MutuallyExclusiveCallbackGroup()
            sub = self.create_subscription
            sub(
                Image,
                "image_raw",
                self._on_image,
                qos.image_qos("reliable", 1),
                raw=True,
                callback_group=group,
            )
            sub(
                PointCloud2,
                "detections",
                self._on_detections,
                qos.DETECTIONS_QOS,
                callback_group=group,
            )
            sub(
                JointTrajectory, "pan_tilt_cmd", self._on_cmd, qos.COMMAND_QOS, callback_group=group
            )
            sub(JointState, "joint_states", self._on_joints, qos.STATE_QOS, callback_group=group)
            sub(
                Float32MultiArray,
                "belief_grid",
                self._on_belief,
                qos.BELIEF_QOS,
                callback_group=group,
            )
            sub(String, "sim/ground_truth", self._on_truth, qos.STATE_QOS, callback_group=group)
            sub(
                DiagnosticArray,
                "diagnostics",
                self._on_diag,
                qos.DIAGNOSTICS_QOS,
                callback_group=group,
            )
            self._deserialize = deserialize_message
            self._image_type = Image
            self._msgs = msgs
            if bag is not None:
                self._rec_group = MutuallyExclusiveCallbackGroup()
                self._recorded: dict[str, Any] = {}
                self._unsupported: set[str] = set()
                self._qos_best_effort = QoSProfile(
                    depth=50, reliability=ReliabilityPolicy.BEST_EFFORT
                )
                self._qos_reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
                self._record_agent_topics()
                self.create_timer(0.5, self._discover, callback_group=self._rec_group)
                self._discover()
            if self._video_thread is not None:
                self._video_thread.start()

        # -- recording -----------------------------------------------------------------
        def _record_agent_topics(self) -> None:
            """Subscribe the agent's own topics before its nodes start publishing.

            Discovery alone would subscribe up to 0.5 s after the first messages, and a
            planner-only replay of such a bag cannot reproduce the decisions taken on the
            frames whose joint states it lacks.
            """
            image = qos.image_qos(image_reliability, 1)
            topics = (
                ("image_raw", Image, image),
                ("joint_states", JointState, qos.STATE_QOS),
                ("sim/ground_truth", String, qos.STATE_QOS),
                ("detections", PointCloud2, qos.DETECTIONS_QOS),
                ("debug_image", Image, qos.image_qos("reliable", 1)),
                ("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS),
                ("belief", Image, qos.BELIEF_QOS),
                ("belief_grid", Float32MultiArray, qos.BELIEF_QOS),
                ("diagnostics", DiagnosticArray, qos.DIAGNOSTICS_QOS),
            )
            for name, cls, offered in topics:
                topic = self.resolve_topic_name(name)
                msgtype = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
                reliable = offered.reliability == ReliabilityPolicy.RELIABLE
                self._recorded[topic] = self.create_subscription(
                    cls,
                    topic,
                    self._recorder(topic, (msgtype, [OfferedQos.of(offered)])),
                    self._qos_reliable if reliable else self._qos_best_effort,
                    raw=True,
                    callback_group=self._rec_group,
                )

        def _discover(self) -> None:
            for topic, types in self.get_topic_names_and_types():
                if topic in self._recorded or topic in self._unsupported or len(types) != 1:
                    continue
                msgtype = types[0]
                if not self.bag.supports(msgtype):
                    self._unsupported.add(topic)
                    self.get_logger().warn(f"not recording {topic}: unknown type {msgtype}")
                    continue
                try:
                    pkg, _, name = msgtype.split("/")
                    cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
                except (ImportError, AttributeError, ValueError):
                    self._unsupported.add(topic)
                    self.get_logger().warn(f"not recording {topic}: cannot import {msgtype}")
                    continue
                pubs = self.get_publishers_info_by_topic(topic)
                if not pubs:
                    continue
                reliable = all(
                    p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs
                )
                offered = [OfferedQos.of(p.qos_profile) for p in pubs]
                try:
                    self.bag.add_topic(topic, msgtype, offered)
                except ValueError:
                    self.bag.add_topic(topic, msgtype)
                self._recorded[topic] = self.create_subscription(
                    cls,
                    topic,
                    self._recorder(topic),
                    self._qos_reliable if reliable else self._qos_best_effort,
                    raw=True,
                    callback_group=self._rec_group,
                )

        def _recorder(self, topic: str, register: tuple[str, list[OfferedQos]] | None = None):
            """The callback writing ``topic``'s messages; with ``register`` (type, offered
            QoS) it also adds the topic to the bag on its first message."""
            pending = [register] if register else []

            def cb(data: bytes) -> None:
                if pending:
                    self.bag.add_topic(topic, *pending.pop())
                self.bag.write(topic, time.time_ns(), data)

            return cb

        # -- sample collection -----------------------------------------------------------
        def _on_image(self, data: bytes) -> None:
            try:
                stamp = raw_header_stamp(data)
            except ValueError as exc:
                self.get_logger().warn(f"bad image: {exc}", throttle_duration_sec=5.0)
                return
            self.samples.image_stamps.append(stamp)
            self._latest_image = data  # the video thread picks it up

        def _video_loop(self) -> None:
            """Draw and encode the video off the executor, at ``video_fps`` at most."""
            period = 1.0 / self.cfg.video_fps
            last = None
            while not self._video_stop.wait(period):
                data = self._latest_image
                if data is None or data is last:
                    continue
                last = data
                try:
                    self._write_video_frame(data)
                except Exception as exc:  # never let the video take the run down
                    self.get_logger().warn(f"video frame failed: {exc}", throttle_duration_sec=5.0)

        def _write_video_frame(self, data: bytes) -> None:
            try:
                img, enc = self._msgs.image_from_msg(self._deserialize(data, self._image_type))
            except Exception as exc:
                self.get_logger().warn(f"cannot decode image: {exc}", throttle_duration_sec=5.0)
                return
            if enc == "rgb8":
                img = img[..., ::-1]
            elif enc not in ("bgr8", "mono8"):
                return
            now = time.time()
            traj = np.array(list(self._trajectory), np.float64).reshape(-1, 2)
            caption = (
                f"t={now - self.samples.t0:5.1f}s  {self.status.mode}  fix {self.status.fixation}"
            )
            det = self._last_det
            frame = compose_frame(
                img, det, self._belief, traj, self.cfg, caption, self._truth, labels=COCO_LABELS
            )
            self.video.write(frame)
            score = float(det.score.sum()) + (self._belief is not None)
            if score > self._best_frame_score and now - self.samples.t0 > 3.0:
                import cv2

                self._best_frame_score = score
                cv2.imwrite(str(self.frame_png), frame, [cv2.IMWRITE_PNG_COMPRESSION, 9])

        def _on_detections(self, msg: PointCloud2) -> None:
            now = time.time()
            try:
                det = self._msgs.detections_from_msg(msg)
            except self._msgs.MessageError as exc:
                self.get_logger().warn(f"bad detections: {exc}", throttle_duration_sec=5.0)
                return
            stamp = self._msgs.stamp_to_sec(msg.header.stamp)
            self.samples.detections.append(DetectionSample(stamp, now, det))
            self._last_det = det
            self._det_times.append((now, len(det)))

        def _on_cmd(self, msg: JointTrajectory) -> None:
            try:
                pan, tilt = self._msgs.pan_tilt_from_cmd(msg)
            except self._msgs.MessageError as exc:
                self.get_logger().warn(f"bad command: {exc}", throttle_duration_sec=5.0)
                return
            stamp = self._msgs.stamp_to_sec(msg.header.stamp)
            self.samples.commands.append(
                CommandSample(time.time(), pan, tilt, stamp if stamp > 0 else math.nan)
            )

        def _on_joints(self, msg: JointState) -> None:
            try:
                st = self._msgs.pan_tilt_from_joint_state(msg)
            except self._msgs.MessageError as exc:
                self.get_logger().warn(f"bad joint state: {exc}", throttle_duration_sec=5.0)
                return
            self.samples.joints.append(JointSample(st.stamp, st.pan, st.tilt, st.moving))
            self.status.pan, self.status.tilt = st.pan, st.tilt
            if (
                not self._trajectory
                or np.hypot(self._trajectory[-1][0] - st.pan, self._trajectory[-1][1] - st.tilt)
                > 1e-3
            ):
                self._trajectory.append((st.pan, st.tilt))

        def _on_belief(self, msg: Float32MultiArray) -> None:
            dims = [d.size for d in msg.layout.dim]
            data = np.asarray(msg.data, np.float32)
            if len(dims) != 2 or dims[0] * dims[1] != data.size:
                self.get_logger().warn(
                    f"belief_grid layout {dims} does not match {data.size} values",
                    throttle_duration_sec=5.0,
                )
                return
            self._belief = data.reshape(dims)

        def _on_truth(self, msg: String) -> None:
            try:
                self._truth = truth_from_json(msg.data)
            except ValueError as exc:
                self.get_logger().warn(str(exc), throttle_duration_sec=5.0)
                return
            self.samples.truth.append(self._truth)

        def _on_diag(self, msg: DiagnosticArray) -> None:
            now = time.time()
            for vals in self._msgs.diagnostics_from_msg(msg).values():
                if "decisions" not in vals and "fixation_block" not in vals:
                    continue
                p = PlannerSample(
                    arrival=now,
                    mode=vals.get("mode", ""),
                    fixation_block=_int(vals.get("fixation_block"), -1),
                    decisions=_int(vals.get("decisions"), 0),
                    decision_rate_hz=_float(vals.get("decision_rate_hz")),
                    belief_entropy_bits=_float(vals.get("belief_entropy_bits")),
                    blocks_covered=_int(vals.get("blocks_covered"), 0),
                    num_blocks=_int(vals.get("num_blocks"), 0),
                )
                self.samples.planner.append(p)
                s = self.status
                s.mode, s.decision_hz, s.entropy_bits = (
                    p.mode,
                    p.decision_rate_hz,
                    (p.belief_entropy_bits),
                )
                s.covered, s.num_blocks = p.blocks_covered, p.num_blocks
                s.fixation = str(p.fixation_block) if p.fixation_block >= 0 else "-"

        def live_status(self, window_s: float = 5.0) -> LiveStatus:
            """The status with perception rates over the last ``window_s`` seconds."""
            now = time.time()
            recent = [(t, n) for t, n in list(self._det_times) if now - t <= window_s]
            s = self.status
            s.perception_hz = len(recent) / window_s
            s.boxes_per_s = sum(n for _, n in recent) / window_s
            return s

        def finish(self) -> dict:
            """Close the video and write metrics.json and summary.png."""
            self.samples.t_end = time.time()
            self._video_stop.set()
            if self._video_thread is not None:
                self._video_thread.join(timeout=10.0)
            video = self.video.close() if self.video is not None else None
            metrics = write_report(self.samples, self.cfg, run_dir)
            metrics["video"] = None if video is None else video.name
            return metrics

    return MonitorNode()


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


# --- command line ----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``saccade-agent`` command line."""
    p = argparse.ArgumentParser(
        prog="saccade-agent",
        description="Run the saccade agent (camera_driver, yolo_detector, aif_planner) and "
        "write a run folder with a video, metrics.json and a summary plot.",
    )
    add_profile_arguments(p)
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop by itself after this many seconds (default: until Ctrl-C)",
    )
    p.add_argument(
        "--single-process",
        action="store_true",
        help="all nodes in this process on one executor (lowest memory)",
    )
    p.add_argument(
        "--record",
        default=None,
        metavar="BAG",
        help="record all topics into a rosbag2 MCAP bag (run.mcap -> run/run.mcap)",
    )
    p.add_argument("--run-dir", default=None, help="run folder (default runs/<timestamp>)")
    p.add_argument("--namespace", default="/saccade", help="namespace of the nodes")
    p.add_argument(
        "--executor",
        choices=("per-node", "multi"),
        default="per-node",
        help="nodes in this process: one SingleThreadedExecutor thread per node (default), or "
        "all on one MultiThreadedExecutor",
    )
    p.add_argument("--no-video", action="store_true", help="skip the video (saves CPU)")
    p.add_argument(
        "--status-interval",
        type=float,
        default=None,
        help="seconds between status lines (default 0.5 on a TTY, 5 otherwise)",
    )
    p.add_argument(
        "--max-restarts",
        type=int,
        default=5,
        help="give a crashing node up after this many failures within 60 s",
    )
    return p


class _StopFlag:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def __call__(self, signum: int, frame: object) -> None:
        self.signal = signum
        self.event.set()


def say(msg: str) -> None:
    """Tell the user something on stderr (the CLI's voice; stdout carries the run folder)."""
    print(f"saccade-agent: {msg}", file=sys.stderr, flush=True)


def _child_env(env: dict[str, str]) -> dict[str, str]:
    out = dict(env)
    out.setdefault("PYTHONUNBUFFERED", "1")
    prefix = out.get("AMENT_PREFIX_PATH", "")
    if sys.prefix not in prefix.split(os.pathsep):
        out["AMENT_PREFIX_PATH"] = os.pathsep.join(x for x in (sys.prefix, prefix) if x)
    return out


def child_env(name: str, env: dict[str, str]) -> dict[str, str]:
    """The environment of child ``name``: the image publisher (``camera_driver``) gets the
    shared-memory Fast DDS profile, which halves a frame's transit; the others do not need it
    (a subscriber reads the publisher's segment) and would only pay its 8 MB."""
    return with_shm_dds_profile(env) if name == "camera_driver" else dict(env)


def run(argv: Sequence[str] | None = None) -> int:
    """Run the agent; return the exit code (0, or 2 for bad arguments, 1 when a node gave up)."""
    args = build_parser().parse_args(argv)
    try:
        profile, overrides, params = load_profile(args)
    except ProfileError as exc:
        print(f"saccade-agent: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print("saccade-agent: --duration must be > 0 seconds", file=sys.stderr)
        return 2
    run_dir = Path(args.run_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S"))
    run_dir.mkdir(parents=True, exist_ok=True)
    params_file = run_dir / "params.yaml"
    params_file.write_text(
        f"# profile {profile} with overrides {overrides}\n" + yaml.safe_dump(params)
    )
    env = _child_env(default_ros_env(os.environ, log_dir=run_dir / "ros_log"))
    for key in (
        "ROS_AUTOMATIC_DISCOVERY_RANGE",
        "ROS_DOMAIN_ID",
        "ROS_LOG_DIR",
        "AMENT_PREFIX_PATH",
    ):
        os.environ[key] = env[key]
    logging.basicConfig(level=logging.INFO, format="saccade-agent: %(message)s")
    say(
        f"profile {profile}; ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} "
        f"discovery={env['ROS_AUTOMATIC_DISCOVERY_RANGE']}; run folder {run_dir}"
    )

    started_wall = time.time()
    bag = None
    if args.record:
        try:
            bag = BagWriter(args.record)
        except (FileExistsError, OSError) as exc:
            say(str(exc))
            return 2
        say(f"recording into {bag.bag_dir}")
    stop = _StopFlag()
    old_handlers = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    import rclpy
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    ros_args = ["--ros-args", "--params-file", str(params_file), "-r", f"__ns:={args.namespace}"]
    sup: Supervisor | None = None
    nodes: list[Any] = []
    exit_code = 0
    rclpy.init(
        args=[sys.argv[0], *ros_args] if args.single_process else None,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    nodes_in_proc = args.single_process
    per_node = args.executor == "per-node"
    shared = None if per_node else MultiThreadedExecutor(num_threads=4 if nodes_in_proc else 2)
    executors: list[Any] = []

    def add(node: Any) -> None:
        ex = SingleThreadedExecutor() if per_node else shared
        ex.add_node(node)
        if ex not in executors:
            executors.append(ex)

    spin_threads: list[threading.Thread] = []
    stop_spin = threading.Event()
    monitor = None
    try:
        cfg = report_config_from_params(params)
        from saccade_ros.nodes.camera_driver import PARAMETERS as CAMERA_PARAMETERS

        default_reliability = CAMERA_PARAMETERS["image_reliability"][0]
        camera = {"image_reliability": default_reliability, **node_params(params, "camera_driver")}
        monitor = make_monitor_node(
            cfg,
            run_dir,
            args.namespace,
            bag,
            video=not args.no_video,
            image_reliability=str(camera["image_reliability"]),
        )
        add(monitor)
        if args.single_process:
            for name, module, cls in NODES:
                try:
                    node = getattr(importlib.import_module(module), cls)(namespace=args.namespace)
                except Exception as exc:  # a bad parameter: say which node and why, then stop
                    say(f"{name} failed to start: {exc}")
                    exit_code = 1
                    break
                nodes.append(node)
                add(node)
                say(f"{name} running in-process")
        else:
            specs = [
                ChildSpec(
                    name,
                    (sys.executable, "-m", module, *ros_args),
                    env=child_env(name, env),
                    log_path=run_dir / "logs" / f"{name}.log",
                )
                for name, module, _ in NODES
            ]
            policy = RestartPolicy(max_failures=args.max_restarts, window_s=60.0)
            sup = Supervisor(specs, policy)
            for ev in sup.start():
                say(ev.message)
        if exit_code == 0:
            for i, ex in enumerate(executors):
                t = threading.Thread(
                    target=_spin, args=(ex, stop_spin), name=f"executor-{i}", daemon=True
                )
                t.start()
                spin_threads.append(t)
            exit_code = _main_loop(args, sup, monitor, stop, say)
    finally:
        # Shutting down is bounded by the supervisor's timeouts; further signals are ignored
        # so that a second Ctrl-C cannot leave children behind.
        for s in old_handlers:
            signal.signal(s, signal.SIG_IGN)
        if sup is not None:
            say("stopping nodes")
            codes = sup.stop()
            if monitor is not None:
                monitor.samples.events.append({"stop_exit_codes": codes})
        stop_spin.set()
        for t in spin_threads:
            t.join(timeout=10.0)
        for ex in executors:
            _drain(ex)
            ex.shutdown(timeout_sec=5.0)
        if monitor is not None:
            if sup is not None:
                monitor.samples.events.append(
                    {
                        "restarts": {n: sup.restarts(n) for n in sup.names},
                        "given_up": sup.given_up(),
                    }
                )
            metrics = monitor.finish()
            metrics["mode"] = "single-process" if args.single_process else "multi-process"
            metrics["bag"] = None if bag is None else str(bag.bag_dir)
            (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if bag is not None:
            bag.close()
            say(f"bag: {bag.bag_dir} ({bag.count} messages)")
        for node in [*nodes, monitor]:
            if node is not None:
                with contextlib.suppress(Exception):
                    node.destroy_node()
        own_shm = shm_files_of([os.getpid()])
        rclpy.try_shutdown()
        # Our own participant's segments are released only now; Fast DDS leaves port
        # segments behind by design. Remove what we (or our children) used that nobody holds.
        seen = own_shm | (sup.shm_seen if sup is not None else set())
        removed = remove_stale_fastdds_shm(newer_than=started_wall - 1.0, names=seen)
        if removed:
            say(f"removed {len(removed)} stale Fast DDS files from /dev/shm")
        for s, h in old_handlers.items():
            signal.signal(s, h)
    print(run_dir.resolve(), flush=True)
    return exit_code


def _spin(executor: Any, stop_spin: threading.Event) -> None:
    """Spin until told to stop; a failing callback is logged, not fatal to the other nodes."""
    while not stop_spin.is_set():
        try:
            executor.spin_once(timeout_sec=0.1)
        except Exception as exc:  # a node callback raised: keep the rest of the agent running
            _log.error("callback failed: %r", exc)


def _drain(executor: Any) -> None:
    """Wait for callbacks already handed to the executor's thread pool, fetch their errors.

    rclpy's ``MultiThreadedExecutor.shutdown()`` (Jazzy 7.1) does not wait for them, and
    destroying nodes under running callbacks raises in those threads.
    """
    pool = getattr(executor, "_executor", None)
    if pool is not None:
        pool.shutdown(wait=True)
    for fut in list(getattr(executor, "_futures", [])):
        if fut.done():
            with contextlib.suppress(Exception):
                fut.result()


def _main_loop(args, sup: Supervisor | None, monitor, stop: _StopFlag, say) -> int:
    tty = sys.stderr.isatty()
    interval = args.status_interval or (0.5 if tty else 5.0)
    t0 = time.monotonic()
    next_status = t0 + interval
    code = 0
    while not stop.event.is_set():
        now = time.monotonic()
        if args.duration is not None and now - t0 >= args.duration:
            break
        if sup is not None:
            for ev in sup.poll():
                if tty:
                    sys.stderr.write("\n")
                say(ev.message)
                monitor.samples.events.append(
                    {
                        "t": round(time.time() - monitor.samples.t0, 3),
                        "kind": ev.kind,
                        "node": ev.name,
                        "message": ev.message,
                    }
                )
            if sup.given_up() and len(sup.given_up()) == len(sup.names):
                say("every node gave up; stopping")
                code = 1
                break
        if now >= next_status:
            restarts = sum(sup.restarts(n) for n in sup.names) if sup else 0
            line = monitor.live_status().line(now - t0, restarts)
            if tty:
                sys.stderr.write("\r" + line[:200] + "\x1b[K")
                sys.stderr.flush()
            else:
                print(line, file=sys.stderr, flush=True)
            next_status = now + interval
        stop.event.wait(0.1)
    if tty:
        sys.stderr.write("\n")
    if stop.signal is not None:
        say(f"received {signal.Signals(stop.signal).name}; shutting down")
    if sup is not None and sup.given_up():
        code = 1
        say(f"gave up on: {', '.join(sup.given_up())} (see {Path(args.run_dir or 'runs')}/logs)")
    return code


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point ``saccade-agent``."""
    sys.exit(run(argv))


if __name__ == "__main__":
    main()
