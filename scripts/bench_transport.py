#!/usr/bin/env python3
"""Benchmark the image transports: raw ``image_raw`` against JPEG ``image_raw/compressed``.

Usage: python scripts/bench_transport.py [--frames 30] [--sizes 640x480 1280x720]

For each frame size, on the simulated camera's frames (scenario ``two_people_walking``, the
camera sweeping across the room):

- bytes per frame of the serialized message: ``sensor_msgs/Image`` (bgr8) against
  ``sensor_msgs/CompressedImage`` at each JPEG quality (default 80 and 90), the bit rate at
  the camera's 15 frames/s, and the JPEG's PSNR against the raw frame;
- the JPEG's cost: encode (what ``camera_driver`` does with ``publish_compressed``) and
  decode (what ``yolo_detector`` does with ``transport: compressed``), ms per frame, 1
  OpenCV thread;
- frame published -> detections received over DDS on loopback: two ``yolo_detector``
  processes, ``transport: raw`` and ``transport: compressed``, fed the same frames one at a
  time, alternating between the transports frame by frame. For JPEG the clock starts before
  the encode (the camera pays it), so the latency is encode + transport + decode + detector.
  The publisher has the shared-memory Fast DDS profile, as the agent's camera driver.

Writes ``benchmarks/<machine>/transport.json`` and the summary in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from saccade_ros.bench import results as bench_results  # noqa: E402
from saccade_ros.cameras.sim import PinholeModel, SimCameraConfig, SimPanTiltCamera  # noqa: E402
from saccade_ros.compressed_image import decode_image, encode_jpeg  # noqa: E402
from saccade_ros.resources import DDS_PROFILE_VARS, with_shm_dds_profile  # noqa: E402

FPS = 15.0  # the sim profile's frame rate, for the bit rate


def sim_frames(size: tuple[int, int], count: int, scenario: str) -> list[np.ndarray]:
    """``count`` bgr8 frames of the sim camera, panning across the room."""
    w, h = size
    cam = SimPanTiltCamera.from_scenario(scenario, SimCameraConfig(camera=PinholeModel(w, h)))
    return [
        cam.renderer.render(math.radians(-60 + 120 * i / max(count - 1, 1)), 0.05, i / FPS)
        for i in range(count)
    ]


def median(values) -> float:
    return float(statistics.median(values))


def measure_sizes(frames: list[np.ndarray], qualities: list[int]) -> dict[str, dict]:
    """Bytes, bit rate, encode/decode ms and PSNR per transport, over ``frames``."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CompressedImage

    from saccade_ros.ros import msgs

    header = msgs.make_header(1.0, "camera_optical_frame")
    raw = [len(serialize_message(msgs.image_to_msg(f, "bgr8", header))) for f in frames]
    out = {"raw": {"bytes": median(raw)}}
    for q in qualities:
        sizes, enc_ms, dec_ms, psnr = [], [], [], []
        encode_jpeg(frames[0], "bgr8", q)  # warm-up
        for f in frames:
            t0 = time.perf_counter()
            data, fmt = encode_jpeg(f, "bgr8", q)
            t1 = time.perf_counter()
            image, _ = decode_image(data, fmt)
            t2 = time.perf_counter()
            enc_ms.append((t1 - t0) * 1e3)
            dec_ms.append((t2 - t1) * 1e3)
            sizes.append(
                len(serialize_message(CompressedImage(header=header, format=fmt, data=data)))
            )
            psnr.append(cv2.PSNR(f, image))
        out[f"jpeg q{q}"] = {
            "bytes": median(sizes),
            "encode_ms": median(enc_ms),
            "decode_ms": median(dec_ms),
            "psnr_db": median(psnr),
            "quality": q,
        }
    return out


class Detectors:
    """A raw and a compressed ``yolo_detector`` on their own domain, and a publishing probe."""

    def __init__(self, backend: str, model: str, threads: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CompressedImage, Image, PointCloud2

        from saccade_ros.ros import msgs, qos

        domain = random.SystemRandom().randint(1, 200)
        env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        env.update(ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(REPO))
        env["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="bench_transport_roslog_")
        node_env = {k: v for k, v in env.items() if k not in DDS_PROFILE_VARS}  # subscribers
        os.environ.update(with_shm_dds_profile(env))  # this process publishes the images
        self.procs, self.logs = [], []
        for transport in ("raw", "compressed"):
            cmd = [sys.executable, "-m", "saccade_ros.nodes.yolo_detector", "--ros-args"]
            params = {"backend": backend, "threads": threads, "transport": transport}
            params.update({"model_path": model} if model else {})
            params["image_reliability"] = "reliable"  # as the camera publishes
            for key, value in params.items():
                cmd += ["-p", f"{key}:={value}"]
            cmd += ["-r", f"__ns:=/{transport}"]
            log = tempfile.NamedTemporaryFile(
                prefix=f"bench_{transport}_", suffix=".log", delete=False
            )
            self.logs.append(log)
            self.procs.append(
                subprocess.Popen(cmd, env=node_env, stdout=log, stderr=subprocess.STDOUT)
            )
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("bench_transport", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.msgs = msgs
        self.got: dict[tuple[str, float], float] = {}
        self.stamp = 1000.0
        self.pubs = {
            "raw": self.node.create_publisher(Image, "/raw/image_raw", qos.image_qos()),
            "compressed": self.node.create_publisher(
                CompressedImage, "/compressed/image_raw/compressed", qos.image_qos()
            ),
        }
        for transport in self.pubs:
            self.node.create_subscription(
                PointCloud2,
                f"/{transport}/detections",
                lambda m, t=transport: self.got.setdefault(
                    (t, msgs.stamp_to_sec(m.header.stamp)), time.perf_counter()
                ),
                qos.DETECTIONS_QOS,
            )
        ready = lambda: all(p.get_subscription_count() for p in self.pubs.values())  # noqa: E731
        if not self.spin_until(ready, 60):
            raise RuntimeError(f"the detectors did not subscribe; logs {self.log_names()}")
        self.spin_until(lambda: False, 1.0)  # both ends of the match settle

    def log_names(self) -> list[str]:
        return [log.name for log in self.logs]

    def spin_until(self, done, seconds: float) -> bool:
        limit = time.monotonic() + seconds
        while not done() and time.monotonic() < limit:
            if any(p.poll() is not None for p in self.procs):
                raise RuntimeError(f"a detector exited; logs {self.log_names()}")
            self.ex.spin_once(timeout_sec=0.01)
        return done()

    def latency_ms(self, frame: np.ndarray, transport: str, quality: int) -> float:
        """Publish one frame (encoding it first for JPEG); ms until its detections arrive."""
        from sensor_msgs.msg import CompressedImage

        self.stamp += 1.0  # a stamp of its own: the key of its detections
        stamp = self.stamp
        header = self.msgs.make_header(stamp, "camera_optical_frame")
        t0 = time.perf_counter()
        if transport == "raw":
            msg = self.msgs.image_to_msg(frame, "bgr8", header)
        else:
            data, fmt = encode_jpeg(frame, "bgr8", quality)
            msg = CompressedImage(header=header, format=fmt, data=data)
        self.pubs[transport].publish(msg)
        key = (transport, stamp)
        if not self.spin_until(lambda: key in self.got, 20):
            raise RuntimeError(f"no detections for {key}; logs {self.log_names()}")
        return (self.got[key] - t0) * 1e3

    def close(self) -> None:
        import rclpy

        for p in self.procs:
            p.send_signal(2)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def measure_latency(
    det: Detectors, frames: list[np.ndarray], qualities: list[int], rounds: int
) -> dict[str, list[float]]:
    """Frame published -> detections received per transport, interleaved frame by frame."""
    cases = [("raw", 0)] + [("compressed", q) for q in qualities]
    out: dict[str, list[float]] = {"raw" if t == "raw" else f"jpeg q{q}": [] for t, q in cases}
    for i in range(rounds + 1):  # round 0 warms up
        frame = frames[i % len(frames)]
        order = cases if i % 2 == 0 else cases[::-1]
        for transport, q in order:
            ms = det.latency_ms(frame, transport, q)
            if i:
                out["raw" if transport == "raw" else f"jpeg q{q}"].append(ms)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30, help="sim frames per size (default 30)")
    ap.add_argument("--rounds", type=int, default=30, help="DDS frames per transport (30)")
    ap.add_argument("--sizes", nargs="+", default=["640x480", "1280x720"], metavar="WxH")
    ap.add_argument("--qualities", nargs="+", type=int, default=[80, 90])
    ap.add_argument("--scenario", default="two_people_walking")
    ap.add_argument("--backend", default="ssd", help="the detectors' backend (default ssd)")
    ap.add_argument("--model", default="", help="the detectors' model_path (onnx, tflite)")
    ap.add_argument("--threads", type=int, default=1, help="the detectors' inference threads")
    ap.add_argument("--no-save", action="store_true", help="print only, write no results file")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    load_before = os.getloadavg()[0]
    sizes = [tuple(int(v) for v in s.lower().split("x")) for s in args.sizes]
    frames = {s: sim_frames(s, args.frames, args.scenario) for s in sizes}
    static = {s: measure_sizes(frames[s], args.qualities) for s in sizes}
    det = Detectors(args.backend, args.model, args.threads)
    try:
        latency = {s: measure_latency(det, frames[s], args.qualities, args.rounds) for s in sizes}
    finally:
        det.close()
    rows = []
    for s in sizes:
        raw_bytes = static[s]["raw"]["bytes"]
        raw_ms = median(latency[s]["raw"])
        for case, st in static[s].items():
            ms = latency[s][case]
            rows.append(
                {
                    "frame": f"{s[0]}x{s[1]}",
                    "transport": case,
                    "kb_per_frame": st["bytes"] / 1e3,
                    "x_raw_bytes": st["bytes"] / raw_bytes,
                    "mbit_s_at_15fps": st["bytes"] * 8 * FPS / 1e6,
                    "psnr_db": st.get("psnr_db"),  # None for raw: lossless
                    "encode_ms": st.get("encode_ms"),
                    "decode_ms": st.get("decode_ms"),
                    "latency_ms_median": median(ms),
                    "latency_ms_p90": float(np.percentile(ms, 90)),
                    "latency_minus_raw_ms": median(ms) - raw_ms,
                    "quality": st.get("quality"),
                }
            )
    doc = bench_results.Results(
        benchmark="transport",
        title="Image transport: raw image_raw against JPEG image_raw/compressed",
        columns=[
            ("frame", "frame"),
            ("transport", "transport"),
            ("kb_per_frame", "kB / frame"),
            ("x_raw_bytes", "x raw bytes"),
            ("mbit_s_at_15fps", "Mbit/s at 15 fps"),
            ("psnr_db", "PSNR dB"),
            ("encode_ms", "encode ms"),
            ("decode_ms", "decode ms"),
            ("latency_ms_median", "published -> detections ms"),
            ("latency_ms_p90", "p90 ms"),
            ("latency_minus_raw_ms", "- raw ms"),
        ],
        rows=rows,
        notes=[
            f"sim camera frames (scenario {args.scenario}, {args.frames} per size, panning),"
            " bgr8; bytes = the serialized message, medians",
            "encode/decode: OpenCV imencode/imdecode, 1 thread; JPEG latency includes the encode",
            f"latency: frame published -> detections received over DDS on loopback, two"
            f" yolo_detector processes ({args.backend}, {args.threads} thread), {args.rounds}"
            " frames per transport, interleaved; publisher with the shared-memory profile",
            f"1-min load average {load_before:.1f} at the start, {os.getloadavg()[0]:.1f} at"
            f" the end, on {os.cpu_count()} CPUs (the latencies scale with it; compare rows of"
            " one run)",
        ],
    )
    print(bench_results.markdown_table(doc.columns, rows))
    if not args.no_save:
        print(f"wrote {bench_results.write_results(doc, REPO).relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
