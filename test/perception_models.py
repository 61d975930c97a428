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


def silu_qdq_model(
    path: Path,
    *,
    silus: int = 2,
    input_hw=(16, 16),
    tap_first_sigmoid: bool = False,
    rows: np.ndarray | None = None,
) -> Path:
    """A QDQ INT8 chain of ``silus`` SiLUs (``x * sigmoid(x)``) on uint8 images -> float.

    ORT fuses each into QLinearSigmoid + QLinearMul, the pattern ``silu_lookup`` rewrites.
    ``tap_first_sigmoid`` also returns the first sigmoid (as float): then it has a second
    user and must be left alone. With ``rows`` the output is instead a YOLOv10-style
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
    for k in range(silus):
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
            helper.make_node("ReduceMean", [f"f{silus}"], ["mean"], keepdims=0),
            helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
            helper.make_node("Add", ["rows", "nothing"], ["output0"]),
        ]
        outputs.append(
            helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(rows.shape))
        )
    else:
        outputs.append(helper.make_tensor_value_info(f"f{silus}", TensorProto.FLOAT, [1, 3, h, w]))
    if tap_first_sigmoid:
        nodes.append(helper.make_node("Identity", ["sig0_f"], ["first_sigmoid"]))
        outputs.append(
            helper.make_tensor_value_info("first_sigmoid", TensorProto.FLOAT, [1, 3, h, w])
        )
    graph = helper.make_graph(
        nodes,
        "silu_chain",
        [helper.make_tensor_value_info("images", TensorProto.UINT8, [1, 3, h, w])],
        outputs,
        initializer=inits,
    )
    meta = {"names": repr(COCO_FIRST), "end2end": "True", "imgsz": repr([h, w])}
    return _save(graph, path, meta if rows is not None else None)


def concat_qdq_model(path: Path, *, input_hw=(16, 16), axis: int = 1) -> Path:
    """A QDQ INT8 model with one SiLU and one Concat of three differently quantised parts.

    ORT fuses the Concat into QLinearConcat: part ``a`` (the SiLU's output) and part ``b`` (the
    input at another scale) are requantised to the output's scale through tables, part ``c``
    already has the output's scale and zero point and is copied. Concatenated along ``axis``
    of the NCHW tensors (the parts differ only there when ``axis`` is not 1: the input is
    sliced to 3, 2 and 1 rows or columns of it).
    """
    h, w = input_hw
    scales = {
        "x": (0.05, 128),
        "sig": (1 / 256, 0),
        "a": (0.04, 20),
        "b": (0.09, 3),
        "c": (0.07, 9),
    }
    inits = []
    for name, (s, z) in scales.items():
        inits += [
            numpy_helper.from_array(np.array(s, np.float32), f"{name}_s"),
            numpy_helper.from_array(np.array(z, np.uint8), f"{name}_z"),
        ]
    nodes = [
        helper.make_node("DequantizeLinear", ["images", "x_s", "x_z"], ["f"]),
        helper.make_node("Sigmoid", ["f"], ["sig"]),
        helper.make_node("QuantizeLinear", ["sig", "sig_s", "sig_z"], ["sig_q"]),
        helper.make_node("DequantizeLinear", ["sig_q", "sig_s", "sig_z"], ["sig_f"]),
        helper.make_node("Mul", ["f", "sig_f"], ["silu"]),
    ]
    parts = {"a": "silu", "b": "f", "c": "f"}
    out_shape = [1, 9, h, w]
    if axis != 1:  # slices of unequal size along the axis, so the widths differ
        size = (1, 3, h, w)[axis]
        for k, (name, source) in enumerate(parts.items()):
            start, end = k * size // 6 * 2, k * size // 6 * 2 + (3 - k) * size // 6
            inits += [
                numpy_helper.from_array(np.array([start], np.int64), f"{name}_start"),
                numpy_helper.from_array(np.array([end], np.int64), f"{name}_end"),
            ]
            nodes.append(
                helper.make_node(
                    "Slice",
                    [source, f"{name}_start", f"{name}_end", "axes"],
                    [f"{name}_in"],
                )
            )
            parts[name] = f"{name}_in"
        out_shape = [1, 3, h, w]
        out_shape[axis] = sum((3 - k) * size // 6 for k in range(3))
        inits.append(numpy_helper.from_array(np.array([axis], np.int64), "axes"))
    for name, source in parts.items():
        nodes += [
            helper.make_node("QuantizeLinear", [source, f"{name}_s", f"{name}_z"], [f"{name}_q"]),
            helper.make_node("DequantizeLinear", [f"{name}_q", f"{name}_s", f"{name}_z"], [name]),
        ]
    nodes += [
        helper.make_node("Concat", ["a", "b", "c"], ["cat"], axis=axis),
        helper.make_node("QuantizeLinear", ["cat", "c_s", "c_z"], ["cat_q"]),
        helper.make_node("DequantizeLinear", ["cat_q", "c_s", "c_z"], ["out"]),
    ]
    graph = helper.make_graph(
        nodes,
        "silu_concat",
        [helper.make_tensor_value_info("images", TensorProto.UINT8, [1, 3, h, w])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, out_shape)],
        initializer=inits,
    )
    return _save(graph, path)


def softmax_qdq_model(path: Path, *, shape=(1, 2, 40, 40), x_scale=0.05, y_scale=1 / 256) -> Path:
    """A QDQ INT8 model with one SiLU and a Softmax over the last axis of a uint8 input.

    ORT fuses DequantizeLinear -> Softmax -> QuantizeLinear into com.microsoft.QLinearSoftmax,
    the node ``silu_lookup`` turns into a LookupSoftmax (the SiLU makes the model eligible).
    Outputs the softmax and the SiLU, both as float.
    """
    inits = [
        numpy_helper.from_array(np.array(x_scale, np.float32), "x_s"),
        numpy_helper.from_array(np.array(128, np.uint8), "x_z"),
        numpy_helper.from_array(np.array(y_scale, np.float32), "y_s"),
        numpy_helper.from_array(np.array(0, np.uint8), "y_z"),
        numpy_helper.from_array(np.array(1 / 256, np.float32), "sig_s"),
        numpy_helper.from_array(np.array(0, np.uint8), "sig_z"),
        numpy_helper.from_array(np.array(0.04, np.float32), "a_s"),
        numpy_helper.from_array(np.array(20, np.uint8), "a_z"),
    ]
    nodes = [
        helper.make_node("DequantizeLinear", ["x", "x_s", "x_z"], ["f"]),
        helper.make_node("Softmax", ["f"], ["sm"], axis=-1),
        helper.make_node("QuantizeLinear", ["sm", "y_s", "y_z"], ["sm_q"]),
        helper.make_node("DequantizeLinear", ["sm_q", "y_s", "y_z"], ["softmax"]),
        helper.make_node("Sigmoid", ["f"], ["sig"]),
        helper.make_node("QuantizeLinear", ["sig", "sig_s", "sig_z"], ["sig_q"]),
        helper.make_node("DequantizeLinear", ["sig_q", "sig_s", "sig_z"], ["sig_f"]),
        helper.make_node("Mul", ["f", "sig_f"], ["silu"]),
        helper.make_node("QuantizeLinear", ["silu", "a_s", "a_z"], ["silu_q"]),
        helper.make_node("DequantizeLinear", ["silu_q", "a_s", "a_z"], ["silu_f"]),
    ]
    graph = helper.make_graph(
        nodes,
        "softmax",
        [helper.make_tensor_value_info("x", TensorProto.UINT8, list(shape))],
        [
            helper.make_tensor_value_info("softmax", TensorProto.FLOAT, list(shape)),
            helper.make_tensor_value_info("silu_f", TensorProto.FLOAT, list(shape)),
        ],
        initializer=inits,
    )
    return _save(graph, path)
