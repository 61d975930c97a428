"""The ``yolo_detector`` node: newest ``image_raw`` frame -> ``detections`` (+ diagnostics).

With ``transport: compressed`` it reads ``image_raw/compressed`` (JPEG) instead."""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSPolicyKind
from sensor_msgs.msg import CompressedImage, Image, JointState, PointCloud2
from visualization_msgs.msg import ImageMarker

from saccade_ros.params_spec import ParamSpec
from saccade_ros.perception.detector import BACKENDS, Detector, DetectorConfig
from saccade_ros.perception.engines import GRAPH_OPTIMIZATION_LEVELS, EngineConfig, ModelError
from saccade_ros.perception.preprocess import ImageError
from saccade_ros.planning.timing import (
    ACCEPTED,
    JOINT_NAME_PARAMETERS,
    MOVING,
    SETTLE_PARAMETERS,
    JointHistory,
    TimingConfig,
    Verdict,
)
from saccade_ros.process_tuning import (
    FRAME_MEMORY,
    check_cpu_affinity,
    pin_threads,
    set_frame_memory,
)
from saccade_ros.ros import msgs, qos
from saccade_ros.ros.cdr import compressed_image_from_cdr, image_from_cdr
from saccade_ros.ros.params import add_live_update, declare_all
from saccade_ros.ros.runner import run_node

try:  # optional: one apt package on a ROS install, not on PyPI
    from vision_msgs import msg as vision_msgs
except ImportError:  # pragma: no cover - depends on the install
    vision_msgs = None

NODE_NAME = "yolo_detector"
DIAGNOSTIC_COMPONENT = "detector"  # status "<ns>/yolo_detector: detector"
#: s: diagnostics say WARN while a frame was rejected this recently (then OK again).
REJECT_WINDOW_S = 5.0
#: transport -> (topic, message type) of the frames the node subscribes.
TRANSPORTS = {"raw": ("image_raw", Image), "compressed": ("image_raw/compressed", CompressedImage)}

#: Every parameter in one place. Read-only: the model, QoS and process settings (a restart);
#: dynamic (a running node takes them, ``add_live_update``): the decoding and debug_image.
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("backend", "ssd", "ssd (offline person detector), onnx or tflite", choices=BACKENDS),
    ParamSpec("model_path", "", "model file (.onnx / .tflite; empty for the packaged SSD)"),
    ParamSpec("providers", ["auto"], "ONNX Runtime providers: auto, tensorrt, cuda, cpu"),
    ParamSpec("threads", 0, "CPU threads for inference (0 = all cores)", range=(0, None)),
    ParamSpec(
        "graph_optimization",
        "all",
        "ORT graph optimisation level",
        choices=GRAPH_OPTIMIZATION_LEVELS,
    ),
    ParamSpec("trt_fp16", True, "TensorRT: build FP16 engines"),
    ParamSpec("trt_cache_dir", "", "TensorRT engine cache (empty: ~/.cache/saccade_ros)"),
    ParamSpec(
        "input_size",
        0,
        "square model input side, multiple of 32 (0 = from the model)",
        range=(0, None),
    ),
    ParamSpec(
        "score_threshold", 0.5, "minimum detection confidence", range=(0.0, 1.0), read_only=False
    ),
    ParamSpec(
        "iou_threshold",
        0.45,
        "NMS IoU threshold (YOLOv8/11 layout only), in (0, 1]",
        range=(0.0, 1.0),
        read_only=False,
    ),
    ParamSpec(
        "classes", ["person"], "class names (or ids) to publish; ['*'] = all", read_only=False
    ),
    ParamSpec(
        "max_detections",
        100,
        "at most this many detections per frame",
        range=(1, None),
        read_only=False,
    ),
    ParamSpec(
        "image_reliability",
        "best_effort",
        "image_raw QoS reliability: best_effort matches reliable and best-effort cameras",
        choices=tuple(qos.RELIABILITY),
    ),
    ParamSpec("image_depth", 1, "image_raw QoS history depth", range=(1, None)),
    ParamSpec(
        "transport",
        "raw",
        "raw: image_raw (sensor_msgs/Image); compressed: image_raw/compressed"
        " (sensor_msgs/CompressedImage, JPEG or PNG, decoded with OpenCV)",
        choices=tuple(TRANSPORTS),
    ),
    ParamSpec(
        "publish_debug_image",
        False,
        "publish debug_image with the boxes drawn (advertised from the first time it is on)",
        read_only=False,
    ),
    ParamSpec("diagnostics_period", 1.0, "s between diagnostics messages (> 0)"),
    ParamSpec(
        "cpu_affinity",
        [],
        "CPU ids this node's threads run on (Linux), e.g. [1] to keep inference off the camera"
        " driver's core; [] = wherever the OS puts them",
        type="int[]",
    ),
    ParamSpec(
        "frame_memory",
        "reuse",
        "glibc: reuse (freed frame buffers stay in the heap for the next frame: no page"
        " faults), release (returned to the OS at once: lowest RSS between frames, slower)"
        " or glibc (its adaptive default)",
        choices=tuple(FRAME_MEMORY),
    ),
    ParamSpec(
        "skip_moving_frames",
        True,
        "publish no detections for frames captured while the camera moves (the planner's"
        " settle rule on joint_states, with settle_tolerance, velocity_tolerance and"
        " dwell_time); without joint_states every frame is published",
    ),
    *SETTLE_PARAMETERS,
    *JOINT_NAME_PARAMETERS,
)

#: s: before publishing, wait at most this long for a joint state stamped at or after the
#: frame (the settle rule then sees what the planner will see); only while joint states
#: are arriving (their newest is within max_extrapolation of the frame).
JOINT_STATE_WAIT_S = 0.1


@dataclass(frozen=True)
class NodeSettings:
    """The node's resolved parameters: the detector config plus topic settings."""

    detector: DetectorConfig
    image_reliability: str = "best_effort"
    image_depth: int = 1
    transport: str = "raw"
    publish_debug_image: bool = False
    diagnostics_period: float = 1.0
    frame_memory: str = "reuse"
    cpu_affinity: tuple[int, ...] = ()
    skip_moving_frames: bool = True
    timing: TimingConfig = field(default_factory=TimingConfig)
    pan_joint: str = "pan"
    tilt_joint: str = "tilt"


def settings_from_parameters(values: dict[str, object]) -> NodeSettings:
    """Build :class:`NodeSettings` from parameter values; errors name the parameter.

    Parameters
    ----------
    values : dict
        Parameter name -> value, already checked against :data:`PARAMETERS` (types,
        ranges, choices: ``declare_all``, or ``params_spec.resolve`` without a node).
    """

    def fail(name: str, exc: Exception) -> ValueError:
        return ValueError(f"parameter {name}: {exc}")

    classes = tuple(str(c) for c in values["classes"] if str(c).strip())  # type: ignore[union-attr]
    if "*" in classes:
        classes = ()
    engine_fields = {
        "providers": tuple(str(p) for p in values["providers"]),  # type: ignore[union-attr]
        "threads": int(values["threads"]),  # type: ignore[arg-type]
        "graph_optimization": str(values["graph_optimization"]),
        "trt_fp16": bool(values["trt_fp16"]),
        "trt_cache_dir": str(values["trt_cache_dir"]),
    }
    for name, value in engine_fields.items():
        try:
            EngineConfig(**{name: value})
        except ValueError as exc:
            raise fail(name, exc) from exc
    engine = EngineConfig(**engine_fields)
    detector_fields = {
        "model_path": str(values["model_path"]),
        "backend": str(values["backend"]),
        "input_size": int(values["input_size"]),  # type: ignore[arg-type]
        "score_threshold": float(values["score_threshold"]),  # type: ignore[arg-type]
        "iou_threshold": float(values["iou_threshold"]),  # type: ignore[arg-type]
        "max_detections": int(values["max_detections"]),  # type: ignore[arg-type]
    }
    try:
        detector = DetectorConfig(**detector_fields, classes=classes, engine=engine)
    except ValueError as exc:
        text = str(exc)
        name = next((n for n in detector_fields if n in text), "backend/model_path")
        raise fail(name, exc) from exc
    period = float(values["diagnostics_period"])  # type: ignore[arg-type]
    if not period > 0:
        raise ValueError(f"parameter diagnostics_period: must be > 0, got {period}")
    try:
        cpus = check_cpu_affinity(values["cpu_affinity"])  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise fail("cpu_affinity", exc) from exc
    settle = {spec.name: float(values[spec.name]) for spec in SETTLE_PARAMETERS}  # type: ignore[arg-type]
    for name, value in settle.items():
        try:
            TimingConfig(**{name: value})
        except ValueError as exc:
            raise fail(name, exc) from exc
    pan_joint, tilt_joint = str(values["pan_joint"]).strip(), str(values["tilt_joint"]).strip()
    if not pan_joint or not tilt_joint or pan_joint == tilt_joint:
        raise fail(
            "pan_joint",
            ValueError(
                "pan_joint/tilt_joint must be two different non-empty joint names, got"
                f" {values['pan_joint']!r} and {values['tilt_joint']!r}"
            ),
        )
    return NodeSettings(
        detector=detector,
        image_reliability=str(values["image_reliability"]),
        image_depth=int(values["image_depth"]),  # type: ignore[arg-type]
        transport=str(values["transport"]),
        publish_debug_image=bool(values["publish_debug_image"]),
        diagnostics_period=period,
        frame_memory=str(values["frame_memory"]),
        cpu_affinity=cpus,
        skip_moving_frames=bool(values["skip_moving_frames"]),
        timing=TimingConfig(**settle),
        pan_joint=pan_joint,
        tilt_joint=tilt_joint,
    )


def problem_key(exc: Exception) -> tuple[str, str]:
    """What the rejection warnings are throttled by: the problem, i.e. the exception's type
    and text with the numbers left out. The same fault in frames of another size (or another
    byte count) is one problem; two faults in frames of one size are two."""
    return type(exc).__name__, re.sub(r"\d+", "#", str(exc))


def _median(values) -> float:
    """Median of recent timings; NaN before the first frame."""
    return float(np.median(np.asarray(values, np.float64))) if len(values) else float("nan")


class _Stats:
    """Counters and recent timings shared by the worker and the diagnostics timer."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.received = 0
        self.frames = 0
        self.dropped = 0
        self.rejected = 0
        self.rejected_at: deque[tuple[float, str]] = deque(maxlen=200)  # (monotonic s, why)
        self.errors = 0
        self.skipped_moving = 0  # frames captured while moving: no detections published
        self.unchecked = 0  # published without a settle verdict (no or too few joint states)
        self.joint_states = 0
        self.joint_states_rejected = 0
        self.joint_state_problem = ""
        self.incompatible_qos = 0
        self.detections_last = 0
        self.latency_ms: deque[float] = deque(maxlen=200)
        # Its parts: received -> the worker takes the frame, reading + letterbox, model, decode.
        self.wait_ms: deque[float] = deque(maxlen=200)
        self.preprocess_ms: deque[float] = deque(maxlen=200)
        self.inference_ms: deque[float] = deque(maxlen=200)
        self.postprocess_ms: deque[float] = deque(maxlen=200)
        self.done_at: deque[float] = deque(maxlen=200)


class YoloDetectorNode(Node):
    """Detect objects in the newest camera frame and publish them as ``detections``.

    Subscribes ``image_raw`` (sensor_msgs/Image); publishes ``detections``
    (sensor_msgs/PointCloud2, header copied from the image, see ``msgs.detections_to_msg``), the
    same boxes as ``detections_2d`` (vision_msgs/Detection2DArray, when vision_msgs is
    installed) and ``detections_markers`` (visualization_msgs/ImageMarker), both in pixels with
    the image's header, ``debug_image`` (optional) and ``/diagnostics``. Only the newest frame
    is processed: a worker thread takes the latest message; frames that arrive while it is busy
    replace the waiting one and count as ``dropped``. Bad frames are rejected with a throttled
    warning and produce no message (an empty message would claim "nothing there"). A model that
    cannot be loaded is reported at start-up and in diagnostics (level ERROR); the node then
    stays up without publishing detections instead of crash-looping.

    With ``skip_moving_frames`` (default) it also subscribes ``joint_states`` and applies
    the planner's settle rule (:meth:`JointHistory.settled_at
    <saccade_ros.planning.timing.JointHistory.settled_at>`) to each frame's stamp: a frame
    captured while the camera moves gets no detections message and no debug image (counted
    ``skipped_moving``), checked before the inference (which it is spared) and again before
    publishing. Frames the joint states cannot judge (none received yet, too short a
    history, states lagging) are published as before and counted ``unchecked``.
    """

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("namespace", "/saccade")
        super().__init__(NODE_NAME, **kwargs)
        values = declare_all(self, PARAMETERS)
        self.settings = settings_from_parameters(values)  # ValueError names the parameter
        self._values = values  # the dynamic ones change with each accepted set
        self.get_logger().info(f"config: {self.settings}")
        # Before the model and the first frame, so all their large blocks follow it.
        set_frame_memory(self.settings.frame_memory)
        try:
            pinned = pin_threads(self.settings.cpu_affinity)
        except OSError as exc:
            raise ValueError(
                f"parameter cpu_affinity: the OS refuses CPUs {list(self.settings.cpu_affinity)}"
                f" ({exc.strerror}); this process may use {sorted(os.sched_getaffinity(0))}"
            ) from exc
        if self.settings.cpu_affinity and not pinned:
            self.get_logger().warning(
                "cpu_affinity is not supported on this OS (Linux only); the node runs unpinned"
            )

        self._stats = _Stats()
        self._warned: dict[tuple, float] = {}
        self._latest: tuple[bytes, float] | None = None
        self._slot_lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.detector: Detector | None = None
        self.model_error = ""
        try:
            self.detector = Detector(self.settings.detector)
            self.get_logger().info(f"detector ready: {self.detector.describe()}")
        except (ModelError, ValueError) as exc:
            self.model_error = str(exc)
            self.get_logger().error(
                f"no detections will be published: {exc}. Fix the model parameters and restart"
                " this node."
            )

        self._history = JointHistory(self.settings.timing)
        self._joints = threading.Condition()  # guards _history; notified on each state
        if self.settings.skip_moving_frames:
            self.create_subscription(
                JointState, "joint_states", self._on_joint_state, qos.STATE_QOS
            )

        self._pub = self.create_publisher(PointCloud2, "detections", qos.DETECTIONS_QOS)
        # the same detections for standard tools: vision_msgs (when installed) and boxes a
        # viewer draws over image_raw
        self._vision_pub = (
            self.create_publisher(
                vision_msgs.Detection2DArray, "detections_2d", qos.DETECTION_OUTPUTS_QOS
            )
            if vision_msgs is not None
            else None
        )
        if self._vision_pub is None:
            self.get_logger().info(
                "no detections_2d: vision_msgs is not installed (apt install"
                " ros-jazzy-vision-msgs); detections and detections_markers are published"
            )
        self._marker_pub = self.create_publisher(
            ImageMarker, "detections_markers", qos.DETECTION_OUTPUTS_QOS
        )
        self._diag_pub = self.create_publisher(
            DiagnosticArray, msgs.DIAGNOSTICS_TOPIC, qos.DIAGNOSTICS_QOS
        )
        self._debug_pub = self._debug_publisher() if self.settings.publish_debug_image else None
        self._decode_jpeg = None
        if self.settings.transport == "compressed":
            from saccade_ros.compressed_image import decode_image  # OpenCV: only when asked for

            self._decode_jpeg = decode_image
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
        # raw: the serialized frame is read in place (ros/cdr.py), not converted to a
        # Python message first: two copies of every frame fewer.
        topic, msg_type = TRANSPORTS[self.settings.transport]
        self._sub = self.create_subscription(
            msg_type,
            topic,
            self._on_image,
            qos.image_qos(self.settings.image_reliability, self.settings.image_depth),
            event_callbacks=events,
            raw=True,
        )
        self._diag_timer = self.create_timer(
            self.settings.diagnostics_period, self._publish_diagnostics
        )
        self._worker = threading.Thread(target=self._work, name="yolo_detector", daemon=True)
        self._worker.start()
        add_live_update(self, PARAMETERS, self._retune)

    def _debug_publisher(self):
        return self.create_publisher(Image, "debug_image", qos.image_qos("reliable", 1))

    # --- live tuning (the parameter services, executor thread) ---------------------------
    def _retune(self, changes: dict[str, object]):
        """``add_live_update``'s apply: the settings with ``changes``, checked as at start-up
        and against the loaded model (its classes), and the swap that puts them in force.

        The worker reads ``settings`` and the detector's decoding once per frame each: a
        frame in flight finishes with the old values or the new ones.
        """
        values = {**self._values, **changes}
        settings = settings_from_parameters(values)  # ValueError names the parameter
        detector = self.detector
        decode = None if detector is None else detector.decoding_for(settings.detector)

        def swap() -> None:
            if settings.publish_debug_image and self._debug_pub is None:
                self._debug_pub = self._debug_publisher()  # kept (silent) once turned off
            if detector is not None:
                detector.retune(settings.detector, decode)
            self.settings, self._values = settings, values

        return swap

    # --- callbacks (executor thread): only convert and hand over -------------------------
    def _on_image(self, serialized: bytes) -> None:
        with self._slot_lock:
            replaced = self._latest is not None
            self._latest = (serialized, time.perf_counter())
        with self._stats.lock:
            self._stats.received += 1
            self._stats.dropped += int(replaced)
        self._wake.set()

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            state = msgs.pan_tilt_from_joint_state(
                msg, self.settings.pan_joint, self.settings.tilt_joint
            )
        except msgs.MessageError as exc:
            problem = str(exc)
        else:
            with self._joints:
                problem = self._history.add(state) or ""
                self._joints.notify_all()
        with self._stats.lock:
            self._stats.joint_states += 1
            self._stats.joint_states_rejected += int(bool(problem))
            if problem:
                self._stats.joint_state_problem = problem
        if problem:
            self.get_logger().warning(f"ignoring joint state: {problem}", throttle_duration_sec=5.0)

    def _on_incompatible_qos(self, info) -> None:
        try:
            policy = QoSPolicyKind(info.last_policy_kind).name
        except ValueError:
            policy = str(info.last_policy_kind)
        with self._stats.lock:
            self._stats.incompatible_qos = int(info.total_count)
        self.get_logger().warning(
            f"a publisher on {self._sub.topic_name} offers QoS incompatible with this"
            f" subscription ({self.settings.image_reliability}, depth"
            f" {self.settings.image_depth}); policy {policy}: no images will arrive from it."
            " If the camera publishes best_effort, set image_reliability:=best_effort"
        )

    # --- worker thread ----------------------------------------------------------------
    def _take_latest(self) -> tuple[bytes, float] | None:
        with self._slot_lock:
            item, self._latest = self._latest, None
            return item

    def _work(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(timeout=0.2)
            self._wake.clear()
            if self._stop.is_set():
                continue
            try:
                self._process_latest()
            except Exception as exc:  # never let one frame kill the worker
                with self._stats.lock:
                    self._stats.errors += 1
                self.get_logger().error(
                    f"frame failed unexpectedly: {exc!r}", throttle_duration_sec=5.0
                )

    def _process_latest(self) -> None:
        """Take the newest frame (if any), detect in it and publish.

        This frame's serialized bytes have no other owner once taken, so they (a camera
        frame, 2.7 MB at 720p) are let go before the inference: while the next frames arrive
        during the ~40 ms of it, one frame fewer is alive.
        """
        item = self._take_latest()
        if item is None:
            return
        taken_at = time.perf_counter()
        serialized, received_at = item
        del item
        if self.detector is None:
            with self._stats.lock:
                self._stats.rejected += 1
            self.get_logger().error(
                f"image dropped, no model loaded: {self.model_error}", throttle_duration_sec=10.0
            )
            return
        compressed = self._decode_jpeg is not None
        try:
            msg = (
                compressed_image_from_cdr(serialized) if compressed else image_from_cdr(serialized)
            )
        except msgs.MessageError as exc:
            self._reject(exc)
            return
        del serialized  # msg.data is a view of it
        try:
            if compressed:  # the decode counts in preprocess_ms
                image, encoding = self._decode_jpeg(msg.data, msg.format)
            else:
                image, encoding = msgs.image_from_msg(msg)
            tensor, info, pre_ms = self.detector.prepare(image, encoding)
        except (msgs.MessageError, ImageError) as exc:
            self._reject(exc)
            return
        header = msg.header
        size = int(image.shape[1]), int(image.shape[0])  # width, height of the original frame
        debug_pub = self._debug_pub if self.settings.publish_debug_image else None
        debug = debug_pub is not None and debug_pub.get_subscription_count() > 0
        drawable = (image, encoding) if debug else None
        del msg, image  # the frame lives on only in the input tensor (and for debug_image)
        prepared_at = time.perf_counter()
        stamp = msgs.stamp_to_sec(header.stamp)
        verdict = self._settle_verdict(stamp, wait_s=0.0)
        if verdict.kind == MOVING:  # not published: spare the inference
            self._skip_moving(verdict)
            return
        det, timings = self.detector.finish(tensor, info, pre_ms)
        verdict = self._settle_verdict(stamp, wait_s=JOINT_STATE_WAIT_S)
        if verdict.kind == MOVING:  # joint states that came during the inference say so
            self._skip_moving(verdict)
            return
        self._pub.publish(msgs.detections_to_msg(det, header))
        self._publish_standard(det, header, *size)
        done = time.perf_counter()
        with self._stats.lock:
            self._stats.frames += 1
            self._stats.unchecked += int(verdict.kind != ACCEPTED)
            self._stats.detections_last = len(det)
            self._stats.latency_ms.append((done - received_at) * 1e3)
            self._stats.wait_ms.append((taken_at - received_at) * 1e3)
            self._stats.preprocess_ms.append((prepared_at - taken_at) * 1e3)
            self._stats.inference_ms.append(timings.run_ms)
            self._stats.postprocess_ms.append(timings.postprocess_ms)
            self._stats.done_at.append(done)
        if drawable is not None and debug_pub is not None:
            from saccade_ros.drawing import draw_detections  # loads OpenCV: only when drawing
            from saccade_ros.perception.preprocess import to_rgb

            bgr = to_rgb(*drawable)[..., ::-1]  # a view; draw_detections copies it
            drawn = draw_detections(bgr, det, self.detector.names)
            debug_pub.publish(msgs.image_to_msg(drawn, "bgr8", header))
        self.get_logger().info(
            f"{len(det)} detections, {timings.total_ms:.1f} ms"
            f" (pre {timings.preprocess_ms:.1f}, run {timings.run_ms:.1f},"
            f" post {timings.postprocess_ms:.1f})",
            throttle_duration_sec=10.0,
        )

    def _publish_standard(self, det, header, width: int, height: int) -> None:
        """``detections_2d`` (vision_msgs, when installed) and ``detections_markers``: the same
        boxes in pixels of the ``width`` x ``height`` frame, with its header."""
        if self._vision_pub is not None:
            self._vision_pub.publish(
                msgs.detection2d_array_to_msg(
                    det, header, width, height, vision_msgs, self.detector.names
                )
            )
        self._marker_pub.publish(msgs.detection_markers_to_msg(det, header, width, height))

    def _settle_verdict(self, stamp: float, wait_s: float) -> Verdict:
        """The settle rule at ``stamp`` (``accepted`` when ``skip_moving_frames`` is off).

        With ``wait_s`` > 0, first wait up to that long for a joint state stamped at or
        after ``stamp``, unless none has arrived yet or the newest lags by more than
        ``max_extrapolation`` (then waiting would only slow every frame down).
        """
        if not self.settings.skip_moving_frames:
            return Verdict(ACCEPTED, "skip_moving_frames is off")
        lag = self.settings.timing.max_extrapolation

        def judged() -> bool:
            latest = self._history.latest
            return latest is None or latest.stamp >= stamp or stamp - latest.stamp > lag

        with self._joints:
            if wait_s > 0.0:
                self._joints.wait_for(judged, timeout=wait_s)
            return self._history.settled_at(stamp)

    def _skip_moving(self, verdict: Verdict) -> None:
        """Count a frame captured while moving (no detections, no debug image for it)."""
        with self._stats.lock:
            self._stats.skipped_moving += 1
        self.get_logger().info(
            f"frames captured while moving are not published: {verdict.reason}",
            throttle_duration_sec=10.0,
        )

    def _reject(self, exc: Exception) -> None:
        """Count a frame that cannot be used; warn at most every 5 s per problem
        (:func:`problem_key`), so a new problem is reported at once."""
        now = time.monotonic()
        with self._stats.lock:
            self._stats.rejected += 1
            self._stats.rejected_at.append((now, str(exc)))
        key = problem_key(exc)
        if now - self._warned.get(key, -1e9) >= 5.0:
            self._warned[key] = now
            self.get_logger().warning(f"image rejected, no detections published for it: {exc}")

    # --- diagnostics ------------------------------------------------------------------
    def diagnostics_values(self) -> tuple[int, str, dict[str, object]]:
        """Level, message and key/values of the node's diagnostics status."""
        s = self._stats
        with s.lock:
            lat = np.asarray(s.latency_ms, np.float64)
            now = time.perf_counter()
            recent = [t for t in s.done_at if now - t <= 5.0]
            rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 else 0.0
            values: dict[str, object] = {
                "backend": self.settings.detector.backend,
                "model": self.settings.detector.model_path or "(packaged SSD)",
                "providers": ",".join(self.detector.providers) if self.detector else "",
                "frames": s.frames,
                "received": s.received,
                "dropped": s.dropped,
                "rejected": s.rejected,
                "errors": s.errors,
                "incompatible_qos": s.incompatible_qos,
                "rate_hz": float(rate),
                "latency_ms_median": _median(lat),
                "latency_ms_p90": float(np.percentile(lat, 90)) if lat.size else float("nan"),
                # The parts of latency_ms (their medians need not add up to its median).
                "wait_ms_median": _median(s.wait_ms),
                "preprocess_ms_median": _median(s.preprocess_ms),
                "inference_ms_median": _median(s.inference_ms),
                "postprocess_ms_median": _median(s.postprocess_ms),
                "detections_last": s.detections_last,
                "skip_moving_frames": self.settings.skip_moving_frames,
                "skipped_moving": s.skipped_moving,
                "unchecked": s.unchecked,
                "joint_states": s.joint_states,
                "joint_states_rejected": s.joint_states_rejected,
                "motion_filter": self._motion_filter(s),
                "detections_2d": (
                    "on" if self._vision_pub is not None else "off (vision_msgs not installed)"
                ),
            }
            incompatible = s.incompatible_qos
            since = time.monotonic() - REJECT_WINDOW_S
            recent = [why for t, why in s.rejected_at if t >= since]
            values["rejected_recent"] = len(recent)
        if self.detector is None:
            return 2, f"model not loaded: {self.model_error}", values
        if incompatible:
            return 1, "a publisher on image_raw has incompatible QoS", values
        if recent:
            return (
                1,
                f"{len(recent)} frame(s) rejected in the last {REJECT_WINDOW_S:g} s, the last: "
                f"{recent[-1]}",
                values,
            )
        if values["motion_filter"] != "on":
            return 0, f"ok; moving frames are published: {values['motion_filter']}", values
        return 0, "ok", values

    def _motion_filter(self, s: _Stats) -> str:
        """Whether frames captured while moving are held back, in words (``on`` when so)."""
        if not self.settings.skip_moving_frames:
            return "off (skip_moving_frames is false)"
        if s.joint_states == 0:
            return "no joint_states received: frames are not checked"
        if s.joint_states == s.joint_states_rejected:
            return f"every joint state was rejected: {s.joint_state_problem}"
        return "on"

    def _publish_diagnostics(self) -> None:
        level, message, values = self.diagnostics_values()
        t = self.get_clock().now().nanoseconds * 1e-9
        name = msgs.diagnostic_status_name(self.get_namespace(), NODE_NAME, DIAGNOSTIC_COMPONENT)
        hardware = ",".join(self.detector.providers) if self.detector else ""
        hardware_id = f"{self.settings.detector.backend} {hardware}".strip()
        self._diag_pub.publish(
            msgs.diagnostics_to_msg(t, [(name, level, message, values)], hardware_id)
        )

    def destroy_node(self) -> None:
        """Stop the worker thread, then destroy the node."""
        self._stop.set()
        self._wake.set()
        if self._worker.is_alive():
            self._worker.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the node until Ctrl-C (``python -m saccade_ros.nodes.yolo_detector --ros-args ...``).

    An invalid parameter ends the process at start-up with exit code 2 and a message that
    names the parameter.
    """
    sys.exit(run_node(YoloDetectorNode, NODE_NAME, args))


if __name__ == "__main__":
    main()
