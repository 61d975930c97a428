"""The agent's closed loop in simulated time, without a ROS graph: sim camera -> detector ->
planner core -> camera, recording what the agent's monitor records.

The real cores run as the nodes run them: ``SimPanTiltCamera`` captures frames on an exact
grid of its frame rate and publishes joint states at its rate; the ``Detector`` (the
profile's ``yolo_detector`` settings: the packaged SSD by default) takes the newest frame
whenever it is free, as the node's worker does, so frames that arrive while it is busy are
dropped, and with ``skip_moving_frames`` it publishes nothing for a frame its joint states
say was captured while moving (the settle rule, before and after the inference); the
planner's per-message pipeline (``EvidencePipeline`` built from the
``aif_planner`` parameters by the node's own ``configs_from_parameters``, or a comparison
policy's :class:`~saccade_ros.planning.baselines.PolicyPipeline`) decides on each detection
message and commands the camera, re-sending a held target every ``command_period`` and
settling on the nearest fixation before the first decision, as the node does.

The clock is simulated: each stage takes a fixed time (:class:`LoopTiming`), so a run is
deterministic given the scenario, the seed and the parameters, and runs as fast as the
detector computes. The recorded :class:`~saccade_ros.run.samples.RunSamples` are what the
agent's monitor records, so :func:`saccade_ros.run.metrics.compute_metrics` gives the same
``metrics.json``.

The parameter tables are the nodes' own (``saccade_ros.nodes.*.PARAMETERS``): importing them
loads rclpy's Python package, but no ROS context, node or graph is created.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from saccade_ros.cameras.base import PanTiltState
from saccade_ros.cameras.sim import SimPanTiltCamera, make_camera
from saccade_ros.cameras.sim import TargetTruth as SimTruth
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.params_spec import resolve
from saccade_ros.planning.baselines import POLICIES, build_pipeline
from saccade_ros.planning.evidence import EvidencePipeline
from saccade_ros.planning.timing import MOVING, JointHistory
from saccade_ros.profiles import find_profile, load_params_file, merge_params, node_params
from saccade_ros.run.report import ReportConfig
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    PlannerSample,
    RunSamples,
    TargetTruth,
    TruthSample,
)

#: Detector choices: ``model`` = the profile's ``yolo_detector`` (the SSD by default);
#: ``truth`` = a stand-in that returns the ground-truth boxes of the people (a fast option for
#: tests of the loop itself, never a benchmark result).
DETECTORS = ("model", "truth")
#: COCO class id the ``truth`` stand-in gives people.
PERSON_CLASS_ID = 0
#: s the detector spends on a frame it skips before the inference (taking it, the letterbox).
SKIP_S = 0.002


@dataclass(frozen=True)
class LoopTiming:
    """How long each stage of the agent takes, in simulated seconds.

    Attributes
    ----------
    detector_s : float or None
        Per frame: the detector's processing time (letterbox, inference, decoding,
        publishing). None = the measured wall time of each call (real, but then a run is
        not deterministic).
    image_delay_s : float
        Capture -> the frame reaches the detector: ``camera_driver`` polls the device at
        twice the frame rate (on average a quarter of a frame period) plus transport.
    joint_state_delay_s : float
        ``joint_states`` publication -> the planner.
    command_delay_s : float
        The planner's command -> the camera driver (the camera adds its own ``latency``).
    """

    detector_s: float | None = 0.07
    image_delay_s: float = 0.02
    joint_state_delay_s: float = 0.002
    command_delay_s: float = 0.002

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "detector_s":
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """One closed-loop run.

    Attributes
    ----------
    scenario : str
        Scenario name (``config/scenarios``) or YAML path.
    seed : int or None
        World seed (room texture, random walks); None = the scenario's own.
    duration_s : float
        Simulated seconds from the first frame.
    policy : str
        One of :data:`~saccade_ros.planning.baselines.POLICIES` (``aif`` = the planner).
    profile : str
        Parameter profile (``config/<name>.yaml`` or a path), as ``saccade-agent --profile``.
    params : tuple of str
        Overrides as ``saccade-agent --params`` takes them (``aif_planner.mode:=track``,
        ``camera_driver.frame_rate:=10``, a YAML file); scenario and seed come from above.
    detector : str
        One of :data:`DETECTORS`.
    detector_threads : int
        Inference threads (the node's ``threads``; 0 = all cores). One per run when runs go
        in parallel.
    timing : LoopTiming
    t0 : float
        Simulated clock at the first frame (s); any value, stamps are relative to it.
    """

    scenario: str = "one_person"
    seed: int | None = None
    duration_s: float = 60.0
    policy: str = "aif"
    profile: str = "sim"
    params: tuple[str, ...] = ()
    detector: str = "model"
    detector_threads: int = 1
    timing: LoopTiming = field(default_factory=LoopTiming)
    t0: float = 1000.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", tuple(self.params))
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {list(POLICIES)}, got {self.policy!r}")
        if self.detector not in DETECTORS:
            raise ValueError(f"detector must be one of {list(DETECTORS)}, got {self.detector!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be finite and > 0, got {self.duration_s}")
        if self.seed is not None and self.seed < 0:
            raise ValueError(f"seed must be >= 0 or None, got {self.seed}")


@dataclass
class ClosedLoopRun:
    """What a run recorded and how it went.

    Attributes
    ----------
    samples : RunSamples
        As the agent's monitor records them (``compute_metrics`` takes them).
    report_config : ReportConfig
        The grid range for drawing and the metric settings, as the agent builds them.
    geometry : GridGeometry
        The planner's grid.
    stats : dict
        ``frames``, ``frames_detected`` (detection messages published),
        ``skipped_moving`` (frames the detector skipped as captured while moving),
        ``decisions``, ``commands``, ``wall_s``, ``detector_ms`` (median wall time of one
        detector call).
    """

    samples: RunSamples
    report_config: ReportConfig
    geometry: GridGeometry
    stats: dict[str, Any]


@dataclass(frozen=True)
class FrameView:
    """One detected frame, for a caller that draws the run (``on_frame``)."""

    stamp: float
    image: np.ndarray
    detections: Detections
    belief: np.ndarray
    truth: TruthSample


def profile_params(config: ClosedLoopConfig) -> dict[str, Any]:
    """The parameter file the agent would give its nodes: the profile, the overrides, then
    the scenario and seed for ``camera_driver``."""
    params = merge_params(load_params_file(find_profile(config.profile)), list(config.params))
    seed = -1 if config.seed is None else int(config.seed)
    return merge_params(
        params, [f"camera_driver.scenario:={config.scenario}", f"camera_driver.seed:={seed}"]
    )


def node_values(config: ClosedLoopConfig) -> dict[str, dict[str, Any]]:
    """Each node's checked parameter values for ``config`` (:func:`profile_params`, each
    node's defaults for the rest, as ``declare_all`` gives them).

    Raises
    ------
    ValueError
        Naming an unknown or invalid parameter.
    """
    from saccade_ros.cameras import registry
    from saccade_ros.nodes import aif_planner, camera_driver, yolo_detector

    params = profile_params(config)
    cam = node_params(params, "camera_driver")
    driver = str(cam.get("driver", "sim"))
    if driver != "sim":
        raise ValueError(f"the closed loop runs the simulated camera; the profile has {driver!r}")
    cam_specs = (*camera_driver.PARAMETERS[:1], *registry.node_parameters(driver,
                 camera_driver.PARAMETERS[1:]))  # fmt: skip
    return {
        "camera_driver": resolve(cam_specs, cam),
        "yolo_detector": resolve(yolo_detector.PARAMETERS, node_params(params, "yolo_detector")),
        "aif_planner": resolve(aif_planner.PARAMETERS, node_params(params, "aif_planner")),
    }


def truth_sample(
    stamp: float, state: PanTiltState, truth: Sequence[SimTruth], scene_t: float = math.nan
) -> TruthSample:
    """The monitor's ground-truth sample for one frame (``sim/ground_truth`` as parsed)."""
    return TruthSample(
        stamp,
        state.pan,
        state.tilt,
        tuple(TargetTruth(t.id, t.cls, t.pan, t.tilt, t.in_view, t.box) for t in truth),
        scene_t,
    )


def truth_detections(truth: Sequence[SimTruth], min_visible: float = 0.5) -> Detections:
    """The ``truth`` stand-in detector: the true box of every person with at least
    ``min_visible`` of it inside the image, score 1 (moving or not)."""
    boxes = [
        t.box for t in truth if t.cls == "person" and t.box and t.visible_fraction >= min_visible
    ]
    n = len(boxes)
    return Detections(
        np.asarray(boxes, np.float32).reshape(n, 4),
        np.ones(n, np.float32),
        np.full(n, PERSON_CLASS_ID, np.int64),
    )


class ClosedLoop:
    """The event loop of one run (see the module docstring); :meth:`run` runs it once."""

    def __init__(self, config: ClosedLoopConfig) -> None:
        from saccade_ros.cli.agent import report_config_from_params
        from saccade_ros.nodes.aif_planner import configs_from_parameters
        from saccade_ros.nodes.yolo_detector import settings_from_parameters

        self.config = config
        values = node_values(config)
        cam = values["camera_driver"]
        self.camera: SimPanTiltCamera = make_camera(cam)
        self.frame_rate = float(cam["frame_rate"])
        self.joint_rate = float(cam["joint_state_rate"])
        self.geometry, planner, timing, self.settings = configs_from_parameters(
            values["aif_planner"]
        )
        # a comparison policy from the config, else the node's own ``policy`` parameter
        policy = config.policy if config.policy != "aif" else self.settings.policy
        self.mode = planner.mode if policy == "aif" else policy
        self.core: EvidencePipeline = build_pipeline(
            policy, self.geometry, planner, timing, self.settings.limits
        )
        det_settings = settings_from_parameters(values["yolo_detector"])
        self.detector = None
        if config.detector == "model":
            from saccade_ros.perception.detector import Detector

            det_cfg = det_settings.detector
            engine = dataclasses.replace(det_cfg.engine, threads=config.detector_threads)
            self.detector = Detector(dataclasses.replace(det_cfg, engine=engine))
        # the detector's own joint-state history for skip_moving_frames (the settle rule)
        self.motion = JointHistory(det_settings.timing) if det_settings.skip_moving_frames else None
        self.report_config: ReportConfig = report_config_from_params(profile_params(config))
        self.samples = RunSamples(t0=config.t0, t_end=config.t0 + config.duration_s)
        self._queue: list[tuple[float, int, Callable[[float], None]]] = []
        self._seq = itertools.count()
        # frame index -> (its truth sample, the sim's truth), until the detector takes it
        self._truth: dict[int, tuple[TruthSample, list[SimTruth]]] = {}
        self._waiting: int | None = None  # newest frame that reached the busy detector
        self._busy = False
        self._command: tuple[float, float] | None = None
        self._last_command = -math.inf
        self._decision_times: list[float] = []
        self._detector_ms: list[float] = []
        self._skipped_moving = 0
        self._on_frame: Callable[[FrameView], None] | None = None

    # -- the event queue -----------------------------------------------------------------
    def _at(self, t: float, event: Callable[[float], None]) -> None:
        heapq.heappush(self._queue, (t, next(self._seq), event))

    def _every(self, start: float, period: float, event: Callable[[float], None]) -> None:
        def tick(t: float, k: int = 0) -> None:
            event(t)
            nxt = start + (k + 1) * period
            heapq.heappush(self._queue, (nxt, next(self._seq), lambda u: tick(u, k + 1)))

        self._at(start, tick)

    def run(self, on_frame: Callable[[FrameView], None] | None = None) -> ClosedLoopRun:
        """Run from the first frame for ``duration_s`` simulated seconds.

        Parameters
        ----------
        on_frame : callable, optional
            Called with a :class:`FrameView` for every frame the detector processed (to
            draw a video); not needed for the metrics.
        """
        wall = time.perf_counter()
        self._on_frame = on_frame
        t0, end = self.config.t0, self.samples.t_end
        self.camera.read_state(t0)  # fixes the camera's clock: world time 0 at the first frame
        self._every(t0, 1.0 / self.frame_rate, self._capture)
        self._every(t0, 1.0 / self.joint_rate, self._joint_state)
        period = min(0.25, self.settings.command_period / 2)
        self._every(t0 + period, period, self._command_timer)
        self._every(t0 + self.settings.diagnostics_period, self.settings.diagnostics_period,
                    self._diagnostics)  # fmt: skip
        while self._queue and self._queue[0][0] <= end:
            t, _, event = heapq.heappop(self._queue)
            event(t)
        stats = {
            "frames": len(self.samples.image_stamps),
            "frames_detected": len(self.samples.detections),
            "skipped_moving": self._skipped_moving,
            "decisions": int(self.core.agent.decisions),
            "commands": len(self.samples.commands),
            "wall_s": round(time.perf_counter() - wall, 3),
            "detector_ms": (
                round(float(np.median(self._detector_ms)), 2) if self._detector_ms else None
            ),
        }
        return ClosedLoopRun(self.samples, self.report_config, self.geometry, stats)

    # -- camera_driver -------------------------------------------------------------------
    def _frame_index(self, t: float) -> int:
        return math.floor((t - self.config.t0) * self.frame_rate + 0.5)

    def _capture(self, t: float) -> None:
        """A frame is captured at ``t``: its stamp and truth are published; the image is
        rendered only if the detector takes it."""
        k = self._frame_index(t)
        stamp = self.config.t0 + k / self.frame_rate
        state = self.camera.read_state(stamp)
        sim_truth = self.camera.ground_truth(stamp)
        truth = truth_sample(stamp, state, sim_truth, self.camera.scene_time(stamp))
        self.samples.image_stamps.append(stamp)
        self.samples.truth.append(truth)
        self._truth[k] = truth, sim_truth
        self._at(stamp + self.config.timing.image_delay_s, lambda u: self._frame_arrives(u, k))

    def _joint_state(self, t: float) -> None:
        s = self.camera.read_state(t)
        speed = max(abs(s.pan_velocity), abs(s.tilt_velocity))
        self.samples.joints.append(JointSample(s.stamp, s.pan, s.tilt, s.moving, speed))
        self._at(t + self.config.timing.joint_state_delay_s, lambda u: self._joint_arrives(s))

    def _joint_arrives(self, s: PanTiltState) -> None:
        self.core.add_joint_state(s)
        if self.motion is not None:
            self.motion.add(s)

    def _moving_at(self, stamp: float) -> bool:
        """The detector's settle rule (``skip_moving_frames``) on the joint states it has."""
        return self.motion is not None and self.motion.settled_at(stamp).kind == MOVING

    def _camera_command(self, pan: float, tilt: float, t: float) -> None:
        self.camera.command(*self.camera.limits.clamp(pan, tilt), now=t)

    # -- yolo_detector -------------------------------------------------------------------
    def _frame_arrives(self, t: float, k: int) -> None:
        if self._busy:
            if self._waiting is not None:
                self._truth.pop(self._waiting, None)  # dropped, as the node drops it
            self._waiting = k
            return
        self._detect(t, k)

    def _detect(self, t: float, k: int) -> None:
        """Start processing frame ``k`` at ``t``; its detections are published when done,
        unless the settle rule says the camera moved at capture, before the inference or
        after it (the node's ``skip_moving_frames``)."""
        self._busy = True
        stamp = self.config.t0 + k / self.frame_rate
        truth, sim_truth = self._truth.pop(k)
        if self._moving_at(stamp):  # skipped before the inference
            self._skipped_moving += 1
            self._at(t + SKIP_S, self._free)
            return
        wall = time.perf_counter()
        frame = None
        if self.detector is not None or self._on_frame is not None:  # rendered when needed
            frame = self.camera.read_frame(stamp)
            assert frame is not None and abs(frame.stamp - stamp) < 1e-9, "frame out of step"
        if self.detector is None:
            det = truth_detections(sim_truth)
        else:
            det, _ = self.detector.detect(frame.image, frame.encoding)
        image = None if frame is None else frame.image
        spent = time.perf_counter() - wall
        self._detector_ms.append(spent * 1e3)
        took = self.config.timing.detector_s
        done = t + (spent if took is None else took)
        self._at(done, lambda u: self._published(u, stamp, det, image, truth))

    def _published(self, t: float, stamp: float, det: Detections, image, truth) -> None:
        if self._moving_at(stamp):  # joint states that came during the inference say so
            self._skipped_moving += 1
        else:
            self.samples.detections.append(DetectionSample(stamp, t, det))
            self._on_detections(t, stamp, det)
            if self._on_frame is not None and image is not None:
                belief = self.core.agent.belief.reshape(self.geometry.L, self.geometry.K)
                self._on_frame(FrameView(stamp, image, det, belief, truth))
        self._free(t)

    def _free(self, t: float) -> None:
        """The detector is free: it takes the frame that waited, if any."""
        self._busy = False
        if self._waiting is not None:
            k, self._waiting = self._waiting, None
            self._detect(t, k)

    # -- aif_planner ---------------------------------------------------------------------
    def _send(self, t: float, command: tuple[float, float]) -> None:
        pan, tilt = command
        delay = self.config.timing.command_delay_s
        self.samples.commands.append(CommandSample(t + delay, pan, tilt, t))
        self._command, self._last_command = command, t
        self._at(t + delay, lambda u: self._camera_command(pan, tilt, u))

    def _on_detections(self, t: float, stamp: float, det: Detections) -> None:
        out = self.core.process(det, stamp, t)
        if not out.decided:
            return
        self._decision_times.append(t)
        changed = out.command != self._command
        if changed or t - self._last_command >= self.settings.command_period:
            self._send(t, out.command)

    def _command_timer(self, t: float) -> None:
        if self._command is None:
            start = self.core.start_target()
            if start is not None:
                self._send(t, self.core.command_angles(start))
        elif t - self._last_command >= self.settings.command_period:
            self._send(t, self._command)

    def _diagnostics(self, t: float) -> None:
        agent = self.core.agent
        recent = [d for d in self._decision_times[-256:] if t - d <= 10.0]
        rate = (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6) if len(recent) >= 2 else 0.0
        block = -1 if self._command is None else self.geometry.nearest_fixation(*self._command)
        self.samples.planner.append(
            PlannerSample(
                arrival=t,
                mode=self.mode,
                fixation_block=block,
                decisions=int(agent.decisions),
                decision_rate_hz=float(rate),
                belief_entropy_bits=float(agent.entropy_bits()),
                blocks_covered=int(agent.seen.sum()),
                num_blocks=int(self.geometry.num_blocks),
            )
        )


def run_closed_loop(
    config: ClosedLoopConfig, on_frame: Callable[[FrameView], None] | None = None
) -> ClosedLoopRun:
    """Build the loop for ``config`` and run it once (see :class:`ClosedLoop`)."""
    return ClosedLoop(config).run(on_frame)


def config_from_mapping(values: Mapping[str, Any]) -> ClosedLoopConfig:
    """A :class:`ClosedLoopConfig` from plain values (``timing`` as a mapping), e.g. from a
    worker process's arguments."""
    values = dict(values)
    timing = values.pop("timing", None)
    if isinstance(timing, Mapping):
        values["timing"] = LoopTiming(**timing)
    return ClosedLoopConfig(**values)
