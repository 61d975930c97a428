#!/usr/bin/env python3
"""Benchmark the detector engines, each in a fresh process, and the node's end-to-end latency.

Every measurement runs in its own new Python process (so peak RSS is that engine's alone):
1 warm-up + N timed runs on the same camera-like frame, at 1 thread and at all cores. Rows:

- ``pytorch``   Ultralytics YOLOv10n eager ``predict`` (pre + model + post), the baseline;
                run with the export venv (``--export-python``, default /work/venv-export)
- ``ort-fp32``  this package's Detector, backend onnx, fp32 export (pre + run + post)
- ``ort-int8``  the same on the default static INT8 QDQ export, uint8 grey-level input
                (``-conv``: ``--int8-scope conv``; ``-floatin``: ``--int8-float-input``, the
                same model with the float [0, 1] input and its QuantizeLinear;
                ``-plainstem``: ``--no-space-to-depth``, the first convolution as exported;
                ``-stockhead``: ``--stock-head``, Ultralytics' head decoding all 8400 anchors;
                ``-nolookup``: the default model with ``silu_lookup`` off, its SiLUs run by
                ORT's QLinearSigmoid + QLinearMul instead of one table lookup)
- ``litert-*``  backend tflite (``ai-edge-litert``): ``-fp32`` the end-to-end export, ``-int8``
                the static INT8 one (one-to-many head + NMS), when the ``.tflite`` files are
                there or can be exported with ``--litert-python`` (default /work/venv-litert)
- ``ssd``       the offline default (packaged SSDLite person detector, OpenCV dnn)
- ``node-*``    the yolo_detector node over DDS on loopback: frame published -> detections
                received with that stamp, measured by a separate probe process. Both processes
                load ``--dds-profile`` (default ``config/fastdds_shm.xml``, Fast DDS with an
                8 MB shared-memory segment) in the probe, the image publisher; the node itself
                only receives images and runs without it (``--node-dds-profile``); ``*-udp``
                rows use Fast DDS's default transports in both. One frame at a time, except
                ``node-int8-30hz``: 300 frames streamed at 30 Hz like a camera (peak RSS
                with frames arriving during inference; latency of the frames processed);
                ``node-int8-glibcmem``: the node with ``frame_memory:=glibc`` (glibc's
                adaptive malloc instead of the default ``reuse``); ``node-int8-nolookup``:
                ``silu_lookup:=false``

Frames (``--frames``): 1280x720 (a Tapo HD stream) and 640x480 (the simulated camera); the
PyTorch baseline runs on each size, so every node row is compared with PyTorch on the same
frame. YOLOv10n uses random weights (speed and memory do not depend on them); models are
exported with scripts/export_yolo.py when ``--models-dir`` does not hold them yet.

``--paired`` measures only the latency target's two sides, PyTorch and ``node-int8``, frame
by frame in turn (one predict, then one node frame, alternating within ~0.1 s), so that both
see the same state of a shared machine; it prints the ratio of the medians and the median
(p10-p90) of the per-pair ratios. ``--denormals`` times only the PyTorch baseline with
denormal floats kept (PyTorch's default, what the baseline uses) and flushed to zero, in
alternating blocks in one process: how much of its time denormals cost on these weights.
``--torch-isa`` times only the PyTorch baseline with its defaults and with its kernels capped
at AVX2 (oneDNN's, ATen's, both), each in a fresh process, interleaved: whether the defaults
the baseline keeps are its fastest on this CPU.
``--mac-peak`` builds and runs ``scripts/mac_peak.c`` (needs a C compiler): one core's peak
fp32 FMA and uint8 x int8 multiply-accumulate rates, the ceilings of PyTorch's fp32 and ORT's
INT8 (x86 without VNNI) convolutions, and their ratio.

    .venv/bin/python scripts/bench_detector.py --runs 20 --rounds 2
    .venv/bin/python scripts/bench_detector.py --paired --runs 60 --rounds 2
    .venv/bin/python scripts/bench_detector.py --denormals --pin --runs 8
    .venv/bin/python scripts/bench_detector.py --torch-isa --runs 20 --rounds 2
    .venv/bin/python scripts/bench_detector.py --preprocess --frames 1280x720,640x480,1920x1080
    .venv/bin/python scripts/bench_detector.py --mac-peak
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import resource
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FP32, INT8 = "yolov10n_random.onnx", "yolov10n_random_int8.onnx"
TFLITE, TFLITE8 = "yolov10n_random.tflite", "yolov10n_random_int8.tflite"  # export_yolo --litert
INT8C = "yolov10n_random_int8_conv.onnx"  # export_yolo.py --int8-scope conv
INT8F = "yolov10n_random_floatin_int8.onnx"  # export_yolo.py --int8-float-input (old default)
INT8P = "yolov10n_random_plainstem_int8.onnx"  # export_yolo.py --no-space-to-depth
STOCK = "yolov10n_random_stockhead"  # export_yolo.py --stock-head: <STOCK>.onnx, <STOCK>_int8.onnx
PT = "yolov10n_random.pt"  # the same random weights, for the PyTorch baseline
NODE_DDS_PROFILE_VAR = "SACCADE_BENCH_NODE_DDS_PROFILE"


def test_frame(size: str = "1280x720") -> np.ndarray:
    """A ``WxH`` BGR camera-like frame (scikit-image's astronaut, resized).

    The PNG is read with OpenCV from scikit-image's data folder, without importing scikit-image
    (whose import alone adds ~30 MB to the peak RSS being measured).
    """
    import importlib.util

    import cv2

    spec = importlib.util.find_spec("skimage")
    img = None
    for loc in (spec.submodule_search_locations or []) if spec else []:
        img = cv2.imread(str(Path(loc) / "data" / "astronaut.png"), cv2.IMREAD_COLOR)
        if img is not None:
            break
    if img is None:  # no scikit-image: a fixed random texture
        img = np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    w, h = (int(v) for v in size.split("x"))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)


def peak_rss_mb() -> float:
    """This process's peak resident set size, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def summary(ms: list[float]) -> dict[str, float]:
    """Median, p90 and mean of a list of milliseconds."""
    a = np.asarray(ms, np.float64)
    return {
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "mean": float(a.mean()),
    }


# --- workers (each runs in a fresh process) -----------------------------------------------
def _pytorch_predictor(threads: int, model_path: str, frame_size: str):
    """Ultralytics eager ``predict`` on the benchmark frame, set up and warmed up once;
    returns a callable that runs one predict and gives its ms."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_AUTOINSTALL", "false")
    import torch
    from ultralytics import YOLO

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = YOLO(model_path or "yolov10n.yaml")
    frame = test_frame(frame_size)

    def predict() -> float:
        t0 = time.perf_counter()
        # nms=False selects the end-to-end (one-to-one, NMS-free) head, as in the ONNX export;
        # it also keeps predict() from importing torchvision (its PyPI wheel is a CUDA build).
        # rect=False letterboxes to the full 640x640, the static input of the ONNX export
        # (Ultralytics' default for .pt pads only to the stride: 640x384 for 1280x720).
        model.predict(
            frame, imgsz=640, conf=0.25, verbose=False, device="cpu", nms=False, rect=False
        )
        return (time.perf_counter() - t0) * 1e3

    predict()  # the warm-up
    # The first predict sets the device up, and Ultralytics' select_device then calls
    # torch.set_num_threads(os.cpu_count() - 1): 1 thread on a 2-core machine.
    torch.set_num_threads(threads)
    return predict


def worker_pytorch(threads: int, runs: int, model_path: str, frame_size: str) -> dict:
    """Ultralytics eager predict on the random-weight YOLOv10n ``.pt`` the ONNX came from."""
    predict = _pytorch_predictor(threads, model_path, frame_size)
    import torch

    ms = [predict() for _ in range(runs)]
    return {"ms": ms, "cpu_capability": torch.backends.cpu.get_cpu_capability()}


#: ``--denormals``: alternations of a block of predicts with denormals kept and one flushed.
DENORMAL_BLOCKS = 8


def worker_pytorch_denormals(threads: int, runs: int, model_path: str, frame_size: str) -> dict:
    """:func:`worker_pytorch`'s predict with denormal floats kept (PyTorch's default, the
    baseline) and flushed to zero (``torch.set_flush_denormal``), in alternating blocks of
    ``runs`` predicts in one process, so both see the same machine."""
    import torch

    predict = _pytorch_predictor(threads, model_path, frame_size)
    kept: list[float] = []
    flushed: list[float] = []
    try:
        for _ in range(DENORMAL_BLOCKS):
            for flush, out in ((False, kept), (True, flushed)):
                torch.set_flush_denormal(flush)
                predict()  # not timed: the first predict after the switch
                out += [predict() for _ in range(runs)]
    finally:
        torch.set_flush_denormal(False)
    return {"ms": kept, "ms_flushed": flushed}


def _detector_worker(
    threads: int, runs: int, backend: str, model: str, frame_size: str, silu_lookup: bool = True
) -> dict:
    sys.path.insert(0, str(REPO))
    from saccade_ros.perception.detector import Detector, DetectorConfig
    from saccade_ros.perception.engines import EngineConfig

    cfg = DetectorConfig(
        backend=backend,
        model_path=model,
        score_threshold=0.25,
        classes=(),
        engine=EngineConfig(threads=threads, silu_lookup=silu_lookup),
    )
    det = Detector(cfg)
    frame = test_frame(frame_size)
    ms, run_ms = [], []
    for i in range(runs + 1):
        t0 = time.perf_counter()
        _, timings = det.detect(frame, "bgr8")
        if i:
            ms.append((time.perf_counter() - t0) * 1e3)
            run_ms.append(timings.run_ms)
    lookups = getattr(det.engine, "silu_lookups", 0)
    return {"ms": ms, "run_ms": run_ms, "providers": det.providers, "silu_lookups": lookups}


def worker_ort(threads: int, runs: int, model: str, frame_size: str) -> dict:
    """Detector, backend onnx."""
    return _detector_worker(threads, runs, "onnx", model, frame_size)


def worker_ort_nolookup(threads: int, runs: int, model: str, frame_size: str) -> dict:
    """Detector, backend onnx, the model's SiLUs as exported (``silu_lookup`` off)."""
    return _detector_worker(threads, runs, "onnx", model, frame_size, silu_lookup=False)


def worker_litert(threads: int, runs: int, model: str, frame_size: str) -> dict:
    """Detector, backend tflite."""
    return _detector_worker(threads, runs, "tflite", model, frame_size)


def worker_ssd(threads: int, runs: int, _model: str, frame_size: str) -> dict:
    """Detector, backend ssd (the packaged person model)."""
    return _detector_worker(threads, runs, "ssd", "", frame_size)


#: The node's diagnostics a node row reports: callback -> detections published, and its
#: parts (received -> taken by the worker, reading + letterbox, inference, decode).
NODE_TIMINGS = (
    "latency_ms_median",
    "wait_ms_median",
    "preprocess_ms_median",
    "inference_ms_median",
    "postprocess_ms_median",
)


def worker_node(
    threads: int,
    runs: int,
    model: str,
    frame_size: str,
    stream_hz: float = 0.0,
    node_params: tuple[str, ...] = (),
    baseline=None,
) -> dict:
    """Start the node as a subprocess; publish frames; time until the matching detections.

    One frame at a time, each after the previous one's detections; with ``stream_hz``, like a
    camera instead: ``10 * stream_hz`` frames at that rate whatever the node does (it keeps
    only the newest), timing the frames it processed (their wait for the one before
    included) and reporting the share processed. ``baseline``, a callable returning ms, runs
    before each frame (one PyTorch predict in :func:`worker_paired`); its times come back
    as ``baseline_ms``.
    """
    sys.path.insert(0, str(REPO))
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image, PointCloud2

    from saccade_ros.ros import msgs, qos

    domain = random.SystemRandom().randint(1, 200)
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(domain),
        ROS_LOG_DIR=tempfile.mkdtemp(prefix="bench_roslog_"),
        PYTHONPATH=str(REPO),
    )
    backend = "ssd" if not model else ("tflite" if model.endswith(".tflite") else "onnx")
    cmd = [
        sys.executable,
        "-m",
        "saccade_ros.nodes.yolo_detector",
        "--ros-args",
        "-p",
        f"backend:={backend}",
        "-p",
        f"threads:={threads}",
        "-p",
        "classes:=['*']",
        "-p",
        "score_threshold:=0.25",
    ]
    if model:  # an empty value cannot be given on the command line; ssd needs none
        cmd += ["-p", f"model_path:={model}"]
    for param in node_params:
        cmd += ["-p", param]
    pin = pinned_cpus()
    if pin:
        cmd += ["-p", f"cpu_affinity:=[{pin[1]}]"]
    log = tempfile.NamedTemporaryFile(prefix="bench_node_", suffix=".log", delete=False)
    node_profile = os.environ.get(NODE_DDS_PROFILE_VAR, "")
    for var in DDS_PROFILE_VARS:
        env.pop(var, None)
        if node_profile:
            env[var] = node_profile
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    if pin:  # the probe, the camera's stand-in, on another CPU than the node
        os.sched_setaffinity(0, {pin[0]})
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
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
    diag: list = []  # the node's own view: image callback -> detections published
    node.create_subscription(DiagnosticArray, "diagnostics", diag.append, qos.DIAGNOSTICS_QOS)
    ms: list[float] = []
    try:
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        frame = test_frame(frame_size)
        extra: dict[str, float] = {}
        if stream_hz:
            ms, extra["processed"] = _stream(ex, pub, got, frame, stream_hz)
        base_ms: list[float] = []
        publish_ms: list[float] = []  # the probe's own publish() of each frame
        for i in range(0 if stream_hz else runs + 1):
            if baseline is not None:
                took = baseline()
                if i:
                    base_ms.append(took)
            stamp = 1000.0 + i
            msg = msgs.image_to_msg(frame, "bgr8", msgs.make_header(stamp, "camera"))
            t0 = time.perf_counter()
            pub.publish(msg)
            published = time.perf_counter()
            limit = time.monotonic() + 10
            while stamp not in got and time.monotonic() < limit:
                ex.spin_once(timeout_sec=0.01)
            if stamp not in got:
                raise RuntimeError(f"no detections for frame {i}; node log: {log.name}")
            if i:
                ms.append((got[stamp] - t0) * 1e3)
                publish_ms.append((published - t0) * 1e3)
        if publish_ms:
            extra["publish_ms_median"] = float(np.median(publish_ms))
        with open(f"/proc/{proc.pid}/status") as f:
            status = {ln.split(":")[0]: ln.split()[1] for ln in f if ln.startswith(("Vm", "Rss"))}
        hwm = int(status["VmHWM"])
        parts = {k: int(status[k]) / 1024.0 for k in ("RssAnon", "RssFile", "RssShmem")}
        n_diag = len(diag)
        limit = time.monotonic() + 3  # one diagnostics message that covers the timed frames
        while len(diag) <= n_diag and time.monotonic() < limit:
            ex.spin_once(timeout_sec=0.05)
        inside = {}
        if diag:
            values = next(iter(msgs.diagnostics_from_msg(diag[-1]).values()))
            inside = {k: float(values[k]) for k in NODE_TIMINGS}
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    if baseline is not None:
        extra["baseline_ms"] = base_ms
    return {"ms": ms, "rss_mb": hwm / 1024.0, "rss_parts_mb": parts, **inside, **extra}


def _stream(ex, pub, got: dict, frame, hz: float) -> tuple[list[float], float]:
    """Publish ``10 * hz`` frames at ``hz``; latencies of those with detections, and their share."""
    from saccade_ros.ros import msgs  # the worker put the repository on sys.path

    n = int(10 * hz)
    sent: dict[float, float] = {}
    start = time.perf_counter()
    for k in range(n):
        due = start + k / hz
        while (now := time.perf_counter()) < due:
            ex.spin_once(timeout_sec=min(0.005, due - now))
        stamp = 2000.0 + k
        msg = msgs.image_to_msg(frame, "bgr8", msgs.make_header(stamp, "camera"))
        sent[stamp] = time.perf_counter()
        pub.publish(msg)
    limit = time.monotonic() + 2  # the last frames' detections
    while time.monotonic() < limit:
        ex.spin_once(timeout_sec=0.02)
    ms = [(got[t] - t0) * 1e3 for t, t0 in sent.items() if t in got]
    return ms, len(ms) / n


def serve_pytorch(threads: int, model_path: str, frame_size: str) -> int:
    """:func:`worker_pytorch`'s predict, one per ``go`` line on stdin, its ms on stdout."""
    predict = _pytorch_predictor(threads, model_path, frame_size)
    print("ready", flush=True)
    for line in sys.stdin:
        if line.strip() != "go":
            break
        print(f"{predict():.4f}", flush=True)
    return 0


#: The export venv's python, for the PyTorch half of a ``paired`` worker.
PYTORCH_PYTHON_VAR = "SACCADE_BENCH_PYTORCH_PYTHON"
#: Set (by ``--pin``, 1-thread rows) for a worker to run pinned: see :func:`pin_worker`.
PIN_VAR = "SACCADE_BENCH_PIN"
#: Workers that start a node: they pin the node and their own probe (:func:`worker_node`).
NODE_WORKERS = ("node", "node30", "nodeglibc", "nodenolookup", "paired")


def pinned_cpus() -> tuple[int, int] | None:
    """``--pin`` in force (1-thread rows, >= 2 CPUs): (the probe's CPU, the worker's CPU),
    the first and the last this process may use; None otherwise."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    if not os.environ.get(PIN_VAR) or len(cpus) < 2:
        return None
    return min(cpus), max(cpus)


def pin_worker(kind: str) -> None:
    """``--pin``: an engine (or PyTorch) worker runs on the last CPU; a node worker leaves
    itself alone here and, in :func:`worker_node`, gives the node ``cpu_affinity:=[last]``
    and its probe the first CPU, as a user would keep a detector off the camera's core."""
    pin = pinned_cpus()
    if pin and kind not in NODE_WORKERS:
        os.sched_setaffinity(0, {pin[1]})


def worker_paired(threads: int, runs: int, model: str, frame_size: str) -> dict:
    """PyTorch and the node, frame by frame in turn: one predict, then one node frame.

    The PyTorch baseline runs in a server process (:func:`serve_pytorch`) that waits on its
    stdin while the node works, and the node waits for frames while PyTorch predicts, so the
    two alternate within ~0.1 s and see the same machine: a ratio that the other jobs on a
    shared machine move much less than one between rows measured a minute apart.
    """
    python = os.environ.get(PYTORCH_PYTHON_VAR, "")
    if not python:
        raise RuntimeError(f"{PYTORCH_PYTHON_VAR} is not set (the export venv's python)")
    pt = str(Path(model).with_name(PT))
    cmd = [python, str(Path(__file__).resolve()), "--worker", "serve-pytorch"]
    cmd += ["--threads", str(threads), "--model", pt, "--frame", frame_size]
    server = subprocess.Popen(
        cmd,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=dict(os.environ, OMP_NUM_THREADS=str(threads)),
    )

    def read_line() -> str:
        line = server.stdout.readline()
        if not line:
            raise RuntimeError(f"the PyTorch server exited (code {server.wait(timeout=10)})")
        return line.strip()

    try:
        if read_line() != "ready":
            raise RuntimeError("the PyTorch server did not start")

        def one_predict() -> float:
            server.stdin.write("go\n")
            server.stdin.flush()
            return float(read_line())

        return worker_node(threads, runs, model, frame_size, baseline=one_predict)
    finally:
        if server.stdin:
            server.stdin.close()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()


WORKERS = {
    "pytorch": worker_pytorch,
    "pytorch-denormals": worker_pytorch_denormals,
    "paired": worker_paired,
    "ort": worker_ort,
    "litert": worker_litert,
    "ssd": worker_ssd,
    "node": worker_node,
    "node30": lambda threads, runs, model, frame: worker_node(threads, runs, model, frame, 30.0),
    "nodeglibc": lambda threads, runs, model, frame: worker_node(
        threads, runs, model, frame, node_params=("frame_memory:=glibc",)
    ),
    "ort-nolookup": worker_ort_nolookup,
    "nodenolookup": lambda threads, runs, model, frame: worker_node(
        threads, runs, model, frame, node_params=("silu_lookup:=false",)
    ),
}


DDS_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def run_worker(
    python: str,
    kind: str,
    threads: int,
    runs: int,
    model: str,
    frame: str,
    dds_profile: str,
    node_dds_profile: str = "",
    pin: bool = False,
    extra_env: dict[str, str] | None = None,
) -> dict:
    """Run one measurement in a fresh process; returns its JSON result (or an error).

    ``pin`` (1 thread only): the worker runs pinned, see :func:`pin_worker`. ``extra_env`` is
    added to the worker's environment.

    ``dds_profile`` is exported as the Fast DDS XML profile file of that process (Fast DDS 2.x
    reads FASTRTPS_DEFAULT_PROFILES_FILE, 3.x FASTDDS_DEFAULT_PROFILES_FILE), and
    ``node_dds_profile`` as that of the node a ``node`` worker starts; empty leaves Fast DDS on
    its default transports.
    """
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), PYTHONPATH=str(REPO), **(extra_env or {}))
    env[PIN_VAR] = "1" if pin and threads == 1 else ""
    env[NODE_DDS_PROFILE_VAR] = node_dds_profile if dds_profile else ""
    for var in DDS_PROFILE_VARS:
        env.pop(var, None)
        if dds_profile:
            env[var] = dds_profile
    cmd = [python, str(Path(__file__).resolve()), "--worker", kind, "--threads", str(threads)]
    cmd += ["--runs", str(runs), "--model", model, "--frame", frame]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode or not lines:
        return {"error": (proc.stderr or proc.stdout)[-600:]}
    return json.loads(lines[-1])


def ensure_models(
    models_dir: Path, export_python: str | None, litert_python: str | None = None
) -> None:
    """Export the random-weight YOLOv10n models when they are missing.

    With ``litert_python`` (the LiteRT converter venv, scripts/requirements-litert.txt) the
    whole set, ``.tflite`` files included, comes from that venv's export of the same weights.
    """
    script = str(REPO / "scripts" / "export_yolo.py")
    need = (FP32, INT8, PT) + ((TFLITE, TFLITE8) if litert_python else ())
    python = litert_python or export_python
    # Files from before the top-k-first head are exported again.
    if not all((models_dir / f).is_file() for f in need) or not _topk_first(models_dir / FP32):
        if not python:
            raise SystemExit(f"{models_dir} lacks {FP32}/{INT8}/{PT} and no export venv was found")
        cmd = [python, script, "--random-weights", "--int8", "--out-dir", str(models_dir)]
        subprocess.run(
            cmd + (["--litert"] if litert_python else []), check=True, cwd=tempfile.gettempdir()
        )
    stock = models_dir / f"{STOCK}_int8.onnx"  # the same weights with Ultralytics' head
    if python and (
        not stock.is_file() or stock.stat().st_mtime < (models_dir / FP32).stat().st_mtime
    ):
        cmd = [python, script, "--random-weights", "--int8", "--stock-head", "--name", STOCK]
        subprocess.run([*cmd, "--out-dir", str(models_dir)], check=True, cwd=tempfile.gettempdir())
    # Quantisation only needs onnxruntime. INT8 files older than the fp32 export or from
    # before the uint8 input are redone.
    quantise = [sys.executable, script, "--from-onnx", str(models_dir / FP32)]
    out = ["--out-dir", str(models_dir)]
    for f, extra in (
        (INT8, []),
        (INT8C, ["--int8-scope", "conv"]),
        (INT8F, ["--name", INT8F.removesuffix("_int8.onnx"), "--int8-float-input"]),
        (INT8P, ["--name", INT8P.removesuffix("_int8.onnx"), "--no-space-to-depth"]),
    ):
        want = (f != INT8F, f != INT8P)  # (uint8 input, 2x2-block stem)
        path, source = models_dir / f, models_dir / FP32
        stale = not path.is_file() or path.stat().st_mtime < source.stat().st_mtime
        if stale or _input_and_stem(path) != want:
            subprocess.run(quantise + extra + out, check=True, cwd=tempfile.gettempdir())
    # Build the SiLU lookup rewrites now (once per machine), not in the first timed worker.
    sys.path.insert(0, str(REPO))
    from saccade_ros.perception import silu_lookup
    from saccade_ros.perception.engines import user_cache_dir

    for f in (INT8, INT8F, INT8P, f"{STOCK}_int8.onnx"):
        if (models_dir / f).is_file():
            try:
                silu_lookup.prepare(models_dir / f, user_cache_dir())
            except silu_lookup.LookupUnavailableError as exc:
                print(f"SiLU lookup for {f}: not available ({exc})", file=sys.stderr)


def _topk_first(path: Path) -> bool:
    """Whether an fp32 export's head decodes only the detections it keeps (export_yolo.py)."""
    import onnx

    sys.path.insert(0, str(REPO / "scripts"))
    from export_yolo import _raw_head_tensors

    return path.is_file() and bool(_raw_head_tensors(onnx.load(str(path)).graph)[0])


def _input_and_stem(path: Path) -> tuple[bool, bool]:
    """Whether a model file takes uint8 input, and whether its first convolution reads 2x2
    pixel blocks (a SpaceToDepth reads the input)."""
    import onnx

    graph = onnx.load(str(path)).graph
    inp = graph.input[0]
    s2d = any(n.op_type == "SpaceToDepth" and inp.name in n.input for n in graph.node)
    return inp.type.tensor_type.elem_type == onnx.TensorProto.UINT8, s2d


def cpu_model() -> str:
    """``lscpu`` model name (falls back to platform.processor())."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return platform.processor() or "unknown"


def _report(label: str, threads: int, rnd: int, res: dict) -> None:
    if "error" in res:
        print(f"{label} @{threads} round {rnd}: FAILED {res['error']}", file=sys.stderr)
        return
    s = summary(res["ms"])
    own = res.get("round_medians", [s["median"]])[-1]  # this round's runs only
    inside = ""
    if len(res.get("round_medians", [])) > 1:
        inside += f" (all rounds so far {s['median']:.1f})"
    if "publish_ms_median" in res:
        inside += f", probe publish() {res['publish_ms_median']:.1f}"
    if "latency_ms_median" in res:
        wait, pre, run, post = (res[k] for k in NODE_TIMINGS[1:])
        inside += (
            f", in node {res['latency_ms_median']:.1f} (wait {wait:.1f}, pre {pre:.1f},"
            f" inference {run:.1f}, post {post:.1f})"
        )
    if "processed" in res:
        inside += f", {100 * res['processed']:.0f}% of the frames processed"
    if "rss_parts_mb" in res:
        inside += ", now " + " ".join(f"{k} {v:.0f}" for k, v in res["rss_parts_mb"].items())
    print(
        f"{label} @{threads} round {rnd}: median {own:.1f} ms{inside},"
        f" rss {res['rss_mb']:.0f} MB (load {os.getloadavg()[0]:.1f})",
        file=sys.stderr,
    )


def _has_litert() -> bool:
    """Whether this venv can run ``.tflite`` models (``ai-edge-litert``)."""
    import importlib.util

    return importlib.util.find_spec("ai_edge_litert") is not None


Row = tuple[str, str, str, str, str, str]  # label, python, worker, model, frame, dds profile


def build_rows(
    models: Path, export_py: str | None, frames: list[str], dds_profile: str
) -> list[Row]:
    """Every row of the benchmark: engines on the first frame size, nodes on every size."""
    here = sys.executable
    litert = _has_litert() and all((models / f).is_file() for f in (TFLITE, TFLITE8))
    rows: list[Row] = []
    for k, frame in enumerate(frames):
        tag = "" if k == 0 else f"@{frame}"
        if export_py:
            rows.append((f"pytorch{tag}", export_py, "pytorch", str(models / PT), frame, ""))
        if k == 0:
            rows += [
                ("ort-fp32", here, "ort", str(models / FP32), frame, ""),
                ("ort-int8", here, "ort", str(models / INT8), frame, ""),
                ("ort-int8-nolookup", here, "ort-nolookup", str(models / INT8), frame, ""),
                ("ort-int8-conv", here, "ort", str(models / INT8C), frame, ""),
                ("ort-int8-floatin", here, "ort", str(models / INT8F), frame, ""),
                ("ort-int8-plainstem", here, "ort", str(models / INT8P), frame, ""),
            ]
            stock = models / f"{STOCK}_int8.onnx"
            if stock.is_file():
                rows.append(("ort-int8-stockhead", here, "ort", str(stock), frame, ""))
            if litert:
                rows += [
                    ("litert-fp32", here, "litert", str(models / TFLITE), frame, ""),
                    ("litert-int8", here, "litert", str(models / TFLITE8), frame, ""),
                ]
            rows.append(("ssd", here, "ssd", "", frame, ""))
        rows += [
            (f"node-int8{tag}", here, "node", str(models / INT8), frame, dds_profile),
            (f"node-ssd{tag}", here, "node", "", frame, dds_profile),
        ]
        old_input = (f"node-int8-floatin{tag}", here, "node", str(models / INT8F))
        rows.append((*old_input, frame, dds_profile))
        rows.append(
            (f"node-int8-30hz{tag}", here, "node30", str(models / INT8), frame, dds_profile)
        )
        rows.append(
            (f"node-int8-glibcmem{tag}", here, "nodeglibc", str(models / INT8), frame, dds_profile)
        )
        no_lookup = (f"node-int8-nolookup{tag}", here, "nodenolookup", str(models / INT8))
        rows.append((*no_lookup, frame, dds_profile))
        if k == 0:
            rows.append(("node-int8-conv", here, "node", str(models / INT8C), frame, dds_profile))
            if litert:
                rows.append(
                    ("node-litert-int8", here, "node", str(models / TFLITE8), frame, dds_profile)
                )
        if dds_profile and k == 0:  # the same node on Fast DDS's default transports
            rows.append((f"node-int8-udp{tag}", here, "node", str(models / INT8), frame, ""))
    return rows


def _round_ratios(base: dict, res: dict, streamed: bool) -> str:
    """``min-max`` of the baseline's median over the row's, round by round; "-" when there is
    no baseline, one round only, or a round failed on either side."""
    a, b = base.get("round_medians", []), res.get("round_medians", [])
    if streamed or len(a) < 2 or len(a) != len(b):
        return "-"
    ratios = [x / y for x, y in zip(a, b, strict=True)]
    return f"{min(ratios):.2f}-{max(ratios):.2f}x"


def _baseline_label(label: str) -> str:
    return "pytorch" + (label[label.index("@") :] if "@" in label else "")


def bench_paired(
    args, models: Path, export_py: str, frames: list[str], dds_profile: str, node_profile: str
) -> int:
    """``--paired``: PyTorch and node-int8 in turn, frame by frame (:func:`worker_paired`)."""
    os.environ[PYTORCH_PYTHON_VAR] = export_py
    threads_list = [int(t) for t in args.thread_counts.split(",")] if args.thread_counts else [1]
    model = str(models / INT8)
    pooled: dict[tuple[str, int], dict[str, list]] = {}
    loads = [os.getloadavg()[0]]
    for rnd in range(args.rounds):
        for threads in threads_list:
            for frame in frames:
                res = run_worker(
                    sys.executable, "paired", threads, args.runs, model, frame, dds_profile,
                    node_profile, args.pin,
                )  # fmt: skip
                loads.append(os.getloadavg()[0])
                if "error" in res:
                    print(
                        f"paired {frame} @{threads} round {rnd}: FAILED {res['error']}",
                        file=sys.stderr,
                    )
                    continue
                acc = pooled.setdefault((frame, threads), {"pt": [], "node": [], "rss": []})
                acc["pt"] += res["baseline_ms"]
                acc["node"] += res["ms"]
                acc["rss"].append(res["rss_mb"])
                print(
                    f"paired {frame} @{threads} round {rnd}: PyTorch"
                    f" {summary(res['baseline_ms'])['median']:.1f} ms, node"
                    f" {summary(res['ms'])['median']:.1f} ms (load {loads[-1]:.1f})",
                    file=sys.stderr,
                )
    date = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"\nPyTorch vs node-int8 frame by frame in turn, {date}, {cpu_model()},"
        f" {args.rounds} x {args.runs} pairs after 1 warm-up pair, node over Fast DDS with"
        f" {Path(dds_profile).name if dds_profile else 'default transports'} in the publisher"
        f"{'; 1-thread rows pinned (--pin)' if args.pin else ''};"
        f" 1-min load average {min(loads):.1f}-{max(loads):.1f}\n"
    )
    print(
        "| frame | threads | PyTorch median ms | node-int8 median ms | node p90 ms"
        " | node peak RSS MB | vs PyTorch | per pair, median (p10-p90) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for (frame, threads), acc in pooled.items():
        pt, node = summary(acc["pt"]), summary(acc["node"])
        pairs = np.array(acc["pt"]) / np.array(acc["node"])
        p10, p50, p90 = np.percentile(pairs, [10, 50, 90])
        print(
            f"| {frame} | {threads} | {pt['median']:.1f} | {node['median']:.1f} | {node['p90']:.1f}"
            f" | {max(acc['rss']):.0f} | {pt['median'] / node['median']:.2f}x"
            f" | {p50:.2f}x ({p10:.2f}-{p90:.2f}x) |"
        )
    return 0


def bench_denormals(args, models: Path, export_py: str, frames: list[str]) -> int:
    """``--denormals``: the PyTorch baseline with denormals kept vs flushed, per frame size."""
    print(
        f"\nPyTorch predict with denormals kept (default) and flushed, 1 thread,"
        f" {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')}, {cpu_model()},"
        f" {DENORMAL_BLOCKS} alternations of {args.runs} predicts in one process"
        f"{', pinned (--pin)' if args.pin else ''}\n"
    )
    print("| frame | kept (default) median ms | flushed median ms | kept / flushed |")
    print("|---|---|---|---|")
    for frame in frames:
        res = run_worker(
            export_py, "pytorch-denormals", 1, args.runs, str(models / PT), frame, "", "",
            args.pin,
        )  # fmt: skip
        if "error" in res:
            print(f"denormals {frame}: FAILED {res['error']}", file=sys.stderr)
            continue
        kept, flushed = summary(res["ms"])["median"], summary(res["ms_flushed"])["median"]
        print(f"| {frame} | {kept:.1f} | {flushed:.1f} | {kept / flushed:.3f}x |")
    return 0


#: ``--torch-isa``: PyTorch's kernels as it picks them, and capped at AVX2.
TORCH_ISA_VARIANTS = {
    "defaults": {},
    "ONEDNN_MAX_CPU_ISA=AVX2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "ATEN_CPU_CAPABILITY=avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "both": {"ONEDNN_MAX_CPU_ISA": "AVX2", "ATEN_CPU_CAPABILITY": "avx2"},
}


def bench_torch_isa(args, models: Path, export_py: str, frames: list[str]) -> int:
    """``--torch-isa``: the PyTorch baseline with its defaults and with its kernels capped at
    AVX2, each run in a fresh process, the variants interleaved over ``--rounds``."""
    print(
        f"\nPyTorch predict, 1 thread, defaults and kernels capped at AVX2,"
        f" {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')}, {cpu_model()}, {args.rounds} x"
        f" {args.runs} predicts per variant, each in a fresh process"
        f"{', pinned (--pin)' if args.pin else ''}\n"
    )
    print("| frame | variant | ATen kernels | median ms per round | vs defaults |")
    print("|---|---|---|---|---|")
    for frame in frames:
        medians: dict[str, list[float]] = {name: [] for name in TORCH_ISA_VARIANTS}
        kernels: dict[str, str] = {}
        for _ in range(args.rounds):
            for name, env in TORCH_ISA_VARIANTS.items():
                res = run_worker(
                    export_py, "pytorch", 1, args.runs, str(models / PT), frame, "", "",
                    args.pin, extra_env=env,
                )  # fmt: skip
                if "error" in res:
                    print(f"torch-isa {frame} {name}: FAILED {res['error']}", file=sys.stderr)
                    continue
                medians[name].append(summary(res["ms"])["median"])
                kernels[name] = res.get("cpu_capability", "?")
        if not medians["defaults"]:
            continue
        base = float(np.median(medians["defaults"]))
        for name, values in medians.items():
            if values:
                runs = ", ".join(f"{v:.1f}" for v in values)
                ratio = float(np.median(values)) / base
                print(f"| {frame} | {name} | {kernels[name]} | {runs} | {ratio:.2f}x |")
    return 0


def bench_preprocess(frames: list[str], repeats: int = 3, runs: int = 40) -> int:
    """Print the letterbox time per frame size and tensor type (min of ``repeats`` medians).

    One thread (numpy's resize here has no threads), the output buffer reused as the detector
    does; float32 is the fp32/SSD models' input, uint8 the INT8 exports', in numpy and with the
    C 2x downscale the detector uses for uint8 (only frames exactly twice the resized size).
    """
    sys.path.insert(0, str(REPO))
    from saccade_ros.perception import native
    from saccade_ros.perception.engines import user_cache_dir
    from saccade_ros.perception.preprocess import letterbox

    halve, note = native.load_halve(user_cache_dir() / "native")
    date = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"\nLetterbox to 640x640, {date}, {cpu_model()}, min of {repeats} x median of {runs}\n")
    if halve is None:
        print(f"(no C 2x downscale: {note})\n")
    print("| frame | float32 ms | uint8 ms (numpy) | uint8 ms (C 2x downscale) |")
    print("|---|---|---|---|")
    variants = {"float32": (np.float32, None), "uint8": (np.uint8, None), "c": (np.uint8, halve)}
    for size in frames:
        frame = test_frame(size)
        best = {}
        for _ in range(repeats):
            for key, (dtype, fn) in variants.items():
                out, ms = None, []
                for _ in range(runs):
                    t0 = time.perf_counter()
                    out, _info = letterbox(
                        frame, "bgr8", (640, 640), dtype=dtype, out=out, halve=fn
                    )
                    ms.append((time.perf_counter() - t0) * 1e3)
                best[key] = min(best.get(key, np.inf), float(np.median(ms)))
        c_used = halve is not None and _info.scale == (0.5, 0.5)  # exactly half: the C path
        c_text = f"{best['c']:.2f}" if c_used else f"{best['c']:.2f} (numpy: not 2x)"
        print(f"| {size} | {best['float32']:.2f} | {best['uint8']:.2f} | {c_text} |")
    return 0


def bench_mac_peak() -> int:
    """Build and run scripts/mac_peak.c: one core's peak fp32 and uint8 x int8 MAC rates.

    The ceiling of each arithmetic: PyTorch's fp32 convolutions approach the first, ONNX
    Runtime's INT8 ones the second (on x86 without VNNI); their ratio bounds what INT8 can
    gain over fp32 on this CPU when both are compute-bound.
    """
    sys.path.insert(0, str(REPO))
    from saccade_ros.perception.engines import cpu_flags, int8_pair_sums_saturate
    from saccade_ros.perception.silu_lookup import find_compiler

    cc = find_compiler()
    if cc is None:
        raise SystemExit("--mac-peak needs a C compiler (cc, gcc or clang; or set CC)")
    date = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "mac_peak"
        subprocess.run(
            [cc, "-O2", "-o", str(exe), str(REPO / "scripts" / "mac_peak.c")], check=True
        )
        out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    rates = {}
    for line in out.splitlines():
        name, _, value = line.partition(" ")
        if name == "skip":
            print(f"--mac-peak: not measured: {value}")
            return 0
        rates[name] = float(value)
    machine, flags = cpu_flags()
    print(f"\nPeak MAC rate of one core, {date}, {cpu_model()} ({machine}), best of 5\n")
    print("| kernel | GMAC/s | vs fp32 FMA ymm |")
    print("|---|---|---|")
    labels = {
        "fp32": "fp32 FMA (vfmadd231ps ymm)",
        "u8s8": "uint8 x int8 (vpmaddubsw + vpmaddwd + vpaddd ymm)",
        "fp32_zmm": "fp32 FMA (vfmadd231ps zmm)",
        "vnni_ymm": "uint8 x int8 VNNI (vpdpbusd ymm)",
        "vnni_zmm": "uint8 x int8 VNNI (vpdpbusd zmm)",
    }
    for name, rate in rates.items():
        print(f"| {labels.get(name, name)} | {rate:.1f} | {rate / rates['fp32']:.2f}x |")
    fp32 = max(rate for name, rate in rates.items() if name.startswith("fp32"))
    if int8_pair_sums_saturate(machine, flags):
        print(f"\nINT8 / fp32 ceiling (ORT's sequence here): {rates['u8s8'] / fp32:.2f}x")
    elif "vnni_zmm" in rates:
        int8 = max(rates["vnni_ymm"], rates["vnni_zmm"])
        print(f"\nINT8 / fp32 ceiling (VNNI, the widest of each): {int8 / fp32:.2f}x")
    else:
        print(
            "\nThis CPU has INT8 dot-product instructions (AVX-VNNI or AMX) that the kernels"
            " above do not measure: ONNX Runtime's INT8 kernels use those here, so the uint8 x"
            " int8 row is not their ceiling."
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run every engine at 1 thread and all cores and print a Markdown table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20, help="timed runs per row (after 1 warm-up)")
    p.add_argument("--rounds", type=int, default=2, help="repeat the sweep, pooling the runs")
    p.add_argument("--models-dir", default=str(Path(tempfile.gettempdir()) / "saccade_models"))
    p.add_argument(
        "--export-python",
        default="/work/venv-export/bin/python",
        help="python of the export venv (ultralytics + torch); '' skips PyTorch",
    )
    p.add_argument(
        "--litert-python",
        default="/work/venv-litert/bin/python",
        help="python of the LiteRT converter venv, to export the .tflite models when missing"
        " ('' skips the export; existing .tflite files are still benchmarked)",
    )
    p.add_argument(
        "--frames",
        default="1280x720,640x480",
        help="comma list of WxH frame sizes; the engine rows use the first",
    )
    p.add_argument(
        "--dds-profile",
        default=str(REPO / "config" / "fastdds_shm.xml"),
        help="Fast DDS XML profile for the node rows ('' = Fast DDS default transports)",
    )
    p.add_argument(
        "--node-dds-profile",
        default="",
        help="Fast DDS XML profile for the node process itself (default: none; a subscriber"
        " reads the publisher's shared-memory segment without a large one of its own)",
    )
    p.add_argument(
        "--thread-counts", default="", help="comma list of thread counts (default: 1 and all)"
    )
    p.add_argument("--threads", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--worker", default="", help=argparse.SUPPRESS)
    p.add_argument("--model", default="", help=argparse.SUPPRESS)
    p.add_argument("--frame", default="1280x720", help=argparse.SUPPRESS)
    p.add_argument("--only", default="", help="comma list of rows to run (e.g. ort-int8,node-int8)")
    p.add_argument(
        "--pin",
        action="store_true",
        help="1-thread rows pinned: engines and PyTorch on the last CPU, a node there too"
        " (cpu_affinity) and its probe on the first",
    )
    p.add_argument(
        "--paired",
        action="store_true",
        help="only PyTorch against node-int8, frame by frame in turn, on each --frames size",
    )
    p.add_argument(
        "--denormals",
        action="store_true",
        help="only the PyTorch baseline with denormal floats kept and flushed, per --frames size",
    )
    p.add_argument(
        "--torch-isa",
        action="store_true",
        help="only the PyTorch baseline with its defaults and its kernels capped at AVX2"
        " (oneDNN, ATen, both), per --frames size: whether the defaults are its fastest",
    )
    p.add_argument(
        "--preprocess",
        action="store_true",
        help="only time the letterbox (float32 and uint8 tensors) on each --frames size",
    )
    p.add_argument(
        "--mac-peak",
        action="store_true",
        help="only build and run scripts/mac_peak.c: one core's peak fp32 FMA and uint8 x int8"
        " multiply-accumulate rates (the ceilings of PyTorch's and INT8 ONNX Runtime's kernels)",
    )
    args = p.parse_args(argv)
    if args.mac_peak:
        return bench_mac_peak()
    if args.preprocess:
        return bench_preprocess([f.strip() for f in args.frames.split(",") if f.strip()])

    if args.worker:
        pin_worker(args.worker)
    if args.worker == "serve-pytorch":
        return serve_pytorch(args.threads, args.model, args.frame)
    if args.worker:
        result = WORKERS[args.worker](args.threads, args.runs, args.model, args.frame)
        result.setdefault("rss_mb", peak_rss_mb())
        print(json.dumps(result))
        return 0

    export_py = (
        args.export_python if args.export_python and Path(args.export_python).is_file() else None
    )
    models = Path(args.models_dir)
    models.mkdir(parents=True, exist_ok=True)
    litert_py = (
        args.litert_python if args.litert_python and Path(args.litert_python).is_file() else None
    )
    ensure_models(models, export_py, litert_py if _has_litert() else None)
    frames = [f.strip() for f in args.frames.split(",") if f.strip()]
    dds_profile = str(Path(args.dds_profile).resolve()) if args.dds_profile else ""
    if dds_profile and not Path(dds_profile).is_file():
        raise SystemExit(f"--dds-profile {dds_profile} does not exist")
    node_profile = str(Path(args.node_dds_profile).resolve()) if args.node_dds_profile else ""
    if args.paired:
        if not export_py:
            raise SystemExit("--paired needs the export venv (--export-python) for PyTorch")
        return bench_paired(args, models, export_py, frames, dds_profile, node_profile)
    if args.denormals:
        if not export_py:
            raise SystemExit("--denormals needs the export venv (--export-python) for PyTorch")
        return bench_denormals(args, models, export_py, frames)
    if args.torch_isa:
        if not export_py:
            raise SystemExit("--torch-isa needs the export venv (--export-python) for PyTorch")
        return bench_torch_isa(args, models, export_py, frames)
    rows = build_rows(models, export_py, frames, dds_profile)
    if args.only:
        keep = set(args.only.split(","))
        rows = [r for r in rows if r[0] in keep]
    all_cores = os.cpu_count() or 1
    thread_counts = (
        sorted({int(t) for t in args.thread_counts.split(",")})
        if args.thread_counts
        else sorted({1, all_cores})
    )
    loads = [os.getloadavg()[0]]
    results: dict[tuple[str, int], dict] = {}
    # Rows interleave, and the sweep repeats ``--rounds`` times with the runs pooled, so that a
    # burst of load from other jobs on a shared machine does not land on one engine only.
    for rnd in range(args.rounds):
        for threads in thread_counts:
            for label, python, worker, model, frame, profile in rows:
                res = run_worker(
                    python, worker, threads, args.runs, model, frame, profile, node_profile,
                    args.pin,
                )  # fmt: skip
                loads.append(os.getloadavg()[0])
                old = results.get((label, threads))
                if "error" not in res:
                    res["round_medians"] = [summary(res["ms"])["median"]]
                if old and "error" not in old and "error" not in res:
                    res = {
                        **res,
                        "ms": old["ms"] + res["ms"],
                        "rss_mb": max(old["rss_mb"], res["rss_mb"]),
                        "round_medians": old["round_medians"] + res["round_medians"],
                    }
                elif old and "error" in res:
                    res = old
                results[(label, threads)] = res
                _report(label, threads, rnd, res)

    date = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"\nDetector benchmark, {date}, {cpu_model()}, {all_cores} cores,"
        f" {args.rounds} x {args.runs} runs after 1 warm-up, frames {', '.join(frames)}"
        " (engine rows: the first), YOLOv10n 640 random weights, node rows over Fast DDS with"
        f" {Path(dds_profile).name if dds_profile else 'default transports'} in the publisher"
        f" ({Path(node_profile).name if node_profile else 'no profile'} in the node)"
        f"{'; 1-thread rows pinned (--pin)' if args.pin else ''};"
        f" 1-min load average {min(loads):.1f}-{max(loads):.1f} (median"
        f" {float(np.median(loads)):.1f})\n"
    )
    # Per round, each row's median against PyTorch's median of the same round (seconds apart
    # with --only, up to about a minute in the full sweep): the spread shows how far the other
    # jobs on the machine move a ratio.
    print(
        "| engine | threads | median ms | p90 ms | mean ms | peak RSS MB | vs PyTorch"
        " | vs PyTorch, per round |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for threads in thread_counts:
        for label, *_ in rows:
            res = results[(label, threads)]
            if "error" in res:
                print(f"| {label} | {threads} | failed | | | | | |")
                continue
            base = results.get((_baseline_label(label), threads), {})
            base_med = summary(base["ms"])["median"] if "ms" in base else None
            s = summary(res["ms"])
            streamed = "processed" in res  # latency includes waiting: not a speed-up
            ratio = f"{base_med / s['median']:.2f}x" if base_med and not streamed else "-"
            print(
                f"| {label} | {threads} | {s['median']:.1f} | {s['p90']:.1f} | {s['mean']:.1f}"
                f" | {res['rss_mb']:.0f} | {ratio} | {_round_ratios(base, res, streamed)} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
