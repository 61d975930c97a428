#!/usr/bin/env python3
"""Export YOLOv10n to ONNX (end-to-end head), optionally INT8 QDQ and LiteRT, for the detector.

Run it with the export tooling venv (see scripts/requirements-export.txt and the README,
section perception)::

    python3 -m venv /work/venv-export
    /work/venv-export/bin/pip install torch==2.13.0 torchvision==0.28.0   # first, from disk
    /work/venv-export/bin/pip install -r scripts/requirements-export.txt
    /work/venv-export/bin/python scripts/export_yolo.py --weights yolov10n.pt --int8
    /work/venv-export/bin/python scripts/export_yolo.py --random-weights --int8  # no download

Outputs in ``--out-dir`` (default ``models/``): ``<name>.onnx`` (fp32, ``[1, 300, 6]``
output, Ultralytics metadata kept), ``<name>_int8.onnx`` (static INT8 QDQ on Conv/MatMul only)
and, with ``--litert``, Ultralytics' LiteRT export.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
from pathlib import Path

import numpy as np

_LOG = logging.getLogger("export_yolo")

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


def build_model(weights: str | None, random_weights: bool, arch: str):
    """Load the user's ``.pt`` or build the architecture with random weights (no download)."""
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
    return YOLO(weights)


def export_onnx(model, out: Path, imgsz: int, opset: int | None) -> Path:
    """Export with the end-to-end (one-to-one, NMS-free) head and move the file to ``out``.

    Ultralytics 8.4 keeps the end-to-end head only when ``nms=False`` is passed; its default
    (``nms=None``) exports the one-to-many head that needs NMS ([1, 84, 8400]).
    """
    kwargs = dict(format="onnx", imgsz=imgsz, nms=False, dynamic=False, simplify=True, batch=1)
    if opset:
        kwargs["opset"] = opset
    path = Path(model.export(**kwargs))
    if path.resolve() != out.resolve():
        shutil.move(str(path), out)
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


#: Op types quantised per ``--int8-scope``. ``conv``: the safe default. ``backbone``: also the
#: SiLU (Sigmoid, Mul), Add, Concat, MaxPool, Resize and Split between the convolutions, so
#: activations stay int8 instead of being de- and re-quantised around every Conv.
INT8_OPS = {
    "conv": ["Conv", "MatMul"],
    "backbone": ["Conv", "MatMul", "Sigmoid", "Mul", "Add", "Concat", "MaxPool", "Resize", "Split"],
}


def head_decode_nodes(model_path: Path) -> list[str]:
    """Nodes of the detection head's decode (everything of the last module but its convs).

    Ultralytics names nodes ``/model.<i>/<branch>/...``; in the last module (the head) the
    ``cv2``/``cv3`` branches are the box and class convolutions, while the nodes directly in
    it and in ``dfl`` decode the boxes (DFL softmax, anchors, strides, sigmoid, top-k).
    """
    import re

    import onnx

    graph = onnx.load(str(model_path), load_external_data=False).graph
    index = [int(m.group(1)) for n in graph.node if (m := re.match(r"/model\.(\d+)/", n.name))]
    if not index:
        return []
    head = f"/model.{max(index)}/"
    return [
        n.name
        for n in graph.node
        if n.name.startswith(head) and (n.name.count("/") == 2 or n.name.startswith(head + "dfl/"))
    ]


def quantize_int8(fp32: Path, out: Path, images, imgsz: int, scope: str = "conv") -> Path:
    """Static INT8 QDQ quantisation, calibrated on ``images``.

    ``scope="conv"`` quantises Conv and MatMul only. Quantising every op (Concat, Sigmoid, the
    box decode arithmetic, TopK/Gather of the end-to-end head) breaks the decoded boxes;
    Conv/MatMul keeps the post-processing in fp32. ``scope="backbone"`` also quantises the
    element-wise ops between the convolutions but still leaves the head's decode in fp32
    (:func:`head_decode_nodes`): ~1.5x faster than ``conv`` on an AVX-512 VNNI CPU here, but
    its accuracy could not be checked without real weights: validate it on your own data.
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

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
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
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        calibrate_method=CalibrationMethod.MinMax,
    )
    pre.unlink(missing_ok=True)
    _copy_metadata(fp32, out)
    return out


def _copy_metadata(src: Path, dst: Path) -> None:
    """Carry Ultralytics' metadata_props (names, imgsz, end2end) over to the quantised model."""
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(src), load_external_data=False).metadata_props}
    model = onnx.load(str(dst))
    have = {p.key for p in model.metadata_props}
    for k, v in meta.items():
        if k not in have:
            p = model.metadata_props.add()
            p.key, p.value = k, v
    onnx.save(model, str(dst))


def export_litert(model, out_dir: Path, imgsz: int, int8: bool) -> Path:
    """Ultralytics' LiteRT export (needs its extra tooling: litert-torch, ai-edge-litert)."""
    kwargs = dict(format="litert", imgsz=imgsz, nms=False, batch=1)
    if int8:
        kwargs.update(quantize=8, data="coco8.yaml")
    path = Path(model.export(**kwargs))
    dst = out_dir / path.name
    if path.resolve() != dst.resolve():
        shutil.move(str(path), dst)
    return dst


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
    parser.add_argument("--out-dir", default="models", help="output folder")
    parser.add_argument("--name", default="", help="output base name (default: from weights)")
    parser.add_argument("--opset", type=int, default=0, help="ONNX opset (0: Ultralytics default)")
    parser.add_argument("--int8", action="store_true", help="also write static INT8 QDQ")
    parser.add_argument(
        "--int8-scope",
        choices=sorted(INT8_OPS),
        default="conv",
        help="conv: Conv/MatMul only (default); backbone: also the ops between them",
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
    if args.from_onnx:
        fp32 = Path(args.from_onnx)
        if not fp32.is_file():
            parser.error(f"--from-onnx file {fp32} does not exist")
        if args.litert:
            parser.error("--litert needs --weights or --random-weights (it exports from PyTorch)")
        name = args.name or fp32.stem
        args.int8 = True
    else:
        name = args.name or (
            Path(args.arch).stem + "_random" if args.random_weights else Path(args.weights).stem
        )
        model = build_model(args.weights, args.random_weights, args.arch)
        fp32 = export_onnx(model, out_dir / f"{name}.onnx", args.imgsz, args.opset or None)
        _LOG.info("wrote %s", fp32)
    if args.int8:
        images = calibration_images(args.calib_dir or None, args.calib_count)
        suffix = "_int8" if args.int8_scope == "conv" else f"_int8_{args.int8_scope}"
        q = quantize_int8(
            fp32, out_dir / f"{name}{suffix}.onnx", images, args.imgsz, args.int8_scope
        )
        _LOG.info("wrote %s (calibrated on %d images)", q, len(images))
    if args.litert:
        try:
            lite = export_litert(model, out_dir, args.imgsz, args.int8)
        except Exception as exc:
            _LOG.error(
                "LiteRT export failed (%s). It needs Ultralytics' LiteRT tooling:"
                " pip install litert-torch ai-edge-litert==2.3.0 into this venv",
                exc,
            )
            return 1
        _LOG.info("wrote %s", lite)
    return 0


if __name__ == "__main__":
    sys.exit(main())
