"""Tiny ONNX detector models built with onnx.helper, for the perception and node tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

COCO_FIRST = {0: "person", 1: "bicycle", 2: "car"}


def constant_model(
    path: Path,
    output: np.ndarray,
    *,
    input_hw: tuple[int, int] = (64, 64),
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write an ONNX model whose single output is ``output`` whatever the image.

    The output really is computed from the input (``const + 0 * mean(images)``), so the
    session has to receive a correctly shaped float32 image to run.
    """
    out = np.asarray(output, dtype=np.float32)
    h, w = input_hw
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["const", "nothing"], ["output0"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_detector",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(out.shape))],
        initializer=[
            numpy_helper.from_array(out, "const"),
            numpy_helper.from_array(np.zeros((), np.float32), "zero"),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    for k, v in (metadata or {}).items():
        p = model.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def end2end_model(path: Path, rows: np.ndarray, *, input_hw=(64, 64), names=None) -> Path:
    """A YOLOv10-style end-to-end model: output (1, K, 6) rows x1 y1 x2 y2 score class."""
    rows = np.asarray(rows, np.float32).reshape(1, -1, 6)
    meta = {
        "names": repr(names or COCO_FIRST),
        "end2end": "True",
        "imgsz": repr(list(input_hw)),
        "task": "detect",
    }
    return constant_model(path, rows, input_hw=input_hw, metadata=meta)


def dense_model(path: Path, cols: np.ndarray, *, input_hw=(64, 64), names=None) -> Path:
    """A YOLOv8-style model: output (1, 4+nc, N); ``cols`` is (N, 4+nc) cx cy w h scores."""
    cols = np.asarray(cols, np.float32)
    meta = {
        "names": repr(names or COCO_FIRST),
        "end2end": "False",
        "imgsz": repr(list(input_hw)),
        "task": "detect",
    }
    return constant_model(path, cols.T[None], input_hw=input_hw, metadata=meta)
