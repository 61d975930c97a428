"""The run folder's report: ``ReportConfig`` and ``write_report`` (metrics.json, summary.png).

The parts are in their own modules: recorded samples in :mod:`saccade_ros.run.samples`,
metrics in :mod:`saccade_ros.run.metrics`, the summary plot in :mod:`saccade_ros.run.plots`,
video frames in :mod:`saccade_ros.run.frames` and their writing in :mod:`saccade_ros.run.video`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from saccade_ros.run.metrics import compute_metrics
from saccade_ros.run.plots import plot_summary
from saccade_ros.run.samples import RunSamples


@dataclass(frozen=True)
class ReportConfig:
    """How metrics are computed and the video drawn.

    Attributes
    ----------
    pan_min, pan_max, tilt_min, tilt_max : float
        The grid's pan/tilt range (rad), to draw the fixation trajectory over the belief.
    target_classes : tuple of str
        Ground-truth classes that count as targets (``person``); others are distractors.
    target_class_ids : tuple of int
        Detector class ids that count as the target class (empty = any class).
    match_iou : float
        A detection finds a target when its box overlaps the target's box by this IoU.
    truth_tolerance_s : float
        Largest stamp gap between a detection and the ground-truth sample it is compared to.
    centre_fraction : float
        A target is "centred" when its box centre is inside the central
        ``centre_fraction`` of the image on both axes (1/3 = the centre cell of a 3x3 FOV).
    saccade_threshold_rad : float
        A command counts as a saccade when it moves the target by more than this.
    video_fps : float
        Frames per second of the video: one frame per ``1 / video_fps`` s of the run, the
        newest camera frame (repeated when none came or drawing fell behind).
    panel_height : int
        Height in pixels of the video panels.
    grid_k, grid_l : int
        The planner's grid (blocks along pan and tilt), known at start, so that the belief
        panel has its width (``panel_height * grid_k / grid_l``) from the first frame on;
        0 = unknown (a square panel).
    settle_tolerance, velocity_tolerance, dwell_time : float
        The planner's settle rule (:func:`~saccade_ros.planning.timing.settle_check`), to
        count ``ghost_boxes``: boxes published for frames captured while moving.
    box_hold_s : float
        The video draws the latest boxes on camera frames captured at most this long after
        the boxes' frame, and not once the camera moved after it.
    """

    pan_min: float = -math.pi / 2
    pan_max: float = math.pi / 2
    tilt_min: float = -math.pi / 4
    tilt_max: float = math.pi / 4
    target_classes: tuple[str, ...] = ("person",)
    target_class_ids: tuple[int, ...] = ()
    match_iou: float = 0.3
    truth_tolerance_s: float = 0.25
    centre_fraction: float = 1.0 / 3.0
    saccade_threshold_rad: float = 1e-3
    video_fps: float = 10.0
    panel_height: int = 360
    grid_k: int = 0
    grid_l: int = 0
    settle_tolerance: float = 0.01
    velocity_tolerance: float = 0.02
    dwell_time: float = 0.15
    box_hold_s: float = 1.0

    def __post_init__(self) -> None:
        if not (self.pan_min < self.pan_max and self.tilt_min < self.tilt_max):
            raise ValueError(
                f"need pan_min < pan_max and tilt_min < tilt_max, got pan [{self.pan_min}, "
                f"{self.pan_max}], tilt [{self.tilt_min}, {self.tilt_max}]"
            )
        if not 0.0 < self.match_iou <= 1.0:
            raise ValueError(f"match_iou must be in (0, 1], got {self.match_iou}")
        if not 0.0 < self.centre_fraction <= 1.0:
            raise ValueError(f"centre_fraction must be in (0, 1], got {self.centre_fraction}")
        if not self.video_fps > 0:
            raise ValueError(f"video_fps must be > 0, got {self.video_fps}")
        if self.panel_height < 32:
            raise ValueError(f"panel_height must be >= 32 px, got {self.panel_height}")
        if self.grid_k < 0 or self.grid_l < 0 or (self.grid_k == 0) != (self.grid_l == 0):
            raise ValueError(
                f"grid_k and grid_l must both be > 0 (or both 0), got {self.grid_k}, {self.grid_l}"
            )
        for name in ("settle_tolerance", "velocity_tolerance", "dwell_time", "box_hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")


def write_report(s: RunSamples, cfg: ReportConfig, run_dir: str | Path) -> dict:
    """Write ``metrics.json`` and ``summary.png`` into ``run_dir``; return the metrics."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    metrics = compute_metrics(s, cfg)
    metrics["report_config"] = asdict(cfg)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot_summary(s, metrics, cfg, run_dir / "summary.png")
    return metrics
