#!/usr/bin/env python3
"""Export YOLOv10n to ONNX (end-to-end head), optionally INT8 QDQ and LiteRT, for the detector.

Run it from the checkout with the export tooling venv (scripts/requirements-export.txt,
docs/perception.md)::

    bash scripts/setup_env.sh --export          # .venv-export, once
    .venv-export/bin/python scripts/export_yolo.py --weights yolov10n.pt --int8
    .venv-export/bin/python scripts/export_yolo.py --random-weights --int8  # no download

Outputs in ``--out-dir`` (default ``models/`` in the checkout): ``<name>.onnx`` (fp32,
``[1, 300, 6]`` output, Ultralytics metadata kept, the head decoding only the detections it
keeps unless ``--stock-head``, DFL softmax rewritten for ONNX Runtime), ``<name>_int8.onnx``
(static INT8 QDQ of the backbone and head convolutions, the head's decode kept in fp32, input
uint8 grey levels unless ``--int8-float-input``, first convolution on 2x2 pixel blocks unless
``--no-space-to-depth``, nearest upsampling as a uint8 broadcast; with ``--int8-scope conv``
Conv/MatMul only, ``<name>_int8_conv.onnx``). ``--random-weights`` also writes ``<name>.pt``
and exports from it (the same fp16-stored weights, for the PyTorch baseline of
scripts/bench_detector.py).

``--litert`` (run it with the LiteRT converter venv, scripts/requirements-litert.txt) also
writes ``<name>.tflite`` (fp32, end-to-end head ``[1, 300, 6]``, boxes in input pixels) and,
with ``--int8``, ``<name>_int8.tflite`` (static INT8 calibrated on the same images, one-to-many
head ``[1, 84, 8400]``, boxes normalised, NMS in the detector), both through Ultralytics'
litert-torch export, and checks each against the fp32 ONNX model through the Detector::

    bash scripts/setup_env.sh --litert          # .venv-litert, once
    .venv-litert/bin/python scripts/export_yolo.py --random-weights --int8 --litert
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

_LOG = logging.getLogger("export_yolo")
#: The checkout this script belongs to (its ``models/`` folder is the default output).
REPO = Path(__file__).resolve().parents[1]

# Never let Ultralytics install packages or reach the network behind the user's back.
os.environ.setdefault("YOLO_AUTOINSTALL", "false")
os.environ.setdefault("YOLO_OFFLINE", "1")

# The scikit-image sample images used for calibration when no folder is given.
SAMPLE_IMAGES = (
    "astronaut",
    "camera",
    "coffee",
    "chelsea",
    "rocket",
    "coins",
    "horse",
    "hubble_deep_field",
    "immunohistochemistry",
    "moon",
    "page",
    "text",
)


def build_model(weights: str | None, random_weights: bool, arch: str, copy: bool = False):
    """Load the user's ``.pt`` or build the architecture with random weights (no download).

    With ``copy`` the ``.pt`` is loaded from a copy in a scratch folder (removed at exit):
    Ultralytics writes each export next to the weights it loaded, and the script then moves
    it to ``--out-dir``, which would replace and take away a ``<weights>.onnx`` the user keeps
    beside their ``.pt``.
    """
    from ultralytics import YOLO

    if random_weights:
        import torch

        torch.manual_seed(0)
        model = YOLO(arch)  # builds from the architecture yaml shipped with ultralytics
        try:
            from ultralytics.utils import YAML
            from ultralytics.utils.checks import check_yaml

            names = YAML.load(check_yaml("coco.yaml"))["names"]
            model.model.names = {int(k): str(v) for k, v in names.items()}
        except Exception as exc:  # names only matter for class filters in tests
            _LOG.warning("could not load COCO names (%s); classes stay numbered", exc)
        return model
    if not weights:
        raise SystemExit("give --weights yolov10n.pt (your own file) or --random-weights")
    if not Path(weights).is_file():
        raise SystemExit(
            f"weights file {weights} does not exist; nothing is downloaded here, copy your own"
            " yolov10n.pt next to this script or use --random-weights for speed tests"
        )
    if copy:
        scratch = Path(tempfile.mkdtemp(prefix="export_yolo_"))
        atexit.register(shutil.rmtree, scratch, True)
        weights = shutil.copy2(weights, scratch / Path(weights).name)
    return YOLO(str(weights))


def recalibrate_batchnorm(model, tensors: list[np.ndarray]) -> None:
    """Give a random-weight model BatchNorm statistics measured on real images.

    With PyTorch's default initialisation and BatchNorm running statistics of (0, 1), the
    activations of a freshly built YOLOv10n shrink layer by layer: its output does not depend
    on the image at all (the head returns its biases), so INT8 errors cannot be measured on it
    and fp32 kernels may run on denormal numbers. Re-estimating every BatchNorm's mean and
    variance on the calibration images (a forward pass in train mode, cumulative averages)
    keeps each layer's output normalised. Same architecture, same ops, same cost: only the
    numbers change.
    """
    import torch

    net = model.model
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.reset_running_stats()
            m.momentum = None  # cumulative moving average over all images
    net.train()
    with torch.no_grad():
        for t in tensors:
            net(torch.from_numpy(t))
    net.eval()


def _topk_first_forward(self, x):
    """The end-to-end head's forward, choosing its detections before decoding them.

    Bound to a ``Detect``/``v10Detect`` instance by :func:`topk_first_head`. Ultralytics
    decodes every anchor (DFL softmax, box corners, class sigmoid: 8400 at 640) and then keeps
    the ``max_det`` best. The sigmoid keeps the order of the class logits, so the same anchors
    are the best by their logits: this picks them first (top-k of each anchor's best logit,
    then top-k over their ``max_det * nc`` scores, as Ultralytics does) and runs the DFL and
    the box decode on the ``max_det`` kept anchors only. Same output layout
    ``(batch, max_det, 6)``: x1, y1, x2, y2 (input pixels), score, class.
    """
    import torch

    if self.training or not self.end2end or getattr(self, "agnostic_nms", False):
        return type(self).forward(self, x)  # one-to-many or training: Ultralytics' own path
    # Channels last, (b, anchors, channels) per level: ONNX Runtime's convolutions already
    # hold them so (NHWC), and the explicit permute cancels its own transpose back.
    box_head, cls_head = self.one2one["box_head"], self.one2one["cls_head"]
    boxes = torch.cat(
        [box_head[i](f).permute(0, 2, 3, 1).flatten(1, 2) for i, f in enumerate(x)], 1
    )
    logits = torch.cat(
        [cls_head[i](f).permute(0, 2, 3, 1).flatten(1, 2) for i, f in enumerate(x)], 1
    )
    b, n, nc = logits.shape  # boxes: (b, n, 4 * reg_max)
    centres, strides = [], []
    for level, feat in enumerate(x):  # anchor centres in grid units, as make_anchors places them
        h, w = feat.shape[2:]
        ys, xs = torch.meshgrid(
            torch.arange(h, dtype=logits.dtype) + 0.5,
            torch.arange(w, dtype=logits.dtype) + 0.5,
            indexing="ij",
        )
        centres.append(torch.stack((xs.reshape(-1), ys.reshape(-1))))
        strides.append(torch.full((h * w,), float(self.stride[level]), dtype=logits.dtype))
    centres, strides = torch.cat(centres, 1), torch.cat(strides)  # (2, n), (n,)
    k = min(int(self.max_det), n)
    best = logits.amax(2).topk(k, dim=1).indices  # (b, k) anchors
    kept = logits.gather(1, best[..., None].expand(-1, -1, nc)).sigmoid()  # (b, k, nc)
    scores, flat = kept.flatten(1).topk(k, dim=1)  # ranked as Ultralytics ranks them
    labels = flat % nc
    anchor = best.gather(1, torch.div(flat, nc, rounding_mode="floor"))  # (b, k)
    rows = boxes.gather(1, anchor[..., None].expand(-1, -1, boxes.shape[2]))  # (b, k, 64)
    dist = self.dfl(rows.transpose(1, 2))  # (b, 4, k)
    centre = centres[None].expand(b, -1, -1).gather(2, anchor[:, None].expand(-1, 2, -1))
    stride = strides[anchor][:, None]  # (b, 1, k)
    xyxy = torch.cat((centre - dist[:, :2], centre + dist[:, 2:]), 1) * stride
    y = torch.cat((xyxy.transpose(1, 2), scores[..., None], labels[..., None].to(scores.dtype)), -1)
    if self.export:
        return y
    return y, {"boxes": boxes.transpose(1, 2), "scores": logits.transpose(1, 2), "feats": x}


def _same_detections(ref: np.ndarray, new: np.ndarray, atol: float = 1e-3) -> bool:
    """Whether two ``(k, 6)`` end-to-end outputs hold the same detections, in any order.

    Rows scored exactly as the last kept one may differ (which of several tied anchors makes
    the cut is arbitrary); every row above it must be in both, to ``atol`` pixels.
    """
    if ref.shape != new.shape or not np.allclose(np.sort(ref[:, 4]), np.sort(new[:, 4]), 0, 1e-6):
        return False
    above = ref[ref[:, 4] > ref[:, 4].min() + 1e-6]
    close = np.abs(above[:, None, :] - new[None, :, :]) <= atol  # (above, k, 6)
    return bool(close.all(axis=2).any(axis=1).all())


@contextlib.contextmanager
def topk_first_head(model, tensors: list[np.ndarray]):
    """While exporting, give the model's end-to-end head :func:`_topk_first_forward`.

    Checked first on ``tensors`` against Ultralytics' own head (same detections, see
    :func:`_same_detections`); any other head, or a mismatch (an Ultralytics version whose head
    differs), keeps Ultralytics' forward, with a warning for the mismatch. Yields whether
    the head was replaced. At 640 the decode then runs on 300 anchors instead of 8400: the
    INT8 model's head takes ~1.8 ms instead of ~3.8 at 1 thread (docs/perception.md).
    """
    import types

    import torch

    net = model.model
    head = net.model[-1]
    usable = (
        type(head).__name__ in ("Detect", "v10Detect")
        and getattr(head, "one2one_cv2", None) is not None
        and not getattr(head, "agnostic_nms", False)
        and getattr(head, "reg_max", 0) > 1
    )
    if usable:
        net.eval()
        before = head.__dict__.get("_end2end")  # the exporter sets it again for nms=False
        head._end2end = True
        with torch.no_grad():
            ref = [net(torch.from_numpy(t))[0][0].numpy() for t in tensors]
            head.forward = types.MethodType(_topk_first_forward, head)
            new = [net(torch.from_numpy(t))[0][0].numpy() for t in tensors]
        if before is None:
            del head._end2end
        else:
            head._end2end = before
        if not all(_same_detections(r, y) for r, y in zip(ref, new, strict=True)):
            _LOG.warning("the top-k-first head does not match Ultralytics' here; exporting its own")
            del head.forward
            usable = False
    try:
        yield usable
    finally:
        if usable:
            del head.forward


def export_onnx(
    model, out: Path, imgsz: int, opset: int | None, tensors: list[np.ndarray] | None = None
) -> Path:
    """Export with the end-to-end (one-to-one, NMS-free) head and move the file to ``out``.

    Ultralytics 8.4 keeps the end-to-end head only when ``nms=False`` is passed; its default
    (``nms=None``) exports the one-to-many head that needs NMS ([1, 84, 8400]). With
    calibration ``tensors`` the head decodes only the detections it keeps
    (:func:`topk_first_head`, checked on them first).
    """
    kwargs = dict(format="onnx", imgsz=imgsz, nms=False, dynamic=False, simplify=True, batch=1)
    if opset:
        kwargs["opset"] = opset
    with topk_first_head(model, list(tensors)) if tensors else contextlib.nullcontext(False) as tk:
        path = Path(model.export(**kwargs))
    _LOG.info("%s: head %s", out.name, "decodes the kept anchors only" if tk else "as Ultralytics")
    if path.resolve() != out.resolve():
        shutil.move(str(path), out)
    replaced = rewrite_inner_softmax(out)
    _LOG.info("%s: %d inner-axis Softmax rewritten (DFL)", out.name, replaced)
    return out


def calibration_images(folder: str | None, limit: int) -> list[tuple[np.ndarray, str]]:
    """Images (array, encoding) for INT8 calibration: a folder's files or skimage samples."""
    import cv2

    images: list[tuple[np.ndarray, str]] = []
    if folder:
        exts = {".jpg", ".jpeg", ".png", ".bmp"}
        for p in sorted(Path(folder).iterdir()):
            if p.suffix.lower() in exts:
                img = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if img is not None:
                    images.append((img, "bgr8"))
            if len(images) >= limit:
                break
        if not images:
            raise SystemExit(f"no .jpg/.png images in calibration folder {folder}")
        return images
    try:
        import skimage.data
    except ImportError as exc:
        raise SystemExit(
            "INT8 calibration needs images: pass --calib-dir DIR, or pip install"
            " scikit-image==0.26.0 for its sample images"
        ) from exc
    for name in SAMPLE_IMAGES[:limit]:
        img = np.asarray(getattr(skimage.data, name)())
        if img.dtype != np.uint8:
            img = np.clip(img / max(float(img.max()), 1e-9) * 255, 0, 255).astype(np.uint8)
        enc = "mono8" if img.ndim == 2 else "rgb8"
        if img.ndim == 3 and img.shape[2] == 4:
            enc = "rgba8"
        images.append((np.ascontiguousarray(img), enc))
    return images


#: Op types quantised per ``--int8-scope``. ``backbone`` (default): also the SiLU (Sigmoid, Mul),
#: Add, Concat, MaxPool, Resize and Split between the convolutions, so activations stay int8
#: instead of being de- and re-quantised around every Conv. ``conv``: Conv/MatMul only.
INT8_OPS = {
    "conv": ["Conv", "MatMul"],
    "backbone": ["Conv", "MatMul", "Sigmoid", "Mul", "Add", "Concat", "MaxPool", "Resize", "Split"],
}


def _users(graph) -> dict[str, list]:
    """Tensor name -> the nodes that read it."""
    users: dict[str, list] = {}
    for n in graph.node:
        for x in n.input:
            users.setdefault(x, []).append(n)
    return users


def _head_prefix(graph) -> str:
    """``/model.<i>/`` of the graph's last Ultralytics module (the head); "" when none."""
    import re

    index = [int(m.group(1)) for n in graph.node if (m := re.match(r"/model\.(\d+)/", n.name))]
    return f"/model.{max(index)}/" if index else ""


def head_decode_nodes(model_path: Path) -> list[str]:
    """Nodes of the detection head's decode (everything of the last module but its convs).

    Ultralytics names nodes ``/model.<i>/<branch>/...``; in the last module (the head) the
    ``cv2``/``cv3`` branches are the box and class convolutions, while the nodes directly in
    it and in ``dfl`` decode the boxes (DFL softmax, anchors, strides, sigmoid, top-k).
    """
    import onnx

    graph = onnx.load(str(model_path), load_external_data=False).graph
    head = _head_prefix(graph)
    if not head:
        return []
    return [
        n.name
        for n in graph.node
        if n.name.startswith(head) and (n.name.count("/") == 2 or n.name.startswith(head + "dfl/"))
    ]


def rewrite_inner_softmax(model_path: Path) -> int:
    """Replace every Softmax over a non-last axis by ReduceMax/Sub/Exp/ReduceSum/Div in place.

    YOLOv10's DFL takes a softmax over the 16 distance bins on axis 1 of a (1, 16, 4, 8400)
    tensor. ONNX Runtime's CPU Softmax only runs over the last axis and transposes around any
    other one: 6.8 ms of a 45 ms INT8 inference at 1 thread here. The replacement computes
    ``exp(x - max(x)) / sum(exp(x - max(x)))`` along the same axis (numerically the same
    softmax, to float rounding) in ~1 ms. The new nodes keep the old node's name as a prefix,
    so :func:`head_decode_nodes` still finds them (and keeps them fp32).

    Returns
    -------
    count : int
        Softmax nodes replaced.
    """
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(model_path))
    graph = model.graph
    inferred = onnx.shape_inference.infer_shapes(model).graph
    ranks = {
        v.name: len(v.type.tensor_type.shape.dim)
        for v in [*inferred.value_info, *inferred.input, *inferred.output]
        if v.type.tensor_type.HasField("shape")
    }
    opset = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), 0)
    if opset < 18:
        _LOG.info("opset %d < 18: Softmax left as it is", opset)
        return 0
    nodes, count = [], 0
    for node in graph.node:
        rank = ranks.get(node.input[0]) if node.op_type == "Softmax" else None
        axis = next((a.i for a in node.attribute if a.name == "axis"), -1)
        if rank is None or axis % rank == rank - 1:
            nodes.append(node)
            continue
        n, x, y = node.name or f"softmax_{count}", node.input[0], node.output[0]
        axes = f"{n}/axes"
        graph.initializer.append(numpy_helper.from_array(np.array([axis], np.int64), axes))
        nodes += [
            helper.make_node("ReduceMax", [x, axes], [f"{n}/max"], name=f"{n}/ReduceMax"),
            helper.make_node("Sub", [x, f"{n}/max"], [f"{n}/shifted"], name=f"{n}/Sub"),
            helper.make_node("Exp", [f"{n}/shifted"], [f"{n}/exp"], name=f"{n}/Exp"),
            helper.make_node("ReduceSum", [f"{n}/exp", axes], [f"{n}/sum"], name=f"{n}/ReduceSum"),
            helper.make_node("Div", [f"{n}/exp", f"{n}/sum"], [y], name=f"{n}/Div"),
        ]
        count += 1
    if count:
        del graph.node[:]
        graph.node.extend(nodes)
        onnx.checker.check_model(model)
        onnx.save(model, str(model_path))
    return count


def _raw_head_tensors(graph) -> tuple[str, str]:
    """(box distributions, class logits) of a top-k-first head (:func:`_topk_first_forward`).

    Both are channels last: the logits ``(1, n, nc)`` feed the head's own ReduceMax, the box
    distributions ``(1, n, 4 * reg_max)`` the GatherElements whose rows go (transposed) into
    the DFL. ``("", "")`` for any other graph.
    """
    head = _head_prefix(graph)
    users = _users(graph)

    def feeds_dfl(name: str, hops: int = 2) -> bool:
        return any(
            u.name.startswith(head + "dfl/") or (hops and feeds_dfl(u.output[0], hops - 1))
            for u in users.get(name, [])
        )

    own = [n for n in graph.node if n.name.startswith(head) and n.name.count("/") == 2]
    logits = next((n.input[0] for n in own if n.op_type == "ReduceMax"), "")
    boxes = next(
        (n.input[0] for n in own if n.op_type == "GatherElements" and feeds_dfl(n.output[0])), ""
    )
    return (boxes, logits) if boxes and logits else ("", "")


def _anchor_strides(n: int, height: int, width: int) -> np.ndarray | None:
    """Stride of each of ``n`` anchors on YOLO's 8/16/32 grids, or None if they do not add up."""
    sizes = [(height // s) * (width // s) for s in (8, 16, 32)]
    if sum(sizes) != n:
        return None
    return np.repeat(np.array([8.0, 16.0, 32.0], np.float32), sizes)


def compare_with_fp32(fp32: Path, quantised: Path, tensors: list[np.ndarray]) -> dict[str, float]:
    """Error of a quantised model against its fp32 source on the same inputs.

    Compares the head's decoded boxes (pixels) and class scores of **every** anchor, taken
    before the end-to-end top-k (so a changed ranking does not hide or inflate errors), and the
    overlap of the 100 best anchors. A top-k-first head (:func:`topk_first_head`) decodes
    only the kept anchors, so for it the raw head outputs of every anchor are decoded here
    (DFL expectation times the anchor's stride: a corner moves by the change of its distance;
    sigmoid of the logits). Returns ``{}`` when the graph has neither kind of tensor.
    """
    import onnx
    import onnxruntime as ort

    def session(path: Path):
        model = onnx.load(str(path))
        g = model.graph
        raw = _raw_head_tensors(g)
        if not raw[0]:
            decoded = next(
                (
                    n.input[0]
                    for n in g.node
                    if n.op_type == "Transpose" and n.name == head_transpose_name(g)
                ),
                None,
            )
            if decoded is None:
                return None
            raw = (decoded,)
        for name in raw:
            g.output.append(onnx.helper.make_tensor_value_info(name, 1, None))
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        sess = ort.InferenceSession(
            model.SerializeToString(), opts, providers=["CPUExecutionProvider"]
        )
        return sess, len(raw)

    def decoded(sess, count: int, x: np.ndarray) -> np.ndarray | None:
        """(4 + nc, n): box side distances or corners (pixels), then class scores."""
        out = sess.run(None, {sess.get_inputs()[0].name: x})
        if count == 1:
            return out[-1][0]
        dist, logits = out[-2][0].T, out[-1][0].T  # (4 * reg_max, n), (nc, n)
        reg_max = dist.shape[0] // 4
        bins = dist.reshape(4, reg_max, -1)
        e = np.exp(bins - bins.max(axis=1, keepdims=True))
        sides = (e * np.arange(reg_max, dtype=np.float32)[:, None]).sum(1) / e.sum(1)
        strides = _anchor_strides(logits.shape[1], *x.shape[2:])
        if strides is None:
            return None
        return np.concatenate([sides * strides, 1.0 / (1.0 + np.exp(-logits))])

    ref, q = session(fp32), session(quantised)
    if ref is None or q is None or ref[1] != q[1]:
        return {}
    pixels = q[0].get_inputs()[0].type == "tensor(uint8)"
    box, score, overlap, spread = [], [], [], []
    for t in tensors:
        r = decoded(*ref, t)
        y = decoded(*q, np.rint(t / PIXEL_SCALE).astype(np.uint8) if pixels else t)
        if r is None or y is None:
            return {}
        box.append(np.abs(y[:4] - r[:4]).ravel())
        score.append(np.abs(y[4:] - r[4:]).ravel())
        spread.append(float(np.std(r[4:].max(axis=0))))
        top = min(100, r.shape[1])
        best_r = set(np.argsort(-r[4:].max(axis=0))[:top].tolist())
        best_q = set(np.argsort(-y[4:].max(axis=0))[:top].tolist())
        overlap.append(len(best_r & best_q) / top)
    b, sc = np.concatenate(box), np.concatenate(score)
    return {
        "box_px_median": float(np.median(b)),
        "box_px_p99": float(np.percentile(b, 99)),
        "box_px_max": float(b.max()),
        "score_median": float(np.median(sc)),
        "score_p99": float(np.percentile(sc, 99)),
        "score_max": float(sc.max()),
        "score_spread": float(np.mean(spread)),
        "top100_overlap": float(np.mean(overlap)),
    }


def head_transpose_name(graph) -> str:
    """Name of the head's (1, 4 + nc, N) -> (1, N, 4 + nc) Transpose before the top-k."""
    head = _head_prefix(graph)
    for n in graph.node:
        if n.op_type == "Transpose" and n.name.startswith(head) and n.name.count("/") == 2:
            perm = next((list(a.ints) for a in n.attribute if a.name == "perm"), [])
            if perm == [0, 2, 1]:
                return n.name
    return ""


def letterboxed(images, imgsz: int) -> list[np.ndarray]:
    """Calibration images as the detector's model inputs (1, 3, imgsz, imgsz) float32."""
    sys.path.insert(0, str(REPO))
    from saccade_ros.perception.preprocess import letterbox

    return [letterbox(img, enc, (imgsz, imgsz))[0] for img, enc in images]


DEFAULT_SCOPE = "backbone"


#: Input quantisation of the INT8 exports: pixel / 255 with zero point 0 is exact for the
#: [0, 1] inputs the fp32 model takes, so the uint8 grey levels can be the graph input.
PIXEL_SCALE = np.float32(1.0 / 255.0)


def pixel_input(model_path: Path) -> bool:
    """Make a QDQ model take uint8 grey levels: drop the input's QuantizeLinear.

    The fp32 model takes ``pixel / 255``; quantised with scale 1/255 and zero point 0 that is
    ``pixel`` again, exactly, so the QuantizeLinear in front of the graph does nothing but a
    float -> uint8 round trip (and the caller's float conversion, with a 4x larger tensor). Its
    consumers then read the graph input, declared uint8. Returns False (model unchanged) unless
    the input feeds exactly that one QuantizeLinear.
    """
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(model_path))
    g = model.graph
    name = g.input[0].name
    users = [n for n in g.node if name in n.input]
    if len(users) != 1 or users[0].op_type != "QuantizeLinear" or len(users[0].input) != 3:
        return False
    q = users[0]
    init = {t.name: numpy_helper.to_array(t) for t in g.initializer}
    scale, zero = init.get(q.input[1]), init.get(q.input[2])
    if scale is None or zero is None or zero.dtype != np.uint8 or scale.size != 1:
        return False
    if abs(float(scale) - float(PIXEL_SCALE)) > 1e-9 or int(zero) != 0:
        return False
    for n in g.node:
        for i, x in enumerate(n.input):
            if x == q.output[0]:
                n.input[i] = name
    g.node.remove(q)
    g.input[0].type.tensor_type.elem_type = onnx.TensorProto.UINT8
    onnx.save(model, str(model_path))
    return True


def upsample_as_expand(model_path: Path) -> int:
    """Run each quantised nearest-neighbour 2x (or kx) upsampling as a broadcast, in place.

    YOLO's neck upsamples with ``Resize`` (nearest, asymmetric, floor; integer scales on H and
    W), which the INT8 export wraps in a DequantizeLinear / QuantizeLinear pair with the same
    scale and zero point, so ONNX Runtime runs it on uint8 in its NHWC layout, where its
    nearest Resize takes ~1 ms of a frame at 1 thread. A nearest upsampling is a pure
    repetition of values: on the uint8 tensor itself, in NHWC, it is a Reshape to
    ``(N, H, 1, W, 1, C)``, an Expand to ``(N, H, s, W, s, C)`` and a Reshape back: ~0.1 ms.
    The rewrite spells the NHWC layout out with a Transpose on each side, which cancel against
    the ones ORT's layout pass puts around its NHWC convolutions, so none runs. The values are
    the same bytes (bit-identical outputs). Returns the number of Resize nodes rewritten.
    """
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(model_path))
    g = model.graph
    shapes = {
        v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in onnx.shape_inference.infer_shapes(model).graph.value_info
    }
    producers = {o: n for n in g.node for o in n.output}
    users = _users(g)
    inits = {t.name: numpy_helper.to_array(t) for t in g.initializer}

    def qparams(node) -> tuple | None:
        if len(node.input) != 3:
            return None
        scale, zero = inits.get(node.input[1]), inits.get(node.input[2])
        if scale is None or zero is None or scale.size != 1 or zero.size != 1:
            return None
        return float(scale), int(zero), zero.dtype

    rewritten = 0
    for rs in [n for n in g.node if n.op_type == "Resize"]:
        attrs = {a.name: helper.get_attribute_value(a) for a in rs.attribute}
        dq, after = producers.get(rs.input[0]), users.get(rs.output[0], [])
        scales = inits.get(rs.input[2]) if len(rs.input) > 2 else None
        shape = shapes.get(rs.input[0], [])
        if (
            attrs.get("mode", b"nearest") != b"nearest"
            or attrs.get("coordinate_transformation_mode") != b"asymmetric"
            or attrs.get("nearest_mode", b"round_prefer_floor") != b"floor"
            or dq is None
            or dq.op_type != "DequantizeLinear"
            or len(after) != 1
            or after[0].op_type != "QuantizeLinear"
            or scales is None
            or scales.shape != (4,)
            or list(scales[:2]) != [1.0, 1.0]
            or scales[2] != scales[3]
            or scales[2] != int(scales[2])
            or scales[2] < 2
            or len(shape) != 4
            or 0 in shape
            or qparams(dq) is None
            or qparams(dq) != qparams(after[0])
        ):
            continue
        q, k = after[0], int(scales[2])
        n_, c, h, w = shape
        p = rs.name + "_expand"
        for suffix, dims in (("in", [n_, h, 1, w, 1, c]), ("to", [n_, h, k, w, k, c])):
            g.initializer.append(numpy_helper.from_array(np.array(dims, np.int64), f"{p}_{suffix}"))
        g.initializer.append(
            numpy_helper.from_array(np.array([n_, h * k, w * k, c], np.int64), f"{p}_out")
        )
        chain = [
            ("Transpose", [dq.input[0]], {"perm": [0, 2, 3, 1]}),
            ("Reshape", [f"{p}_in"], {}),
            ("Expand", [f"{p}_to"], {}),
            ("Reshape", [f"{p}_out"], {}),
            ("Transpose", [], {"perm": [0, 3, 1, 2]}),
        ]
        nodes, prev = [], None
        for i, (op, extra, kw) in enumerate(chain):
            inputs = extra if prev is None else [prev, *extra]
            out = q.output[0] if i == len(chain) - 1 else f"{p}_{i}"
            nodes.append(helper.make_node(op, inputs, [out], name=f"{p}/{op}_{i}", **kw))
            prev = out
        at = list(g.node).index(rs)
        for i, node in enumerate(nodes):
            g.node.insert(at + i, node)
        g.node.remove(rs)
        g.node.remove(q)
        if len(users[dq.output[0]]) == 1:  # the DequantizeLinear fed only the Resize
            g.node.remove(dq)
        rewritten += 1
    if rewritten:
        used = {x for n in g.node for x in n.input}
        unused = [t for t in g.initializer if t.name not in used]  # the Resize scales
        for t in unused:
            g.initializer.remove(t)
        onnx.checker.check_model(model)
        onnx.save(model, str(model_path))
    return rewritten


def space_to_depth_stem(model_path: Path) -> bool:
    """Run the first convolution (3x3, stride 2, on the 3 colour planes) as a 2x2 stride-1
    convolution on 2x2 pixel blocks: a ``SpaceToDepth`` of the input, then the same weights
    rearranged over its 12 channels (zeros where a 2x2 kernel reaches past the 3x3 one).

    The two compute the same sums from the same quantised weights, so the outputs are
    bit-identical; ORT's QLinearConv is poor at 3 input channels (11 GMAC/s at 1 thread on an
    AVX-512 VNNI Xeon, against ~250 for the later layers), and this stem's convolution runs in
    half the time (4.7 -> 2.2 ms; docs/perception.md, *INT8 export*). Returns False (model
    unchanged) unless the graph input feeds, through at most a QuantizeLinear and a
    DequantizeLinear, one such Conv whose weights are an initializer (or its
    DequantizeLinear, per output channel).
    """
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(model_path))
    g = model.graph
    inp = g.input[0]
    dims = [d.dim_value for d in inp.type.tensor_type.shape.dim]
    if len(dims) != 4 or dims[1] != 3 or dims[2] % 2 or dims[3] % 2 or 0 in dims:
        return False
    users = _users(g)
    producers = {o: n for n in g.node for o in n.output}
    inits = {t.name: t for t in g.initializer}
    # graph input -> [QuantizeLinear] -> [DequantizeLinear] -> Conv
    chain, tensor = [], inp.name
    while len(users.get(tensor, [])) == 1 and users[tensor][0].op_type in (
        "QuantizeLinear",
        "DequantizeLinear",
    ):
        chain.append(users[tensor][0])
        tensor = chain[-1].output[0]
    conv = users.get(tensor, [None])[0]
    if conv is None or conv.op_type != "Conv" or len(users[tensor]) != 1 or len(chain) > 2:
        return False
    attrs = {a.name: helper.get_attribute_value(a) for a in conv.attribute}
    if (
        list(attrs.get("kernel_shape", [3, 3])) != [3, 3]  # absent: the weights' (checked below)
        or list(attrs.get("strides", [1, 1])) != [2, 2]
        or list(attrs.get("pads", [0, 0, 0, 0])) != [1, 1, 1, 1]
        or list(attrs.get("dilations", [1, 1])) != [1, 1]
        or attrs.get("group", 1) != 1
        or attrs.get("auto_pad", b"NOTSET") not in (b"NOTSET", "NOTSET")
    ):
        return False
    w_name = conv.input[1]
    w_dq = producers.get(w_name)
    if w_dq is not None:  # QDQ: DequantizeLinear(int8 weights, per-channel scales, axis 0)
        axis = next((helper.get_attribute_value(a) for a in w_dq.attribute if a.name == "axis"), 1)
        if w_dq.op_type != "DequantizeLinear" or axis != 0 or len(users[w_name]) != 1:
            return False
        w_name = w_dq.input[0]
    if w_name not in inits or len(users[w_name]) != 1:
        return False
    w = numpy_helper.to_array(inits[w_name])
    if w.shape[1:] != (3, 3, 3):
        return False
    # SpaceToDepth (DCR): channel (dy * 2 + dx) * 3 + c holds pixel (2i + dy, 2j + dx) of
    # plane c. Tap ky of the 3x3 kernel reads row 2i - 1 + ky = 2(i + a) + dy, so it becomes
    # tap a + 1 of a 2x2 kernel over block rows i - 1, i, on channel block dy (pad 1 on top).
    w2 = np.zeros((w.shape[0], 2, 2, 3, 2, 2), w.dtype)  # out, dy, dx, c, ky', kx'
    for ky in range(3):
        a_y, dy = divmod(ky - 1, 2)
        for kx in range(3):
            a_x, dx = divmod(kx - 1, 2)
            w2[:, dy, dx, :, a_y + 1, a_x + 1] = w[:, :, ky, kx]
    inits[w_name].CopyFrom(numpy_helper.from_array(w2.reshape(w.shape[0], 12, 2, 2), w_name))
    s2d_out = inp.name + "_space_to_depth"
    first = chain[0] if chain else conv
    first.input[list(first.input).index(inp.name)] = s2d_out
    g.node.insert(
        list(g.node).index(first),
        helper.make_node("SpaceToDepth", [inp.name], [s2d_out], blocksize=2, name=s2d_out),
    )
    del conv.attribute[:]
    conv.attribute.extend(
        [
            helper.make_attribute("kernel_shape", [2, 2]),
            helper.make_attribute("strides", [1, 1]),
            helper.make_attribute("pads", [1, 1, 0, 0]),
            helper.make_attribute("dilations", [1, 1]),
            helper.make_attribute("group", 1),
        ]
    )
    stale = {n.output[0] for n in chain}  # their shapes changed: let ORT infer them again
    kept = [vi for vi in g.value_info if vi.name not in stale]
    del g.value_info[:]
    g.value_info.extend(kept)
    onnx.checker.check_model(model)
    onnx.save(model, str(model_path))
    return True


def quantize_int8(
    fp32: Path,
    out: Path,
    images,
    imgsz: int,
    scope: str = DEFAULT_SCOPE,
    uint8_input: bool = True,
    space_to_depth: bool = True,
    reduce_range: bool = False,
) -> Path:
    """Static INT8 QDQ quantisation, calibrated on ``images``.

    ``scope="conv"`` quantises Conv and MatMul only. Quantising every op (Concat, Sigmoid, the
    box decode arithmetic, TopK/Gather of the end-to-end head) breaks the decoded boxes;
    Conv/MatMul keeps the post-processing in fp32. ``scope="backbone"`` also quantises the
    element-wise ops between the convolutions but still leaves the head's decode in fp32
    (:func:`head_decode_nodes`): ~1.6x faster than ``conv`` on an AVX-512 VNNI CPU here. On a
    random-weight YOLOv10n with BatchNorm statistics from the calibration images (the only
    model available here) both scopes differ from fp32 by about the same amount
    (:func:`compare_with_fp32`, printed after each export); validate on your own data.

    The input is quantised with scale 1/255 and zero point 0 (exact for pixel / 255) and, with
    ``uint8_input``, the model then takes the uint8 grey levels themselves
    (:func:`pixel_input`): the same outputs, without the float conversion on either side.
    With ``space_to_depth`` the first convolution reads 2x2 pixel blocks
    (:func:`space_to_depth_stem`): the same outputs again, 1-2 ms sooner at 1 thread.

    ``reduce_range`` quantises the weights to 7 bits ([-64, 64]). x86 CPUs without VNNI (AVX2
    only) multiply uint8 activations by int8 weights in pairs summed in saturating 16-bit
    arithmetic (``vpmaddubsw``); 8-bit weights can overflow it (2 x 255 x 127 > 32767), 7-bit
    ones cannot. The key ``saccade_int8_weight_bits`` in the model's metadata records which.
    """
    import onnxruntime as ort
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    sys.path.insert(0, str(REPO))
    from saccade_ros.perception.preprocess import letterbox

    input_name = (
        ort.InferenceSession(str(fp32), providers=["CPUExecutionProvider"]).get_inputs()[0].name
    )
    tensors = [letterbox(img, enc, (imgsz, imgsz))[0] for img, enc in images]

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter(tensors)

        def get_next(self):
            t = next(self._it, None)
            return None if t is None else {input_name: t}

    pre = out.with_suffix(".pre.onnx")
    try:
        quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
        src = pre
        rewrite_inner_softmax(pre)  # no-op for files this script exported
    except Exception as exc:  # pre-processing is an optimisation, not a requirement
        _LOG.warning("quant_pre_process failed (%s); quantising the raw export", exc)
        src = fp32
    quantize_static(
        str(src),
        str(out),
        Reader(),
        quant_format=QuantFormat.QDQ,
        op_types_to_quantize=INT8_OPS[scope],
        nodes_to_exclude=head_decode_nodes(src) if scope != "conv" else None,
        per_channel=True,
        reduce_range=reduce_range,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        calibrate_method=CalibrationMethod.MinMax,
        extra_options={
            "TensorQuantOverrides": {
                input_name: [{"scale": np.array(PIXEL_SCALE), "zero_point": np.array(0, np.uint8)}]
            }
        },
    )
    pre.unlink(missing_ok=True)
    if uint8_input and not pixel_input(out):
        _LOG.warning("%s: the input could not be made uint8; it keeps float input", out.name)
    if space_to_depth and not space_to_depth_stem(out):
        _LOG.warning("%s: no 3x3 stride-2 first convolution; its stem is left as it is", out.name)
    _LOG.info(
        "%s: %d nearest upsamplings run as uint8 broadcasts", out.name, upsample_as_expand(out)
    )
    _copy_metadata(fp32, out, {WEIGHT_BITS_KEY: "7" if reduce_range else "8"})
    return out


#: Metadata key of the INT8 exports: the bits their int8 weights use ("8" or "7").
WEIGHT_BITS_KEY = "saccade_int8_weight_bits"


def _copy_metadata(src: Path, dst: Path, extra: dict[str, str] | None = None) -> None:
    """Carry Ultralytics' metadata_props (names, imgsz, end2end) over to the quantised model,
    plus ``extra`` keys."""
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(src), load_external_data=False).metadata_props}
    meta.update(extra or {})
    model = onnx.load(str(dst))
    have = {p.key for p in model.metadata_props}
    for k, v in meta.items():
        if k not in have:
            p = model.metadata_props.add()
            p.key, p.value = k, v
    onnx.save(model, str(dst))


def export_litert(
    model, out_dir: Path, name: str, imgsz: int, tensors: list[np.ndarray] | None
) -> Path:
    """Ultralytics' LiteRT export through litert-torch; INT8 when calibration tensors are given.

    fp32 keeps the end-to-end head (``[1, 300, 6]``, boxes in input pixels). Ultralytics 8.4
    exports static INT8 (int8 weights and activations, fp32 graph input/output, calibrated
    with ai-edge-quantizer) only with the one-to-many head (``[1, 84, 8400]``, boxes
    normalised to the input; the detector runs NMS), because int8 activations collapse the
    end-to-end class-index output. Calibration uses ``tensors`` (the letterboxed images of
    ``--calib-dir`` or the scikit-image samples) instead of Ultralytics' dataset download.
    Writes ``<name>.tflite`` or ``<name>_int8.tflite`` in ``out_dir``.
    """
    import torch
    from ultralytics.engine import exporter

    kwargs = dict(format="litert", imgsz=imgsz, nms=False, batch=1)
    original = exporter.Exporter.get_int8_calibration_dataloader
    if tensors is not None:
        batches = [
            {"img": torch.from_numpy(np.rint(t * 255.0).clip(0, 255).astype(np.uint8))}
            for t in tensors
        ]
        # Ultralytics divides the calibration images by 255; this replaces its dataset loader.
        exporter.Exporter.get_int8_calibration_dataloader = lambda self, prefix="": batches
        kwargs.update(quantize=8, data="calibration-images-from-export_yolo")
    try:
        path = Path(model.export(**kwargs))
    finally:
        exporter.Exporter.get_int8_calibration_dataloader = original
    dst = out_dir / f"{name}{'_int8' if tensors is not None else ''}.tflite"
    if path.resolve() != dst.resolve():
        shutil.move(str(path), dst)
    return dst


def compare_litert_with_onnx(
    onnx_path: Path, tflite_path: Path, images, threshold: float = 0.05
) -> dict[str, float]:
    """Run both models through the project's Detector on ``images`` and compare detections.

    Each ONNX detection is matched to the LiteRT detection of the same class with the highest
    IoU (>= 0.5). Returns counts and the median and largest box-corner difference (normalised
    image coordinates) and score difference over the matched pairs; ``{}`` when ai-edge-litert or
    onnxruntime is missing. The fp32 export has the same end-to-end head as the ONNX model,
    so its detections should agree to float rounding; the INT8 export uses the one-to-many
    head and NMS, so only its strong detections are expected to match.
    """
    sys.path.insert(0, str(REPO))
    try:
        from saccade_ros.perception.decoders import box_iou
        from saccade_ros.perception.detector import Detector, DetectorConfig
        from saccade_ros.perception.engines import EngineConfig

        def detector(backend: str, path: Path) -> Detector:
            return Detector(
                DetectorConfig(
                    backend=backend,
                    model_path=str(path),
                    score_threshold=threshold,
                    engine=EngineConfig(threads=1),
                )
            )

        onnx_det, lite_det = detector("onnx", onnx_path), detector("tflite", tflite_path)
    except Exception as exc:  # ModelError, ImportError: skip the check, say why
        _LOG.warning("LiteRT vs ONNX check skipped: %s", exc)
        return {}
    n_onnx = n_lite = 0
    box_err: list[float] = []
    score_err: list[float] = []
    for img, enc in images:
        a, _ = onnx_det.detect(img, enc)
        b, _ = lite_det.detect(img, enc)
        n_onnx += len(a.score)
        n_lite += len(b.score)
        for i in range(len(a.score)):
            same = np.flatnonzero(b.class_id == a.class_id[i])
            if not same.size:
                continue
            iou = box_iou(a.xyxy[i], b.xyxy[same])
            j = same[int(np.argmax(iou))]
            if iou.max() < 0.5:
                continue
            box_err.append(float(np.abs(a.xyxy[i] - b.xyxy[j]).max()))
            score_err.append(abs(float(a.score[i]) - float(b.score[j])))
    return dict(
        n_onnx=n_onnx,
        n_lite=n_lite,
        matched=len(box_err),
        box_median=float(np.median(box_err)) if box_err else 0.0,
        box_max=max(box_err, default=0.0),
        score_median=float(np.median(score_err)) if score_err else 0.0,
        score_max=max(score_err, default=0.0),
        threshold=threshold,
    )


def main(argv: list[str] | None = None) -> int:
    """Parse arguments and run the requested exports."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--weights", help="your own YOLOv10 .pt file")
    src.add_argument(
        "--from-onnx",
        default="",
        help="quantise an existing fp32 .onnx export only (needs onnxruntime, not torch)",
    )
    src.add_argument(
        "--random-weights",
        action="store_true",
        help="build the architecture with random weights (speed/memory only, no download)",
    )
    parser.add_argument("--arch", default="yolov10n.yaml", help="architecture for --random-weights")
    parser.add_argument("--imgsz", type=int, default=640, help="square input side (multiple of 32)")
    parser.add_argument(
        "--out-dir", default=str(REPO / "models"), help="output folder (default: models/ here)"
    )
    parser.add_argument("--name", default="", help="output base name (default: from weights)")
    parser.add_argument("--opset", type=int, default=0, help="ONNX opset (0: Ultralytics default)")
    parser.add_argument("--int8", action="store_true", help="also write static INT8 QDQ")
    parser.add_argument(
        "--int8-scope",
        choices=sorted(INT8_OPS),
        default=DEFAULT_SCOPE,
        help="backbone (default): convs and the ops between them, head decode in fp32;"
        " conv: Conv/MatMul only (writes <name>_int8_conv.onnx)",
    )
    parser.add_argument(
        "--int8-float-input",
        action="store_true",
        help="keep the INT8 model's float [0, 1] input (default: uint8 grey levels, faster;"
        " saccade_ros reads both)",
    )
    parser.add_argument(
        "--no-space-to-depth",
        action="store_true",
        help="keep the INT8 model's first convolution as exported (default: it reads 2x2 pixel"
        " blocks through a SpaceToDepth, the same outputs, faster on ORT's CPU provider)",
    )
    parser.add_argument(
        "--reduce-range",
        action="store_true",
        help="INT8 weights in 7 bits: for x86 CPUs without VNNI (AVX2 only), whose INT8"
        " kernels can overflow with 8-bit weights (default: 8 bits, for VNNI x86 and ARM)",
    )
    parser.add_argument(
        "--stock-head",
        action="store_true",
        help="export Ultralytics' end-to-end head as it is, decoding every anchor (default: it"
        " decodes only the detections it keeps, the same output, checked at export)",
    )
    parser.add_argument("--calib-dir", default="", help="folder of calibration images")
    parser.add_argument("--calib-count", type=int, default=12, help="calibration images to use")
    parser.add_argument("--litert", action="store_true", help="also export LiteRT (.tflite)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    _LOG.setLevel(logging.INFO)
    if args.imgsz <= 0 or args.imgsz % 32:
        parser.error(f"--imgsz must be a positive multiple of 32, got {args.imgsz}")

    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cache: list = []

    def images():  # loaded once, when first needed
        if not cache:
            cache.extend(calibration_images(args.calib_dir or None, args.calib_count))
        return cache

    if args.from_onnx:
        fp32 = Path(args.from_onnx)
        if not fp32.is_file():
            parser.error(f"--from-onnx file {fp32} does not exist")
        if args.litert or args.stock_head:
            parser.error(
                "--litert and --stock-head need --weights or --random-weights (they export from"
                " PyTorch)"
            )
        name = args.name or fp32.stem
        args.int8 = True
    else:
        name = args.name or (
            Path(args.arch).stem + "_random" if args.random_weights else Path(args.weights).stem
        )
        model = build_model(args.weights, args.random_weights, args.arch, copy=True)
        if args.random_weights:
            recalibrate_batchnorm(model, letterboxed(images(), args.imgsz))
            pt = out_dir / f"{name}.pt"
            model.save(str(pt))  # the PyTorch baseline of the benchmark
            # Ultralytics stores .pt weights in fp16: export from the file itself, so that the
            # ONNX/LiteRT files and the PyTorch baseline hold exactly the same weights.
            model = build_model(str(pt), False, args.arch)
            _LOG.info("wrote %s (BatchNorm statistics from the calibration images)", pt.name)
        fp32 = export_onnx(
            model,
            out_dir / f"{name}.onnx",
            args.imgsz,
            args.opset or None,
            None if args.stock_head else letterboxed(images(), args.imgsz),
        )
        _LOG.info("wrote %s", fp32)
    if args.int8:
        suffix = "_int8" if args.int8_scope == DEFAULT_SCOPE else f"_int8_{args.int8_scope}"
        q = quantize_int8(
            fp32,
            out_dir / f"{name}{suffix}.onnx",
            images(),
            args.imgsz,
            args.int8_scope,
            uint8_input=not args.int8_float_input,
            space_to_depth=not args.no_space_to_depth,
            reduce_range=args.reduce_range,
        )
        _LOG.info("wrote %s (calibrated on %d images)", q, args.calib_count)
        from saccade_ros.perception.engines import cpu_flags, int8_pair_sums_saturate

        if not args.reduce_range and int8_pair_sums_saturate(*cpu_flags()):
            _LOG.warning(
                "this CPU has no VNNI: ONNX Runtime's INT8 kernels here can clip sums of 8-bit"
                " weights (the comparison below includes that). To deploy on such a CPU,"
                " export with --reduce-range; keep 8-bit weights for VNNI x86 and ARM"
            )
        err = compare_with_fp32(fp32, q, letterboxed(images(), args.imgsz))
        if err:
            _LOG.info(
                "%s vs fp32 on the calibration images, all anchors before top-k: box error"
                " median %.2f / p99 %.2f / max %.2f px; score error median %.4f / p99 %.4f /"
                " max %.4f (spread of the best class score %.4f); top-100 anchors shared %.0f%%",
                q.name,
                err["box_px_median"],
                err["box_px_p99"],
                err["box_px_max"],
                err["score_median"],
                err["score_p99"],
                err["score_max"],
                err["score_spread"],
                100 * err["top100_overlap"],
            )
    if args.litert:
        tensors = letterboxed(images(), args.imgsz)
        runs = [None, tensors] if args.int8 else [None]
        for calib in runs:
            try:
                lite = export_litert(model, out_dir, name, args.imgsz, calib)
            except Exception as exc:
                _LOG.error(
                    "LiteRT export failed (%s: %s). It needs the LiteRT tooling in this venv:"
                    " pip install -r scripts/requirements-litert.txt (see its header)",
                    type(exc).__name__,
                    exc,
                )
                return 1
            _LOG.info("wrote %s", lite)
            err = compare_litert_with_onnx(fp32, lite, images())
            if err:
                _LOG.info(
                    "%s vs %s through the Detector on the calibration images: %d vs %d"
                    " detections >= %.2f, %d matched (same class, IoU >= 0.5); box corner"
                    " difference median %.4f / max %.4f (normalised; max %.2f px at %d), score"
                    " difference median %.4f / max %.4f",
                    lite.name,
                    fp32.name,
                    err["n_lite"],
                    err["n_onnx"],
                    err["threshold"],
                    err["matched"],
                    err["box_median"],
                    err["box_max"],
                    err["box_max"] * args.imgsz,
                    args.imgsz,
                    err["score_median"],
                    err["score_max"],
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
