"""YOLO output decoders: YOLOv10 end-to-end [1,K,6] and YOLOv8/11 [1,4+nc,N] with class-wise NMS."""

from __future__ import annotations

import ast
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from saccade_ros.detections import Detections
from saccade_ros.perception.preprocess import LetterboxInfo

END2END = "end2end"
DENSE = "dense"

# Offset between classes for class-wise NMS in one pass (larger than any input side).
_CLASS_OFFSET = 8192.0


class LayoutError(ValueError):
    """A model output whose layout no decoder understands."""


@dataclass(frozen=True)
class DecodeConfig:
    """Post-processing settings shared by all decoders.

    Attributes
    ----------
    score_threshold : float
        Detections below this confidence are dropped (0..1).
    iou_threshold : float
        Class-wise NMS overlap threshold for the dense layout (0..1).
    classes : tuple of int
        Class ids to keep; empty keeps all.
    max_candidates : int
        Candidates kept (highest score) before NMS, so a degenerate model cannot stall it.
    max_detections : int
        Detections returned at most, highest score first.
    """

    score_threshold: float = 0.25
    iou_threshold: float = 0.45
    classes: tuple[int, ...] = ()
    max_candidates: int = 1000
    max_detections: int = 100

    def __post_init__(self) -> None:
        if not 0.0 <= self.score_threshold <= 1.0:
            raise ValueError(f"score_threshold must be in [0, 1], got {self.score_threshold}")
        if not 0.0 < self.iou_threshold <= 1.0:
            raise ValueError(f"iou_threshold must be in (0, 1], got {self.iou_threshold}")
        if self.max_candidates < 1 or self.max_detections < 1:
            raise ValueError(
                f"max_candidates and max_detections must be >= 1, got {self.max_candidates}"
                f" and {self.max_detections}"
            )
        if any(int(c) < 0 for c in self.classes):
            raise ValueError(f"class ids must be >= 0, got {self.classes}")


@dataclass(frozen=True)
class OutputLayout:
    """What a model's output means.

    Attributes
    ----------
    kind : str
        ``"end2end"`` (rows ``x1, y1, x2, y2, score, class``; no NMS) or ``"dense"``
        (``cx, cy, w, h`` then one score per class, per anchor column; needs NMS).
    num_classes : int
        Classes the model predicts (0 when an end-to-end model has no ``names``).
    """

    kind: str
    num_classes: int


@dataclass(frozen=True)
class UltralyticsMetadata:
    """The fields of Ultralytics' export metadata this package uses.

    Attributes
    ----------
    names : dict int -> str
        Class names (empty when absent).
    end2end : bool or None
        True for an end-to-end (NMS-free) head, None when the metadata does not say.
    imgsz : tuple (height, width) or None
        Input size the model was exported at.
    task : str or None
        ``detect``, ``segment``...; only ``detect`` is supported.
    """

    names: dict[int, str]
    end2end: bool | None = None
    imgsz: tuple[int, int] | None = None
    task: str | None = None


def _literal(value: str, key: str):
    try:
        return ast.literal_eval(value)
    except (ValueError, SyntaxError) as exc:
        raise LayoutError(
            f"model metadata {key!r} is not a Python literal: {value[:80]!r}"
        ) from exc


def parse_ultralytics_metadata(props: Mapping[str, str]) -> UltralyticsMetadata:
    """Parse Ultralytics metadata (ONNX ``metadata_props`` or the TFLite ``metadata.json``).

    Parameters
    ----------
    props : mapping str -> str (or already-parsed values)
        E.g. ``{"names": "{0: 'person', ...}", "imgsz": "[640, 640]", "end2end": "True"}``.

    Returns
    -------
    UltralyticsMetadata
    """
    names: dict[int, str] = {}
    if "names" in props:
        raw = props["names"]
        parsed = _literal(raw, "names") if isinstance(raw, str) else raw
        if isinstance(parsed, dict):
            names = {int(k): str(v) for k, v in parsed.items()}
        elif isinstance(parsed, list | tuple):
            names = {i: str(v) for i, v in enumerate(parsed)}
        else:
            raise LayoutError(f"model metadata 'names' must be a dict or list, got {raw!r:.80}")
    end2end = None
    if "end2end" in props:
        raw = props["end2end"]
        end2end = bool(_literal(raw, "end2end")) if isinstance(raw, str) else bool(raw)
    imgsz = None
    if "imgsz" in props:
        raw = props["imgsz"]
        val = _literal(raw, "imgsz") if isinstance(raw, str) else raw
        if isinstance(val, int):
            imgsz = (val, val)
        elif isinstance(val, list | tuple) and len(val) == 2:
            imgsz = (int(val[0]), int(val[1]))
        else:
            raise LayoutError(f"model metadata 'imgsz' must be int or [h, w], got {raw!r:.80}")
    task = str(props["task"]) if "task" in props else None
    return UltralyticsMetadata(names=names, end2end=end2end, imgsz=imgsz, task=task)


def select_layout(
    output_shape: Sequence[int], metadata: UltralyticsMetadata | None = None
) -> OutputLayout:
    """Pick the decoder for a model from its (concrete) output shape and metadata.

    Parameters
    ----------
    output_shape : sequence of int
        Shape of the first output, e.g. ``(1, 300, 6)`` or ``(1, 84, 8400)``.
    metadata : UltralyticsMetadata, optional

    Returns
    -------
    OutputLayout

    Raises
    ------
    LayoutError
        When the shape fits neither layout, or contradicts the metadata.
    """
    meta = metadata or UltralyticsMetadata(names={})
    shape = tuple(int(s) for s in output_shape)
    expected = "expected [1, K, 6] (YOLOv10 end-to-end) or [1, 4+nc, N] (YOLOv8/YOLO11)"
    if meta.task not in (None, "detect"):
        raise LayoutError(f"model task is {meta.task!r}; only 'detect' models are supported")
    if len(shape) != 3 or shape[0] != 1:
        raise LayoutError(f"unknown output layout {list(shape)}: {expected}")
    _, a, b = shape
    nc = len(meta.names)
    looks_e2e = b == 6 and a >= 1
    looks_dense = a >= 5 and (b > a or meta.end2end is False)
    if meta.end2end is True or (meta.end2end is None and looks_e2e and not looks_dense):
        if not looks_e2e:
            raise LayoutError(
                f"metadata says end2end but the output is {list(shape)}, not [1, K, 6]"
            )
        return OutputLayout(END2END, nc)
    if looks_dense:
        if nc and a != 4 + nc:
            raise LayoutError(
                f"output {list(shape)} has {a - 4} class rows but the metadata names {nc} classes"
            )
        return OutputLayout(DENSE, a - 4)
    raise LayoutError(f"unknown output layout {list(shape)}: {expected}")


def denormalise_boxes(output: np.ndarray, layout: OutputLayout, input_size: tuple[int, int]):
    """Scale boxes given in [0, 1] of the input (TFLite exports) to input pixels.

    Parameters
    ----------
    output : array, shape (1, K, 6) or (1, 4+nc, N)
    layout : OutputLayout
    input_size : tuple (height, width)

    Returns
    -------
    output : array, same shape, float32 (a new array)
    """
    out = np.array(output, dtype=np.float32)
    h, w = input_size
    if layout.kind == END2END:
        out[..., 0:4] *= np.array([w, h, w, h], np.float32)
    else:
        out[:, 0:4, :] *= np.array([w, h, w, h], np.float32)[None, :, None]
    return out


def box_units(output: np.ndarray, layout: OutputLayout) -> str | None:
    """Tell from a model output whether its boxes are normalised to the input or in pixels.

    Exporters disagree (Ultralytics' TFLite files normalise the boxes in some versions and
    layouts, not in others; their metadata is the same), but the numbers do not: a YOLO head
    places its candidate boxes all over the input, so pixel boxes reach tens to hundreds
    while normalised ones stay within about [0, 1].

    Parameters
    ----------
    output : array, shape (1, K, 6) or (1, 4+nc, N)
        A raw output, e.g. of the detector's warm-up inference.
    layout : OutputLayout

    Returns
    -------
    units : ``"normalised"`` (all |coordinates| <= 1.5), ``"pixels"`` (some >= 4) or None
        (no finite box, or in between: cannot tell).
    """
    out = np.asarray(output, np.float32)
    boxes = out[..., 0:4] if layout.kind == END2END else out[:, 0:4, :]
    finite = np.abs(boxes[np.isfinite(boxes)])
    if finite.size == 0:
        return None
    peak = float(finite.max())
    if peak <= 1.5:
        return "normalised"
    return "pixels" if peak >= 4.0 else None


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one box (4,) against many (M, 4), all ``x1, y1, x2, y2``; returns (M,)."""
    ix1 = np.maximum(box[0], boxes[:, 0])
    iy1 = np.maximum(box[1], boxes[:, 1])
    ix2 = np.minimum(box[2], boxes[:, 2])
    iy2 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(ix2 - ix1, 0.0, None) * np.clip(iy2 - iy1, 0.0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return inter / np.maximum(area + areas - inter, 1e-9)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, max_keep: int) -> np.ndarray:
    """Greedy non-maximum suppression.

    Parameters
    ----------
    boxes : array, shape (M, 4)
        ``x1, y1, x2, y2``.
    scores : array, shape (M,)
    iou_threshold : float
        A box overlapping a kept box by more than this is suppressed.
    max_keep : int
        At most this many indices are returned (bounds the loop).

    Returns
    -------
    keep : array, shape (K,), int64
        Indices into ``boxes``, highest score first.
    """
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    while order.size and len(keep) < max_keep:
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        if not rest.size:
            break
        order = rest[box_iou(boxes[i], boxes[rest]) <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def _finish(
    xyxy: np.ndarray, score: np.ndarray, cls: np.ndarray, info: LetterboxInfo
) -> Detections:
    det = Detections(info.to_original(xyxy), score, cls)
    # Boxes that collapse to nothing once clipped to the image are not detections.
    x1, y1, x2, y2 = det.xyxy.T
    return det.select(det.valid_mask() & (x2 > x1) & (y2 > y1))


def decode_end2end(output: np.ndarray, info: LetterboxInfo, config: DecodeConfig) -> Detections:
    """Decode a YOLOv10 end-to-end output (already NMS-free).

    Parameters
    ----------
    output : array, shape (1, K, 6)
        Rows ``x1, y1, x2, y2`` (model-input pixels), ``score``, ``class``.
    info : LetterboxInfo
        From preprocessing, to map boxes to the original image.
    config : DecodeConfig

    Returns
    -------
    Detections
        Normalised original-image coordinates, highest score first.
    """
    rows = np.asarray(output, dtype=np.float32).reshape(-1, 6)
    finite = np.all(np.isfinite(rows), axis=1)
    rows = rows[finite & (rows[:, 4] >= config.score_threshold)]
    cls = np.rint(rows[:, 5])
    keep = cls >= 0
    if config.classes:
        keep &= np.isin(cls, np.asarray(config.classes, np.float32))
    rows, cls = rows[keep], cls[keep]
    order = np.argsort(-rows[:, 4], kind="stable")[: config.max_detections]
    return _finish(rows[order, :4], rows[order, 4], cls[order].astype(np.int32), info)


def decode_dense(output: np.ndarray, info: LetterboxInfo, config: DecodeConfig) -> Detections:
    """Decode a YOLOv8/YOLO11 (one-to-many) output with class-wise NMS.

    Parameters
    ----------
    output : array, shape (1, 4 + nc, N)
        Per anchor column: ``cx, cy, w, h`` (model-input pixels) then nc class scores.
    info : LetterboxInfo
    config : DecodeConfig

    Returns
    -------
    Detections
        Normalised original-image coordinates, highest score first.
    """
    out = np.asarray(output, dtype=np.float32)
    pred = out.reshape(out.shape[-2], out.shape[-1])
    class_rows = pred[4:]
    nc = class_rows.shape[0]
    class_ids = np.arange(nc)
    if config.classes:
        class_ids = np.asarray([c for c in config.classes if c < nc], dtype=np.int64)
        if class_ids.size == 0:
            return Detections.empty()
        class_rows = class_rows[class_ids]
    with np.errstate(invalid="ignore"):
        scores_all = np.where(np.isfinite(class_rows), class_rows, -np.inf)
    best = np.argmax(scores_all, axis=0)
    score = scores_all[best, np.arange(pred.shape[1])]
    boxes = pred[:4]
    cand = np.flatnonzero((score >= config.score_threshold) & np.all(np.isfinite(boxes), axis=0))
    if cand.size > config.max_candidates:
        top = np.argpartition(-score[cand], config.max_candidates - 1)[: config.max_candidates]
        cand = cand[top]
    cx, cy, w, h = boxes[:, cand]
    xyxy = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    cls = class_ids[best[cand]].astype(np.int32)
    score = score[cand]
    shifted = xyxy + (cls.astype(np.float32) * _CLASS_OFFSET)[:, None]
    keep = nms(shifted, score, config.iou_threshold, config.max_detections)
    return _finish(xyxy[keep], score[keep], cls[keep], info)


def decode(
    output: np.ndarray, layout: OutputLayout, info: LetterboxInfo, config: DecodeConfig
) -> Detections:
    """Decode one model output according to its ``layout`` (see :func:`select_layout`)."""
    if layout.kind == END2END:
        return decode_end2end(output, info, config)
    if layout.kind == DENSE:
        return decode_dense(output, info, config)
    raise LayoutError(f"unknown layout kind {layout.kind!r}")
