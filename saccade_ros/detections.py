"""The one canonical detection result type shared by perception, planning and the ROS glue."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detections:
    """Object detections in one image, in normalised coordinates of the original image.

    Attributes
    ----------
    xyxy : array, shape (N, 4), float32
        Box corners ``x1, y1, x2, y2`` in [0, 1]; x to the right, y down.
    score : array, shape (N,), float32
        Detector confidence in [0, 1].
    class_id : array, shape (N,), int32
        Class index into the detector's label map.
    """

    xyxy: np.ndarray
    score: np.ndarray
    class_id: np.ndarray

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy, dtype=np.float32)
        if xyxy.size == 0:
            xyxy = xyxy.reshape(0, 4)
        score = np.asarray(self.score, dtype=np.float32).reshape(-1)
        class_id = np.asarray(self.class_id).reshape(-1)
        if xyxy.ndim != 2 or xyxy.shape[1] != 4:
            raise ValueError(f"xyxy must have shape (N, 4), got {xyxy.shape}")
        n = xyxy.shape[0]
        if score.shape != (n,):
            raise ValueError(f"score must have shape ({n},), got {score.shape}")
        if class_id.shape != (n,):
            raise ValueError(f"class_id must have shape ({n},), got {class_id.shape}")
        if class_id.size and not np.all(np.isfinite(class_id)):
            raise ValueError("class_id contains non-finite values")
        object.__setattr__(self, "xyxy", xyxy)
        object.__setattr__(self, "score", score)
        object.__setattr__(self, "class_id", class_id.astype(np.int32))

    @classmethod
    def empty(cls) -> Detections:
        """Return a result with no detections."""
        return cls(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int32))

    def __len__(self) -> int:
        return int(self.score.shape[0])

    def select(self, mask: np.ndarray) -> Detections:
        """Return the detections where ``mask`` (shape (N,), bool) is true."""
        mask = np.asarray(mask, dtype=bool)
        return Detections(self.xyxy[mask], self.score[mask], self.class_id[mask])

    def valid_mask(self) -> np.ndarray:
        """Rows that are finite, ordered (x1<=x2, y1<=y2), overlap [0,1]^2, and score in [0,1].

        Returns
        -------
        mask : array, shape (N,), bool
        """
        finite = np.all(np.isfinite(self.xyxy), axis=1) & np.isfinite(self.score)
        with np.errstate(invalid="ignore"):
            x1, y1, x2, y2 = self.xyxy.T
            ordered = (x1 <= x2) & (y1 <= y2)
            overlaps = (x2 >= 0.0) & (x1 <= 1.0) & (y2 >= 0.0) & (y1 <= 1.0)
            score_ok = (self.score >= 0.0) & (self.score <= 1.0)
        return finite & ordered & overlaps & score_ok

    def centres(self) -> np.ndarray:
        """Box centres, shape (N, 2): columns ``cx, cy`` in normalised image coordinates."""
        return np.stack(
            [(self.xyxy[:, 0] + self.xyxy[:, 2]) * 0.5, (self.xyxy[:, 1] + self.xyxy[:, 3]) * 0.5],
            axis=1,
        )
