"""Tiny ONNX detector models built with onnx.helper, for the perception and node tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

COCO_FIRST = {0: "person", 1: "bicycle", 2: "car"}


def _save(graph, path: Path, metadata: dict[str, str] | None = None) -> Path:
    """``graph`` as a checked opset-18 model at ``path``, with ``metadata`` as its properties."""
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 9
    for k, v in (metadata or {}).items():
        p = model.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def constant_model(
    path: Path,
    output: np.ndarray,
    *,
    input_hw: tuple[int, int] = (64, 64),
    metadata: dict[str, str] | None = None,
    input_type: int = TensorProto.FLOAT,
) -> Path:
    """Write an ONNX model whose single output is ``output`` whatever the image.

    The output really is computed from the input (``const + 0 * mean(images)``), so the
    session has to receive a correctly shaped image of ``input_type`` (an onnx.TensorProto
    type; float32 by default, others are cast to float inside) to run.
    """
    out = np.asarray(output, dtype=np.float32)
    h, w = input_hw
    cast = input_type != TensorProto.FLOAT
    nodes = [
        *([helper.make_node("Cast", ["images"], ["as_float"], to=TensorProto.FLOAT)] * cast),
        helper.make_node("ReduceMean", ["as_float" if cast else "images"], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["const", "nothing"], ["output0"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_detector",
        [helper.make_tensor_value_info("images", input_type, [1, 3, h, w])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(out.shape))],
        initializer=[
            numpy_helper.from_array(out, "const"),
            numpy_helper.from_array(np.zeros((), np.float32), "zero"),
        ],
    )
    return _save(graph, path, metadata)


def end2end_model(
    path: Path, rows: np.ndarray, *, input_hw=(64, 64), names=None, input_type=TensorProto.FLOAT
) -> Path:
    """A YOLOv10-style end-to-end model: output (1, K, 6) rows x1 y1 x2 y2 score class."""
    rows = np.asarray(rows, np.float32).reshape(1, -1, 6)
    meta = {
        "names": repr(names or COCO_FIRST),
        "end2end": "True",
        "imgsz": repr(list(input_hw)),
        "task": "detect",
    }
    return constant_model(path, rows, input_hw=input_hw, metadata=meta, input_type=input_type)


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


def tflite_model(
    path: Path, output: np.ndarray, *, input_hw=(64, 64), metadata=None, nchw: bool = False
) -> Path:
    """Write a LiteRT (.tflite) model: float32 input, output ``const + 0 * mean(input)``.

    The input is NHWC (legacy onnx2tf exports) or, with ``nchw``, NCHW (litert-torch exports).

    Built with the flatbuffer schema that ``ai-edge-litert`` ships; ``metadata`` is appended
    as a zip holding ``metadata.json``, as Ultralytics does. Needs ``ai_edge_litert``.
    """
    import io
    import json
    import zipfile

    import flatbuffers
    from ai_edge_litert import schema_py_generated as s

    out = np.asarray(output, np.float32)
    h, w = input_hw

    def tensor(name, shape, buffer, ttype=s.TensorType.FLOAT32):
        t = s.TensorT()
        t.name, t.shape, t.buffer, t.type = name, list(shape), buffer, ttype
        return t

    def buffer(data: bytes = b""):
        b = s.BufferT()
        b.data = list(data) if data else None
        return b

    def opcode(code):
        c = s.OperatorCodeT()
        c.builtinCode, c.deprecatedBuiltinCode, c.version = code, min(code, 127), 1
        return c

    def op(index, inputs, outputs, opt_type, opt):
        o = s.OperatorT()
        o.opcodeIndex, o.inputs, o.outputs = index, inputs, outputs
        o.builtinOptionsType, o.builtinOptions = opt_type, opt
        return o

    reducer = s.ReducerOptionsT()
    reducer.keepDims = False
    graph = s.SubGraphT()
    graph.tensors = [
        tensor("images", (1, 3, h, w) if nchw else (1, h, w, 3), 1),
        tensor("axes", (4,), 2, s.TensorType.INT32),
        tensor("mean", (), 3),
        tensor("zero", (), 4),
        tensor("nothing", (), 5),
        tensor("const", out.shape, 6),
        tensor("output0", out.shape, 7),
    ]
    graph.inputs, graph.outputs = [0], [6]
    graph.operators = [
        op(0, [0, 1], [2], s.BuiltinOptions.ReducerOptions, reducer),
        op(1, [2, 3], [4], s.BuiltinOptions.MulOptions, s.MulOptionsT()),
        op(2, [5, 4], [6], s.BuiltinOptions.AddOptions, s.AddOptionsT()),
    ]
    model = s.ModelT()
    model.version = 3
    model.operatorCodes = [
        opcode(s.BuiltinOperator.MEAN),
        opcode(s.BuiltinOperator.MUL),
        opcode(s.BuiltinOperator.ADD),
    ]
    model.subgraphs = [graph]
    model.buffers = [
        buffer(),
        buffer(),
        buffer(np.arange(4, dtype=np.int32).tobytes()),
        buffer(),
        buffer(np.zeros((), np.float32).tobytes()),
        buffer(),
        buffer(out.tobytes()),
        buffer(),
    ]
    builder = flatbuffers.Builder(1024)
    builder.Finish(model.Pack(builder), file_identifier=b"TFL3")
    data = bytes(builder.Output())
    if metadata:
        zbuf = io.BytesIO()
        with zipfile.ZipFile(zbuf, "w") as z:
            z.writestr("metadata.json", json.dumps(metadata))
        data += zbuf.getvalue()
    path.write_bytes(data)
    return path


def int8_qdq_model(
    path: Path, *, layers: int = 2, input_hw=(16, 16), rows: np.ndarray | None = None
) -> Path:
    """A QDQ INT8 model on uint8 images (as ``scripts/export_yolo.py --int8`` writes them).

    A chain of ``layers`` quantised SiLUs (``x * sigmoid(x)``); ORT fuses each into
    QLinearSigmoid + QLinearMul. With ``rows`` the output is instead a YOLOv10-style
    end-to-end detection output (as :func:`end2end_model`) that depends on the chain
    (``rows + 0 * mean(chain)``).
    """
    h, w = input_hw
    inits = [
        numpy_helper.from_array(np.array(0.05, np.float32), "x_s"),
        numpy_helper.from_array(np.array(128, np.uint8), "x_z"),
        numpy_helper.from_array(np.array(1 / 256, np.float32), "sig_s"),
        numpy_helper.from_array(np.array(0, np.uint8), "sig_z"),
    ]
    nodes = [helper.make_node("DequantizeLinear", ["images", "x_s", "x_z"], ["f0"])]
    outputs = []
    for k in range(layers):
        s, z = 0.04 + 0.01 * k, 20 + 7 * k
        inits += [
            numpy_helper.from_array(np.array(s, np.float32), f"y{k}_s"),
            numpy_helper.from_array(np.array(z, np.uint8), f"y{k}_z"),
        ]
        nodes += [
            helper.make_node("Sigmoid", [f"f{k}"], [f"sig{k}"]),
            helper.make_node("QuantizeLinear", [f"sig{k}", "sig_s", "sig_z"], [f"sig{k}_q"]),
            helper.make_node("DequantizeLinear", [f"sig{k}_q", "sig_s", "sig_z"], [f"sig{k}_f"]),
            helper.make_node("Mul", [f"f{k}", f"sig{k}_f"], [f"m{k}"]),
            helper.make_node("QuantizeLinear", [f"m{k}", f"y{k}_s", f"y{k}_z"], [f"m{k}_q"]),
            helper.make_node("DequantizeLinear", [f"m{k}_q", f"y{k}_s", f"y{k}_z"], [f"f{k + 1}"]),
        ]
    if rows is not None:
        rows = np.asarray(rows, np.float32).reshape(1, -1, 6)
        inits += [
            numpy_helper.from_array(rows, "rows"),
            numpy_helper.from_array(np.zeros((), np.float32), "zero"),
        ]
        nodes += [
            helper.make_node("ReduceMean", [f"f{layers}"], ["mean"], keepdims=0),
            helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
            helper.make_node("Add", ["rows", "nothing"], ["output0"]),
        ]
        outputs.append(
            helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(rows.shape))
        )
    else:
        outputs.append(helper.make_tensor_value_info(f"f{layers}", TensorProto.FLOAT, [1, 3, h, w]))
    graph = helper.make_graph(
        nodes,
        "int8_chain",
        [helper.make_tensor_value_info("images", TensorProto.UINT8, [1, 3, h, w])],
        outputs,
        initializer=inits,
    )
    meta = {"names": repr(COCO_FIRST), "end2end": "True", "imgsz": repr([h, w])}
    return _save(graph, path, meta if rows is not None else None)
