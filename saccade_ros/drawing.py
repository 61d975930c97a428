"""Drawing detections on an image (OpenCV): the detector's debug image and the run video.

It lives at the package top rather than in ``run/`` because the detector node uses it too;
callers import it only when they draw, so a detector without ``debug_image`` never loads
OpenCV.
"""

from __future__ import annotations

import cv2
import numpy as np

from saccade_ros.detections import Detections


def draw_detections(
    image: np.ndarray, det: Detections, labels: dict[int, str] | None = None
) -> np.ndarray:
    """Return a copy of ``image`` with the boxes of ``det`` and their labels drawn.

    Parameters
    ----------
    image : array, shape (H, W, 3), uint8 BGR
    det : Detections
        Rows that fail ``valid_mask`` are not drawn; the others are clipped to the image.
    labels : dict of int -> str, optional
        Class names; a class without one is labelled with its id.

    Returns
    -------
    drawn : array, shape (H, W, 3), uint8 BGR
        A new C-contiguous array (``image`` may be a view, e.g. RGB reversed to BGR).
    """
    out = np.ascontiguousarray(image.copy())
    h, w = out.shape[:2]
    det = det.select(det.valid_mask())
    scale = np.array([w - 1, h - 1, w - 1, h - 1], np.float32)
    px = (np.clip(det.xyxy, 0.0, 1.0) * scale).astype(np.int64)
    for (x1, y1, x2, y2), sc, c in zip(px.tolist(), det.score, det.class_id, strict=True):
        cv2.rectangle(out, (x1, y1), (x2, y2), (0, 255, 0), 2)
        name = (labels or {}).get(int(c), str(int(c)))
        cv2.putText(
            out,
            f"{name} {sc:.2f}",
            (x1 + 2, y1 - 4 if y1 >= 16 else y1 + 14),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 255, 0),
            1,
            cv2.LINE_AA,
        )
    return out
