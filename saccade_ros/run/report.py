"""The run folder: video of camera view + belief, metrics.json and a summary plot, from samples."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from saccade_ros.detections import Detections

_log = logging.getLogger(__name__)


# --- recorded samples (what the monitor collects) -------------------------------------------
@dataclass(frozen=True)
class TargetTruth:
    """Where one simulated target is (sim ground truth; metrics only, never the planner).

    ``box`` is ``(x1, y1, x2, y2)`` in normalised image coordinates, None when not in view.
    """

    id: str
    cls: str
    pan: float
    tilt: float
    in_view: bool
    box: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class TruthSample:
    """Ground truth at ``stamp``: camera pan/tilt and every target."""

    stamp: float
    pan: float
    tilt: float
    targets: tuple[TargetTruth, ...]


@dataclass(frozen=True)
class DetectionSample:
    """One ``detections`` message: image capture stamp, arrival time, the boxes."""

    stamp: float
    arrival: float
    detections: Detections


@dataclass(frozen=True)
class CommandSample:
    """One ``pan_tilt_cmd``: arrival time, target (rad) and its header stamp (NaN if unset)."""

    arrival: float
    pan: float
    tilt: float
    stamp: float = math.nan


@dataclass(frozen=True)
class JointSample:
    """One ``joint_states`` message."""

    stamp: float
    pan: float
    tilt: float
    moving: bool = False


@dataclass(frozen=True)
class PlannerSample:
    """The planner's ``diagnostics`` at ``arrival`` (absent values are NaN / -1)."""

    arrival: float
    mode: str = ""
    fixation_block: int = -1
    decisions: int = 0
    decision_rate_hz: float = math.nan
    belief_entropy_bits: float = math.nan
    blocks_covered: int = 0
    num_blocks: int = 0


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
        Frames per second of the video (camera frames are subsampled to this).
    panel_height : int
        Height in pixels of the video panels.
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


def truth_from_json(text: str) -> TruthSample:
    """Parse a ``sim/ground_truth`` JSON string.

    Raises
    ------
    ValueError
        With the missing or malformed field named.
    """
    try:
        d = json.loads(text)
        targets = []
        for t in d.get("targets", []):
            box = t.get("box")
            targets.append(
                TargetTruth(
                    id=str(t["id"]),
                    cls=str(t.get("class", "")),
                    pan=float(t.get("pan", math.nan)),
                    tilt=float(t.get("tilt", math.nan)),
                    in_view=bool(t.get("in_view", False)),
                    box=None if box is None else tuple(float(v) for v in box),
                )
            )
        return TruthSample(float(d["stamp"]), float(d["pan"]), float(d["tilt"]), tuple(targets))
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"malformed ground truth JSON ({exc!r}): {text[:120]!r}") from exc


# --- metrics (pure) -------------------------------------------------------------------------
def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in ``a`` (N, 4) with every box in ``b`` (M, 4); returns (N, M)."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0.0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0.0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0.0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def _nearest_truth(truth: Sequence[TruthSample], stamps: np.ndarray, t: float, tol: float):
    if not len(truth):
        return None
    i = int(np.searchsorted(stamps, t))
    best = None
    for j in (i - 1, i):
        if 0 <= j < len(truth) and abs(stamps[j] - t) <= tol:
            if best is None or abs(stamps[j] - t) < abs(stamps[best] - t):
                best = j
    return None if best is None else truth[best]


def first_detections(
    truth: Sequence[TruthSample], dets: Sequence[DetectionSample], cfg: ReportConfig, t0: float
) -> dict[str, dict]:
    """When each target first came into view and was first detected (s after ``t0``).

    A detection finds a target when its class is a target class id (any, when
    ``cfg.target_class_ids`` is empty) and its box overlaps the target's ground-truth box, in
    the truth sample nearest to the image stamp, by at least ``cfg.match_iou``.

    Returns
    -------
    per_target : dict
        id -> ``{"class", "first_in_view_s", "first_detected_s", "time_to_first_detection_s"}``;
        the times are None when it never happened. ``time_to_first_detection_s`` counts
        from the start of the run.
    """
    truth = sorted(truth, key=lambda s: s.stamp)
    stamps = np.array([s.stamp for s in truth])
    out: dict[str, dict] = {}
    for s in truth:
        for tg in s.targets:
            rec = out.setdefault(
                tg.id, {"class": tg.cls, "first_in_view_s": None, "first_detected_s": None}
            )
            if tg.in_view and rec["first_in_view_s"] is None:
                rec["first_in_view_s"] = round(s.stamp - t0, 3)
    ids = np.array(cfg.target_class_ids, dtype=np.int64)
    for d in sorted(dets, key=lambda d: d.stamp):
        det = d.detections.select(d.detections.valid_mask())
        if ids.size:
            det = det.select(np.isin(det.class_id, ids))
        if not len(det):
            continue
        s = _nearest_truth(truth, stamps, d.stamp, cfg.truth_tolerance_s)
        if s is None:
            continue
        for tg in s.targets:
            rec = out[tg.id]
            if rec["first_detected_s"] is not None or tg.box is None:
                continue
            if float(box_iou(det.xyxy, np.array(tg.box)).max()) >= cfg.match_iou:
                rec["first_detected_s"] = round(d.stamp - t0, 3)
    for rec in out.values():
        rec["time_to_first_detection_s"] = rec["first_detected_s"]
    return out


def view_fractions(
    truth: Sequence[TruthSample], cfg: ReportConfig, last_s: float = 5.0
) -> dict[str, dict]:
    """Fraction of ground-truth samples in which each target is in view, and centred.

    Parameters
    ----------
    last_s : float
        Also report the centred fraction over the last ``last_s`` seconds of the run
        (whether the agent ends up holding the target in the centre).

    Returns
    -------
    per_target : dict
        id -> ``{"in_view_fraction", "centred_fraction", "centred_fraction_last_<n>s"}``.
    """
    counts: dict[str, list[int]] = {}
    lo, hi = 0.5 - cfg.centre_fraction / 2, 0.5 + cfg.centre_fraction / 2
    t_end = max((s.stamp for s in truth), default=0.0)
    for s in truth:
        late = s.stamp >= t_end - last_s
        for tg in s.targets:
            c = counts.setdefault(tg.id, [0, 0, 0, 0, 0])
            c[0] += 1
            c[3] += late
            if tg.in_view and tg.box is not None:
                cx = (tg.box[0] + tg.box[2]) / 2
                cy = (tg.box[1] + tg.box[3]) / 2
                centred = int(lo <= cx <= hi and lo <= cy <= hi)
                c[2] += centred
                c[4] += centred * late
            c[1] += int(tg.in_view)
    key = f"centred_fraction_last_{last_s:g}s"
    return {
        k: {
            "in_view_fraction": round(v[1] / v[0], 4),
            "centred_fraction": round(v[2] / v[0], 4),
            key: round(v[4] / v[3], 4) if v[3] else 0.0,
        }
        for k, v in counts.items()
    }


def saccade_count(cmds: Sequence[CommandSample], threshold_rad: float = 1e-3) -> int:
    """Number of commands that move the target by more than ``threshold_rad`` (first counts)."""
    if not cmds:
        return 0
    xy = np.array([[c.pan, c.tilt] for c in sorted(cmds, key=lambda c: c.arrival)])
    steps = np.abs(np.diff(xy, axis=0)).max(axis=1)
    return 1 + int(np.count_nonzero(steps > threshold_rad))


def coverage_series(planner: Sequence[PlannerSample], t0: float) -> list[list[float]]:
    """``[[t_s, fraction_of_blocks_covered], ...]`` from the planner's diagnostics."""
    return [
        [round(p.arrival - t0, 3), round(p.blocks_covered / p.num_blocks, 4)]
        for p in sorted(planner, key=lambda p: p.arrival)
        if p.num_blocks > 0
    ]


def _stats_ms(values: Sequence[float]) -> dict:
    v = np.asarray(values, np.float64) * 1e3
    if v.size == 0:
        return {"n": 0, "median": None, "p90": None, "max": None}
    return {
        "n": int(v.size),
        "median": round(float(np.median(v)), 2),
        "p90": round(float(np.percentile(v, 90)), 2),
        "max": round(float(v.max()), 2),
    }


def command_latencies(
    dets: Sequence[DetectionSample], cmds: Sequence[CommandSample]
) -> dict[str, dict]:
    """Latencies of each command behind the newest detection that arrived before it.

    Returns
    -------
    stats : dict
        ``image_to_command_ms`` (command arrival - that detection's header stamp, i.e. the
        image capture time: end to end), ``image_to_command_stamp_ms`` (the command's own
        header stamp - the image stamp: capture to the planner's decision, without the
        command's transport), ``detection_to_command_ms`` (command arrival - detection
        arrival: the planner's share) and ``image_to_detection_ms`` (detection arrival -
        image stamp: the detector's share, over all detections). Each is
        ``{"n", "median", "p90", "max"}`` in milliseconds.
    """
    d = sorted(dets, key=lambda d: d.arrival)
    arr = np.array([x.arrival for x in d])
    img_cmd, img_cmd_stamp, det_cmd = [], [], []
    for c in cmds:
        i = int(np.searchsorted(arr, c.arrival, side="right")) - 1
        if i < 0:
            continue
        img_cmd.append(c.arrival - d[i].stamp)
        det_cmd.append(c.arrival - d[i].arrival)
        if math.isfinite(c.stamp):
            img_cmd_stamp.append(c.stamp - d[i].stamp)
    return {
        "image_to_command_ms": _stats_ms(img_cmd),
        "image_to_command_stamp_ms": _stats_ms(img_cmd_stamp),
        "detection_to_command_ms": _stats_ms(det_cmd),
        "image_to_detection_ms": _stats_ms([x.arrival - x.stamp for x in d]),
    }


def _rate(times: Sequence[float]) -> float | None:
    if len(times) < 2:
        return None
    span = max(times) - min(times)
    return round((len(times) - 1) / span, 3) if span > 0 else None


@dataclass
class RunSamples:
    """Everything the monitor recorded during one run (append-only lists)."""

    t0: float = 0.0
    t_end: float = 0.0
    truth: list[TruthSample] = field(default_factory=list)
    detections: list[DetectionSample] = field(default_factory=list)
    commands: list[CommandSample] = field(default_factory=list)
    joints: list[JointSample] = field(default_factory=list)
    planner: list[PlannerSample] = field(default_factory=list)
    image_stamps: list[float] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)


def compute_metrics(s: RunSamples, cfg: ReportConfig) -> dict:
    """All of ``metrics.json`` from the recorded samples (see the README, section agent)."""
    per_target = first_detections(s.truth, s.detections, cfg, s.t0)
    for tid, fr in view_fractions(s.truth, cfg).items():
        per_target.setdefault(tid, {}).update(fr)
    last = max(s.planner, key=lambda p: p.arrival) if s.planner else None
    n_det = sum(len(d.detections) for d in s.detections)
    person_first = [
        v["time_to_first_detection_s"]
        for v in per_target.values()
        if v.get("class") in cfg.target_classes
    ]
    return {
        "duration_s": round(s.t_end - s.t0, 3),
        "targets": per_target,
        "time_to_first_target_detection_s": (
            min((t for t in person_first if t is not None), default=None)
        ),
        "coverage_over_time": coverage_series(s.planner, s.t0),
        "final_coverage": (
            round(last.blocks_covered / last.num_blocks, 4) if last and last.num_blocks else None
        ),
        "last_frame_s": (round(max(s.image_stamps) - s.t0, 3) if s.image_stamps else None),
        "saccades": saccade_count(s.commands, cfg.saccade_threshold_rad),
        "commands": len(s.commands),
        "rates_hz": {
            "camera": _rate(s.image_stamps),
            "joint_states": _rate([j.stamp for j in s.joints]),
            "perception": _rate([d.arrival for d in s.detections]),
            "commands": _rate([c.arrival for c in s.commands]),
            "decisions_reported": None if last is None else _finite(last.decision_rate_hz),
        },
        "detections_total": n_det,
        "detections_per_s": (
            round(n_det / (s.t_end - s.t0), 3) if s.t_end > s.t0 and s.detections else 0.0
        ),
        "latency": command_latencies(s.detections, s.commands),
        "final_belief_entropy_bits": None if last is None else _finite(last.belief_entropy_bits),
        "planner_mode": None if last is None else last.mode,
        "events": list(s.events),
    }


def _finite(x: float) -> float | None:
    return round(float(x), 4) if math.isfinite(x) else None


# --- video ---------------------------------------------------------------------------------
def draw_detections(
    image: np.ndarray, det: Detections, labels: dict[int, str] | None = None
) -> np.ndarray:
    """Return a copy of ``image`` (H, W, 3) BGR uint8 with ``det`` boxes and scores drawn."""
    out = np.ascontiguousarray(image.copy())
    h, w = out.shape[:2]
    det = det.select(det.valid_mask())
    for (x1, y1, x2, y2), sc, c in zip(det.xyxy, det.score, det.class_id, strict=True):
        p1 = (int(np.clip(x1, 0, 1) * (w - 1)), int(np.clip(y1, 0, 1) * (h - 1)))
        p2 = (int(np.clip(x2, 0, 1) * (w - 1)), int(np.clip(y2, 0, 1) * (h - 1)))
        cv2.rectangle(out, p1, p2, (0, 255, 0), 2)
        name = (labels or {}).get(int(c), str(int(c)))
        cv2.putText(
            out,
            f"{name} {sc:.2f}",
            (p1[0] + 2, p1[1] - 4 if p1[1] >= 16 else p1[1] + 14),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 255, 0),
            1,
            cv2.LINE_AA,
        )
    return out


def pan_tilt_to_grid_xy(pan: np.ndarray, tilt: np.ndarray, cfg: ReportConfig) -> np.ndarray:
    """Pan/tilt (rad) -> position on the grid image as fractions (x right, y down), (N, 2).

    Column k grows with decreasing pan and row l with increasing tilt (docs/architecture.md).
    """
    x = (cfg.pan_max - np.asarray(pan, np.float64)) / (cfg.pan_max - cfg.pan_min)
    y = (np.asarray(tilt, np.float64) - cfg.tilt_min) / (cfg.tilt_max - cfg.tilt_min)
    return np.stack([x, y], axis=-1).reshape(-1, 2)


def render_belief(
    belief: np.ndarray | None,
    trajectory: np.ndarray,
    cfg: ReportConfig,
    size: tuple[int, int],
    truth: TruthSample | None = None,
) -> np.ndarray:
    """The belief heatmap with the grid, the fixation trajectory and (sim) target positions.

    Parameters
    ----------
    belief : array, shape (L, K), optional
        P(target present) per block; None draws an empty grid.
    trajectory : array, shape (N, 2)
        Recent pan/tilt (rad), oldest first; the last point is the current one.
    size : (width, height)

    Returns
    -------
    panel : array, shape (height, width, 3), uint8 BGR
    """
    w, h = size
    if belief is None or belief.size == 0:
        panel = np.full((h, w, 3), 40, np.uint8)
        L, K = 1, 1
    else:
        b = np.clip(np.nan_to_num(np.asarray(belief, np.float64)), 0.0, 1.0)
        L, K = b.shape
        img = cv2.resize((b * 255).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        panel = cv2.applyColorMap(img, cv2.COLORMAP_INFERNO)
        for k in range(1, K):
            x = round(k * w / K)
            cv2.line(panel, (x, 0), (x, h - 1), (90, 90, 90), 1)
        for ll in range(1, L):
            y = round(ll * h / L)
            cv2.line(panel, (0, y), (w - 1, y), (90, 90, 90), 1)
    if truth is not None:
        for tg in truth.targets:
            if not (math.isfinite(tg.pan) and math.isfinite(tg.tilt)):
                continue
            ((x, y),) = pan_tilt_to_grid_xy(tg.pan, tg.tilt, cfg)
            colour = (255, 255, 0) if tg.cls in cfg.target_classes else (160, 160, 160)
            cv2.drawMarker(panel, (int(x * w), int(y * h)), colour, cv2.MARKER_TILTED_CROSS, 12, 2)
    if len(trajectory):
        pts = (pan_tilt_to_grid_xy(trajectory[:, 0], trajectory[:, 1], cfg) * [w, h]).astype(
            np.int32
        )
        cv2.polylines(panel, [pts.reshape(-1, 1, 2)], False, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.circle(panel, tuple(int(v) for v in pts[-1]), 6, (0, 255, 255), 2)
    cv2.putText(
        panel,
        "belief P(present)",
        (6, 16),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return panel


def compose_frame(
    image: np.ndarray,
    det: Detections,
    belief: np.ndarray | None,
    trajectory: np.ndarray,
    cfg: ReportConfig,
    caption: str = "",
    truth: TruthSample | None = None,
    labels: dict[int, str] | None = None,
) -> np.ndarray:
    """One video frame: the camera view with detections, beside the belief panel.

    Parameters
    ----------
    image : array, shape (H, W, 3) BGR or (H, W) mono, uint8
    det : Detections
    belief : array, shape (L, K), optional
    trajectory : array, shape (N, 2)
        Recent pan/tilt (rad).

    Returns
    -------
    frame : array, shape (panel_height, width, 3), uint8 BGR; width is even.
    """
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    ph = cfg.panel_height
    cam = draw_detections(image, det, labels)
    cam = cv2.resize(cam, (max(2, round(image.shape[1] * ph / image.shape[0])), ph))
    if belief is not None and belief.size:
        L, K = belief.shape
        bw = max(2, round(ph * K / L))
    else:
        bw = ph
    right = render_belief(
        belief, np.asarray(trajectory, np.float64).reshape(-1, 2), cfg, (bw, ph), truth
    )
    frame = np.concatenate([cam, right], axis=1)
    if frame.shape[1] % 2:
        frame = np.concatenate([frame, np.zeros((ph, 1, 3), np.uint8)], axis=1)
    if caption:
        cv2.putText(
            frame,
            caption,
            (6, ph - 8),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
    return frame


class VideoSink:
    """Write frames to an MP4 (OpenCV ``mp4v``) or, where no encoder works, a GIF (imageio).

    Frames whose size differs from the first are resized to it.

    Parameters
    ----------
    path_stem : path
        Output path without suffix; ``.mp4`` or ``.gif`` is added.
    fps : float
    prefer : {"mp4", "gif"}
    """

    def __init__(self, path_stem: str | Path, fps: float, prefer: str = "mp4") -> None:
        if prefer not in ("mp4", "gif"):
            raise ValueError(f"prefer must be 'mp4' or 'gif', got {prefer!r}")
        self.stem = Path(path_stem)
        self.fps = float(fps)
        self.prefer = prefer
        self.path: Path | None = None
        self.frames = 0
        self._cv: cv2.VideoWriter | None = None
        self._gif: list[np.ndarray] | None = None
        self._size: tuple[int, int] | None = None

    def _open(self, size: tuple[int, int]) -> None:
        self._size = size
        if self.prefer == "mp4":
            path = self.stem.with_suffix(".mp4")
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, size)
            if writer.isOpened():
                self._cv, self.path = writer, path
                return
            writer.release()
            path.unlink(missing_ok=True)
            _log.warning("no MP4 encoder available in OpenCV; writing a GIF instead")
        self._gif, self.path = [], self.stem.with_suffix(".gif")

    def write(self, frame: np.ndarray) -> None:
        """Append one BGR uint8 frame (H, W, 3)."""
        if self._size is None:
            self._open((frame.shape[1], frame.shape[0]))
        if (frame.shape[1], frame.shape[0]) != self._size:
            frame = cv2.resize(frame, self._size)
        if self._cv is not None:
            self._cv.write(np.ascontiguousarray(frame))
        else:
            # GIFs are big: keep every frame but at half size.
            small = cv2.resize(frame, (self._size[0] // 2, self._size[1] // 2))
            self._gif.append(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))
        self.frames += 1

    def close(self) -> Path | None:
        """Finish the file; return its path (None when no frame was written)."""
        if self._cv is not None:
            self._cv.release()
            self._cv = None
        elif self._gif is not None:
            if self._gif:
                import imageio.v3 as iio

                iio.imwrite(self.path, np.stack(self._gif), duration=1000.0 / self.fps, loop=0)
            self._gif = None
        return self.path if self.frames else None


# --- summary plot and the folder -----------------------------------------------------------
def plot_summary(s: RunSamples, metrics: dict, cfg: ReportConfig, path: str | Path) -> Path:
    """Save the summary PNG: fixation trajectory, coverage, entropy, detections over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    t0 = s.t0
    ax = axes[0]
    if s.joints:
        jt = np.array([[j.stamp - t0, j.pan, j.tilt] for j in s.joints])
        ax.plot(jt[:, 0], np.degrees(jt[:, 1]), label="pan")
        ax.plot(jt[:, 0], np.degrees(jt[:, 2]), label="tilt")
    if s.truth:
        ids = sorted({tg.id for ts in s.truth for tg in ts.targets})
        for tid in ids:
            pts = [
                (ts.stamp - t0, tg.pan)
                for ts in s.truth
                for tg in ts.targets
                if tg.id == tid and tg.cls in cfg.target_classes
            ]
            if pts:
                p = np.array(pts)
                ax.plot(p[:, 0], np.degrees(p[:, 1]), "--", lw=1, label=f"{tid} pan (truth)")
    ax.set_ylabel("angle (deg)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)
    ax.set_title("fixation trajectory")
    cov = np.array(metrics["coverage_over_time"]).reshape(-1, 2)
    axes[1].plot(cov[:, 0], cov[:, 1] * 100, color="tab:green")
    axes[1].set_ylabel("blocks covered (%)")
    axes[1].set_ylim(0, 105)
    ent = np.array([[p.arrival - t0, p.belief_entropy_bits] for p in s.planner]).reshape(-1, 2)
    axes[2].plot(ent[:, 0], ent[:, 1], color="tab:purple")
    axes[2].set_ylabel("belief entropy (bits)")
    if s.detections:
        dt = np.array([[d.stamp - t0, len(d.detections)] for d in s.detections])
        axes[3].step(dt[:, 0], dt[:, 1], where="post", color="tab:orange", label="detections")
    if s.truth:
        iv = np.array(
            [
                [
                    ts.stamp - t0,
                    sum(tg.in_view and tg.cls in cfg.target_classes for tg in ts.targets),
                ]
                for ts in s.truth
            ]
        )
        axes[3].step(
            iv[:, 0],
            iv[:, 1],
            where="post",
            color="tab:blue",
            alpha=0.6,
            label="targets in view (truth)",
        )
    axes[3].set_ylabel("count")
    axes[3].set_xlabel("time (s)")
    if axes[3].get_legend_handles_labels()[0]:
        axes[3].legend(loc="upper right", fontsize=7)
    fig.suptitle(
        f"saccades {metrics['saccades']}, final coverage {metrics['final_coverage']}, "
        f"first target detection {metrics['time_to_first_target_detection_s']} s"
    )
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(s: RunSamples, cfg: ReportConfig, run_dir: str | Path) -> dict:
    """Write ``metrics.json`` and ``summary.png`` into ``run_dir``; return the metrics."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    metrics = compute_metrics(s, cfg)
    metrics["report_config"] = asdict(cfg)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot_summary(s, metrics, cfg, run_dir / "summary.png")
    return metrics
