"""The INT8 SiLU as one table lookup: the C operator, the graph rewrite, the engine's fallbacks."""

from __future__ import annotations

import logging
import os

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from perception_models import (
    concat_qdq_model,
    end2end_model,
    silu_qdq_model,
    softmax_qdq_model,
)

from saccade_ros.perception import silu_lookup
from saccade_ros.perception.detector import Detector, DetectorConfig
from saccade_ros.perception.engines import EngineConfig, OrtEngine

#: Tests that build the operator; the fallbacks below run on any machine.
needs_cc = pytest.mark.skipif(
    silu_lookup.find_compiler() is None, reason="no C compiler to build the lookup operator"
)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh package cache for this test."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache" / "saccade_ros" / "silu_lookup"


def _every_value_image(hw=(16, 16)) -> np.ndarray:
    """A uint8 image holding each of the 256 values (3 x 16 x 16 = 768 pixels)."""
    return (np.arange(3 * hw[0] * hw[1]) * 7 % 256).astype(np.uint8).reshape(1, 3, *hw)


@needs_cc
@pytest.mark.parametrize("n", [0, 1, 15, 16, 17, 31, 32, 33, 64, 100, 4099])
def test_library_lookup_matches_numpy_at_every_length(cache, n):
    lib = silu_lookup.build_library(cache)
    rng = np.random.default_rng(n)
    table = rng.integers(0, 256, 256, dtype=np.uint8)
    x = rng.integers(0, 256, n, dtype=np.uint8)
    x[: min(n, 2)] = [0, 255][: min(n, 2)]
    for portable in (False, True):
        y, _ = silu_lookup.library_lookup(lib, x, table, portable=portable)
        np.testing.assert_array_equal(y, table[x])


@needs_cc
def test_library_lookup_covers_all_256_entries_with_simd(cache):
    lib = silu_lookup.build_library(cache)
    table = np.arange(256, dtype=np.uint8)[::-1].copy()
    x = np.tile(np.arange(256, dtype=np.uint8), 5)
    y, simd = silu_lookup.library_lookup(lib, x, table)
    np.testing.assert_array_equal(y, table[x])
    if os.uname().machine in ("x86_64", "aarch64"):
        assert simd  # AVX2 (on any x86-64 of the last decade) or NEON


@needs_cc
def test_int8_silus_become_lookups_with_bit_identical_outputs(tmp_path, cache):
    path = silu_qdq_model(tmp_path / "silu.onnx", silus=3)
    fast = OrtEngine(path, EngineConfig(threads=1))
    plain = OrtEngine(path, EngineConfig(threads=1, silu_lookup=False))
    assert (fast.silu_lookups, fast.silu_lookup_note) == (3, "")
    assert plain.silu_lookups == 0
    x = _every_value_image()
    np.testing.assert_array_equal(fast.run(x)[0], plain.run(x)[0])
    # the model file itself is untouched; the rewrite lives in the cache
    assert len(list(cache.glob("silu-*.onnx"))) == 1
    assert fast.input_shape == plain.input_shape and fast.output_names == plain.output_names


@needs_cc
def test_a_sigmoid_with_another_user_is_left_as_it_is(tmp_path, cache):
    path = silu_qdq_model(tmp_path / "tap.onnx", silus=3, tap_first_sigmoid=True)
    fast = OrtEngine(path, EngineConfig(threads=1))
    plain = OrtEngine(path, EngineConfig(threads=1, silu_lookup=False))
    assert fast.silu_lookups == 2
    x = _every_value_image()
    for a, b in zip(fast.run(x), plain.run(x), strict=True):
        np.testing.assert_array_equal(a, b)


@needs_cc
def test_the_second_load_uses_the_cache(tmp_path, cache, monkeypatch):
    path = silu_qdq_model(tmp_path / "silu.onnx", silus=2)
    OrtEngine(path, EngineConfig(threads=1))

    def no_subprocess(*args, **kwargs):
        raise AssertionError("the cached rewrite should have been used")

    monkeypatch.setattr(silu_lookup.subprocess, "run", no_subprocess)
    assert OrtEngine(path, EngineConfig(threads=1)).silu_lookups == 2


@needs_cc
def test_models_without_int8_silu_run_unchanged_with_the_reason(tmp_path, cache):
    fp32 = end2end_model(tmp_path / "fp32.onnx", [[1, 2, 3, 4, 0.5, 0]])
    eng = OrtEngine(fp32, EngineConfig(threads=1))
    assert eng.silu_lookups == 0 and "not a quantised (QDQ) model" in eng.silu_lookup_note
    # QDQ, but no sigmoid: ORT is asked once, then the cache remembers
    qdq = silu_qdq_model(tmp_path / "nosilu.onnx", silus=0)
    for _ in range(2):
        eng = OrtEngine(qdq, EngineConfig(threads=1))
        assert eng.silu_lookups == 0 and "has no INT8 SiLU" in eng.silu_lookup_note
    assert len(list(cache.glob("nosilu-*.none"))) == 1


def test_lower_optimisation_levels_keep_the_model_as_exported(tmp_path, cache):
    path = silu_qdq_model(tmp_path / "silu.onnx", silus=1)
    eng = OrtEngine(path, EngineConfig(threads=1, graph_optimization="basic"))
    assert eng.silu_lookups == 0 and eng.silu_lookup_note == "needs graph_optimization: all"


def test_no_compiler_falls_back_and_says_how_to_fix_it(tmp_path, cache, monkeypatch):
    monkeypatch.setattr(silu_lookup, "find_compiler", lambda: None)
    path = silu_qdq_model(tmp_path / "silu.onnx", silus=2)
    eng = OrtEngine(path, EngineConfig(threads=1))
    assert eng.silu_lookups == 0
    assert "no C compiler" in eng.silu_lookup_note and "silu_lookup: false" in eng.silu_lookup_note
    plain = OrtEngine(path, EngineConfig(threads=1, silu_lookup=False))
    x = _every_value_image()
    np.testing.assert_array_equal(eng.run(x)[0], plain.run(x)[0])


def test_a_failing_build_reports_the_compiler_message(tmp_path, cache, monkeypatch):
    fake = tmp_path / "fakecc"
    fake.write_text("#!/bin/sh\necho 'fakecc: cannot build today' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setattr(silu_lookup, "find_compiler", lambda: str(fake))
    eng = OrtEngine(silu_qdq_model(tmp_path / "silu.onnx"), EngineConfig(threads=1))
    assert eng.silu_lookups == 0
    assert "building the SiLU lookup operator failed" in eng.silu_lookup_note
    assert "cannot build today" in eng.silu_lookup_note


@needs_cc
def test_a_corrupt_cache_entry_is_reported_and_the_model_still_runs(tmp_path, cache, caplog):
    path = silu_qdq_model(tmp_path / "silu.onnx", silus=2)
    assert OrtEngine(path, EngineConfig(threads=1)).silu_lookups == 2
    (entry,) = cache.glob("silu-*.onnx")
    entry.write_bytes(b"not a model")
    with caplog.at_level(logging.WARNING):
        eng = OrtEngine(path, EngineConfig(threads=1))
    assert eng.silu_lookups == 0 and "failed" in eng.silu_lookup_note
    assert "delete" in caplog.text and str(cache) in caplog.text
    plain = OrtEngine(path, EngineConfig(threads=1, silu_lookup=False))
    x = _every_value_image()
    np.testing.assert_array_equal(eng.run(x)[0], plain.run(x)[0])


@needs_cc
def test_a_detector_on_an_int8_model_runs_its_silus_as_lookups(tmp_path, cache):
    # 200x100 image on a 64x64 input: scale 0.32, 16 rows of padding on top.
    rows = [[6.4, 19.2, 32.0, 35.2, 0.9, 0]]
    path = silu_qdq_model(tmp_path / "det.onnx", silus=2, input_hw=(64, 64), rows=rows)
    config = DetectorConfig(backend="onnx", model_path=str(path), engine=EngineConfig(threads=1))
    det = Detector(config)
    assert "silu_lookup=2 SiLUs" in det.describe()
    found, _ = det.detect(np.zeros((100, 200, 3), np.uint8), "rgb8")
    np.testing.assert_allclose(found.xyxy, [[0.1, 0.1, 0.5, 0.6]], atol=1e-5)
    plain = DetectorConfig(
        backend="onnx", model_path=str(path), engine=EngineConfig(threads=1, silu_lookup=False)
    )
    assert "silu_lookup" not in Detector(plain).describe()


@needs_cc
def test_a_library_that_computes_wrong_values_is_never_used(tmp_path, cache, monkeypatch):
    real = silu_lookup.library_lookup

    def off_by_one(lib, x, table, portable=False):
        y, simd = real(lib, x, table, portable)
        return (y + np.uint8(portable is False)), simd  # the SIMD path is wrong

    monkeypatch.setattr(silu_lookup, "library_lookup", off_by_one)
    eng = OrtEngine(silu_qdq_model(tmp_path / "silu.onnx"), EngineConfig(threads=1))
    assert eng.silu_lookups == 0
    assert "wrong results (SIMD path" in eng.silu_lookup_note
    assert not list(cache.glob("lookup_op-*.so"))  # nothing left for the next start to trust


@needs_cc
@pytest.mark.parametrize(
    ("name", "function"),
    [("DownsampleConv", "library_downsample_conv"), ("Conv3x3", "library_conv3x3")],
)
def test_a_library_whose_3x3_operator_is_wrong_is_never_used(
    tmp_path, cache, monkeypatch, name, function
):
    real = getattr(silu_lookup, function)
    simd_here = silu_lookup.blocks_conv_simd(silu_lookup.build_library(tmp_path / "other"))

    def wrong_simd(lib, *args, portable=False):
        y, simd = real(lib, *args, portable=portable)
        return (y ^ np.uint8(simd)), simd  # the SIMD path (where there is one) is wrong

    monkeypatch.setattr(silu_lookup, function, wrong_simd)
    eng = OrtEngine(silu_qdq_model(tmp_path / "silu.onnx"), EngineConfig(threads=1))
    if not simd_here:
        assert eng.silu_lookups > 0  # no SIMD rows on this CPU: nothing to get wrong
        return
    assert eng.silu_lookups == 0
    assert f"{name} operator built here gives wrong results" in eng.silu_lookup_note


def _random_image(hw, seed=0) -> np.ndarray:
    """A uint8 image with every grey level at least once (for hw of 16 x 16 and more)."""
    x = np.random.default_rng(seed).integers(0, 256, (1, 3, *hw), dtype=np.uint8)
    x.reshape(-1)[:256] = np.arange(256)
    return x


@needs_cc
@pytest.mark.parametrize(
    ("axis", "hw"),
    [(1, (16, 16)), (1, (40, 40)), (2, (30, 16)), (3, (100, 16)), (-1, (8, 40))],
    ids=["channels", "channels-long-blocks", "rows", "columns-many-rows", "last-axis"],
)
def test_int8_concats_run_as_lookup_concats_with_bit_identical_outputs(tmp_path, cache, axis, hw):
    path = concat_qdq_model(tmp_path / "cat.onnx", input_hw=hw, axis=axis)
    fast = OrtEngine(path, EngineConfig(threads=1))
    plain = OrtEngine(path, EngineConfig(threads=1, silu_lookup=False))
    assert fast.custom_ops == {"Lookup": 1, "LookupConcat": 1}
    assert plain.custom_ops == {}
    for seed in range(3):
        x = _random_image(hw, seed)
        (a,), (b,) = fast.run(x), plain.run(x)
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)


@needs_cc
def test_a_concat_rewrite_that_would_change_the_outputs_is_not_kept(tmp_path, cache, monkeypatch):
    path = concat_qdq_model(tmp_path / "cat.onnx")
    real = silu_lookup.concat_tables

    def one_value_off(model, concats):
        tables = real(model, concats)
        for part in tables:
            for table in part:
                if table is not None:
                    table[:] = table + np.uint8(1)  # every requantised value one level off
        return tables

    monkeypatch.setattr(silu_lookup, "concat_tables", one_value_off)
    target = tmp_path / "rewritten.onnx"
    library = silu_lookup.build_library(cache)
    assert silu_lookup.optimise_and_rewrite(path, target, library) == 1
    assert target.with_suffix(".count").read_text() == "1 Lookup=1"
    ops = {node.op_type for node in onnx.load(str(target)).graph.node}
    assert "Lookup" in ops and "LookupConcat" not in ops and "QLinearConcat" in ops


def _run_one_node(node, feeds, inits=(), lib=None):
    """``node`` alone in a graph over the uint8 ``feeds``, run in a real ORT session (with the
    package's operators when ``lib`` is given); its output."""
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [node],
        "one_node",
        [
            helper.make_tensor_value_info(k, TensorProto.UINT8, list(v.shape))
            for k, v in feeds.items()
        ],
        [helper.make_tensor_value_info(node.output[0], TensorProto.UINT8, None)],
        list(inits),
    )
    domains = [("", 18), ("com.microsoft", 1), (silu_lookup.DOMAIN, 1)]
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid(d, v) for d, v in domains])
    model.ir_version = 9
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    if lib is not None:
        opts.register_custom_ops_library(str(lib))
    session = ort.InferenceSession(
        model.SerializeToString(), opts, providers=["CPUExecutionProvider"]
    )
    return session.run(None, feeds)[0]


def _lookup_concat(lib, parts, axis):
    """Run one LookupConcat over ``parts`` ((x, table or None), ...) in a real ORT session."""
    from onnx import helper, numpy_helper

    inputs, inits, feeds = [], [], {}
    for k, (x, table) in enumerate(parts):
        feeds[f"x{k}"] = x
        table = np.zeros(0, np.uint8) if table is None else table
        inits.append(numpy_helper.from_array(table, f"t{k}"))
        inputs += [f"x{k}", f"t{k}"]
    node = helper.make_node("LookupConcat", inputs, ["y"], domain=silu_lookup.DOMAIN, axis=axis)
    return _run_one_node(node, feeds, inits, lib)


@needs_cc
@pytest.mark.parametrize(
    ("shapes", "axis"),
    [
        ([(1, 40, 40, 16), (1, 40, 40, 16), (1, 40, 40, 32)], 3),  # NHWC channels, 1600 rows
        ([(1, 20, 20, 48), (1, 20, 20, 5)], -1),  # widths that are not multiples of 16
        ([(2, 3, 4), (2, 1, 4), (2, 6, 4)], 1),  # a middle axis
        ([(1, 3000), (1, 2500)], 1),  # blocks longer than the tile: straight into the output
        ([(3, 0, 2), (3, 4, 2)], 1),  # an empty part
    ],
)
def test_the_lookup_concat_operator_matches_numpy(cache, shapes, axis):
    lib = silu_lookup.build_library(cache)
    rng = np.random.default_rng(len(shapes))
    parts = []
    for k, shape in enumerate(shapes):
        table = None if k == 1 else rng.integers(0, 256, 256, dtype=np.uint8)
        parts.append((rng.integers(0, 256, shape, dtype=np.uint8), table))
    want = np.concatenate([x if t is None else t[x] for x, t in parts], axis=axis)
    np.testing.assert_array_equal(_lookup_concat(lib, parts, axis), want)


@needs_cc
def test_the_lookup_concat_operator_rejects_what_it_cannot_concatenate(cache):
    lib = silu_lookup.build_library(cache)
    x = np.zeros((1, 4, 4, 8), np.uint8)
    with pytest.raises(Exception, match="256 uint8 values, or none"):
        _lookup_concat(lib, [(x, np.zeros(100, np.uint8)), (x, None)], 3)
    with pytest.raises(Exception, match="differ in a dimension other than the axis"):
        _lookup_concat(lib, [(x, None), (np.zeros((1, 4, 5, 8), np.uint8), None)], 3)
    with pytest.raises(Exception, match="axis out of range"):
        _lookup_concat(lib, [(x, None), (x, None)], 4)


def _blocks_nhwc(lib, x, blocksize):
    """Run one BlocksNHWC on ``x`` in a real ORT session."""
    from onnx import helper

    node = helper.make_node(
        "BlocksNHWC", ["x"], ["y"], domain=silu_lookup.DOMAIN, blocksize=blocksize
    )
    return _run_one_node(node, {"x": x}, lib=lib)


@needs_cc
@pytest.mark.parametrize(
    ("shape", "blocksize"),
    [((1, 3, 8, 12), 2), ((2, 3, 6, 4), 2), ((1, 2, 6, 9), 3), ((1, 4, 5, 5), 1)],
)
def test_the_blocks_operator_is_space_to_depth_then_channels_last(cache, shape, blocksize):
    lib = silu_lookup.build_library(cache)
    x = np.random.default_rng(blocksize).integers(0, 256, shape, dtype=np.uint8)
    n, c, h, w = shape
    b = blocksize
    # ONNX SpaceToDepth: channel (dy * b + dx) * C + c of block (i, j); then NCHW -> NHWC
    want = x.reshape(n, c, h // b, b, w // b, b).transpose(0, 2, 4, 3, 5, 1)
    np.testing.assert_array_equal(_blocks_nhwc(lib, x, b), want.reshape(n, h // b, w // b, -1))


@needs_cc
def test_the_blocks_operator_rejects_sides_that_are_not_whole_blocks(cache):
    lib = silu_lookup.build_library(cache)
    with pytest.raises(Exception, match="multiples of the blocksize"):
        _blocks_nhwc(lib, np.zeros((1, 3, 7, 8), np.uint8), 2)


def _stem_reference(x, w, bias, scale, zp, table, saturate):
    """numpy: BlocksNHWC, the 2x2 NHWC convolution (pads top/left 1) with its products paired
    as ORT pairs them (kernel tap, then the 4C block channels in order; with ``saturate`` each
    pair's sum clipped to int16), the float requantisation and the table."""
    n, c, h, wd = x.shape
    m = w.shape[0]
    blocks = x.reshape(n, c, h // 2, 2, wd // 2, 2).transpose(0, 2, 4, 3, 5, 1)
    blocks = blocks.reshape(n, h // 2, wd // 2, 4 * c).astype(np.int32)
    padded = np.zeros((n, h // 2 + 1, wd // 2 + 1, 4 * c), np.int32)
    padded[:, 1:, 1:] = blocks
    taps = [padded[:, kh : kh + h // 2, kw : kw + wd // 2] for kh in (0, 1) for kw in (0, 1)]
    patch = np.concatenate(taps, axis=-1)  # (n, oh, ow, 16C): tap-major, as ORT sums
    wk = w.astype(np.int32).transpose(0, 2, 3, 1).reshape(m, 16 * c)
    return _paired_requantised(patch, wk, bias, scale, zp, table, saturate)


def _paired_requantised(patch, wk, bias, scale, zp, table, saturate):
    """numpy, ORT's arithmetic from the taps on: each output's products with ``patch`` paired in
    order (with ``saturate`` each pair's sum clipped to int16), summed with ``bias``, the float
    requantisation and the table."""
    products = patch[..., None, :] * wk  # (n, oh, ow, m, taps)
    pairs = products[..., 0::2] + products[..., 1::2]
    if saturate:
        pairs = np.clip(pairs, -32768, 32767)
    acc = pairs.sum(-1) + bias
    v = np.clip(acc.astype(np.float32) * scale, np.float32(-int(zp)), np.float32(255 - int(zp)))
    return table[(np.rint(v).astype(np.int32) + int(zp)).astype(np.uint8)]


def _row_conv(lib, op_type, x, w, bias, scale, zp, table, saturate, x_zp=None):
    """One of the row-kernel operators on ``x`` in a real ORT session (with ``x_zp``, the
    input's zero point, as its seventh input)."""
    from onnx import helper, numpy_helper

    inits = [
        numpy_helper.from_array(w.astype(np.int8), "w"),
        numpy_helper.from_array(bias.astype(np.int32), "b"),
        numpy_helper.from_array(scale.astype(np.float32), "s"),
        numpy_helper.from_array(np.array(zp, np.uint8), "z"),
        numpy_helper.from_array(table, "t"),
    ]
    names = ["x", "w", "b", "s", "z", "t"]
    if x_zp is not None:
        inits.append(numpy_helper.from_array(np.array(x_zp, np.uint8), "xz"))
        names.append("xz")
    node = helper.make_node(
        op_type, names, ["y"], domain=silu_lookup.DOMAIN, saturate=int(saturate)
    )
    return _run_one_node(node, {"x": x}, inits, lib)


def _blocks_conv(lib, x, w, bias, scale, zp, table, saturate):
    """One BlocksConv on ``x`` in a real ORT session."""
    return _row_conv(lib, "BlocksConv", x, w, bias, scale, zp, table, saturate)


def _qconv_chain(shape, first, conv_input, w, bias, scales, x_zp, zp, table, extra_user, **conv):
    """``first`` nodes, then a com.microsoft NHWC QLinearConv (attributes ``conv``) of
    ``conv_input`` and the Lookup after it, on a uint8 input ``x`` of ``shape``: ORT's own chains
    as the rewrites find them (with ``extra_user`` the convolution's output is a graph output
    too)."""
    from onnx import TensorProto, helper, numpy_helper

    x_scale, w_scale, y_scale = scales
    m = w.shape[0]
    inits = [
        numpy_helper.from_array(np.array(x_scale, np.float32), "xs"),
        numpy_helper.from_array(np.array(x_zp, np.uint8), "xz"),
        numpy_helper.from_array(w.astype(np.int8), "w"),
        numpy_helper.from_array(w_scale.astype(np.float32), "ws"),
        numpy_helper.from_array(np.zeros(m, np.int8), "wz"),
        numpy_helper.from_array(np.array(y_scale, np.float32), "ys"),
        numpy_helper.from_array(np.array(zp, np.uint8), "yz"),
        numpy_helper.from_array(bias.astype(np.int32), "b"),
        numpy_helper.from_array(table, "t"),
    ]
    nodes = [
        *first,
        helper.make_node(
            "QLinearConv",
            [conv_input, "xs", "xz", "w", "ws", "wz", "ys", "yz", "b"],
            ["conv"],
            domain="com.microsoft",
            channels_last=1,
            **conv,
        ),
        helper.make_node("Lookup", ["conv", "t"], ["y"], domain=silu_lookup.DOMAIN),
    ]
    outputs = ["y", "conv"] if extra_user else ["y"]
    graph = helper.make_graph(
        nodes,
        "chain",
        [helper.make_tensor_value_info("x", TensorProto.UINT8, list(shape))],
        [helper.make_tensor_value_info(o, TensorProto.UINT8, None) for o in outputs],
        inits,
    )
    domains = [("", 18), ("com.microsoft", 1), (silu_lookup.DOMAIN, 1)]
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid(d, v) for d, v in domains])
    model.ir_version = 9
    return model


def _stem_model(shape, w, bias, scales, zp, table, extra_user=False):
    """ORT's own stem chain: BlocksNHWC -> NHWC QLinearConv (2x2, pads top/left) -> Lookup."""
    from onnx import helper

    blocks = helper.make_node(
        "BlocksNHWC", ["x"], ["blocks"], domain=silu_lookup.DOMAIN, blocksize=2
    )
    return _qconv_chain(
        shape, [blocks], "blocks", w, bias, scales, 0, zp, table, extra_user,
        kernel_shape=[2, 2], pads=[1, 1, 0, 0], strides=[1, 1],
    )  # fmt: skip


def _run_model(lib, model, x):
    """``model``'s first output on ``x`` in a real ORT session with the package's operators."""
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    opts.intra_op_num_threads = 1
    opts.register_custom_ops_library(str(lib))
    session = ort.InferenceSession(
        model.SerializeToString(), opts, providers=["CPUExecutionProvider"]
    )
    return session.run(None, {"x": x})[0]


def _ort_stem(lib, x, w, bias, scales, zp, table):
    """ORT's own chain on ``x``."""
    return _run_model(lib, _stem_model(x.shape, w, bias, scales, zp, table), x)


def _stem_case(shape, m, seed, zero_taps=False):
    """A random image, full-range int8 weights (their pair sums overflow int16 often), bias,
    scales as ORT computes them, a zero point and a table."""
    rng = np.random.default_rng(seed)
    c = shape[1]
    x = rng.integers(0, 256, shape, dtype=np.uint8)
    w = rng.integers(-127, 128, (m, 4 * c, 2, 2)).astype(np.int8)
    if zero_taps:  # a 3x3 stride-2 kernel as 2x2 blocks: its first block row and column are 0
        w.reshape(m, 2, 2, c, 2, 2)[:, 0, :, :, 0, :] = 0
        w.reshape(m, 2, 2, c, 2, 2)[:, :, 0, :, :, 0] = 0
    bias = rng.integers(-60000, 60000, m).astype(np.int32)
    x_scale, w_scale, y_scale = np.float32(1 / 255), rng.uniform(0.001, 0.01, m), np.float32(0.08)
    scale = (x_scale * w_scale.astype(np.float32)) / y_scale
    zp = int(rng.integers(0, 256))
    table = rng.integers(0, 256, 256, dtype=np.uint8)
    return x, w, bias, (x_scale, w_scale.astype(np.float32), y_scale), scale, zp, table


@needs_cc
@pytest.mark.parametrize(
    ("shape", "m", "zero_taps"),
    [
        ((1, 3, 32, 48), 16, True),  # the YOLO stem's form, whole groups of 8 pixels
        ((1, 3, 20, 26), 8, False),  # 13 pixels a row: a group of 8 and 5 left over
        ((2, 3, 16, 16), 24, True),  # two images, three blocks of 8 channels
        ((1, 1, 8, 10), 8, False),  # one channel: the portable interleave
        ((1, 4, 6, 34), 16, False),  # four channels, 17 pixels a row
    ],
)
def test_the_blocks_conv_operator_gives_ort_stem_bytes(cache, shape, m, zero_taps):
    from saccade_ros.perception.engines import cpu_flags, int8_pair_sums_saturate

    lib = silu_lookup.build_library(cache)
    x, w, bias, scales, scale, zp, table = _stem_case(shape, m, sum(shape) + m, zero_taps)
    want = {s: _stem_reference(x, w, bias, scale, zp, table, s) for s in (True, False)}
    assert not np.array_equal(want[True], want[False])  # the case does saturate
    # the reference is ORT's arithmetic on this CPU ...
    ort_sums_saturate = int8_pair_sums_saturate(*cpu_flags())
    np.testing.assert_array_equal(
        _ort_stem(lib, x, w, bias, scales, zp, table), want[ort_sums_saturate]
    )
    # ... and the operator gives it with either arithmetic, both paths
    for saturate in (True, False):
        got = _blocks_conv(lib, x, w, bias, scale, zp, table, saturate)
        np.testing.assert_array_equal(got, want[saturate])
        for portable in (False, True):
            y, _ = silu_lookup.library_blocks_conv(
                lib, x, w, bias, scale, zp, table, saturate, portable
            )
            np.testing.assert_array_equal(y, want[saturate])


@needs_cc
def test_the_blocks_conv_operator_gives_ort_stem_bytes_on_repeated_rows(cache):
    """A letterboxed frame's padding bands repeat row pairs, which the operator copies instead
    of computing: the bytes must stay ORT's, also where only some planes repeat, where a pair
    repeats once (the next output row reads a different pair) and at the image's edges."""
    from saccade_ros.perception.engines import cpu_flags, int8_pair_sums_saturate

    lib = silu_lookup.build_library(cache)
    x, w, bias, scales, scale, zp, table = _stem_case((1, 3, 48, 40), 16, 7, zero_taps=True)
    x[:, :, :12] = 114  # top band: output rows 2-5 repeat row 1
    x[:, :, 40:] = 114  # bottom band, down to the last row
    x[:, :2, 20:22] = x[:, :2, 22:24] = x[:, :2, 18:20]  # two planes of three repeat
    x[:, :, 28:30] = x[:, :, 26:28]  # one repeat of a pair: row 14 differs from row 13
    x[:, :, 30:32] = x[:, :, 32:34]  # pairs 15 and 16 equal, row 16 reads pairs 15, 16
    x[:, :, 36] = x[:, :, 38] = x[:, :, 34]  # pairs 17-19 share their first rows only
    sat = int8_pair_sums_saturate(*cpu_flags())
    want = _stem_reference(x, w, bias, scale, zp, table, sat)
    assert len(np.unique(want[0, 2:6].reshape(4, -1), axis=0)) == 1  # the band's rows repeat
    np.testing.assert_array_equal(_ort_stem(lib, x, w, bias, scales, zp, table), want)
    np.testing.assert_array_equal(_blocks_conv(lib, x, w, bias, scale, zp, table, sat), want)
    for saturate in (True, False):
        want = _stem_reference(x, w, bias, scale, zp, table, saturate)
        for portable in (False, True):
            y, _ = silu_lookup.library_blocks_conv(
                lib, x, w, bias, scale, zp, table, saturate, portable
            )
            np.testing.assert_array_equal(y, want)


@needs_cc
def test_the_blocks_conv_simd_path_runs_on_avx2(cache):
    lib = silu_lookup.build_library(cache)
    x, w, bias, _, scale, zp, table = _stem_case((1, 3, 8, 16), 16, 1)
    _, simd = silu_lookup.library_blocks_conv(lib, x, w, bias, scale, zp, table, True, False)
    assert simd == silu_lookup.blocks_conv_simd(lib)
    if os.uname().machine == "x86_64":
        assert simd  # AVX2, on any x86-64 of the last decade
    _, simd = silu_lookup.library_blocks_conv(lib, x, w, bias, scale, zp, table, False, False)
    assert not simd  # exact sums: plain C


@needs_cc
def test_the_blocks_conv_operator_rejects_weights_of_another_shape(cache):
    lib = silu_lookup.build_library(cache)
    x, w, bias, _, scale, zp, table = _stem_case((1, 3, 8, 8), 8, 2)
    with pytest.raises(Exception, match="M x 4C x 2 x 2"):
        _blocks_conv(lib, x, w[:, :8], bias, scale, zp, table, True)
    with pytest.raises(Exception, match="T 256"):
        _blocks_conv(lib, x, w, bias, scale, zp, table[:100], True)
    with pytest.raises(Exception, match="H, W even"):
        _blocks_conv(lib, x[:, :, :7], w, bias, scale, zp, table, True)


@needs_cc
def test_the_stem_chain_becomes_one_blocks_conv_only_where_ort_saturates(cache, monkeypatch):
    from saccade_ros.perception import engines

    lib = silu_lookup.build_library(cache)
    x, w, bias, scales, _, zp, table = _stem_case((1, 3, 16, 32), 16, 3, zero_taps=True)
    model = _stem_model(x.shape, w, bias, scales, zp, table)
    fused = onnx.ModelProto()
    fused.CopyFrom(model)
    saturates_here = engines.int8_pair_sums_saturate(*engines.cpu_flags())  # before the patch
    monkeypatch.setattr(engines, "int8_pair_sums_saturate", lambda machine, flags: True)
    assert silu_lookup.rewrite_stems(fused) == 1
    assert [n.op_type for n in fused.graph.node] == ["BlocksConv"]
    assert {i.name for i in fused.graph.initializer} >= {"w", "yz", "t"}
    assert "ws" not in {i.name for i in fused.graph.initializer}  # only read by the old conv
    if saturates_here:  # ORT itself pairs them so: the fused graph must match it
        np.testing.assert_array_equal(_run_model(lib, fused, x), _run_model(lib, model, x))
    # the convolution's output read elsewhere too: left alone
    shared = _stem_model(x.shape, w, bias, scales, zp, table, extra_user=True)
    assert silu_lookup.rewrite_stems(shared) == 0
    # where ORT's sums do not saturate (VNNI, ARM) the rewrite is not tried
    monkeypatch.setattr(engines, "int8_pair_sums_saturate", lambda machine, flags: False)
    assert silu_lookup.rewrite_stems(model) == 0


#: The 3x3 operators by stride: DownsampleConv (YOLO's downsampling) and Conv3x3 (bottlenecks).
_OPS_3X3 = {2: "DownsampleConv", 1: "Conv3x3"}


def _conv3x3_reference(x, w, bias, scale, x_zp, zp, table, saturate, stride):
    """numpy: ORT's 3x3 NHWC QLinearConv of ``stride`` (one pixel of padding, of the input's
    zero point) on the raw uint8 bytes with the products paired as ORT pairs them (tap by tap,
    each tap's C channels in order; with ``saturate`` each pair's sum clipped to int16), less
    the zero point's products, then the float requantisation and the table."""
    n, h, wd, c = x.shape
    m = w.shape[0]
    padded = np.full((n, h + 2, wd + 2, c), x_zp, np.int32)
    padded[:, 1:-1, 1:-1] = x
    st = stride
    taps = [padded[:, r : r + h : st, s : s + wd : st] for r in range(3) for s in range(3)]
    patch = np.concatenate(taps, axis=-1)  # (n, oh, ow, 9C): tap-major, as ORT sums
    wk = w.astype(np.int32).transpose(0, 2, 3, 1).reshape(m, 9 * c)
    zero_point_products = int(x_zp) * wk.sum(-1)
    return _paired_requantised(patch, wk, bias - zero_point_products, scale, zp, table, saturate)


def _conv3x3_model(shape, w, bias, scales, x_zp, zp, table, stride, extra_user=False):
    """ORT's own chain: NHWC QLinearConv (3x3 of ``stride``, pads 1) -> Lookup."""
    return _qconv_chain(
        shape, [], "x", w, bias, scales, x_zp, zp, table, extra_user,
        kernel_shape=[3, 3], pads=[1, 1, 1, 1], strides=[stride, stride],
    )  # fmt: skip


def _conv3x3_op(lib, x, w, bias, scale, x_zp, zp, table, saturate, stride):
    """One DownsampleConv (``stride`` 2) or Conv3x3 (1) on ``x`` in a real ORT session."""
    return _row_conv(lib, _OPS_3X3[stride], x, w, bias, scale, zp, table, saturate, x_zp)


def _conv3x3_library(lib, x, w, bias, scale, x_zp, zp, table, saturate, portable, stride):
    fn = silu_lookup.library_downsample_conv if stride == 2 else silu_lookup.library_conv3x3
    return fn(lib, x, w, bias, scale, zp, table, x_zp, saturate, portable)


def _conv3x3_case(shape, m, seed):
    """A random NHWC activation, full-range int8 3x3 weights (pair sums overflow int16 often),
    bias, scales as ORT computes them, the input's and output's zero points and a table."""
    rng = np.random.default_rng(seed)
    c = shape[3]
    x = rng.integers(0, 256, shape, dtype=np.uint8)
    w = rng.integers(-127, 128, (m, c, 3, 3)).astype(np.int8)
    bias = rng.integers(-60000, 60000, m).astype(np.int32)
    x_scale, w_scale, y_scale = np.float32(0.04), rng.uniform(0.001, 0.01, m), np.float32(0.5)
    scale = (x_scale * w_scale.astype(np.float32)) / y_scale
    x_zp, zp = int(rng.integers(1, 256)), int(rng.integers(0, 256))
    table = rng.integers(0, 256, 256, dtype=np.uint8)
    scales = (x_scale, w_scale.astype(np.float32), y_scale)
    return x, w, bias, scales, scale, x_zp, zp, table


def _check_conv3x3(lib, stride, x, w, bias, scales, scale, x_zp, zp, table):
    """ORT's chain, the operator in a session and the library's two paths against numpy."""
    from saccade_ros.perception.engines import cpu_flags, int8_pair_sums_saturate

    want = {
        s: _conv3x3_reference(x, w, bias, scale, x_zp, zp, table, s, stride) for s in (True, False)
    }
    ort_sums_saturate = int8_pair_sums_saturate(*cpu_flags())
    model = _conv3x3_model(x.shape, w, bias, scales, x_zp, zp, table, stride)
    np.testing.assert_array_equal(_run_model(lib, model, x), want[ort_sums_saturate])
    for saturate in (True, False):
        got = _conv3x3_op(lib, x, w, bias, scale, x_zp, zp, table, saturate, stride)
        np.testing.assert_array_equal(got, want[saturate])
        for portable in (False, True):
            y, _ = _conv3x3_library(
                lib, x, w, bias, scale, x_zp, zp, table, saturate, portable, stride
            )
            np.testing.assert_array_equal(y, want[saturate])
    return want


@needs_cc
@pytest.mark.parametrize(
    ("stride", "shape", "m"),
    [
        (2, (1, 20, 24, 16), 32),  # YOLOv10n's first downsampling: 16 -> 32 channels
        (2, (1, 6, 26, 16), 24),  # 13 pixels a row (groups of 3 and 1), three blocks of 8
        (2, (2, 8, 8, 4), 8),  # two images, one block of 8 channels (groups of 8 pixels)
        (2, (1, 4, 34, 2), 16),  # two channels: one pair per tap
        (1, (1, 12, 20, 16), 16),  # YOLOv10n's first bottleneck: 16 -> 16 channels
        (1, (1, 7, 13, 8), 24),  # odd sides, 13 pixels a row, three blocks of 8
        (1, (2, 5, 6, 4), 8),  # two images, one block, 4 channels: 3 steps a row
        (1, (1, 5, 9, 2), 16),  # two channels: 6 bytes a row, plain C
    ],
)
def test_the_3x3_operators_give_ort_bytes(cache, stride, shape, m):
    lib = silu_lookup.build_library(cache)
    case = _conv3x3_case(shape, m, sum(shape) + m + stride)
    want = _check_conv3x3(lib, stride, *case)
    assert not np.array_equal(want[True], want[False])  # the case does saturate


@needs_cc
def test_the_downsample_conv_operator_gives_ort_bytes_on_repeated_rows(cache):
    """Below the stem a letterbox's padding bands are still rows repeated whole (each row its
    own pixels: the edge columns differ), which the operator copies instead of computing."""
    lib = silu_lookup.build_library(cache)
    x, w, bias, scales, scale, x_zp, zp, table = _conv3x3_case((1, 40, 20, 16), 32, 9)
    x[:, :12] = x[:, 11:12]  # top band: output rows 2-5 repeat row 1
    x[:, 32:] = x[:, 32:33]  # bottom band, down to the last row
    x[:, 20:26] = np.concatenate([x[:, 18:20]] * 3, axis=1)  # pairs 9-12 equal ...
    x[:, 23, 7, 3] ^= 1  # ... but for one byte in the second row of pair 11
    want = _check_conv3x3(lib, 2, x, w, bias, scales, scale, x_zp, zp, table)
    for sat in (True, False):
        assert len(np.unique(want[sat][0, 2:6].reshape(4, -1), axis=0)) == 1  # the band repeats


@needs_cc
def test_the_conv3x3_operator_gives_ort_bytes_on_repeated_rows(cache):
    """Output row i reads input rows i - 1 to i + 1: copied only where all four of rows i - 2
    to i + 1 are equal, not where three are."""
    lib = silu_lookup.build_library(cache)
    x, w, bias, scales, scale, x_zp, zp, table = _conv3x3_case((1, 30, 12, 16), 16, 11)
    x[:, :8] = x[:, 7:8]  # top band: rows 2-6 repeat row 1 (row 0 reads the padding)
    x[:, 24:] = x[:, 24:25]  # bottom band, down to the last row (which reads the padding)
    x[:, 12:15] = x[:, 11:12]  # rows 11-14 equal: row 13 repeats row 12, row 12 does not 11
    x[:, 17:20] = x[:, 16:17]  # rows 16-19 equal ...
    x[:, 18, 5, 9] ^= 1  # ... but for one byte of row 18: rows 17-19 are computed
    want = _check_conv3x3(lib, 1, x, w, bias, scales, scale, x_zp, zp, table)
    for sat in (True, False):
        assert len(np.unique(want[sat][0, 2:7].reshape(5, -1), axis=0)) == 1  # the band repeats
        assert len(np.unique(want[sat][0, 25:29].reshape(4, -1), axis=0)) == 1
        assert not np.array_equal(want[sat][0, 29], want[sat][0, 28])  # the last row differs


@needs_cc
@pytest.mark.parametrize("stride", [2, 1])
def test_the_3x3_operators_reject_tensors_of_another_shape(cache, stride):
    lib = silu_lookup.build_library(cache)
    x, w, bias, _, scale, x_zp, zp, table = _conv3x3_case((1, 8, 8, 4), 8, 2)
    with pytest.raises(Exception, match="M x C x 3 x 3"):
        _conv3x3_op(lib, x, w[:, :2], bias, scale, x_zp, zp, table, True, stride)
    with pytest.raises(Exception, match="T 256"):
        _conv3x3_op(lib, x, w, bias, scale, x_zp, zp, table[:100], True, stride)
    if stride == 2:
        with pytest.raises(Exception, match="H, W even, C even"):
            _conv3x3_op(lib, x[:, :7], w, bias, scale, x_zp, zp, table, True, stride)
    else:
        with pytest.raises(Exception, match=r"\(C even\)"):
            _conv3x3_op(lib, x[..., :3], w[:, :3], bias, scale, x_zp, zp, table, True, stride)


@needs_cc
@pytest.mark.parametrize("stride", [2, 1])
def test_a_3x3_chain_becomes_one_operator_only_where_it_pays(cache, monkeypatch, stride):
    from saccade_ros.perception import engines

    rewrite = {2: silu_lookup.rewrite_downsamples, 1: silu_lookup.rewrite_convs3x3}[stride]
    other = {1: silu_lookup.rewrite_downsamples, 2: silu_lookup.rewrite_convs3x3}[stride]
    lib = silu_lookup.build_library(cache)
    x, w, bias, scales, _, x_zp, zp, table = _conv3x3_case((1, 16, 32, 16), 32, 3)
    model = _conv3x3_model(x.shape, w, bias, scales, x_zp, zp, table, stride)
    fused = onnx.ModelProto()
    fused.CopyFrom(model)
    saturates_here = engines.int8_pair_sums_saturate(*engines.cpu_flags())  # before the patch
    monkeypatch.setattr(engines, "int8_pair_sums_saturate", lambda machine, flags: True)
    assert other(fused) == 0  # the other stride's rewrite leaves it alone
    assert rewrite(fused) == 1
    assert [n.op_type for n in fused.graph.node] == [_OPS_3X3[stride]]
    assert list(fused.graph.node[0].input)[-1] == "xz"  # the padding byte: the input zero point
    if saturates_here:  # ORT itself pairs them so: the fused graph must match it
        np.testing.assert_array_equal(_run_model(lib, fused, x), _run_model(lib, model, x))
    # the convolution's output read elsewhere too: left alone
    shared = _conv3x3_model(x.shape, w, bias, scales, x_zp, zp, table, stride, extra_user=True)
    assert rewrite(shared) == 0
    # more input channels than it is faster on: left to ORT
    x, w, bias, scales, _, x_zp, zp, table = _conv3x3_case((1, 8, 8, 32), 32, 4)
    assert rewrite(_conv3x3_model(x.shape, w, bias, scales, x_zp, zp, table, stride)) == 0
    # where ORT's sums do not saturate (VNNI, ARM) the rewrite is not tried
    monkeypatch.setattr(engines, "int8_pair_sums_saturate", lambda machine, flags: False)
    assert rewrite(model) == 0


def _ort_qlinear_softmax(x, x_scale, y_scale, y_zp):
    """ORT's own com.microsoft.QLinearSoftmax (opset 13, last axis) on ``x``."""
    from onnx import helper, numpy_helper

    inits = [
        numpy_helper.from_array(np.array(x_scale, np.float32), "xs"),
        numpy_helper.from_array(np.array(0, np.uint8), "xz"),
        numpy_helper.from_array(np.array(y_scale, np.float32), "ys"),
        numpy_helper.from_array(np.array(y_zp, np.uint8), "yz"),
    ]
    node = helper.make_node(
        "QLinearSoftmax",
        ["x", "xs", "xz", "ys", "yz"],
        ["y"],
        domain="com.microsoft",
        opset=13,
        axis=-1,
    )
    return _run_one_node(node, {"x": x}, inits)


def _library_softmax(lib, x, x_scale, y_scale, y_zp, portable):
    import ctypes

    fn = ctypes.CDLL(str(lib)).saccade_softmax
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t]
    fn.argtypes += [ctypes.c_float, ctypes.c_float, ctypes.c_uint8, ctypes.c_int]
    x = np.ascontiguousarray(x)
    y = np.full_like(x, 0xA5)
    d = x.shape[-1]
    fn(x.ctypes.data, y.ctypes.data, x.size // d, d, x_scale, y_scale, y_zp, int(portable))
    return y


@needs_cc
@pytest.mark.parametrize(
    ("shape", "x_scale", "y_scale", "y_zp"),
    [
        ((1, 2, 400, 400), 0.05, 1 / 256, 0),  # YOLOv10n's attention: 800 rows of 400
        ((3, 17), 0.31, 1 / 255, 3),  # fewer rows than the eight summed side by side
        ((13, 9, 33), 0.004, 0.0039, 0),  # a remainder of rows, odd widths, a tiny scale
        ((8, 1), 0.2, 1 / 256, 0),  # one element per row: always the largest
    ],
)
def test_the_lookup_softmax_gives_ort_qlinear_softmax_bytes(cache, shape, x_scale, y_scale, y_zp):
    lib = silu_lookup.build_library(cache)
    rng = np.random.default_rng(shape[-1])
    for x in (
        rng.integers(0, 256, shape, dtype=np.uint8),
        rng.normal(200, 25, shape).clip(0, 255).astype(np.uint8),  # logits bunched up high
        np.full(shape, 7, np.uint8),  # ties everywhere
    ):
        want = _ort_qlinear_softmax(x, x_scale, y_scale, y_zp)
        for portable in (False, True):
            got = _library_softmax(lib, x, x_scale, y_scale, y_zp, portable)
            np.testing.assert_array_equal(got, want)


@needs_cc
def test_the_lookup_softmax_matches_ort_over_many_scales_and_widths(cache):
    lib = silu_lookup.build_library(cache)
    rng = np.random.default_rng(7)
    for _ in range(200):
        d = int(rng.integers(1, 80))
        x_scale, y_scale = float(rng.uniform(0.002, 0.5)), float(1 / rng.integers(60, 300))
        y_zp = int(rng.integers(0, 4))
        x = rng.integers(0, 256, (int(rng.integers(1, 20)), d), dtype=np.uint8)
        want = _ort_qlinear_softmax(x, x_scale, y_scale, y_zp)
        for portable in (False, True):
            got = _library_softmax(lib, x, x_scale, y_scale, y_zp, portable)
            assert np.array_equal(got, want), (d, x_scale, y_scale, y_zp, portable)


@needs_cc
def test_an_int8_softmax_runs_as_a_lookup_softmax_with_bit_identical_outputs(tmp_path, cache):
    path = softmax_qdq_model(tmp_path / "softmax.onnx")
    fast = OrtEngine(path, EngineConfig(threads=1))
    plain = OrtEngine(path, EngineConfig(threads=1, silu_lookup=False))
    assert fast.custom_ops == {"Lookup": 1, "LookupSoftmax": 1}
    for seed in range(3):
        x = np.random.default_rng(seed).integers(0, 256, (1, 2, 40, 40), dtype=np.uint8)
        for a, b in zip(fast.run(x), plain.run(x), strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def neon_lookup(tmp_path_factory):
    """lookup_op.c built for aarch64 (the Jetson's NEON path) and loaded in an emulated CPU."""
    import aarch64_emulator

    if not aarch64_emulator.have_toolchain():
        pytest.skip("ziglang, unicorn and pyelftools (requirements-test.txt) are not installed")
    out = tmp_path_factory.mktemp("aarch64")
    elf = aarch64_emulator.build(silu_lookup.SOURCE, "saccade_lookup", out)
    fn = aarch64_emulator.Aarch64Function(elf, "saccade_lookup")
    assert "lookup_neon" in fn.symbols  # the NEON path was compiled in
    return fn


@pytest.mark.parametrize("n", [0, 1, 15, 16, 17, 63, 64, 65, 256, 4099])
def test_the_neon_lookup_matches_numpy_on_an_emulated_aarch64_cpu(neon_lookup, n):
    rng = np.random.default_rng(1000 + n)
    table = rng.integers(0, 256, 256, dtype=np.uint8)
    x = rng.integers(0, 256, n, dtype=np.uint8)
    x[: min(n, 256)] = np.arange(256, dtype=np.uint8)[: min(n, 256)]  # every entry when n >= 256
    y0 = np.zeros(n, np.uint8)
    for portable in (0, 1):
        used_simd, (x_after, y, _table) = neon_lookup.call(x, y0, n, table, portable)
        assert used_simd == (0 if portable else 1)  # force_scalar = 0 runs the NEON path
        np.testing.assert_array_equal(y[:n], table[x])
        assert (y[n:] == 0xA5).all()  # nothing written past the end
        np.testing.assert_array_equal(x_after[:n], x)  # the input is not modified


@pytest.mark.parametrize("n", [0, 1, 15, 16, 17, 400])
def test_the_neon_row_maximum_matches_numpy_on_an_emulated_aarch64_cpu(tmp_path, n):
    import aarch64_emulator

    if not aarch64_emulator.have_toolchain():
        pytest.skip("ziglang, unicorn and pyelftools (requirements-test.txt) are not installed")
    elf = aarch64_emulator.build(silu_lookup.SOURCE, "saccade_row_max", tmp_path)
    fn = aarch64_emulator.Aarch64Function(elf, "saccade_row_max")
    x = np.random.default_rng(n).integers(0, 200, max(n, 1), dtype=np.uint8)
    if n:
        x[n // 2] = 201 + n % 50  # one largest value, anywhere in the row
    got, _ = fn.call(x, n)
    assert got == (int(x[:n].max()) if n else 0)
