"""What a user judges a run by, from its samples: finding people, centring them, finding them
again after losing them, false boxes while moving, and whether the camera parks (pure numpy).

The figures complement :func:`saccade_ros.run.metrics.compute_metrics` (``metrics.json``)
with the same matching rules (``ReportConfig``): a detection finds a target when its box
overlaps the target's true box by ``match_iou`` in the truth sample nearest its stamp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from saccade_ros.geometry import GridGeometry
from saccade_ros.run.metrics import (
    _nearest_truth,
    _rate,
    box_iou,
    moving_at_capture,
    saccade_count,
)
from saccade_ros.run.report import ReportConfig
from saccade_ros.run.samples import (
    CommandSample,
    DetectionSample,
    JointSample,
    RunSamples,
    TruthSample,
)

#: A box overlapping every true person by less than this IoU is a false box.
FALSE_BOX_IOU = 0.1


def _by_stamp(truth: Sequence[TruthSample]) -> tuple[list[TruthSample], np.ndarray]:
    ordered = sorted(truth, key=lambda s: s.stamp)
    return ordered, np.array([s.stamp for s in ordered])


def hit_stamps(
    truth: Sequence[TruthSample], dets: Sequence[DetectionSample], cfg: ReportConfig
) -> dict[str, np.ndarray]:
    """Image stamps of every detection message that finds each target.

    Returns
    -------
    hits : dict
        target id -> stamps (s), increasing; every target in the truth is a key.
    """
    ordered, stamps = _by_stamp(truth)
    found: dict[str, list[float]] = {tg.id: [] for s in ordered for tg in s.targets}
    ids = np.array(cfg.target_class_ids, dtype=np.int64)
    for d in sorted(dets, key=lambda d: d.stamp):
        keep = d.detections.valid_mask()
        if ids.size:
            keep &= np.isin(d.detections.class_id, ids)
        sample = _nearest_truth(ordered, stamps, d.stamp, cfg.truth_tolerance_s)
        if not keep.any() or sample is None:
            continue
        xyxy = d.detections.xyxy[keep]
        for tg in sample.targets:
            if tg.box is not None and box_iou(xyxy, np.array(tg.box)).max() >= cfg.match_iou:
                found[tg.id].append(d.stamp)
    return {k: np.array(v, np.float64) for k, v in found.items()}


def target_timeline(truth: Sequence[TruthSample]) -> dict[str, dict[str, np.ndarray]]:
    """Each target's truth over time: ``{"cls", "stamp", "in_view"}`` (stamps where it is
    listed, i.e. present in the world)."""
    rows: dict[str, tuple[str, list[float], list[bool]]] = {}
    for s in sorted(truth, key=lambda s: s.stamp):
        for tg in s.targets:
            _, st, iv = rows.setdefault(tg.id, (tg.cls, [], []))
            st.append(s.stamp)
            iv.append(bool(tg.in_view))
    return {
        k: {"cls": np.array(c), "stamp": np.array(st), "in_view": np.array(iv, bool)}
        for k, (c, st, iv) in rows.items()
    }


def refind_times(stamps: np.ndarray, in_view: np.ndarray, hits: np.ndarray) -> dict:
    """Losses of a found target and how long each took to find again.

    A loss is a truth sample where the target leaves the image (in view in the sample
    before, not in this one) after its first detection; it is re-found at its next
    detection. Losses never re-found before the run ends are counted apart.

    Parameters
    ----------
    stamps, in_view : array, shape (n,)
        The target's truth samples (:func:`target_timeline`).
    hits : array, shape (m,)
        Stamps of the detections that found it (:func:`hit_stamps`), increasing.

    Returns
    -------
    dict
        ``losses``, ``refound``, ``refind_s`` (list, s per re-found loss).
    """
    if not hits.size or stamps.size < 2:
        return {"losses": 0, "refound": 0, "refind_s": []}
    left = stamps[1:][in_view[:-1] & ~in_view[1:]]
    left = left[left > hits[0]]
    nxt = np.searchsorted(hits, left, side="right")
    ok = nxt < hits.size
    refind = hits[nxt[ok]] - left[ok]
    return {
        "losses": int(left.size),
        "refound": int(ok.sum()),
        "refind_s": [round(float(x), 3) for x in refind],
    }


def false_boxes(
    dets: Sequence[DetectionSample],
    truth: Sequence[TruthSample],
    joints: Sequence[JointSample],
    cfg: ReportConfig,
) -> dict[str, int]:
    """Boxes overlapping no true target (IoU < :data:`FALSE_BOX_IOU` with every target of a
    target class in the nearest truth sample), split by whether the camera moved at capture
    (:func:`~saccade_ros.run.metrics.moving_at_capture`: the planner's settle rule).

    Returns
    -------
    dict
        ``boxes_moving`` (all boxes of frames captured while moving), ``ghost_boxes`` (of
        those, the false ones), ``false_boxes_still`` (false boxes of still frames).
    """
    ordered, stamps = _by_stamp(truth)
    valid = [d for d in dets if d.detections.valid_mask().any()]
    moving = moving_at_capture([d.stamp for d in valid], joints, cfg)
    out = {"boxes_moving": 0, "ghost_boxes": 0, "false_boxes_still": 0}
    for d, mv in zip(valid, moving, strict=True):
        xyxy = d.detections.xyxy[d.detections.valid_mask()]
        sample = _nearest_truth(ordered, stamps, d.stamp, cfg.truth_tolerance_s)
        people = [
            tg.box
            for tg in (sample.targets if sample is not None else ())
            if tg.cls in cfg.target_classes and tg.box is not None
        ]
        iou = box_iou(xyxy, np.array(people)).max(axis=1) if people else np.zeros(len(xyxy))
        n_false = int(np.count_nonzero(iou < FALSE_BOX_IOU))
        if mv:
            out["boxes_moving"] += len(xyxy)
            out["ghost_boxes"] += n_false
        else:
            out["false_boxes_still"] += n_false
    return out


def longest_hold_s(cmds: Sequence[CommandSample], t_end: float, threshold_rad: float) -> float:
    """Longest time (s) the commanded target stayed within ``threshold_rad`` of itself: from
    one saccade (a command moving the target by more than the threshold; the first command
    counts) to the next, the last until ``t_end``. 0 without commands."""
    if not cmds:
        return 0.0
    c = sorted(cmds, key=lambda c: c.arrival)
    xy = np.array([[x.pan, x.tilt] for x in c])
    t = np.array([x.arrival for x in c])
    moved = np.r_[True, np.abs(np.diff(xy, axis=0)).max(axis=1) > threshold_rad]
    starts = np.r_[t[moved], t_end]
    return round(float(np.diff(starts).max()), 3)


def row_fraction(joints: Sequence[JointSample], geometry: GridGeometry, row: int = 0) -> float:
    """Fraction of joint states whose nearest fixation is in grid row ``row`` (0 = the row
    at the lowest tilt, camera pointing up: the ceiling); NaN without joint states."""
    if not joints:
        return math.nan
    rows = [geometry.nearest_fixation(j.pan, j.tilt) // geometry.K for j in joints]
    return round(float(np.mean(np.array(rows) == row)), 4)


def behaviour_metrics(s: RunSamples, cfg: ReportConfig, geometry: GridGeometry) -> dict:
    """The figures of a run a user judges it by (``docs/function.md``).

    Returns
    -------
    dict
        ``people`` (id -> ``appeared_s``, ``first_detected_s``, ``time_to_find_s`` (first
        detection after it appeared), ``in_view_s`` (time it was in the image), ``losses``,
        ``refound``, ``refind_s``), ``people_found``, ``people_total``, the false-box
        counts of :func:`false_boxes`, ``saccades_per_min``, ``longest_hold_s`` and
        ``ceiling_fraction`` (:func:`row_fraction` of row 0).
    """
    hits = hit_stamps(s.truth, s.detections, cfg)
    dt = 1.0 / (_rate(s.image_stamps) or math.inf)
    people = {}
    for tid, tl in target_timeline(s.truth).items():
        if str(tl["cls"]) not in cfg.target_classes:
            continue
        h = hits.get(tid, np.zeros(0))
        appeared = float(tl["stamp"][0])
        people[tid] = {
            "appeared_s": round(appeared - s.t0, 3),
            "first_detected_s": round(float(h[0]) - s.t0, 3) if h.size else None,
            "time_to_find_s": round(float(h[0]) - appeared, 3) if h.size else None,
            "in_view_s": round(float(tl["in_view"].sum()) * dt, 3),
            **refind_times(tl["stamp"], tl["in_view"], h),
        }
    duration = max(s.t_end - s.t0, 1e-9)
    return {
        "people": people,
        "people_found": sum(p["first_detected_s"] is not None for p in people.values()),
        "people_total": len(people),
        **false_boxes(s.detections, s.truth, s.joints, cfg),
        "saccades_per_min": round(
            saccade_count(s.commands, cfg.saccade_threshold_rad) * 60.0 / duration, 3
        ),
        "longest_hold_s": longest_hold_s(s.commands, s.t_end, cfg.saccade_threshold_rad),
        "ceiling_fraction": row_fraction(s.joints, geometry, 0),
    }
