#!/usr/bin/env python3
"""The measuring processes of scripts/bench_detector.py, one fresh process per measurement.

    python scripts/bench_detector_workers.py {onnx,tflite,ssd,node,pytorch} --model M --frame WxH

prints one JSON line: the milliseconds of each stage per frame (``pre``, ``inference``,
``post``, ``total``) and the process's peak RSS (``rss_mb``). ``pytorch`` is a server instead:
one Ultralytics predict per line on its stdin, its stages as a JSON list on stdout; the ``node``
worker drives it between its own frames (``--torch-python``), so that the two alternate within
a fraction of a second and see the same machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from saccade_ros.bench.measure import STAGES, peak_rss_mb, time_detector  # noqa: E402
from saccade_ros.bench.measure import camera_frame as test_frame  # noqa: E402


def serve_pytorch(args) -> None:
    """Ultralytics ``predict`` with the settings of the ONNX export: end-to-end head (nms=False,
    which also keeps torchvision unloaded), letterboxed to the full 640x640 (rect=False)."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_AUTOINSTALL", "false")
    import torch
    from ultralytics import YOLO

    torch.set_num_threads(args.threads)
    model, frame = YOLO(args.model), test_frame(args.frame)

    def predict() -> list[float]:
        t0 = time.perf_counter()
        (r,) = model.predict(
            frame, imgsz=640, conf=0.25, verbose=False, device="cpu", nms=False, rect=False
        )
        total = (time.perf_counter() - t0) * 1e3
        return [r.speed["preprocess"], r.speed["inference"], r.speed["postprocess"], total]

    predict()  # warm-up; Ultralytics' select_device resets the threads on the first predict
    torch.set_num_threads(args.threads)
    print("ready", flush=True)
    for _ in sys.stdin:
        print(json.dumps(predict()), flush=True)
    print(json.dumps({"rss_mb": peak_rss_mb()}), flush=True)


class PyTorchServer:
    """:func:`serve_pytorch` in a child process: ``predict()`` runs one and returns its stages."""

    def __init__(self, python: str, args) -> None:
        cmd = [python, str(Path(__file__).resolve()), "pytorch", "--model", args.torch_model]
        cmd += ["--frame", args.frame, "--threads", str(args.threads)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if self._line() != "ready":
            raise RuntimeError("the PyTorch server did not start")

    def _line(self) -> str:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the PyTorch server exited with {self.proc.wait(timeout=10)}")
        return line.strip()

    def predict(self) -> list[float]:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        return json.loads(self._line())

    def close(self) -> float:
        """End the server; its peak RSS in MB."""
        self.proc.stdin.close()
        rss = json.loads(self._line())["rss_mb"]
        self.proc.wait(timeout=30)
        return rss


def _stages(rows: list[list[float]]) -> dict[str, list[float]]:
    return {key: [float(r[k]) for r in rows] for k, key in enumerate(STAGES)}


def worker_engine(args) -> dict:
    """The package's Detector (preprocess -> run -> postprocess, each timed)."""
    from saccade_ros.perception.detector import Detector, DetectorConfig
    from saccade_ros.perception.engines import EngineConfig

    cfg = DetectorConfig(
        backend=args.kind,
        model_path=args.model,
        score_threshold=0.25,
        engine=EngineConfig(threads=args.threads),
    )
    det = Detector(cfg)
    times = time_detector(det, test_frame(args.frame), "bgr8", warmup=1, runs=args.runs)
    return {**times, "providers": det.providers, "rss_mb": peak_rss_mb()}


def worker_node(args) -> dict:
    """Start the node, publish frames one at a time, time each until its detections arrive;
    with ``--torch-python``, one PyTorch predict before each frame."""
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
    server = PyTorchServer(args.torch_python, args) if args.torch_python else None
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
    node.create_subscription(
        DiagnosticArray, msgs.DIAGNOSTICS_TOPIC, diag.append, qos.DIAGNOSTICS_QOS
    )

    def spin_until(done, seconds: float) -> bool:
        limit = time.monotonic() + seconds
        while not done() and time.monotonic() < limit and proc.poll() is None:
            ex.spin_once(timeout_sec=0.01)
        return done()

    out: dict = {}
    try:
        if not spin_until(lambda: pub.get_subscription_count() > 0, 60):
            raise RuntimeError(f"the node did not subscribe; its log: {log.name}")
        frame, total, baseline = test_frame(args.frame), [], []
        for i in range(args.runs + 1):
            before = server.predict() if server else None
            stamp = 1000.0 + i
            msg = msgs.image_to_msg(frame, "bgr8", msgs.make_header(stamp, "camera"))
            t0 = time.perf_counter()
            pub.publish(msg)
            if not spin_until(lambda s=stamp: s in got, 20):
                raise RuntimeError(f"no detections for frame {i}; the node's log: {log.name}")
            if i:
                total.append((got[stamp] - t0) * 1e3)
                baseline += [before] if before else []
        with open(f"/proc/{proc.pid}/status") as f:
            out["rss_mb"] = next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:")) / 1024
        n = len(diag)
        spin_until(lambda: len(diag) > n, 3)  # a diagnostics message covering every frame
        inside = next(iter(msgs.diagnostics_from_msg(diag[-1]).values())) if diag else {}
        for stage, key in (
            ("pre", "preprocess"),
            ("inference", "inference"),
            ("post", "postprocess"),
        ):
            if f"{key}_ms_median" in inside:  # the node's own medians (diagnostics)
                out[stage] = [float(inside[f"{key}_ms_median"])]
        out["total"] = total
        if server:
            out["pytorch"] = {**_stages(baseline), "rss_mb": server.close()}
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        if server and server.proc.poll() is None:
            server.proc.kill()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("kind", choices=("onnx", "tflite", "ssd", "node", "pytorch"))
    p.add_argument("--model", default="", help="model file (empty: the packaged SSD)")
    p.add_argument("--frame", default="1280x720", help="WxH")
    p.add_argument("--runs", type=int, default=20, help="timed frames after 1 warm-up")
    p.add_argument("--threads", type=int, default=1, help="inference threads (0 = all cores)")
    p.add_argument("--torch-python", default="", help="node: python for the PyTorch server")
    p.add_argument("--torch-model", default="", help="node: the .pt of the PyTorch server")
    args = p.parse_args()
    if args.kind == "pytorch":
        serve_pytorch(args)
        return 0
    print(json.dumps(worker_node(args) if args.kind == "node" else worker_engine(args)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
