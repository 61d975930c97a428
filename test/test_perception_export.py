"""INT8 QDQ quantisation in scripts/export_yolo.py: scopes, decode kept in fp32, metadata."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from saccade_ros.perception.detector import Detector, DetectorConfig
from saccade_ros.perception.engines import EngineConfig


def save_model(path: Path, nodes, inputs, outputs, init, opset: int = 17, meta=None) -> Path:
    """A float graph (``inputs``/``outputs``: name -> shape) saved as an IR 9 model file."""
    graph = helper.make_graph(
        nodes,
        path.stem,
        [helper.make_tensor_value_info(k, TensorProto.FLOAT, v) for k, v in inputs.items()],
        [helper.make_tensor_value_info(k, TensorProto.FLOAT, v) for k, v in outputs.items()],
        initializer=init,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
    model.ir_version = 9
    for k, v in (meta or {}).items():
        prop = model.metadata_props.add()
        prop.key, prop.value = k, v
    onnx.save(model, str(path))
    return path


def yolo_like(path: Path) -> Path:
    """Conv + SiLU 'backbone' (/model.0) and a head (/model.1) whose decode ends in a Sigmoid."""
    rng = np.random.default_rng(0)
    init = [
        numpy_helper.from_array(rng.normal(0, 0.3, (4, 3, 3, 3)).astype(np.float32), "w0"),
        numpy_helper.from_array(rng.normal(0, 0.3, (6, 4, 1, 1)).astype(np.float32), "w1"),
        numpy_helper.from_array(np.array([1, 6, 32 * 32], np.int64), "shape"),
    ]
    nodes = [
        helper.make_node(
            "Conv", ["images", "w0"], ["c0"], "/model.0/conv/Conv", pads=[1] * 4, strides=[2, 2]
        ),
        helper.make_node("Sigmoid", ["c0"], ["s0"], "/model.0/act/Sigmoid"),
        helper.make_node("Mul", ["c0", "s0"], ["a0"], "/model.0/act/Mul"),
        helper.make_node("Conv", ["a0", "w1"], ["c1"], "/model.1/cv2.0/Conv"),
        helper.make_node("Reshape", ["c1", "shape"], ["r1"], "/model.1/Reshape"),
        helper.make_node("Transpose", ["r1"], ["t1"], "/model.1/Transpose", perm=[0, 2, 1]),
        helper.make_node("Sigmoid", ["t1"], ["output0"], "/model.1/Sigmoid"),
    ]
    meta = {"names": "{0: 'person'}", "end2end": "True", "imgsz": "[64, 64]"}
    inputs, outputs = {"images": [1, 3, 64, 64]}, {"output0": [1, 32 * 32, 6]}
    return save_model(path, nodes, inputs, outputs, init, meta=meta)


def producers(path: Path) -> dict[str, list[str]]:
    """Node name -> op types of the nodes producing its inputs."""
    graph = onnx.load(str(path)).graph
    by_output = {o: n.op_type for n in graph.node for o in n.output}
    return {n.name: [by_output.get(i, "input") for i in n.input] for n in graph.node}


def test_head_decode_nodes_are_those_outside_the_head_convs(export_yolo, tmp_path):
    names = export_yolo.head_decode_nodes(yolo_like(tmp_path / "m.onnx"))
    assert sorted(names) == ["/model.1/Reshape", "/model.1/Sigmoid", "/model.1/Transpose"]


@pytest.mark.parametrize(("scope", "act_quantised"), [("conv", False), ("backbone", True)])
def test_quantised_model_keeps_the_decode_in_fp32(export_yolo, tmp_path, scope, act_quantised):
    fp32 = yolo_like(tmp_path / "m.onnx")
    rc = export_yolo.main(
        [
            "--from-onnx",
            str(fp32),
            "--imgsz",
            "64",
            "--calib-count",
            "4",
            "--int8-scope",
            scope,
            "--out-dir",
            str(tmp_path),
        ]
    )
    assert rc == 0
    q = tmp_path / ("m_int8.onnx" if scope == "backbone" else f"m_int8_{scope}.onnx")
    prod = producers(q)
    assert prod["/model.0/conv/Conv"][0] == "DequantizeLinear"  # the conv is quantised
    # The SiLU's sigmoid output is int8 only in the backbone scope.
    assert (prod["/model.0/act/Mul"][1] == "DequantizeLinear") is act_quantised
    assert prod["/model.1/Sigmoid"][0] != "DequantizeLinear"  # decode stays fp32
    # The INT8 model takes the grey levels themselves (uint8), the fp32 one pixel / 255.
    pixels = np.random.default_rng(1).integers(0, 256, (1, 3, 64, 64), dtype=np.uint8)
    x = pixels.astype(np.float32) / 255
    ref = ort.InferenceSession(str(fp32)).run(None, {"images": x})[0]
    session = ort.InferenceSession(str(q))
    assert session.get_inputs()[0].type == "tensor(uint8)"
    got = session.run(None, {"images": pixels})[0]
    assert np.abs(got - ref).max() < 0.05
    # Ultralytics' metadata survives, so the detector still picks the end-to-end decoder.
    det = Detector(
        DetectorConfig(
            backend="onnx", model_path=str(q), score_threshold=0.0, engine=EngineConfig(threads=1)
        )
    )
    assert det.layout.kind == "end2end" and det.names == {0: "person"}


def test_uint8_input_gives_the_same_outputs_as_float_input(export_yolo, tmp_path):
    fp32 = yolo_like(tmp_path / "m.onnx")
    common = ["--from-onnx", str(fp32), "--imgsz", "64", "--calib-count", "4"]
    assert export_yolo.main([*common, "--out-dir", str(tmp_path / "u8")]) == 0
    assert export_yolo.main([*common, "--out-dir", str(tmp_path / "f"), "--int8-float-input"]) == 0
    u8 = ort.InferenceSession(str(tmp_path / "u8" / "m_int8.onnx"))
    f = ort.InferenceSession(str(tmp_path / "f" / "m_int8.onnx"))
    assert (u8.get_inputs()[0].type, f.get_inputs()[0].type) == ("tensor(uint8)", "tensor(float)")
    # No QuantizeLinear reads the uint8 input: its 2x2 blocks are dequantised directly.
    model = onnx.load(str(tmp_path / "u8" / "m_int8.onnx"))
    (s2d,) = [n for n in model.graph.node if "images" in n.input]
    assert s2d.op_type == "SpaceToDepth"
    assert [n.op_type for n in model.graph.node if s2d.output[0] in n.input] == ["DequantizeLinear"]
    pixels = np.random.default_rng(3).integers(0, 256, (2, 1, 3, 64, 64), dtype=np.uint8)
    for p in pixels:
        got = u8.run(None, {"images": p})[0]
        ref = f.run(None, {"images": p.astype(np.float32) / 255})[0]
        np.testing.assert_array_equal(got, ref)
    # The detector feeds each its own input type and gets the same raw outputs.
    image = np.random.default_rng(4).integers(0, 256, (64, 64, 3), dtype=np.uint8)  # no resize
    outs = []
    for sub in ("u8", "f"):
        cfg = DetectorConfig(
            backend="onnx",
            model_path=str(tmp_path / sub / "m_int8.onnx"),
            score_threshold=0.0,
            engine=EngineConfig(threads=1),
        )
        det = Detector(cfg)
        assert det.input_dtype == (np.uint8 if sub == "u8" else np.float32)
        det.detect(image, "rgb8")  # runs end to end
        outs.append(det.run(det.preprocess(image, "rgb8")[0])[0])
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-6)


def first_conv(path: Path) -> onnx.NodeProto:
    return next(n for n in onnx.load(str(path)).graph.node if n.op_type == "Conv")


def test_space_to_depth_stem_gives_bit_identical_int8_outputs(export_yolo, tmp_path):
    fp32 = yolo_like(tmp_path / "m.onnx")
    # 7-bit weights: on x86 without VNNI, ORT's kernels sum pairs of uint8 x int8 products in
    # saturating 16-bit arithmetic, and the two stems pair different products; with 7-bit
    # weights no pair can overflow, so the sums are exact on every CPU.
    common = ["--from-onnx", str(fp32), "--imgsz", "64", "--calib-count", "4", "--reduce-range"]
    assert export_yolo.main([*common, "--out-dir", str(tmp_path / "s2d")]) == 0
    plain = ["--out-dir", str(tmp_path / "plain"), "--no-space-to-depth"]
    assert export_yolo.main([*common, *plain]) == 0

    def geometry(sub):
        conv = first_conv(tmp_path / sub / "m_int8.onnx")
        attrs = {a.name: helper.get_attribute_value(a) for a in conv.attribute}
        return attrs.get("kernel_shape"), attrs["strides"], attrs["pads"]

    assert geometry("s2d") == ([2, 2], [1, 1], [1, 1, 0, 0])
    assert geometry("plain") == (None, [2, 2], [1, 1, 1, 1])  # as exported
    s2d = ort.InferenceSession(str(tmp_path / "s2d" / "m_int8.onnx"))
    ref = ort.InferenceSession(str(tmp_path / "plain" / "m_int8.onnx"))
    for p in np.random.default_rng(5).integers(0, 256, (3, 1, 3, 64, 64), dtype=np.uint8):
        np.testing.assert_array_equal(
            s2d.run(None, {"images": p})[0], ref.run(None, {"images": p})[0]
        )


def _conv_weights(path: Path) -> list[np.ndarray]:
    model = onnx.load(str(path))
    inits = {i.name: i for i in model.graph.initializer}
    weights = {n.input[1] for n in model.graph.node if n.op_type == "Conv"}
    return [
        numpy_helper.to_array(inits[n.input[0]])
        for n in model.graph.node
        if n.op_type == "DequantizeLinear" and n.output[0] in weights and n.input[0] in inits
    ]


def test_reduce_range_keeps_the_int8_weights_in_7_bits_and_says_so(export_yolo, tmp_path):
    fp32 = yolo_like(tmp_path / "m.onnx")
    common = ["--from-onnx", str(fp32), "--imgsz", "64", "--calib-count", "4"]
    assert export_yolo.main([*common, "--out-dir", str(tmp_path / "w8")]) == 0
    assert export_yolo.main([*common, "--out-dir", str(tmp_path / "w7"), "--reduce-range"]) == 0
    for sub, bits, top in (("w8", "8", 127), ("w7", "7", 64)):
        path = tmp_path / sub / "m_int8.onnx"
        meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
        assert meta[export_yolo.WEIGHT_BITS_KEY] == bits and meta["end2end"] == "True"
        weights = _conv_weights(path)
        assert weights and max(int(np.abs(w.astype(int)).max()) for w in weights) == top


def test_an_8_bit_export_on_a_cpu_without_vnni_says_to_use_reduce_range(
    export_yolo, tmp_path, monkeypatch, caplog
):
    from saccade_ros.perception import engines

    fp32 = yolo_like(tmp_path / "m.onnx")
    common = ["--from-onnx", str(fp32), "--imgsz", "64", "--calib-count", "2"]
    monkeypatch.setattr(engines, "cpu_flags", lambda: ("x86_64", "avx2 fma"))
    with caplog.at_level("WARNING"):
        assert export_yolo.main([*common, "--out-dir", str(tmp_path / "a")]) == 0
    assert "export with --reduce-range" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert export_yolo.main([*common, "--out-dir", str(tmp_path / "b"), "--reduce-range"]) == 0
    assert "--reduce-range" not in caplog.text


def test_7_bit_weights_give_exact_int8_convolutions_on_this_cpu():
    """The claim behind --reduce-range, checked on whatever CPU runs the tests: a convolution
    whose products are all 255 x 64 gives the same integers as the plain float reference."""

    def conv_model(w: np.ndarray) -> bytes:
        nodes = [
            helper.make_node("DequantizeLinear", ["x", "xs", "xz"], ["xf"]),
            helper.make_node("DequantizeLinear", ["w", "ws", "wz"], ["wf"], axis=0),
            helper.make_node("Conv", ["xf", "wf"], ["y"], kernel_shape=[2, 2]),
            helper.make_node("QuantizeLinear", ["y", "ys", "yz"], ["yq"]),
        ]
        inits = [
            numpy_helper.from_array(np.array(1 / 255, np.float32), "xs"),
            numpy_helper.from_array(np.array(0, np.uint8), "xz"),
            numpy_helper.from_array(w, "w"),
            numpy_helper.from_array(np.full(w.shape[0], 0.01, np.float32), "ws"),
            numpy_helper.from_array(np.zeros(w.shape[0], np.int8), "wz"),
            numpy_helper.from_array(np.array(2.0, np.float32), "ys"),
            numpy_helper.from_array(np.array(0, np.uint8), "yz"),
        ]
        graph = helper.make_graph(
            nodes,
            "stem",
            [helper.make_tensor_value_info("x", TensorProto.UINT8, [1, 12, 8, 8])],
            [helper.make_tensor_value_info("yq", TensorProto.UINT8, None)],
            inits,
        )
        return helper.make_model(
            graph, opset_imports=[helper.make_opsetid("", 18)]
        ).SerializeToString()

    x = np.full((1, 12, 8, 8), 255, np.uint8)  # a white frame, the worst case for the stem
    model = conv_model(np.full((16, 12, 2, 2), 64, np.int8))
    runs = []
    for level in (
        ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
        ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
    ):
        opts = ort.SessionOptions()
        opts.graph_optimization_level = level
        runs.append(ort.InferenceSession(model, opts).run(None, {"x": x})[0])
    np.testing.assert_array_equal(runs[0], runs[1])  # QLinearConv kernels vs float reference
    assert int(runs[1].max()) == round(48 * 64 * 0.01 / 2.0)


def test_space_to_depth_stem_computes_the_same_float_convolution(export_yolo, tmp_path):
    fp32 = yolo_like(tmp_path / "m.onnx")
    ref = ort.InferenceSession(str(fp32)).run
    x = np.random.default_rng(6).random((1, 3, 64, 64), dtype=np.float32)
    expected = ref(None, {"images": x})[0]
    assert export_yolo.space_to_depth_stem(fp32)
    np.testing.assert_allclose(
        ort.InferenceSession(str(fp32)).run(None, {"images": x})[0], expected, atol=1e-5
    )


@pytest.mark.parametrize(
    ("kernel", "strides", "pads", "size"),
    [(3, 1, 1, 64), (5, 2, 2, 64), (3, 2, 0, 64), (3, 2, 1, 63)],
    ids=["stride1", "kernel5", "no_pad", "odd_size"],
)
def test_space_to_depth_stem_leaves_other_first_layers_alone(
    export_yolo, tmp_path, kernel, strides, pads, size
):
    w = np.ones((4, 3, kernel, kernel), np.float32)
    graph = helper.make_graph(
        [helper.make_node("Conv", ["images", "w"], ["y"], pads=[pads] * 4, strides=[strides] * 2)],
        "g",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, size, size])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, None)],
        initializer=[numpy_helper.from_array(w, "w")],
    )
    path = tmp_path / "m.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    before = path.read_bytes()
    assert export_yolo.space_to_depth_stem(path) is False
    assert path.read_bytes() == before


def dfl_like(path: Path, opset: int = 18) -> Path:
    """A DFL-style softmax over axis 1 of (1, 16, 4, 32), as in YOLOv10's head."""
    rng = np.random.default_rng(2)
    w = rng.normal(0, 1.0, (1, 16, 1, 1)).astype(np.float32)
    nodes = [
        helper.make_node("Softmax", ["x"], ["p"], "/model.1/dfl/Softmax", axis=1),
        helper.make_node("Conv", ["p", "w"], ["y"], "/model.1/dfl/conv/Conv"),
    ]
    init = [numpy_helper.from_array(w, "w")]
    return save_model(path, nodes, {"x": [1, 16, 4, 32]}, {"y": [1, 1, 4, 32]}, init, opset)


def test_inner_axis_softmax_is_rewritten_to_the_same_function(export_yolo, tmp_path):
    path = dfl_like(tmp_path / "dfl.onnx")
    # Large logits too: the rewrite must subtract the maximum, as Softmax does.
    x = np.random.default_rng(3).normal(0, 30, (1, 16, 4, 32)).astype(np.float32)
    ref = ort.InferenceSession(str(path)).run(None, {"x": x})[0]
    assert export_yolo.rewrite_inner_softmax(path) == 1
    ops = [n.op_type for n in onnx.load(str(path)).graph.node]
    assert "Softmax" not in ops and ops.count("Exp") == 1
    got = ort.InferenceSession(str(path)).run(None, {"x": x})[0]
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    # Its nodes keep the DFL's name prefix, so the INT8 export still keeps them in fp32.
    assert all(n.startswith("/model.1/dfl/") for n in export_yolo.head_decode_nodes(path))
    assert len(export_yolo.head_decode_nodes(path)) == 6
    assert export_yolo.rewrite_inner_softmax(path) == 0  # nothing left to rewrite


def test_last_axis_softmax_and_old_opsets_are_left_alone(export_yolo, tmp_path):
    assert export_yolo.rewrite_inner_softmax(dfl_like(tmp_path / "old.onnx", opset=17)) == 0
    ops = [n.op_type for n in onnx.load(str(tmp_path / "old.onnx")).graph.node]
    assert ops == ["Softmax", "Conv"]


def test_int8_export_reports_its_error_against_fp32(export_yolo, tmp_path):
    fp32 = yolo_like(tmp_path / "m.onnx")
    x = [np.random.default_rng(i).uniform(0, 1, (1, 3, 64, 64)).astype(np.float32) for i in (4, 5)]
    assert export_yolo.compare_with_fp32(fp32, fp32, x)["box_px_max"] == 0.0
    args = ["--from-onnx", str(fp32), "--imgsz", "64", "--calib-count", "4"]
    assert export_yolo.main([*args, "--out-dir", str(tmp_path)]) == 0
    err = export_yolo.compare_with_fp32(fp32, tmp_path / "m_int8.onnx", x)
    assert 0.0 < err["score_max"] < 0.5 and err["top100_overlap"] > 0.5  # pre-sigmoid here


def test_random_weights_get_batchnorm_statistics_that_keep_the_output_image_dependent(
    export_yolo,
):
    torch = pytest.importorskip("torch")  # the export venv; skipped in the runtime one
    torch.manual_seed(0)
    layers = []
    for c_in, c_out in ((3, 8), *[(8, 8)] * 11):
        conv = torch.nn.Conv2d(c_in, c_out, 3, padding=1, bias=False)
        torch.nn.init.normal_(conv.weight, 0.0, 0.01)  # shrinks the signal ~10x per layer
        layers += [conv, torch.nn.BatchNorm2d(c_out), torch.nn.SiLU()]

    class Wrapper:  # what Ultralytics' YOLO object offers: the network as .model
        model = torch.nn.Sequential(*layers).eval()

    rng = np.random.default_rng(0)
    images = [rng.uniform(0, 1, (1, 3, 16, 16)).astype(np.float32) for _ in range(4)]

    def spread() -> float:  # how much the output changes from one image to another
        with torch.no_grad():
            outs = [Wrapper.model(torch.from_numpy(x)).numpy() for x in images[:2]]
        return float(np.abs(outs[0] - outs[1]).max())

    assert spread() < 1e-6  # degenerate: the same output for every image
    export_yolo.recalibrate_batchnorm(Wrapper(), images)
    assert not Wrapper.model.training
    assert spread() > 0.1
    bn = [m for m in Wrapper.model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert all(float(m.running_var.mean()) < 0.1 for m in bn[1:])  # measured, not the 1.0 default


def upsampling_like(path: Path) -> Path:
    """Conv + SiLU at half resolution, YOLO's nearest 2x upsampling, then a 1x1 conv."""
    rng = np.random.default_rng(2)
    init = [
        numpy_helper.from_array(rng.normal(0, 0.3, (8, 3, 3, 3)).astype(np.float32), "w0"),
        numpy_helper.from_array(rng.normal(0, 0.3, (6, 8, 1, 1)).astype(np.float32), "w1"),
        numpy_helper.from_array(np.array([1, 1, 2, 2], np.float32), "scales"),
    ]
    nodes = [
        helper.make_node(
            "Conv", ["images", "w0"], ["c0"], "/model.0/conv/Conv", pads=[1] * 4, strides=[2, 2]
        ),
        helper.make_node("Sigmoid", ["c0"], ["s0"], "/model.0/act/Sigmoid"),
        helper.make_node("Mul", ["c0", "s0"], ["a0"], "/model.0/act/Mul"),
        helper.make_node(
            "Resize",
            ["a0", "", "scales"],
            ["u0"],
            "/model.1/Resize",
            mode="nearest",
            coordinate_transformation_mode="asymmetric",
            nearest_mode="floor",
        ),
        helper.make_node("Conv", ["u0", "w1"], ["output0"], "/model.2/conv/Conv"),
    ]
    return save_model(path, nodes, {"images": [1, 3, 64, 64]}, {"output0": [1, 6, 64, 64]}, init)


def test_quantised_upsampling_runs_as_a_broadcast_with_bit_identical_outputs(
    export_yolo, tmp_path, monkeypatch
):
    fp32 = upsampling_like(tmp_path / "m.onnx")
    common = ["--from-onnx", str(fp32), "--imgsz", "64", "--calib-count", "4"]
    assert export_yolo.main([*common, "--out-dir", str(tmp_path / "expand")]) == 0
    with monkeypatch.context() as m:
        m.setattr(export_yolo, "upsample_as_expand", lambda path: 0)
        assert export_yolo.main([*common, "--out-dir", str(tmp_path / "resize")]) == 0
    rewritten, kept = tmp_path / "expand" / "m_int8.onnx", tmp_path / "resize" / "m_int8.onnx"
    ops = [n.op_type for n in onnx.load(str(rewritten)).graph.node]
    assert "Resize" not in ops and "Expand" in ops
    assert "Resize" in [n.op_type for n in onnx.load(str(kept)).graph.node]
    pixels = np.random.default_rng(3).integers(0, 256, (2, 1, 3, 64, 64), dtype=np.uint8)
    a, b = ort.InferenceSession(str(rewritten)), ort.InferenceSession(str(kept))
    for x in pixels:
        np.testing.assert_array_equal(a.run(None, {"images": x})[0], b.run(None, {"images": x})[0])
    assert export_yolo.upsample_as_expand(rewritten) == 0  # nothing left to rewrite


def test_upsampling_that_is_not_a_plain_nearest_repeat_is_left_alone(export_yolo, tmp_path):
    path = upsampling_like(tmp_path / "m.onnx")
    model = onnx.load(str(path))
    resize = next(n for n in model.graph.node if n.op_type == "Resize")
    for a in resize.attribute:
        if a.name == "coordinate_transformation_mode":
            a.s = b"half_pixel"  # a shifted grid: not a repetition of each value
    onnx.save(model, str(path))
    args = ["--from-onnx", str(path), "--imgsz", "64", "--calib-count", "4"]
    assert export_yolo.main([*args, "--out-dir", str(tmp_path)]) == 0
    ops = [n.op_type for n in onnx.load(str(tmp_path / "m_int8.onnx")).graph.node]
    assert "Resize" in ops and "Expand" not in ops


def topk_first_like(path: Path, box_gain: float = 1.0, cls_gain: float = 1.0) -> Path:
    """Three levels (strides 8/16/32 of a 64x64 input) of box distributions and class logits,
    channels last and concatenated as the top-k-first head has them, feeding its ReduceMax
    and the GatherElements whose rows go (transposed) into the DFL."""
    rng = np.random.default_rng(5)
    init, nodes, boxes, logits = [], [], [], []
    for level, s in enumerate((8, 16, 32)):
        for kind, ch, gain, out in (("cv2", 64, box_gain, boxes), ("cv3", 2, cls_gain, logits)):
            w = (rng.normal(0, 0.05, (ch, 3, s, s)) * gain).astype(np.float32)
            name = f"/model.1/one2one_{kind}.{level}"
            init.append(numpy_helper.from_array(w, f"{name}.w"))
            nodes += [
                helper.make_node(
                    "Conv", ["images", f"{name}.w"], [f"{name}.c"], f"{name}/Conv", strides=[s, s]
                ),
                helper.make_node(
                    "Transpose", [f"{name}.c"], [f"{name}.t"], f"{name}/T", perm=[0, 2, 3, 1]
                ),
                helper.make_node(
                    "Reshape", [f"{name}.t", f"shape{ch}"], [f"{name}.r"], f"{name}/Reshape"
                ),
            ]
            out.append(f"{name}.r")
    init += [
        numpy_helper.from_array(np.array([1, -1, 64], np.int64), "shape64"),
        numpy_helper.from_array(np.array([1, -1, 2], np.int64), "shape2"),
        numpy_helper.from_array(np.array([2], np.int64), "last"),
        numpy_helper.from_array(np.zeros((1, 3, 64), np.int64), "rows"),
        numpy_helper.from_array(np.array([1, 4, 16, 3], np.int64), "bins"),
    ]
    nodes += [
        helper.make_node("Concat", boxes, ["boxes"], "/model.1/Concat", axis=1),
        helper.make_node("Concat", logits, ["logits"], "/model.1/Concat_1", axis=1),
        helper.make_node("ReduceMax", ["logits", "last"], ["best"], "/model.1/ReduceMax"),
        helper.make_node(
            "GatherElements", ["boxes", "rows"], ["kept"], "/model.1/GatherElements", axis=1
        ),
        helper.make_node("Transpose", ["kept"], ["kept_t"], "/model.1/Transpose", perm=[0, 2, 1]),
        helper.make_node("Reshape", ["kept_t", "bins"], ["dist"], "/model.1/dfl/Reshape"),
    ]
    outputs = {"best": None, "dist": None}
    return save_model(path, nodes, {"images": [1, 3, 64, 64]}, outputs, init, opset=18)


def test_error_against_fp32_reads_every_anchor_of_a_topk_first_head(export_yolo, tmp_path):
    ref = topk_first_like(tmp_path / "ref.onnx")
    assert export_yolo._raw_head_tensors(onnx.load(str(ref)).graph) == ("boxes", "logits")
    x = [np.random.default_rng(i).uniform(0, 1, (1, 3, 64, 64)).astype(np.float32) for i in (1, 2)]
    same = export_yolo.compare_with_fp32(ref, ref, x)
    assert same["box_px_max"] == 0.0 and same["score_max"] == 0.0
    assert same["top100_overlap"] == 1.0
    boxes = export_yolo.compare_with_fp32(
        ref, topk_first_like(tmp_path / "b.onnx", box_gain=1.5), x
    )
    assert boxes["box_px_max"] > 0.0 and boxes["score_max"] == 0.0
    scores = export_yolo.compare_with_fp32(
        ref, topk_first_like(tmp_path / "c.onnx", cls_gain=1.5), x
    )
    assert scores["score_max"] > 0.0 and scores["box_px_max"] == 0.0
    assert export_yolo._raw_head_tensors(onnx.load(str(yolo_like(tmp_path / "y.onnx"))).graph) == (
        "",
        "",
    )


def test_user_weights_are_exported_from_a_copy_so_their_folder_is_left_alone(
    export_yolo, tmp_path, monkeypatch
):
    import sys
    import types

    loaded = []

    class YOLO:  # Ultralytics writes exports next to the file it was given
        def __init__(self, path):
            loaded.append(Path(path))

    monkeypatch.setitem(sys.modules, "ultralytics", types.SimpleNamespace(YOLO=YOLO))
    weights = tmp_path / "mine" / "yolov10n.pt"
    weights.parent.mkdir()
    weights.write_bytes(b"weights")
    (weights.parent / "yolov10n.onnx").write_bytes(b"an export the user keeps")
    export_yolo.build_model(str(weights), False, "yolov10n.yaml", copy=True)
    assert loaded[0].parent != weights.parent and loaded[0].read_bytes() == b"weights"
    export_yolo.build_model(str(weights), False, "yolov10n.yaml")  # the script's own .pt
    assert loaded[1] == weights
    with pytest.raises(SystemExit, match="does not exist"):
        export_yolo.build_model(str(tmp_path / "none.pt"), False, "yolov10n.yaml", copy=True)
