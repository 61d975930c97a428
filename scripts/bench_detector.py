#!/usr/bin/env python3
"""Detector benchmark: each engine, the yolo_detector node over DDS and PyTorch, per frame size.

Every measurement is a fresh process (scripts/bench_detector_workers.py; its peak RSS is that
engine's alone), 1 warm-up then ``--runs`` timed frames on the same camera-like image, at
``--threads`` (default 1):

- ``node-int8``    the yolo_detector node as its own process on the INT8 model: a probe
                   publishes a frame over DDS on loopback and times it until the detections
                   with its stamp arrive, one frame at a time; the probe, like the camera
                   driver in the agent, uses the shared-memory Fast DDS profile
- ``pytorch``      Ultralytics eager ``predict`` of the same weights (the baseline) in the
                   export venv (``--export-python``), a fresh process per round that the node
                   row drives: one predict, then one node frame, so that both see the same
                   machine; ``node-int8``'s ratio to it is the target figure
- ``onnx-fp32``    the Detector, backend onnx, on the fp32 export (stock ONNX Runtime)
- ``onnx-int8``    the same on the static INT8 export (uint8 grey-level input)
- ``tflite-fp32``, ``tflite-int8``  backend tflite, when the ``.tflite`` files exist
- ``ssd``          the offline default (packaged SSDLite person detector, OpenCV dnn)

The rows repeat ``--rounds`` times, interleaved, and their frames are pooled. The result goes
to ``benchmarks/<machine>/detector.json`` (and ``benchmarks/README.md``). Model files are
``models/<name>{.onnx,_int8.onnx,.pt,.tflite,_int8.tflite}`` in the checkout; the random-weight
YOLOv10n set is exported with the export venv when missing::

    bash scripts/setup_env.sh --export
    .venv/bin/python scripts/bench_detector.py --rounds 3
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from saccade_ros.bench import measure  # noqa: E402

WORKERS = REPO / "scripts" / "bench_detector_workers.py"
DEFAULT_NAME = "yolov10n_random"  # what scripts/export_yolo.py --random-weights writes
PYTORCH_ROW, NODE_ROW = "pytorch", "node-int8"


def run_worker(kind: str, model: str, frame: str, args, extra: tuple[str, ...] = ()) -> dict:
    """One measurement in a fresh process, on a ROS domain of its own; its result or an error."""
    from saccade_ros.resources import with_shm_dds_profile

    env = dict(
        os.environ,
        PYTHONPATH=str(REPO),
        OMP_NUM_THREADS=str(args.threads or os.cpu_count() or 1),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 200)),
        ROS_LOG_DIR=tempfile.mkdtemp(prefix="bench_roslog_"),
    )
    if kind == "node":  # the image publisher's profile, as the agent gives the camera driver
        env = with_shm_dds_profile(env)
    cmd = [sys.executable, str(WORKERS), kind, "--model", model, "--frame", frame]
    cmd += ["--runs", str(args.runs), "--threads", str(args.threads), *extra]
    return measure.run_worker(cmd, env, timeout=900)


def plan(models: Path, name: str, export_python: str) -> list[tuple[str, str, str, tuple]]:
    """The rows to measure: (label, worker kind, model file, extra worker arguments)."""
    fp32, int8, pt = (models / f"{name}{s}" for s in (".onnx", "_int8.onnx", ".pt"))
    torch = ("--torch-python", export_python, "--torch-model", str(pt)) if export_python else ()
    rows = [(NODE_ROW, "node", str(int8), torch), ("onnx-fp32", "onnx", str(fp32), ())]
    rows.append(("onnx-int8", "onnx", str(int8), ()))
    if importlib.util.find_spec("ai_edge_litert") is not None:
        for suffix, label in (("", "tflite-fp32"), ("_int8", "tflite-int8")):
            if (models / f"{name}{suffix}.tflite").is_file():
                rows.append((label, "tflite", str(models / f"{name}{suffix}.tflite"), ()))
    return [*rows, ("ssd", "ssd", "", ())]


def ensure_models(models: Path, name: str, export_python: str) -> None:
    """Export the random-weight YOLOv10n set when a file of it is missing."""
    need = [models / f"{name}{s}" for s in (".onnx", "_int8.onnx")]
    need += [models / f"{name}.pt"] if export_python else []
    missing = ", ".join(str(p) for p in need if not p.is_file())
    if not missing:
        return
    if name != DEFAULT_NAME or not export_python:
        raise SystemExit(
            f"missing {missing}: export with scripts/export_yolo.py (docs/perception.md)"
        )
    print(f"exporting the random-weight YOLOv10n ({missing} missing)", file=sys.stderr)
    cmd = [export_python, str(REPO / "scripts" / "export_yolo.py"), "--random-weights", "--int8"]
    subprocess.run([*cmd, "--out-dir", str(models)], check=True)


def threads_text(threads: int) -> str:
    return "1 thread" if threads == 1 else f"{threads or 'all'} threads"


def versions_of(python: str, packages: tuple[str, ...] = ("torch", "ultralytics")) -> str:
    """``"torch 2.13.0, ultralytics 8.4.190"`` as installed for another interpreter."""
    code = "import importlib.metadata as m, sys\nfor p in sys.argv[1:]: print(p, m.version(p))"
    out = subprocess.run([python, "-c", code, *packages], capture_output=True, text=True)
    return ", ".join(out.stdout.strip().splitlines()) or "unknown versions"


def pooled(results: list[dict]) -> dict:
    """Median and p90 of each stage over the frames of every round; peak RSS."""
    out: dict = {"rss_mb": max(r["rss_mb"] for r in results)}
    for stage in measure.STAGES:
        values = [v for r in results for v in r.get(stage, [])]
        if values:
            out[f"{stage}_ms"] = float(np.median(values))
            out[f"{stage}_p90_ms"] = float(np.percentile(values, 90))
    out["round_medians_ms"] = [float(np.median(r["total"])) for r in results]
    return out


def report(measured: dict, rows: list, frames: list[str], args, loads: list[float]):
    """Result rows (one per measured row and frame size) and the notes that go with them."""
    table, notes = [], []
    for frame in frames:
        base = measured.get((PYTORCH_ROW, frame))
        base_ms = pooled(base)["total_ms"] if base else None
        for label in [PYTORCH_ROW] + [r[0] for r in rows]:
            if (label, frame) not in measured:
                continue
            row = {"row": label, "frame": frame, **pooled(measured[(label, frame)])}
            if "providers" in measured[(label, frame)][0]:
                row["providers"] = ",".join(measured[(label, frame)][0]["providers"])
            if base_ms and label != PYTORCH_ROW:
                row["vs_pytorch"] = round(base_ms / row["total_ms"], 2)
            table.append(row)
        node = measured.get((NODE_ROW, frame))
        if base and node:
            # the same frames: pytorch comes from the node row's own runs
            pairs = np.concatenate(
                [np.divide(b["total"], n["total"]) for b, n in zip(base, node, strict=True)]
            )
            p10, p50, p90 = np.percentile(pairs, [10, 50, 90])
            notes.append(
                f"{frame}: node-int8 is {base_ms / pooled(node)['total_ms']:.2f}x PyTorch eager"
                f" (frame by frame {p50:.2f}x, p10-p90 {p10:.2f}-{p90:.2f}x); node peak RSS"
                f" {pooled(node)['rss_mb']:.0f} MB"
            )
    notes += [
        f"{args.rounds} interleaved rounds x {args.runs} frames after 1 warm-up, each row a fresh"
        f" process, {threads_text(args.threads)}; medians and p90 over the pooled frames",
        "node-int8: frame published -> detections received over DDS on loopback, one frame at a"
        " time; its pre/inference/post are the node's own medians (diagnostics)",
        "pytorch: Ultralytics predict (nms=False, rect=False, imgsz 640) of the same weights,"
        " alternating frame by frame with node-int8; pre/inference/post its own timings",
        f"1-min load average during the run {min(loads):.1f}-{max(loads):.1f}",
    ]
    return table, notes


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20, help="timed frames per row and round")
    p.add_argument("--rounds", type=int, default=3, help="interleaved repeats, frames pooled")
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
    args = p.parse_args(argv)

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
            for label, kind, model, extra in rows:
                res = run_worker(kind, model, frame, args, extra)
                loads.append(os.getloadavg()[0])
                if "error" in res:
                    print(f"{label} {frame} round {rnd}: FAILED {res['error']}", file=sys.stderr)
                    continue
                got = [(label, res)] + (
                    [(PYTORCH_ROW, res.pop("pytorch"))] if "pytorch" in res else []
                )
                for name, r in got:
                    measured.setdefault((name, frame), []).append(r)
                    print(
                        f"{name} {frame} round {rnd}: median {np.median(r['total']):.1f} ms,"
                        f" peak RSS {r['rss_mb']:.0f} MB (load {loads[-1]:.1f})",
                        file=sys.stderr,
                    )
    table, notes = report(measured, rows, frames, args, loads)
    if export_python:  # write_results records this venv's versions, not the export venv's
        notes.append(f"pytorch ran in the export venv: {versions_of(export_python)}")
    for row in table:
        print(json.dumps(row))
    print("\n".join(notes))
    if not args.no_write:
        from saccade_ros.bench.results import Results, write_results

        name = "detector" if args.threads == 1 else f"detector-{args.threads}t"
        title = f"Detector latency and memory, {threads_text(args.threads)}"
        columns = [("row", "row"), ("frame", "frame"), ("pre_ms", "pre ms")]
        columns += [("inference_ms", "inference ms"), ("post_ms", "post ms")]
        columns += [("total_ms", "total ms"), ("total_p90_ms", "total p90 ms")]
        columns += [("rss_mb", "peak RSS MB"), ("vs_pytorch", "x PyTorch")]
        path = write_results(Results(name, title, columns, table, notes), REPO)
        print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
