"""INT8 SiLU as one table lookup: ORT's optimised CPU graph rewritten around custom operators.

ONNX Runtime runs a quantised SiLU (``x * sigmoid(x)``) as two element-wise kernels,
QLinearSigmoid and QLinearMul. Both read a uint8 tensor and the result depends on the uint8
input alone, so a 256-entry table gives the same values in one pass. ORT has no such operator,
so this module

1. builds ``lookup_op.c`` (ORT custom operators in the domain ``ai.saccade_ros``) with the
   system C compiler, once per machine, into the user cache (:mod:`.native`);
2. lets ORT optimise the model for this CPU (its NHWC INT8 kernels, fusions) and saves that
   graph, in a child process so that the throw-away session never counts in the detector's
   peak memory;
3. replaces each QLinearSigmoid -> QLinearMul pair with a ``Lookup`` whose table ORT's own two
   kernels computed on the 256 possible inputs, so the outputs stay bit-identical;
4. then tries :data:`EXTRA_REWRITES` one by one, each kept only if the graph's outputs on a
   fixed random input stay identical: every uint8 QLinearConcat as a ``LookupConcat`` (the
   requantisation tables ORT's QLinearConcat builds, computed by ORT, run with the SIMD
   lookup), the 2x2-block stem's SpaceToDepth + Transpose as one ``BlocksNHWC`` pass, and the
   uint8 QLinearSoftmax as a ``LookupSoftmax`` (ORT's float arithmetic in ORT's order, eight
   rows at a time), and, where ORT's uint8 x int8 pair sums saturate (x86 without VNNI), that
   stem's blocks, 2x2 convolution and SiLU as one ``BlocksConv`` (the same saturated pair
   sums, requantisation and table) and the 3x3 stride-2 convolution after it with its SiLU as
   one ``DownsampleConv`` (the same computation on the NHWC activations), and the first C2f's
   3x3 stride-1 convolutions with their SiLUs as ``Conv3x3`` (the same rows, three input rows
   per output row); all three copy the output rows that a letterbox's padding bands repeat
   instead of computing them;
5. caches the result per model file, onnxruntime version, CPU, operator source and this
   module's own code.

:func:`prepare` returns the rewritten model and the library to load, or the reason it could not
(no compiler, a model without INT8 SiLUs, ...); the engine then runs the model unchanged.
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import platform
import subprocess
import sys
import tempfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from saccade_ros.perception.native import (
    NativeUnavailableError,
    compile_shared,
    digest,
    find_compiler,
)

_LOG = logging.getLogger(__name__)

DOMAIN = "ai.saccade_ros"
OP_TYPE = "Lookup"
CONCAT_OP_TYPE = "LookupConcat"
BLOCKS_OP_TYPE = "BlocksNHWC"
SOFTMAX_OP_TYPE = "LookupSoftmax"
STEM_OP_TYPE = "BlocksConv"
DOWNSAMPLE_OP_TYPE = "DownsampleConv"
CONV3X3_OP_TYPE = "Conv3x3"
SOURCE = Path(__file__).with_name("lookup_op.c")
_MS = "com.microsoft"


class LookupUnavailableError(NativeUnavailableError):
    """The lookup path cannot be used here; the message says why."""


@dataclass(frozen=True)
class Prepared:
    """A model rewritten for the lookup operator, ready to load with its library."""

    model: Path
    library: Path
    lookups: int
    operators: dict[str, int] = field(default_factory=dict)


def _cpu_signature() -> bytes:
    """What ORT's CPU-specific optimisations depend on: the architecture and its features."""
    from saccade_ros.perception.engines import cpu_flags

    machine, flags = cpu_flags()
    return f"{machine} {flags or platform.processor()}".encode()


def build_library(cache_dir: Path) -> Path:
    """Compile ``lookup_op.c`` into ``cache_dir`` (once per source and machine); its path.

    Raises
    ------
    LookupUnavailableError
        No C compiler, the build failed (the compiler's message is included), or the build
        computes wrong lookups.
    """
    return compile_shared(
        SOURCE,
        cache_dir,
        find_compiler(),
        _self_check,
        "the SiLU lookup operator",
        "set silu_lookup: false",
        LookupUnavailableError,
    )


def _self_check(lib: Path) -> None:
    """The built lookup (its SIMD path too) against numpy, before it is used: a wrong
    result on some CPU or compiler must disable the operator, not the detections."""
    rng = np.random.default_rng(256)
    table = rng.integers(0, 256, 256, dtype=np.uint8)
    x = np.concatenate([np.arange(256, dtype=np.uint8), rng.integers(0, 256, 4099, dtype=np.uint8)])
    for portable in (False, True):
        y, _ = library_lookup(lib, x, table, portable=portable)
        if not np.array_equal(y, table[x]):
            path = "portable" if portable else "SIMD"
            raise LookupUnavailableError(
                f"the SiLU lookup operator built here gives wrong results ({path} path,"
                f" {int((y != table[x]).sum())} of {x.size} values); it is not used"
                " (please report your CPU and compiler)"
            )
    # BlocksConv: its SIMD path (if any) against the plain C one, on pair sums that saturate
    x = rng.integers(0, 256, (1, 3, 6, 36), dtype=np.uint8)
    w = rng.integers(-127, 128, (16, 12, 2, 2)).astype(np.int8)
    bias = rng.integers(-9000, 9000, 16)
    args = (x, w, bias, rng.uniform(0.001, 0.01, 16), 7, table, True)
    fast, simd = library_blocks_conv(lib, *args, portable=False)
    plain, _ = library_blocks_conv(lib, *args, portable=True)
    checks = [("BlocksConv", fast, simd, plain)]
    # DownsampleConv: the same rows on an NHWC input with a padding byte
    x = rng.integers(0, 256, (1, 6, 36, 16), dtype=np.uint8)
    w = rng.integers(-127, 128, (16, 16, 3, 3)).astype(np.int8)
    args = (x, w, bias, rng.uniform(0.001, 0.01, 16), 7, table, 9, True)
    fast, simd = library_downsample_conv(lib, *args, portable=False)
    plain, _ = library_downsample_conv(lib, *args, portable=True)
    checks.append(("DownsampleConv", fast, simd, plain))
    # Conv3x3: three rows a pixel apart, odd sides
    x = rng.integers(0, 256, (1, 5, 19, 16), dtype=np.uint8)
    fast, simd = library_conv3x3(lib, x, *args[1:], portable=False)
    plain, _ = library_conv3x3(lib, x, *args[1:], portable=True)
    checks.append(("Conv3x3", fast, simd, plain))
    for name, fast, simd, plain in checks:
        if simd and not np.array_equal(fast, plain):
            raise LookupUnavailableError(
                f"the {name} operator built here gives wrong results (SIMD path,"
                f" {int((fast != plain).sum())} of {fast.size} values); the operators are not"
                " used (please report your CPU and compiler)"
            )


def _library_stem(lib: Path, x, w, bias, scale, zp, table, saturate, portable, kind, pad):
    """``saccade_blocks_conv`` on numpy arrays (``kind`` 0: BlocksConv, 1: DownsampleConv, 2:
    Conv3x3): ``(y, used_simd)``."""
    handle = ctypes.CDLL(str(lib))
    fn = handle.saccade_blocks_conv
    fn.restype = ctypes.c_int
    size, ptr = ctypes.c_size_t, ctypes.c_void_p
    fn.argtypes = [ptr, ptr, size, size, size, size, size, ptr, ptr, ptr, ctypes.c_uint8, ptr]
    fn.argtypes += [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_uint8]
    x = np.ascontiguousarray(x, dtype=np.uint8)
    w = np.ascontiguousarray(w, dtype=np.int8)
    m = w.shape[0]
    if kind:
        n, h, wd, c = x.shape
        ok = w.shape == (m, c, 3, 3) and c % 2 == 0
        need = "x N x H x W x C (C even; H, W even at stride 2) and w M x C x 3 x 3"
    else:
        n, c, h, wd = x.shape
        ok = w.shape == (m, 4 * c, 2, 2)
        need = "x N x C x H x W (H, W even) and w M x 4C x 2 x 2"
    if not ok or (kind != 2 and (h % 2 or wd % 2)):
        raise ValueError(f"need {need}")
    bias = np.ascontiguousarray(np.broadcast_to(bias, (m,)), dtype=np.int32)
    scale = np.ascontiguousarray(np.broadcast_to(scale, (m,)), dtype=np.float32)
    table = np.ascontiguousarray(table, dtype=np.uint8)
    if table.size != 256:
        raise ValueError("the table must hold 256 values")
    y = np.empty((n, h, wd, m) if kind == 2 else (n, h // 2, wd // 2, m), np.uint8)
    args = (x, y, n, c, h, wd, m, w, bias, scale, int(zp), table, int(saturate), int(portable))
    args += (int(kind), int(pad))
    simd = fn(*(a.ctypes.data if isinstance(a, np.ndarray) else a for a in args))
    if simd < 0:
        raise MemoryError("BlocksConv: out of memory")
    return y, bool(simd)


def library_blocks_conv(lib: Path, x, w, bias, scale, zp, table, saturate=True, portable=False):
    """Run the library's BlocksConv directly (for tests and the self-check): ``(y, used_simd)``
    with ``y`` the NHWC output for the uint8 NCHW ``x`` and int8 ``w`` (M x 4C x 2 x 2)."""
    return _library_stem(lib, x, w, bias, scale, zp, table, saturate, portable, 0, 0)


def library_downsample_conv(
    lib: Path, x, w, bias, scale, zp, table, x_zp, saturate=True, portable=False
):
    """Run the library's DownsampleConv directly: ``(y, used_simd)`` with ``y`` the NHWC
    output for the uint8 NHWC ``x`` (zero point ``x_zp``) and int8 ``w`` (M x C x 3 x 3)."""
    return _library_stem(lib, x, w, bias, scale, zp, table, saturate, portable, 1, x_zp)


def library_conv3x3(lib: Path, x, w, bias, scale, zp, table, x_zp, saturate=True, portable=False):
    """Run the library's Conv3x3 directly: ``(y, used_simd)`` with ``y`` the NHWC output (the
    input's size) for the uint8 NHWC ``x`` (zero point ``x_zp``) and int8 ``w`` (M x C x 3 x 3)."""
    return _library_stem(lib, x, w, bias, scale, zp, table, saturate, portable, 2, x_zp)


def blocks_conv_simd(lib: Path) -> bool:
    """Whether the library's BlocksConv has its SIMD path on this CPU (AVX2)."""
    return bool(ctypes.CDLL(str(lib)).saccade_blocks_conv_simd())


def library_lookup(lib: Path, x: np.ndarray, table: np.ndarray, portable: bool = False):
    """Run the library's lookup directly (for tests): ``(table[x], used_simd)``."""
    handle = ctypes.CDLL(str(lib))
    fn = handle.saccade_lookup
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_int]
    x = np.ascontiguousarray(x, dtype=np.uint8)
    table = np.ascontiguousarray(table, dtype=np.uint8)
    if table.size != 256:
        raise ValueError("the table must hold 256 values")
    y = np.empty_like(x)
    simd = fn(x.ctypes.data, y.ctypes.data, x.size, table.ctypes.data, int(portable))
    return y, bool(simd)


def silu_pairs(graph) -> list[tuple[object, object]]:
    """``(QLinearSigmoid, QLinearMul)`` node pairs of an ORT-optimised graph that form a SiLU.

    The sigmoid's output must feed only the multiply, whose other factor is the sigmoid's input.
    """
    consumers = defaultdict(list)
    for node in graph.node:
        for name in node.input:
            consumers[name].append(node)
    outputs = {o.name for o in graph.output}
    pairs = []
    for node in graph.node:
        if node.op_type != "QLinearSigmoid" or node.domain != _MS:
            continue
        users = consumers[node.output[0]]
        if len(users) != 1 or node.output[0] in outputs:
            continue
        mul = users[0]
        if mul.op_type != "QLinearMul" or mul.domain != _MS or len(mul.input) < 7:
            continue
        a, b = mul.input[0], mul.input[3]
        if {a, b} == {node.input[0], node.output[0]}:
            pairs.append((node, mul))
    return pairs


def lookup_tables(model, pairs) -> list[np.ndarray]:
    """Each pair's 256-entry table, computed by ORT's own QLinearSigmoid and QLinearMul."""
    from onnx import TensorProto, helper

    inits = {i.name: i for i in model.graph.initializer}
    nodes, outputs, used = [], [], {}
    for k, (sig, mul) in enumerate(pairs):
        names = list(sig.input[1:]) + [
            mul.input[i] for i in (1, 2, 4, 5, 6, 7) if i < len(mul.input)
        ]
        for name in names:
            if name and name not in used:
                if name not in inits:
                    raise LookupUnavailableError(
                        f"SiLU {sig.name}: quantisation {name} is not constant"
                    )
                used[name] = inits[name]
        nodes.append(
            helper.make_node("QLinearSigmoid", ["v", *sig.input[1:]], [f"s{k}"], domain=_MS)
        )
        mul_in = list(mul.input)
        x_first = mul_in[0] == sig.input[0]
        mul_in[0 if x_first else 3] = "v"
        mul_in[3 if x_first else 0] = f"s{k}"
        nodes.append(helper.make_node("QLinearMul", mul_in, [f"y{k}"], domain=_MS))
        outputs.append(helper.make_tensor_value_info(f"y{k}", TensorProto.UINT8, [256]))
    feeds = {"v": np.arange(256, dtype=np.uint8)}
    return _run_ort_kernels(model, nodes, feeds, outputs, list(used.values()))


def _run_ort_kernels(model, nodes, feeds: dict, outputs, initializers) -> list[np.ndarray]:
    """Run ``nodes`` (ORT's own kernels, as in ``model``'s optimised graph) on the uint8
    ``feeds`` in a small graph of their own: how the rewrites get ORT's exact tables."""
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper

    inputs = [
        helper.make_tensor_value_info(name, TensorProto.UINT8, list(value.shape))
        for name, value in feeds.items()
    ]
    graph = helper.make_graph(nodes, "ort_tables", inputs, outputs, initializers)
    tables_model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", 17), helper.make_opsetid(_MS, 1)]
    )
    tables_model.ir_version = min(model.ir_version, onnx.IR_VERSION)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.log_severity_level = 3
    session = ort.InferenceSession(
        tables_model.SerializeToString(), opts, providers=["CPUExecutionProvider"]
    )
    return session.run(None, feeds)


def _set_nodes(model, nodes) -> None:
    """Make ``nodes`` the graph's nodes, drop the initializers no node reads any more, and
    declare the package's operator domain."""
    from onnx import helper

    graph = model.graph
    del graph.node[:]
    graph.node.extend(nodes)
    used = {name for node in graph.node for name in node.input}
    keep = [i for i in graph.initializer if i.name in used]
    del graph.initializer[:]
    graph.initializer.extend(keep)
    if not any(o.domain == DOMAIN for o in model.opset_import):
        model.opset_import.append(helper.make_opsetid(DOMAIN, 1))


def rewrite(model) -> int:
    """Replace every SiLU pair of an ORT-optimised model with a Lookup, in place; the count."""
    from onnx import helper, numpy_helper

    graph = model.graph
    pairs = silu_pairs(graph)
    if not pairs:
        return 0
    tables = lookup_tables(model, pairs)
    by_mul = {id(mul): (k, sig) for k, (sig, mul) in enumerate(pairs)}
    sigmoids = {id(sig) for sig, _ in pairs}
    nodes = []
    for node in graph.node:
        if id(node) in sigmoids:
            continue
        if id(node) in by_mul:
            k, sig = by_mul[id(node)]
            table = f"{node.output[0]}_silu_table"
            graph.initializer.append(numpy_helper.from_array(tables[k], table))
            nodes.append(
                helper.make_node(
                    OP_TYPE,
                    [sig.input[0], table],
                    list(node.output),
                    name=f"silu_lookup_{k}",
                    domain=DOMAIN,
                )
            )
        else:
            nodes.append(node)
    _set_nodes(model, nodes)
    return len(pairs)


def _uint8_constant(inits: dict, name: str):
    """The value of a constant scalar quantisation parameter, or None."""
    from onnx import numpy_helper

    if name not in inits:
        return None
    value = numpy_helper.to_array(inits[name])
    return value.item() if value.size == 1 else None


def requantising_concats(model) -> list[tuple[object, list[bool]]]:
    """uint8 ``QLinearConcat`` nodes with constant quantisation: ``(node, copies)``.

    ``copies[i]`` is true where input i has the output's scale and zero point (ORT copies it;
    the others it requantises through a table).
    """
    from onnx import TensorProto

    inits = {i.name: i for i in model.graph.initializer}
    found = []
    for node in model.graph.node:
        if node.op_type != "QLinearConcat" or node.domain != _MS or (len(node.input) - 2) % 3:
            continue
        params = [node.input[0], node.input[1]]
        params += [n for k in range(2, len(node.input), 3) for n in node.input[k + 1 : k + 3]]
        if any(_uint8_constant(inits, n) is None for n in params):
            continue
        zero_points = [inits[n] for n in params[1::2]]
        if any(z.data_type != TensorProto.UINT8 for z in zero_points):
            continue
        parts = (len(node.input) - 2) // 3
        if not 1 <= parts <= 16:
            continue
        out = (_uint8_constant(inits, params[0]), _uint8_constant(inits, params[1]))
        copies = [
            (_uint8_constant(inits, params[2 + 2 * i]), _uint8_constant(inits, params[3 + 2 * i]))
            == out
            for i in range(parts)
        ]
        found.append((node, copies))
    return found


def concat_tables(model, concats) -> list[list[np.ndarray | None]]:
    """Per concatenation, per input: the requantisation table ORT's QLinearConcat uses (None
    for a copy), computed by running ORT's QLinearConcat on the 256 possible values."""
    from onnx import TensorProto, helper

    inits = {i.name: i for i in model.graph.initializer}
    nodes, outputs, used, where = [], [], {}, []
    for c, (node, copies) in enumerate(concats):
        where.append([])
        for i, copy in enumerate(copies):
            if copy:
                where[-1].append(None)
                continue
            s, z = node.input[3 + 3 * i], node.input[4 + 3 * i]
            for name in (node.input[0], node.input[1], s, z):
                used.setdefault(name, inits[name])
            name = f"t{c}_{i}"
            # the input's 256 values, then one value already in the output's quantisation
            nodes.append(
                helper.make_node(
                    "QLinearConcat",
                    [node.input[0], node.input[1], "v", s, z, "one", node.input[0], node.input[1]],
                    [name],
                    axis=0,
                    domain=_MS,
                )
            )
            outputs.append(helper.make_tensor_value_info(name, TensorProto.UINT8, [257]))
            where[-1].append(len(outputs) - 1)
    if not outputs:
        return [[None] * len(copies) for _, copies in concats]
    feeds = {"v": np.arange(256, dtype=np.uint8), "one": np.zeros(1, np.uint8)}
    values = _run_ort_kernels(model, nodes, feeds, outputs, list(used.values()))
    return [[None if k is None else values[k][:256] for k in part] for part in where]


def rewrite_concats(model) -> int:
    """Replace every uint8 QLinearConcat with a LookupConcat, in place; the count."""
    from onnx import helper, numpy_helper

    concats = requantising_concats(model)
    if not concats:
        return 0
    tables = concat_tables(model, concats)
    graph = model.graph
    graph.initializer.append(numpy_helper.from_array(np.zeros(0, np.uint8), "concat_copy"))
    replaced = {}
    for c, ((node, _), part_tables) in enumerate(zip(concats, tables, strict=True)):
        inputs = []
        for i, table in enumerate(part_tables):
            name = "concat_copy"
            if table is not None:
                name = f"{node.output[0]}_requant_{i}"
                graph.initializer.append(numpy_helper.from_array(table, name))
            inputs += [node.input[2 + 3 * i], name]
        axis = next((a.i for a in node.attribute if a.name == "axis"), None)
        if axis is None:
            continue
        replaced[id(node)] = helper.make_node(
            CONCAT_OP_TYPE,
            inputs,
            list(node.output),
            name=f"lookup_concat_{c}",
            domain=DOMAIN,
            axis=axis,
        )
    nodes = [replaced.get(id(node), node) for node in graph.node]
    _set_nodes(model, nodes)
    return len(replaced)


def rewrite_blocks(model) -> int:
    """Replace each SpaceToDepth of a uint8 graph input that feeds only a Transpose to
    channels-last (the 2x2-block stem, as ORT optimises it) with one BlocksNHWC; the count."""
    from onnx import TensorProto, helper

    graph = model.graph
    uint8_inputs = {
        i.name for i in graph.input if i.type.tensor_type.elem_type == TensorProto.UINT8
    }
    consumers = defaultdict(list)
    for node in graph.node:
        for name in node.input:
            consumers[name].append(node)
    outputs = {o.name for o in graph.output}
    # keyed by id(): the node objects stay referenced in ``keep`` so that no id is reused
    replaced, drop, keep = {}, set(), []
    for node in graph.node:
        if node.op_type != "SpaceToDepth" or node.domain not in ("", "ai.onnx"):
            continue
        users = consumers[node.output[0]]
        if node.input[0] not in uint8_inputs or len(users) != 1 or node.output[0] in outputs:
            continue
        (transpose,) = users
        perm = next((list(a.ints) for a in transpose.attribute if a.name == "perm"), None)
        if transpose.op_type != "Transpose" or perm != [0, 2, 3, 1]:
            continue
        blocksize = next(a.i for a in node.attribute if a.name == "blocksize")
        replaced[id(transpose)] = helper.make_node(
            BLOCKS_OP_TYPE,
            [node.input[0]],
            list(transpose.output),
            name=f"blocks_nhwc_{len(replaced)}",
            domain=DOMAIN,
            blocksize=blocksize,
        )
        drop.add(id(node))
        keep += [node, transpose]
    if not replaced:
        return 0
    nodes = [replaced.get(id(n), n) for n in graph.node if id(n) not in drop]
    _set_nodes(model, nodes)
    return len(replaced)


def rewrite_softmaxes(model) -> int:
    """Replace each uint8 ``QLinearSoftmax`` over the last axis (opset 13) with a LookupSoftmax,
    in place; the count."""
    from onnx import TensorProto, helper

    graph = model.graph
    inits = {i.name: i for i in graph.initializer}
    replaced, keep = {}, []  # keep: the replaced nodes stay referenced, so no id() is reused
    for node in graph.node:
        if node.op_type != "QLinearSoftmax" or node.domain != _MS or len(node.input) != 5:
            continue
        attrs = {a.name: a.i for a in node.attribute}
        if attrs.get("opset", 0) < 13 or attrs.get("axis", -1) != -1:
            continue
        zero_points = [inits.get(node.input[2]), inits.get(node.input[4])]
        if any(z is None or z.data_type != TensorProto.UINT8 for z in zero_points):
            continue
        replaced[id(node)] = helper.make_node(
            SOFTMAX_OP_TYPE,
            [node.input[0], node.input[1], node.input[3], node.input[4]],
            list(node.output),
            name=f"lookup_softmax_{len(replaced)}",
            domain=DOMAIN,
        )
        keep.append(node)
    if not replaced:
        return 0
    nodes = [replaced.get(id(n), n) for n in graph.node]
    _set_nodes(model, nodes)
    return len(replaced)


def _nhwc_qconv(conv, inits, kernel_shape, strides, pads) -> bool:
    """Whether ``conv`` is ORT's NHWC QLinearConv with this kernel, stride and padding, one
    group, uint8 input and output, symmetric int8 weights and every quantisation parameter
    (and the int32 bias, if any) a constant."""
    from onnx import TensorProto, numpy_helper

    if conv.op_type != "QLinearConv" or conv.domain != _MS or len(conv.input) not in (8, 9):
        return False
    attrs = {a.name: a for a in conv.attribute}
    if not all(
        (list(attrs[k].ints) if k in attrs else default) == want
        for k, default, want in (
            ("kernel_shape", kernel_shape, kernel_shape),
            ("strides", [1, 1], strides),
            ("dilations", [1, 1], [1, 1]),
            ("pads", [0, 0, 0, 0], pads),
        )
    ):
        return False
    if attrs.get("group") is not None and attrs["group"].i != 1:
        return False
    if attrs.get("auto_pad") is not None and attrs["auto_pad"].s not in (b"", b"NOTSET"):
        return False
    if "channels_last" not in attrs or attrs["channels_last"].i != 1:  # NHWC only
        return False
    names = list(conv.input) + [""] * (9 - len(conv.input))
    if any(inits.get(names[i]) is None for i in range(1, 8)):
        return False
    if names[8] and (inits.get(names[8]) is None or inits[names[8]].data_type != TensorProto.INT32):
        return False
    x_zp, w, w_zp, y_zp = (inits[names[i]] for i in (2, 3, 5, 7))
    if (x_zp.data_type, w.data_type, y_zp.data_type) != (
        TensorProto.UINT8,
        TensorProto.INT8,
        TensorProto.UINT8,
    ):
        return False
    return (
        len(w.dims) == 4
        and list(w.dims[2:]) == kernel_shape
        and not numpy_helper.to_array(w_zp).any()
    )


def _lookup_after(conv, consumers, inits, outputs):
    """The Lookup (the SiLU) that alone reads ``conv``'s output, or None."""
    users = consumers[conv.output[0]]
    if len(users) != 1 or conv.output[0] in outputs:
        return None
    (lookup,) = users
    if lookup.op_type != OP_TYPE or lookup.domain != DOMAIN or lookup.input[1] not in inits:
        return None
    return lookup


def _stem_parts(node, consumers, inits, outputs):
    """``(conv, lookup)`` when BlocksNHWC ``node`` feeds only an NHWC QLinearConv of the form
    BlocksConv computes, which feeds only a Lookup; else None."""
    from onnx import numpy_helper

    blocksize = next((a.i for a in node.attribute if a.name == "blocksize"), 0)
    users = consumers[node.output[0]]
    if blocksize != 2 or len(users) != 1 or node.output[0] in outputs:
        return None
    (conv,) = users
    if not _nhwc_qconv(conv, inits, [2, 2], [1, 1], [1, 1, 0, 0]):
        return None
    if numpy_helper.to_array(inits[conv.input[2]]).any():  # input zero point 0 only
        return None
    w = inits[conv.input[3]]
    if w.dims[0] % 8 or w.dims[1] % 4:
        return None
    lookup = _lookup_after(conv, consumers, inits, outputs)
    return None if lookup is None else (conv, lookup)


#: DownsampleConv and Conv3x3 replace ORT's 3x3 convolutions on at most this many input
#: channels: on more, ORT's own kernels are faster than them even with a letterbox's padding
#: rows skipped (development measurements in docs/perception.md, *INT8*).
CONV3X3_MAX_CHANNELS = 16


def _conv3x3_parts(conv, consumers, inits, outputs, stride: int):
    """The Lookup after ``conv`` when ``conv`` is a convolution DownsampleConv (``stride`` 2)
    or Conv3x3 (``stride`` 1) computes (3x3, one pixel of padding, NHWC, M a multiple of 8, C at
    most :data:`CONV3X3_MAX_CHANNELS` and even, a multiple of 4 at stride 1, where each output
    pixel's 3C bytes per row are read in steps of 4) and that Lookup alone reads it; else None."""
    if not _nhwc_qconv(conv, inits, [3, 3], [stride, stride], [1, 1, 1, 1]):
        return None
    w = inits[conv.input[3]]
    if w.dims[0] % 8 or w.dims[1] % (2 if stride == 2 else 4) or w.dims[1] > CONV3X3_MAX_CHANNELS:
        return None
    if _size(inits[conv.input[2]]) != 1:
        return None  # one input zero point: the padding byte
    return _lookup_after(conv, consumers, inits, outputs)


def _size(tensor) -> int:
    return int(np.prod(tensor.dims)) if tensor.dims else 1


def _requantisation(graph, conv, inits, prefix: str) -> tuple[str, str]:
    """Add ``conv``'s per-channel requantisation scale (as ORT computes it, in float32) and its
    int32 bias (zeros when it has none) as initializers; their names."""
    from onnx import numpy_helper

    arr = {n: numpy_helper.to_array(inits[n]) for n in conv.input if n in inits}
    x_scale, w_scale, y_scale = (arr[conv.input[i]] for i in (1, 4, 6))
    m = inits[conv.input[3]].dims[0]
    scale = (np.float32(x_scale) * w_scale.astype(np.float32).reshape(-1)) / np.float32(y_scale)
    scale = np.broadcast_to(scale.astype(np.float32), (m,))
    bias = arr.get(conv.input[8]) if len(conv.input) > 8 and conv.input[8] else None
    bias = np.zeros(m, np.int32) if bias is None else bias.astype(np.int32).reshape(m)
    graph.initializer.extend(
        [
            numpy_helper.from_array(np.ascontiguousarray(scale), f"{prefix}_scale"),
            numpy_helper.from_array(bias, f"{prefix}_bias"),
        ]
    )
    return f"{prefix}_bias", f"{prefix}_scale"


def _graph_index(graph):
    """``(initializers by name, consumers by tensor name, graph output names)``."""
    inits = {i.name: i for i in graph.initializer}
    consumers = defaultdict(list)
    for node in graph.node:
        for name in node.input:
            consumers[name].append(node)
    return inits, consumers, {o.name for o in graph.output}


def _fuse_into_row_convs(model, match) -> int:
    """Replace, in place, each chain that ``match`` finds with one of the package's row-kernel
    convolutions; the count. ``match(node, consumers, inits, outputs)`` gives ``(first, conv,
    lookup, op_type, inputs)`` for a chain that starts at ``node`` (``first`` is replaced, the
    other nodes of the chain dropped; ``inputs`` gets the bias and scale names at 2 and 3), or
    None. Only where ORT's uint8 x int8 pair sums saturate (x86 without VNNI), the arithmetic
    the operators' SIMD rows reproduce."""
    from onnx import helper

    from saccade_ros.perception.engines import cpu_flags, int8_pair_sums_saturate

    if not int8_pair_sums_saturate(*cpu_flags()):
        return 0
    graph = model.graph
    inits, consumers, outputs = _graph_index(graph)
    replaced, drop, keep = {}, set(), []  # keep: no id() of a dropped node is reused
    for node in graph.node:
        found = match(node, consumers, inits, outputs)
        if found is None:
            continue
        first, conv, lookup, op_type, inputs = found
        name = f"{op_type.lower()}_{len(replaced)}"
        bias, scale = _requantisation(graph, conv, inits, name)
        inputs[2:2] = [bias, scale]
        replaced[id(first)] = helper.make_node(
            op_type, inputs, list(lookup.output), name=name, domain=DOMAIN, saturate=1
        )
        drop.update(id(n) for n in (conv, lookup) if n is not first)
        keep += [first, conv, lookup]
    if not replaced:
        return 0
    nodes = [replaced.get(id(n), n) for n in graph.node if id(n) not in drop]
    _set_nodes(model, nodes)
    return len(replaced)


def rewrite_stems(model) -> int:
    """Replace each BlocksNHWC -> 2x2 NHWC QLinearConv -> Lookup chain (the 2x2-block stem and
    its SiLU) with one BlocksConv, in place; the count (x86 without VNNI only)."""

    def match(node, consumers, inits, outputs):
        if node.op_type != BLOCKS_OP_TYPE or node.domain != DOMAIN:
            return None
        parts = _stem_parts(node, consumers, inits, outputs)
        if parts is None:
            return None
        conv, lookup = parts
        inputs = [node.input[0], conv.input[3], conv.input[7], lookup.input[1]]
        return node, conv, lookup, STEM_OP_TYPE, inputs

    return _fuse_into_row_convs(model, match)


def _rewrite_3x3(model, stride: int, op_type: str) -> int:
    """Replace each 3x3 NHWC QLinearConv -> Lookup chain of ``stride`` that
    :func:`_conv3x3_parts` accepts with one ``op_type`` node, in place; the count (x86 without
    VNNI only, as for BlocksConv)."""

    def match(conv, consumers, inits, outputs):
        lookup = _conv3x3_parts(conv, consumers, inits, outputs, stride)
        if lookup is None:
            return None
        inputs = [conv.input[0], conv.input[3], conv.input[7], lookup.input[1], conv.input[2]]
        return conv, conv, lookup, op_type, inputs

    return _fuse_into_row_convs(model, match)


def rewrite_downsamples(model) -> int:
    """Replace each 3x3 stride-2 NHWC QLinearConv -> Lookup chain on few channels (YOLO's first
    downsampling convolution and its SiLU) with one DownsampleConv, in place; the count."""
    return _rewrite_3x3(model, 2, DOWNSAMPLE_OP_TYPE)


def rewrite_convs3x3(model) -> int:
    """Replace each 3x3 stride-1 NHWC QLinearConv -> Lookup chain on few channels (the first
    C2f's bottleneck convolutions and their SiLUs) with one Conv3x3, in place; the count."""
    return _rewrite_3x3(model, 1, CONV3X3_OP_TYPE)


def _outputs(data: bytes, library: Path) -> list[np.ndarray]:
    """A serialized model's outputs on one fixed random input (the same input every call)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.log_severity_level = 3
    opts.register_custom_ops_library(str(library))
    session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    feeds = {}
    for i in session.get_inputs():
        shape = [d if isinstance(d, int) and d > 0 else 1 for d in i.shape]
        if "uint8" in i.type:
            feeds[i.name] = rng.integers(0, 256, shape, dtype=np.uint8)
        else:
            feeds[i.name] = rng.random(shape, dtype=np.float32)
    return session.run(None, feeds)


#: The rewrites after the SiLUs, in order: each is kept only if the outputs stay the same.
EXTRA_REWRITES = {
    "concats": rewrite_concats,
    "blocks": rewrite_blocks,
    "softmaxes": rewrite_softmaxes,
    "stems": rewrite_stems,
    "downsamples": rewrite_downsamples,
    "convs3x3": rewrite_convs3x3,
}


def _extra_rewrites(model, library: Path):
    """Apply :data:`EXTRA_REWRITES` one by one to ``model`` (already SiLU-rewritten); each one
    that changes an output or fails to run is dropped, with a warning. The result."""
    import onnx

    reference = _outputs(model.SerializeToString(), library)
    for name, rewrite_fn in EXTRA_REWRITES.items():
        if name in ("stems", "downsamples", "convs3x3") and not blocks_conv_simd(library):
            continue  # plain C would be slower than ORT's own kernels
        candidate = onnx.ModelProto()
        candidate.CopyFrom(model)
        if not rewrite_fn(candidate):
            continue
        try:
            got = _outputs(candidate.SerializeToString(), library)
            same = all(np.array_equal(a, b) for a, b in zip(reference, got, strict=True))
        except Exception as exc:  # any failure keeps the graph without this rewrite
            _LOG.warning("%s rewrite not used: checking it failed: %s", name, exc)
            continue
        if not same:
            _LOG.warning("%s rewrite not used: it changed the model's outputs", name)
            continue
        model = candidate
    return model


def operator_counts(model) -> dict[str, int]:
    """How many nodes of each of the package's operators the graph has (those it has)."""
    ops = [n.op_type for n in model.graph.node if n.domain == DOMAIN]
    kinds = (OP_TYPE, CONCAT_OP_TYPE, BLOCKS_OP_TYPE, SOFTMAX_OP_TYPE, STEM_OP_TYPE)
    kinds += (DOWNSAMPLE_OP_TYPE, CONV3X3_OP_TYPE)
    return {t: ops.count(t) for t in kinds if t in ops}


def optimise_and_rewrite(source: Path, target: Path, library: Path | None = None) -> int:
    """ORT-optimise ``source`` for this CPU, rewrite its SiLUs, save to ``target``; the count.

    With ``library`` (the built operators) the rewrites of :data:`EXTRA_REWRITES` follow, each
    kept only if the graph then gives the same outputs as with the SiLU rewrite alone. Writes
    nothing when the model has no INT8 SiLU. Run it in a child process (:func:`prepare`
    does): the optimisation builds a whole session.
    """
    import onnx
    import onnxruntime as ort

    with tempfile.TemporaryDirectory() as tmp:
        optimised = Path(tmp) / "optimised.onnx"
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.log_severity_level = 3
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.optimized_model_filepath = str(optimised)
        ort.InferenceSession(str(source), opts, providers=["CPUExecutionProvider"])
        model = onnx.load(str(optimised))
    count = rewrite(model)
    if not count:
        return 0
    if library is not None:
        model = _extra_rewrites(model, library)
    tmp_target = target.with_suffix(".tmp")
    onnx.save(model, str(tmp_target))
    ops = " ".join(f"{k}={v}" for k, v in operator_counts(model).items())
    target.with_suffix(".count").write_text(f"{count} {ops}")
    os.replace(tmp_target, target)
    return count


def prepare(model_path: Path, cache_dir: Path, timeout_s: float = 120.0) -> Prepared:
    """The lookup version of ``model_path`` for this machine, built and cached on first use.

    Raises
    ------
    LookupUnavailableError
        With the reason: no compiler, the build failed, the model has no INT8 SiLU, or the
        rewrite failed (its error included).
    """
    import onnxruntime as ort

    data = Path(model_path).read_bytes()
    if b"DequantizeLinear" not in data:
        raise LookupUnavailableError(f"{Path(model_path).name} is not a quantised (QDQ) model")
    cache_dir = Path(cache_dir) / "silu_lookup"
    library = build_library(cache_dir)
    key = digest(
        data,
        ort.__version__.encode(),
        _cpu_signature(),
        SOURCE.read_bytes(),
        Path(__file__).read_bytes(),  # the rewrite itself
    )
    target = cache_dir / f"{Path(model_path).stem}-{key}.onnx"
    none_marker = target.with_suffix(".none")
    if none_marker.is_file():
        raise LookupUnavailableError(
            f"{Path(model_path).name} has no INT8 SiLU (QLinearSigmoid + QLinearMul)"
        )
    if not target.is_file():
        _LOG.info(
            "rewriting %s's INT8 SiLUs as table lookups for this machine (once; cached in %s)",
            Path(model_path).name,
            cache_dir,
        )
        cmd = [sys.executable, "-m", __name__, str(model_path), str(target), "--library"]
        cmd.append(str(library))
        try:
            run = subprocess.run(
                cmd, capture_output=True, text=True, timeout=timeout_s, check=False
            )
        except subprocess.TimeoutExpired as exc:
            raise LookupUnavailableError(
                f"rewriting the model took over {timeout_s:.0f} s"
            ) from exc
        if run.returncode != 0:
            raise LookupUnavailableError(f"rewriting the model failed: {run.stderr.strip()[-600:]}")
        if not target.is_file():
            none_marker.touch()
            raise LookupUnavailableError(
                f"{Path(model_path).name} has no INT8 SiLU (QLinearSigmoid + QLinearMul)"
            )
    try:  # "<SiLUs> <operator>=<nodes> ..."
        first, *ops = target.with_suffix(".count").read_text().split()
        lookups = int(first)
        operators = {k: int(v) for k, v in (op.split("=") for op in ops)}
    except (OSError, ValueError):
        lookups, operators = -1, {}
    return Prepared(model=target, library=library, lookups=lookups, operators=operators)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="the .onnx model (QDQ INT8)")
    parser.add_argument("target", type=Path, help="where to write the rewritten model")
    parser.add_argument(
        "--library", type=Path, help="the built operator: also rewrite the concatenations"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    count = optimise_and_rewrite(args.source, args.target, args.library)
    _LOG.info("%d SiLU pairs rewritten", count)
    return 0


if __name__ == "__main__":
    sys.exit(main())
