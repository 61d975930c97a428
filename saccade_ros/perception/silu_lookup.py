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
   rows at a time);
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
from dataclasses import dataclass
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
    concats: int = 0
    blocks: int = 0
    softmaxes: int = 0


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
}


def _extra_rewrites(model, library: Path) -> tuple[object, dict[str, int]]:
    """Apply :data:`EXTRA_REWRITES` one by one to ``model`` (already SiLU-rewritten); each one
    that changes an output or fails to run is dropped, with a warning. The result and counts."""
    import onnx

    counts = dict.fromkeys(EXTRA_REWRITES, 0)
    reference = _outputs(model.SerializeToString(), library)
    for name, rewrite_fn in EXTRA_REWRITES.items():
        candidate = onnx.ModelProto()
        candidate.CopyFrom(model)
        count = rewrite_fn(candidate)
        if not count:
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
        model, counts[name] = candidate, count
    return model, counts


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
    counts = dict.fromkeys(EXTRA_REWRITES, 0)
    if library is not None:
        model, counts = _extra_rewrites(model, library)
    tmp_target = target.with_suffix(".tmp")
    onnx.save(model, str(tmp_target))
    target.with_suffix(".count").write_text(" ".join(str(n) for n in (count, *counts.values())))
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
    try:
        lookups, concats, blocks, softmaxes = (
            int(v) for v in target.with_suffix(".count").read_text().split()
        )
    except (OSError, ValueError):
        lookups = concats = blocks = softmaxes = -1
    return Prepared(
        model=target,
        library=library,
        lookups=lookups,
        concats=concats,
        blocks=blocks,
        softmaxes=softmaxes,
    )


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
