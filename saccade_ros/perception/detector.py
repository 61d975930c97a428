"""The detector: preprocess -> run -> postprocess on any backend (ssd, onnx, tflite), timed."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from saccade_ros.detections import Detections
from saccade_ros.perception import decoders
from saccade_ros.perception.decoders import DecodeConfig, LayoutError, OutputLayout
from saccade_ros.perception.engines import (
    EngineConfig,
    LiteRtEngine,
    ModelError,
    OrtEngine,
)
from saccade_ros.perception.preprocess import LetterboxInfo, letterbox

_LOG = logging.getLogger(__name__)

BACKENDS = ("ssd", "onnx", "tflite")
#: DetectorConfig fields a loaded detector changes without reloading (its decoding).
RETUNABLE = ("score_threshold", "iou_threshold", "classes", "max_detections", "max_candidates")


@dataclass(frozen=True)
class DetectorConfig:
    """Everything that decides what the detector loads and returns.

    Attributes
    ----------
    backend : str
        ``ssd`` (the packaged offline person detector, OpenCV dnn), ``onnx`` (ONNX Runtime)
        or ``tflite`` (LiteRT, optional package ``ai-edge-litert``).
    model_path : str
        Model file; required for ``onnx``/``tflite``; empty for ``ssd`` uses the packaged one.
    input_size : int
        Square model input side (pixels, multiple of 32); 0 takes it from the model.
    score_threshold : float
        Minimum confidence of a returned detection.
    iou_threshold : float
        NMS overlap threshold (YOLOv8/11 layout only).
    classes : tuple of str
        Class names (or ids as strings) to keep; empty keeps all.
    max_detections : int
        At most this many detections per image.
    max_candidates : int
        Candidates kept before NMS.
    engine : EngineConfig
        Providers, threads and graph optimisation (threads also applies to ssd and tflite).
    """

    backend: str = "ssd"
    model_path: str = ""
    input_size: int = 0
    score_threshold: float = 0.5
    iou_threshold: float = 0.45
    classes: tuple[str, ...] = ()
    max_detections: int = 100
    max_candidates: int = 1000
    engine: EngineConfig = field(default_factory=EngineConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "classes", tuple(str(c) for c in self.classes))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.backend in ("onnx", "tflite") and not self.model_path:
            raise ValueError(
                f"backend {self.backend} needs model_path (a .{self.backend} file, see"
                " scripts/export_yolo.py); backend ssd works without one"
            )
        if self.input_size < 0 or self.input_size % 32:
            raise ValueError(f"input_size must be 0 or a multiple of 32, got {self.input_size}")
        # The remaining ranges are checked by DecodeConfig; build one to fail early.
        self.decode_config(())

    def decode_config(self, class_ids: tuple[int, ...]) -> DecodeConfig:
        """The decoder settings of this config, with the classes resolved to ids."""
        if not math.isfinite(self.score_threshold) or not math.isfinite(self.iou_threshold):
            raise ValueError("score_threshold and iou_threshold must be finite")
        return DecodeConfig(
            score_threshold=self.score_threshold,
            iou_threshold=self.iou_threshold,
            classes=class_ids,
            max_candidates=self.max_candidates,
            max_detections=self.max_detections,
        )


@dataclass(frozen=True)
class Timings:
    """Milliseconds spent in each stage of one :meth:`Detector.detect` call."""

    preprocess_ms: float
    run_ms: float
    postprocess_ms: float

    @property
    def total_ms(self) -> float:
        """Sum of the three stages."""
        return self.preprocess_ms + self.run_ms + self.postprocess_ms


class Detector:
    """Load a model once; then turn images into :class:`~saccade_ros.detections.Detections`.

    Model problems (missing, corrupt, wrong kind, unknown output layout) raise
    :class:`~saccade_ros.perception.engines.ModelError` here, at construction, naming the file;
    a warm-up inference runs so that nothing new can fail on the first frame.

    Parameters
    ----------
    config : DetectorConfig

    Attributes
    ----------
    names : dict int -> str
        Class names of the model.
    class_ids : tuple of int
        Ids kept by the class filter (empty: all).
    providers : list of str
        What really runs the model (ONNX Runtime providers, "OpenCV dnn CPU", "LiteRT CPU").
    input_size : tuple (height, width)
    input_dtype : numpy dtype
        What :meth:`preprocess` makes: float32, or uint8 grey levels for a model that takes
        them (the INT8 exports of ``scripts/export_yolo.py``).
    """

    def __init__(self, config: DetectorConfig) -> None:
        self.config = config
        self.layout: OutputLayout | None = None
        self._normalised = False  # boxes in [0, 1] of the input (some TFLite exports)
        self._input: np.ndarray | None = None  # detect()'s reused input tensor
        if config.backend == "ssd":
            from saccade_ros.perception.ssd import SsdEngine

            self.engine = SsdEngine(config.model_path, threads=config.engine.threads)
            self.names = dict(self.engine.names)
            self.input_size = self.engine.input_size
            self._norm = (127.5, 1.0 / 127.5, False, 1)  # mean, scale, keep_ratio, stride
            self.input_dtype = np.dtype(np.float32)
        else:
            engine_cls = OrtEngine if config.backend == "onnx" else LiteRtEngine
            self.engine = engine_cls(config.model_path, config.engine)
            self.input_size = self._resolve_input_size()
            self._norm = (0.0, 1.0 / 255.0, True, 32)
            # uint8 for INT8 exports that take grey levels; float16 models get float32, cast.
            dt = self.engine.input_dtype
            self.input_dtype = dt if dt == np.uint8 else np.dtype(np.float32)
        self.providers = list(self.engine.providers)
        path = getattr(self.engine, "path", config.model_path)
        if config.backend != "ssd":
            try:
                self.metadata = decoders.parse_ultralytics_metadata(self.engine.metadata)
                dummy = np.zeros((1, 3, *self.input_size), self.input_dtype)
                outputs = self._run_checked(dummy, path)
                self._input = dummy  # becomes detect()'s reused input buffer
                self.layout = decoders.select_layout(outputs[0].shape, self.metadata)
                self._normalised = self._box_units(outputs[0], path)
            except LayoutError as exc:
                raise ModelError(
                    f"model {path}: {exc}. Export a detection model with scripts/export_yolo.py"
                ) from exc
            nc = self.layout.num_classes
            self.names = self.metadata.names or {i: str(i) for i in range(nc)}
        self.class_ids = self._resolve_classes(config.classes)
        self.decode = config.decode_config(self.class_ids)
        if config.backend == "ssd":
            # Warm-up so that a broken graph fails here, not on the first frame.
            self._input = np.zeros((1, 3, *self.input_size), np.float32)
            self._run_checked(self._input, path)

    def _box_units(self, output: np.ndarray, path) -> bool:
        """Whether the model's boxes are normalised (True) or in input pixels (False).

        ONNX exports give pixels. For ``.tflite`` files the exporters disagree and their
        metadata does not say, so the warm-up output decides (:func:`decoders.box_units`),
        with the engine's exporter convention as the fallback when it cannot tell.
        """
        assert self.layout is not None
        convention = self.engine.boxes_normalised(self.layout.kind)
        if self.config.backend != "tflite":
            return convention
        units = decoders.box_units(output, self.layout)
        if units is None:
            return convention
        if (units == "normalised") != convention:
            _LOG.info(
                "model %s: boxes are in %s (read from its output), not as the exporter"
                " convention for this layout would have it",
                path,
                "[0, 1] of the input" if units == "normalised" else "input pixels",
            )
        return units == "normalised"

    def _run_checked(self, tensor: np.ndarray, path) -> list[np.ndarray]:
        try:
            out = self.engine.run(tensor)
        except Exception as exc:
            raise ModelError(f"model {path} failed on a test input: {exc}") from exc
        return out if isinstance(out, list) else [out]

    def _resolve_input_size(self) -> tuple[int, int]:
        static = self.engine.static_input_hw()
        meta = decoders.parse_ultralytics_metadata(self.engine.metadata).imgsz
        if self.config.input_size:
            size = (self.config.input_size, self.config.input_size)
            if static and tuple(static) != size:
                raise ModelError(
                    f"input_size {self.config.input_size} does not match the model's fixed input"
                    f" {list(static)}; set input_size to 0 or re-export at that size"
                )
            return size
        if static:
            return int(static[0]), int(static[1])
        if meta:
            return meta
        return (640, 640)

    def _resolve_classes(self, classes: tuple[str, ...]) -> tuple[int, ...]:
        by_name = {v: k for k, v in self.names.items()}
        ids = []
        for c in classes:
            if c in by_name:
                ids.append(by_name[c])
            elif c.isdigit() and (int(c) in self.names or not self.names):
                ids.append(int(c))
            else:
                some = ", ".join(list(by_name)[:12])
                raise ValueError(
                    f"class {c!r} is not one of the model's classes ({some}"
                    f"{', ...' if len(by_name) > 12 else ''}); fix the classes parameter"
                )
        return tuple(sorted(set(ids)))

    def decoding_for(self, config: DetectorConfig) -> DecodeConfig:
        """The decoder settings of ``config`` for this loaded model: what :meth:`retune`
        swaps in.

        Raises
        ------
        ValueError
            When ``config`` differs from the loaded one in more than its decoding
            (:data:`RETUNABLE`: those need a new ``Detector``), or names a class the model
            does not have.
        """
        loaded = {f: v for f, v in vars(self.config).items() if f not in RETUNABLE}
        wanted = {f: v for f, v in vars(config).items() if f not in RETUNABLE}
        changed = sorted(f for f in loaded if loaded[f] != wanted[f])
        if changed:
            raise ValueError(
                f"{', '.join(changed)} cannot change on a loaded detector (only"
                f" {', '.join(RETUNABLE)} can); load a new one"
            )
        return config.decode_config(self._resolve_classes(config.classes))

    def retune(self, config: DetectorConfig, decode: DecodeConfig | None = None) -> None:
        """Decode with ``config`` from now on (its :data:`RETUNABLE` fields); ``decode`` is
        :meth:`decoding_for`'s result when the caller has it.

        The decoding is one attribute, swapped at once: a :meth:`detect` running in another
        thread decodes its image with the old settings or the new ones, never a mix.
        """
        decode = self.decoding_for(config) if decode is None else decode
        self.config, self.class_ids = config, tuple(decode.classes)
        self.decode = decode

    @property
    def backend(self) -> str:
        """``ssd``, ``onnx`` or ``tflite``."""
        return self.config.backend

    def preprocess(
        self, image: np.ndarray, encoding: str, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, LetterboxInfo]:
        """Image in any supported encoding -> model input (1, 3, H, W) of ``input_dtype``.

        A new tensor, or ``out`` when it fits (see ``preprocess.letterbox``). Raises
        :class:`~saccade_ros.perception.preprocess.ImageError` for bad images.
        """
        mean, scale, keep, stride = self._norm
        return letterbox(
            image,
            encoding,
            self.input_size,
            stride=stride,
            keep_ratio=keep,
            mean=mean,
            scale=scale,
            dtype=self.input_dtype,
            out=out,
        )

    def run(self, tensor: np.ndarray) -> list[np.ndarray]:
        """Run the model; returns its raw outputs."""
        out = self.engine.run(tensor)
        return out if isinstance(out, list) else [out]

    def postprocess(self, outputs: list[np.ndarray], info: LetterboxInfo) -> Detections:
        """Raw outputs -> detections in normalised original-image coordinates."""
        if self.config.backend == "ssd":
            return self._decode_ssd(outputs[0], info)
        assert self.layout is not None
        out = outputs[0]
        if self._normalised:
            out = decoders.denormalise_boxes(out, self.layout, info.input_size)
        return decoders.decode(out, self.layout, info, self.decode)

    def _decode_ssd(self, out: np.ndarray, info: LetterboxInfo) -> Detections:
        rows = np.asarray(out, np.float32).reshape(-1, 7)
        rows = rows[np.all(np.isfinite(rows), axis=1)]
        cls = np.rint(rows[:, 1]).astype(np.int32) - 1  # label 0 is background
        decode = self.decode  # read once: retune() may swap it meanwhile
        keep = (cls >= 0) & (rows[:, 2] >= decode.score_threshold)
        if decode.classes:
            keep &= np.isin(cls, decode.classes)
        rows, cls = rows[keep], cls[keep]
        order = np.argsort(-rows[:, 2], kind="stable")[: decode.max_detections]
        h, w = info.input_size
        xyxy = rows[order, 3:7] * np.array([w, h, w, h], np.float32)
        det = Detections(info.to_original(xyxy), rows[order, 2], cls[order])
        x1, y1, x2, y2 = det.xyxy.T
        return det.select(det.valid_mask() & (x2 > x1) & (y2 > y1))

    def detect(self, image: np.ndarray, encoding: str) -> tuple[Detections, Timings]:
        """Run all three stages on one image.

        Parameters
        ----------
        image : array, shape (H, W, C) (or (H, W) mono8); not edited
        encoding : str
            A sensor_msgs/Image encoding, see ``preprocess.SUPPORTED_ENCODINGS``.

        Returns
        -------
        detections : Detections
        timings : Timings

        Notes
        -----
        Reuses one input tensor between calls: call it from one thread at a time.
        """
        return self.finish(*self.prepare(image, encoding))

    def prepare(self, image: np.ndarray, encoding: str) -> tuple[np.ndarray, LetterboxInfo, float]:
        """First half of :meth:`detect`: letterbox into the reused input tensor.

        The image is not needed after this, so a caller streaming large frames can let go of
        it before the (long) inference: one frame less in memory while the next arrives.

        Returns
        -------
        tensor : array, shape (1, 3, H, W), ``input_dtype``
            The detector's own reused buffer: valid until the next ``prepare``/``detect``.
        info : LetterboxInfo
        preprocess_ms : float
        """
        t0 = time.perf_counter()
        # Reused: no fresh pages per frame (engines do not keep it).
        tensor, info = self.preprocess(image, encoding, out=self._input)
        self._input = tensor
        return tensor, info, (time.perf_counter() - t0) * 1e3

    def finish(
        self, tensor: np.ndarray, info: LetterboxInfo, preprocess_ms: float = 0.0
    ) -> tuple[Detections, Timings]:
        """Second half of :meth:`detect`: run the model and decode, on :meth:`prepare`'s output."""
        t1 = time.perf_counter()
        outputs = self.run(tensor)
        t2 = time.perf_counter()
        det = self.postprocess(outputs, info)
        t3 = time.perf_counter()
        return det, Timings(preprocess_ms, (t2 - t1) * 1e3, (t3 - t2) * 1e3)

    def describe(self) -> str:
        """One line for start-up logs: backend, model, providers, input size, classes."""
        model = getattr(self.engine, "path", "")
        kept = ", ".join(self.names.get(i, str(i)) for i in self.class_ids) or "all"
        layout = self.layout.kind if self.layout else "ssd"
        return (
            f"backend={self.backend} model={model} layout={layout} providers={self.providers}"
            f" input={self.input_size[1]}x{self.input_size[0]} {self.input_dtype}"
            f" classes={kept}"
            f" score>={self.decode.score_threshold}"
        )
