#!/usr/bin/env python3
"""Detector benchmark: each engine, the yolo_detector node over DDS and PyTorch, per frame size.

Every measurement is a fresh process (its peak RSS is that engine's alone), 1 warm-up then
``--runs`` timed frames on the same camera-like image, at ``--threads`` (default 1):

- ``pytorch``      Ultralytics eager ``predict`` of the same weights (the baseline), in the
                   export venv (``--export-python``, default ``.venv-export/bin/python``)
- ``onnx-fp32``    the Detector, backend onnx, on the fp32 export (stock ONNX Runtime)
- ``onnx-int8``    the same on the static INT8 export (uint8 grey-level input)
- ``tflite-fp32``, ``tflite-int8``  backend tflite, when the ``.tflite`` files exist
- ``ssd``          the offline default (packaged SSDLite person detector, OpenCV dnn)
- ``node-int8``    the yolo_detector node as its own process on the INT8 model: a probe
                   publishes a frame over DDS on loopback and times it until the detections
                   with its stamp arrive, one frame at a time; the probe, like the camera
                   driver in the agent, uses the shared-memory Fast DDS profile

Rows run interleaved, ``--rounds`` times (PyTorch, then the node, then the engines, per frame
size), so that load from other jobs lands on all of them; the runs are pooled. The result goes
to ``benchmarks/<machine>/detector.json`` (and ``benchmarks/README.md``). Model files are
``models/<name>{.onnx,_int8.onnx,.pt,.tflite,_int8.tflite}`` in the checkout; the random-weight
YOLOv10n set is exported with the export venv when missing::

    bash scripts/setup_env.sh --export
    .venv/bin/python scripts/bench_detector.py --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEFAULT_NAME = "yolov10n_random"  # what scripts/export_yolo.py --random-weights writes
PYTORCH_ROW, NODE_ROW = "pytorch", "node-int8"
STAGES = ("pre", "inference", "post", "total")


# --- workers: each runs in a fresh process and prints one JSON line -----------------------
def test_frame(size: str) -> np.ndarray:
    """A ``WxH`` BGR camera-like frame: scikit-image's astronaut, read with OpenCV from its data
    folder without importing scikit-image (~30 MB of RSS); a fixed random texture without it."""
    import importlib.util

    import cv2

    spec = importlib.util.find_spec("skimage")
    img = None
    for loc in (spec.submodule_search_locations or []) if spec else []:
        img = cv2.imread(str(Path(loc) / "data" / "astronaut.png"), cv2.IMREAD_COLOR)
        if img is not None:
            break
    if img is None:
        img = np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    w, h = (int(v) for v in size.split("x"))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)


def _append(stages: dict[str, list[float]], *ms: float) -> None:
    for key, value in zip(STAGES, ms, strict=True):
        stages[key].append(float(value))


def worker_pytorch(args) -> dict:
    """Ultralytics ``predict`` with the settings of the ONNX export: end-to-end head (nms=False,
    which also keeps torchvision unloaded), letterboxed to the full 640x640 (rect=False)."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_AUTOINSTALL", "false")
    import torch
    from ultralytics import YOLO

    torch.set_num_threads(args.threads)
    model, frame = YOLO(args.model), test_frame(args.frame)
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    for i in range(args.runs + 1):
        t0 = time.perf_counter()
        (r,) = model.predict(
            frame, imgsz=640, conf=0.25, verbose=False, device="cpu", nms=False, rect=False
        )
        total = (time.perf_counter() - t0) * 1e3
        if i == 0:  # Ultralytics' select_device resets the threads on the first predict
            torch.set_num_threads(args.threads)
            continue
        speed = r.speed  # Ultralytics' own ms per stage
        _append(stages, speed["preprocess"], speed["inference"], speed["postprocess"], total)
    return stages


def worker_engine(args) -> dict:
    """The package's Detector (preprocess -> run -> postprocess, each timed)."""
    from saccade_ros.perception.detector import Detector, DetectorConfig
    from saccade_ros.perception.engines import EngineConfig

    cfg = DetectorConfig(
        backend=args.worker,
        model_path=args.model,
        score_threshold=0.25,
        engine=EngineConfig(threads=args.threads),
    )
    det, frame = Detector(cfg), test_frame(args.frame)
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    for i in range(args.runs + 1):
        t0 = time.perf_counter()
        _, t = det.detect(frame, "bgr8")
        total = (time.perf_counter() - t0) * 1e3
        if i:
            _append(stages, t.preprocess_ms, t.run_ms, t.postprocess_ms, total)
    return {**stages, "providers": det.providers}


def worker_node(args) -> dict:
    """Start the node, publish frames one at a time, time each until its detections arrive."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image, PointCloud2

    from saccade_ros.resources import DDS_PROFILE_VARS
    from saccade_ros.ros import msgs, qos

    node_env = dict(os.environ)  # the node only subscribes: no shared-memory profile of its own
    for var in DDS_PROFILE_VARS:
        node_env.pop(var, None)
    params = {"backend": "onnx", "model_path": args.model, "threads": args.threads}
    params.update({"classes": "['*']", "score_threshold": 0.25, "diagnostics_period": 0.5})
    cmd = [sys.executable, "-m", "saccade_ros.nodes.yolo_detector", "--ros-args"]
    for key, value in params.items():
        cmd += ["-p", f"{key}:={value}"]
    log = tempfile.NamedTemporaryFile(prefix="bench_node_", suffix=".log", delete=False)
    proc = subprocess.Popen(cmd, env=node_env, stdout=log, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench_probe", namespace="/saccade", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got: dict[float, float] = {}
    pub = node.create_publisher(Image, "image_raw", qos.image_qos())
    node.create_subscription(
        PointCloud2,
        "detections",
        lambda m: got.setdefault(msgs.stamp_to_sec(m.header.stamp), time.perf_counter()),
        qos.DETECTIONS_QOS,
    )
    diag: list = []
    node.create_subscription(DiagnosticArray, "diagnostics", diag.append, qos.DIAGNOSTICS_QOS)

    def spin_until(done, seconds: float) -> bool:
        limit = time.monotonic() + seconds
        while not done() and time.monotonic() < limit and proc.poll() is None:
            ex.spin_once(timeout_sec=0.01)
        return done()

    try:
        if not spin_until(lambda: pub.get_subscription_count() > 0, 60):
            raise RuntimeError(f"the node did not subscribe; its log: {log.name}")
        frame, total = test_frame(args.frame), []
        for i in range(args.runs + 1):
            stamp = 1000.0 + i
            msg = msgs.image_to_msg(frame, "bgr8", msgs.make_header(stamp, "camera"))
            t0 = time.perf_counter()
            pub.publish(msg)
            if not spin_until(lambda s=stamp: s in got, 20):
                raise RuntimeError(f"no detections for frame {i}; the node's log: {log.name}")
            if i:
                total.append((got[stamp] - t0) * 1e3)
        with open(f"/proc/{proc.pid}/status") as f:
            hwm_kb = next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:"))
        n = len(diag)
        spin_until(lambda: len(diag) > n, 3)  # a diagnostics message covering every frame
        inside = next(iter(msgs.diagnostics_from_msg(diag[-1]).values())) if diag else {}
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    stages = {"total": total, "rss_mb": hwm_kb / 1024.0}
    for stage, key in (("pre", "preprocess"), ("inference", "inference"), ("post", "postprocess")):
        if f"{key}_ms_median" in inside:  # the node's own medians (diagnostics)
            stages[stage] = [float(inside[f"{key}_ms_median"])]
    return stages


WORKERS = {"pytorch": worker_pytorch, "node": worker_node}


# --- the run -------------------------------------------------------------------------------
def run_worker(python: str, kind: str, model: str, frame: str, args) -> dict:
    """One measurement in a fresh process, on a ROS domain of its own; its result or an error."""
    env = dict(
        os.environ,
        PYTHONPATH=str(REPO),
        OMP_NUM_THREADS=str(args.threads or os.cpu_count() or 1),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 200)),
        ROS_LOG_DIR=tempfile.mkdtemp(prefix="bench_roslog_"),
    )
    if kind == "node":
        from saccade_ros.resources import with_shm_dds_profile

        env = with_shm_dds_profile(env)
    cmd = [python, str(Path(__file__).resolve()), "--worker", kind, "--model", model]
    cmd += ["--frame", frame, "--runs", str(args.runs), "--threads", str(args.threads)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode or not lines:
        return {"error": (proc.stderr or proc.stdout).strip()[-800:]}
    return json.loads(lines[-1])


def plan(models: Path, name: str, export_python: str) -> list[tuple[str, str, str, str]]:
    """The rows to measure: (label, python, worker, model file)."""
    import importlib.util

    here = sys.executable
    fp32, int8, pt = (models / f"{name}{s}" for s in (".onnx", "_int8.onnx", ".pt"))
    rows = []
    if export_python:
        rows.append((PYTORCH_ROW, export_python, "pytorch", str(pt)))
    rows += [(NODE_ROW, here, "node", str(int8)), ("onnx-fp32", here, "onnx", str(fp32))]
    rows.append(("onnx-int8", here, "onnx", str(int8)))
    if importlib.util.find_spec("ai_edge_litert") is not None:
        for suffix in ("", "_int8"):
            lite = models / f"{name}{suffix}.tflite"
            if lite.is_file():
                rows.append((f"tflite-{'int8' if suffix else 'fp32'}", here, "tflite", str(lite)))
    rows.append(("ssd", here, "ssd", ""))
    return rows


def ensure_models(models: Path, name: str, export_python: str) -> None:
    """Export the random-weight YOLOv10n set when a file of it is missing."""
    need = [models / f"{name}{s}" for s in (".onnx", "_int8.onnx")]
    if export_python:
        need.append(models / f"{name}.pt")
    if all(p.is_file() for p in need):
        return
    missing = ", ".join(str(p.relative_to(REPO)) for p in need if not p.is_file())
    if name != DEFAULT_NAME or not export_python:
        raise SystemExit(
            f"missing {missing}: export them with scripts/export_yolo.py (docs/perception.md)"
        )
    print(f"exporting the random-weight YOLOv10n ({missing} missing)", file=sys.stderr)
    cmd = [export_python, str(REPO / "scripts" / "export_yolo.py"), "--random-weights", "--int8"]
    subprocess.run([*cmd, "--out-dir", str(models)], check=True)


def pooled(results: list[dict]) -> dict:
    """Median and p90 of each stage over the runs of every round; peak RSS; round medians."""
    out: dict = {"rss_mb": max(r["rss_mb"] for r in results)}
    for stage in STAGES:
        values = [v for r in results for v in r.get(stage, [])]
        if values:
            out[f"{stage}_ms"] = float(np.median(values))
            out[f"{stage}_p90_ms"] = float(np.percentile(values, 90))
    out["round_medians_ms"] = [float(np.median(r["total"])) for r in results]
    if "providers" in results[0]:
        out["providers"] = ",".join(results[0]["providers"])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20, help="timed frames per row and round")
    p.add_argument("--rounds", type=int, default=3, help="interleaved repeats, runs pooled")
    p.add_argument("--threads", type=int, default=1, help="inference threads (0 = all cores)")
    p.add_argument("--frames", default="1280x720,640x480", help="comma list of WxH frame sizes")
    p.add_argument("--models-dir", default=str(REPO / "models"), help="folder of the models")
    p.add_argument("--name", default=DEFAULT_NAME, help="model base name in --models-dir")
    p.add_argument(
        "--export-python",
        default=str(REPO / ".venv-export" / "bin" / "python"),
        help="python with torch + ultralytics, for the PyTorch row ('' leaves it out)",
    )
    p.add_argument("--no-write", action="store_true", help="print only, write no result file")
    p.add_argument("--worker", default="", help=argparse.SUPPRESS)
    p.add_argument("--model", default="", help=argparse.SUPPRESS)
    p.add_argument("--frame", default="1280x720", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        result = WORKERS.get(args.worker, worker_engine)(args)
        result.setdefault("rss_mb", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
        print(json.dumps(result))
        return 0

    export_python = args.export_python if Path(args.export_python or "/-").is_file() else ""
    if args.export_python and not export_python:
        print(f"no {args.export_python}: no PyTorch row (setup_env.sh --export)", file=sys.stderr)
    models = Path(args.models_dir).resolve()
    ensure_models(models, args.name, export_python)
    frames = [f.strip() for f in args.frames.split(",") if f.strip()]
    rows = plan(models, args.name, export_python)
    measured: dict[tuple[str, str], list[dict]] = {}
    loads = [os.getloadavg()[0]]
    for rnd in range(args.rounds):
        for frame in frames:
            for label, python, worker, model in rows:
                res = run_worker(python, worker, model, frame, args)
                loads.append(os.getloadavg()[0])
                if "error" in res:
                    print(f"{label} {frame} round {rnd}: FAILED {res['error']}", file=sys.stderr)
                    continue
                measured.setdefault((label, frame), []).append(res)
                print(
                    f"{label} {frame} round {rnd}: median {np.median(res['total']):.1f} ms,"
                    f" peak RSS {res['rss_mb']:.0f} MB (load {loads[-1]:.1f})",
                    file=sys.stderr,
                )
    table, notes = report(measured, rows, frames, args, loads)
    for row in table:
        print(json.dumps(row))
    for note in notes:
        print(note)
    if not args.no_write:
        from saccade_ros.bench.results import Results, write_results

        name = "detector" if args.threads == 1 else f"detector-{args.threads}t"
        title = f"Detector latency and memory at {args.threads or 'all'} thread(s)"
        columns = [("row", "row"), ("frame", "frame"), ("pre_ms", "pre ms")]
        columns += [("inference_ms", "inference ms"), ("post_ms", "post ms")]
        columns += [("total_ms", "total ms"), ("total_p90_ms", "total p90 ms")]
        columns += [("rss_mb", "peak RSS MB"), ("vs_pytorch", "x PyTorch")]
        res = Results(name, title, columns, table, notes)
        print(f"wrote {write_results(res, REPO).relative_to(REPO)}")
    return 0


def report(measured, rows, frames, args, loads) -> tuple[list[dict], list[str]]:
    """Result rows (one per measured row and frame size) and the notes that go with them."""
    table, notes = [], []
    for frame in frames:
        base = measured.get((PYTORCH_ROW, frame))
        base_ms = pooled(base)["total_ms"] if base else None
        for label, *_ in rows:
            if (label, frame) not in measured:
                continue
            row = {"row": label, "frame": frame, **pooled(measured[(label, frame)])}
            if base_ms and label != PYTORCH_ROW:
                row["vs_pytorch"] = round(base_ms / row["total_ms"], 2)
            table.append(row)
        node = measured.get((NODE_ROW, frame))
        if base and node and len(base) == len(node):
            per_round = [
                float(np.median(b["total"]) / np.median(n["total"]))
                for b, n in zip(base, node, strict=True)
            ]
            notes.append(
                f"{frame}: node-int8 is {base_ms / pooled(node)['total_ms']:.2f}x PyTorch eager"
                f" (per round {min(per_round):.2f}-{max(per_round):.2f}x), node peak RSS"
                f" {pooled(node)['rss_mb']:.0f} MB"
            )
    notes += [
        f"{args.rounds} interleaved rounds x {args.runs} frames after 1 warm-up, each row a fresh"
        " process; medians and p90 over the pooled frames",
        "node-int8: frame published -> detections received over DDS on loopback, one frame at a"
        " time; its pre/inference/post are the node's own medians (diagnostics)",
        "pytorch: Ultralytics predict (nms=False, rect=False, imgsz 640) of the same weights,"
        " pre/inference/post from its own timings",
        f"1-min load average during the run {min(loads):.1f}-{max(loads):.1f}",
    ]
    return table, notes


if __name__ == "__main__":
    sys.exit(main())
