"""The run video's frames: the camera view with its detections beside the belief heatmap."""

from __future__ import annotations

import math

import cv2
import numpy as np

from saccade_ros.detections import Detections
from saccade_ros.drawing import draw_detections
from saccade_ros.run.report import ReportConfig
from saccade_ros.run.samples import TruthSample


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


def belief_panel_size(cfg: ReportConfig) -> tuple[int, int]:
    """(width, height) of the belief panel: the grid's aspect (``grid_k : grid_l``) at
    ``panel_height``, square when the grid is unknown."""
    ph = cfg.panel_height
    if cfg.grid_k and cfg.grid_l:
        return max(2, round(ph * cfg.grid_k / cfg.grid_l)), ph
    return ph, ph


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
    frame : array, shape (panel_height, width, 3), uint8 BGR
        ``width`` is the camera view's (``W * panel_height / H``) plus
        :func:`belief_panel_size`'s, rounded up to even: the same for every frame of a run
        whether a belief has arrived or not.
    """
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    ph = cfg.panel_height
    cam = draw_detections(image, det, labels)
    cam = cv2.resize(cam, (max(2, round(image.shape[1] * ph / image.shape[0])), ph))
    right = render_belief(
        belief,
        np.asarray(trajectory, np.float64).reshape(-1, 2),
        cfg,
        belief_panel_size(cfg),
        truth,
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
