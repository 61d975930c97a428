"""Benchmark the simulated camera's rendering: ms per frame and ratios to a plain crop baseline.

Usage: python scripts/bench_camera_sim.py [--scenario two_people_walking] [--frames 200]

Cases, all at the configured resolution (default 640x480, hfov 60°):

- ``crop baseline``: a non-perspective crop of the panorama resized to the frame (what a
  cheap simulator would do; no objects): the reference the other cases are divided by;
- ``still``: camera at rest (background maps cached), objects drawn, truth computed;
- ``moving``: a new pan/tilt every frame (maps recomputed on the coarse grid);
- ``moving + blur``: as moving, with motion blur of a fast diagonal move;
- ``exact maps``: moving, with the map computed at every pixel (``map_step=1``).

Writes ``benchmarks/<machine>/camera_sim.json`` and the summary in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from saccade_ros.bench import results as bench_results  # noqa: E402
from saccade_ros.cameras.sim import PinholeModel, SimCameraConfig, SimPanTiltCamera  # noqa: E402


def _time(fn, frames: int) -> list[float]:
    fn(0)  # warm-up
    out = []
    for i in range(frames):
        t = time.perf_counter()
        fn(i)
        out.append((time.perf_counter() - t) * 1e3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="two_people_walking")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-save", action="store_true", help="print only, write no results file")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    camera = PinholeModel(args.width, args.height)
    cfg = SimCameraConfig(camera=camera)
    t0 = time.perf_counter()
    cam = SimPanTiltCamera.from_scenario(args.scenario, cfg)
    build_s = time.perf_counter() - t0
    exact = SimPanTiltCamera(cam.world, SimCameraConfig(camera=camera, map_step=1))
    pano = cam.world.panorama
    ppd = cam.world.px_per_deg
    W, H = camera.width, camera.height
    K = camera.K

    def crop(i: int) -> None:
        pan = math.radians(-60 + (i % 120))
        x0 = int((180 - math.degrees(pan) - 30) * ppd)
        y0 = int((90 - 22.5) * ppd)
        patch = pano[y0 : y0 + int(45 * ppd), x0 : x0 + int(60 * ppd)]
        cv2.resize(patch, (W, H), interpolation=cv2.INTER_LINEAR)

    def still(i: int) -> None:
        cam.renderer.render(0.6, 0.05, i / 15)
        cam.renderer.truth(0.6, 0.05, i / 15)

    def moving(i: int, blur=(0.0, 0.0), renderer=None) -> None:
        r = renderer or cam.renderer
        pan, tilt = math.radians(-60 + (i % 120)), math.radians(-20 + (i % 40))
        r.render(pan, tilt, i / 15, blur)
        r.truth(pan, tilt, i / 15)

    fast = (2.0 * cfg.exposure * K[0, 0], -1.5 * cfg.exposure * K[1, 1])
    cases = {
        "crop baseline": _time(crop, args.frames),
        "still": _time(still, args.frames),
        "moving": _time(moving, args.frames),
        "moving + blur": _time(lambda i: moving(i, fast), args.frames),
        "exact maps": _time(lambda i: moving(i, renderer=exact.renderer), args.frames),
    }
    base = statistics.median(cases["crop baseline"])
    rows = [
        {
            "case": name,
            "median_ms": statistics.median(ms),
            "p90_ms": float(np.percentile(ms, 90)),
            "x_baseline": statistics.median(ms) / base,
        }
        for name, ms in cases.items()
    ]
    doc = bench_results.Results(
        benchmark="camera_sim",
        title="Simulated camera: render time per frame",
        columns=[
            ("case", "case"),
            ("median_ms", "median ms"),
            ("p90_ms", "p90 ms"),
            ("x_baseline", "x crop baseline"),
        ],
        rows=rows,
        notes=[
            f"{W}x{H}, 1 OpenCV thread, scenario {args.scenario}"
            f" ({len(cam.world.objects)} objects), world build {build_s:.2f} s",
            "crop baseline = a plain crop + resize of the panorama, measured in the same run",
        ],
    )
    print(bench_results.markdown_table(doc.columns, rows))
    if not args.no_save:
        print(f"wrote {bench_results.write_results(doc, REPO).relative_to(REPO)}")


if __name__ == "__main__":
    main()
