"""The metrics of a run (metrics.json), computed from its recorded samples (pure numpy)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from saccade_ros.planning.timing import MOVING, TimingConfig, settle_check
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    PlannerSample,
    RunSamples,
    TruthSample,
)

if TYPE_CHECKING:  # report.py imports this module
    from saccade_ros.run.report import ReportConfig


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


def moving_at_capture(
    stamps: Sequence[float], joints: Sequence[JointSample], cfg: ReportConfig
) -> np.ndarray:
    """Whether the camera moved at each image stamp: the planner's settle rule
    (:func:`~saccade_ros.planning.timing.settle_check` with ``cfg``'s tolerances and dwell
    time) over the run's whole joint-state history says ``moving``.

    Stamps the history cannot judge (before the first joint states, where they lag, not
    finite) are not moving.

    Returns
    -------
    moving : array, shape (len(stamps),), bool
    """
    out = np.zeros(len(stamps), bool)
    if not joints:
        return out
    timing = TimingConfig(
        settle_tolerance=cfg.settle_tolerance,
        velocity_tolerance=cfg.velocity_tolerance,
        dwell_time=cfg.dwell_time,
        history_duration=cfg.dwell_time + 2.0,  # validated, unused: no history is kept here
        max_age=cfg.dwell_time + 1.0,
    )
    rows = sorted({j.stamp: j for j in joints}.values(), key=lambda j: j.stamp)
    t, pan, tilt, speed = (
        np.array([getattr(j, k) for j in rows], np.float64)
        for k in ("stamp", "pan", "tilt", "speed")
    )
    for i, stamp in enumerate(stamps):
        if not math.isfinite(stamp):
            continue
        # the states that decide: the one in force at the window start .. the first after
        lo = int(np.searchsorted(t, stamp - cfg.dwell_time, side="right")) - 1
        w = slice(max(lo, 0), int(np.searchsorted(t, stamp, side="right")) + 1)
        out[i] = settle_check(stamp, t[w], pan[w], tilt[w], speed[w], timing).kind == MOVING
    return out


def ghost_boxes(
    dets: Sequence[DetectionSample], joints: Sequence[JointSample], cfg: ReportConfig
) -> int:
    """Boxes published for frames captured while the camera moved
    (:func:`moving_at_capture` at the box's image stamp).

    The detector skips moving frames (``skip_moving_frames``), so this is 0 unless that is
    off or it had no joint states.
    """
    boxes = [int(np.count_nonzero(d.detections.valid_mask())) for d in dets]
    moving = moving_at_capture([d.stamp for d in dets], joints, cfg)
    return int(np.dot(boxes, moving)) if boxes else 0


def _rate(times: Sequence[float]) -> float | None:
    if len(times) < 2:
        return None
    span = max(times) - min(times)
    return round((len(times) - 1) / span, 3) if span > 0 else None


def scene_start_s(s: RunSamples) -> float | None:
    """When the sim camera took its first frame, s after the run's start (``t0``), from the
    ground truth's scenario clock (``scene_t``); None without it. A monitor that joins the
    graph late misses the first frames, so this, not ``first_frame_s``, is when the
    scenario began."""
    starts = [t.stamp - t.scene_t for t in s.truth if math.isfinite(t.scene_t)]
    return round(min(starts) - s.t0, 3) if starts else None


def compute_metrics(s: RunSamples, cfg: ReportConfig) -> dict:
    """All of ``metrics.json`` from the recorded samples (docs/agent.md)."""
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
        "first_frame_s": (round(min(s.image_stamps) - s.t0, 3) if s.image_stamps else None),
        "scene_start_s": scene_start_s(s),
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
        "ghost_boxes": ghost_boxes(s.detections, s.joints, cfg),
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
