"""saccade-deploy, step 2: measure each candidate in a fresh process, with a progress bar.

Perception: the package's ``Detector`` on a camera-like frame of the camera's size, warm-up
then ``runs`` frames, pre / inference / post (``bench.measure.time_detector``). Planner: one
decision per detection message, pre (boxes into the model) / inference (``infer_states`` +
``infer_policies``) / post (``select_action``) on the profile's grid
(``bench.measure.time_planner``). Each row also holds the process's peak RSS. The worker is
this module run as ``python -m saccade_ros.bench.deploy_measure SPEC_JSON``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from saccade_ros.bench import measure
from saccade_ros.bench.deploy_discover import SETTINGS, Candidate


@dataclass(frozen=True)
class MeasureConfig:
    """How long and on what each candidate is measured.

    Attributes
    ----------
    runs, warmup : int
        Timed and untimed frames per perception candidate.
    planner_steps, planner_warmup : int
        Timed and untimed decisions per planner backend.
    frame : str
        Camera frame size ``WxH`` (the pre-processing scales it to the model input).
    score_threshold : float
        Detector score threshold (as the profile's).
    classes : tuple of str
        Detector classes kept (as the profile's).
    timeout_s : float
        A measurement running longer is stopped and reported as failed.
    """

    runs: int = 100
    warmup: int = 10
    planner_steps: int = 1000
    planner_warmup: int = 20
    frame: str = "640x480"
    score_threshold: float = 0.5
    classes: tuple[str, ...] = ("person",)
    timeout_s: float = 600.0

    def __post_init__(self) -> None:
        for name in ("runs", "planner_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup", "planner_warmup"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        measure.parse_size(self.frame)


def worker_spec(c: Candidate, cfg: MeasureConfig, frame_file: str, planner: dict) -> dict:
    """The JSON-able description a worker process measures."""
    if c.part == "planner":
        return {
            "part": "planner",
            "geometry": planner["geometry"],
            "config": {**planner["config"], "backend": c.backend},
            "warmup": cfg.planner_warmup,
            "steps": cfg.planner_steps,
        }
    return {
        "part": "perception",
        "backend": c.backend,
        "model_path": c.model_path,
        "providers": list(c.providers),
        "threads": c.threads,
        "gpu": c.setting == SETTINGS["gpu"],
        "frame_file": frame_file,
        "score_threshold": cfg.score_threshold,
        "classes": list(cfg.classes),
        "warmup": cfg.warmup,
        "runs": cfg.runs,
    }


def _measure_perception(spec: dict, on_step) -> dict:
    import time

    from saccade_ros.perception.detector import Detector, DetectorConfig
    from saccade_ros.perception.engines import EngineConfig

    t0 = time.perf_counter()
    det = Detector(
        DetectorConfig(
            backend=spec["backend"],
            model_path=spec["model_path"],
            score_threshold=spec["score_threshold"],
            classes=tuple(spec["classes"]),
            engine=EngineConfig(providers=tuple(spec["providers"]), threads=spec["threads"]),
        )
    )
    load_s = time.perf_counter() - t0
    if spec["gpu"] and det.providers[0] == "CPUExecutionProvider":
        return {"error": f"asked for {spec['providers']}, ONNX Runtime fell back to the CPU"}
    frame = np.load(spec["frame_file"])
    times = measure.time_detector(det, frame, "bgr8", spec["warmup"], spec["runs"], on_step)
    return {**measure.summarise(times), "providers_used": det.providers, "load_s": load_s}


def _measure_planner(spec: dict, on_step) -> dict:
    from saccade_ros.geometry import GridGeometry
    from saccade_ros.planning.model import PlannerConfig

    geometry = GridGeometry(**spec["geometry"])
    config = PlannerConfig(**spec["config"])
    times = measure.time_planner(geometry, config, spec["warmup"], spec["steps"], on_step=on_step)
    return {
        **measure.summarise(times),
        "grid": f"{geometry.K}x{geometry.L}/{geometry.W}x{geometry.H}",
    }


def worker(spec: dict) -> dict:
    """Measure ``spec`` in this process; the result with this process's peak RSS."""
    on_step = measure.report_progress()
    try:
        if spec["part"] == "planner":
            out = _measure_planner(spec, on_step)
        else:
            out = _measure_perception(spec, on_step)
    except Exception as exc:  # reported as this candidate's row; the others go on
        return {"error": f"{type(exc).__name__}: {exc}"}
    return {**out, "rss_mb": measure.peak_rss_mb()}


def planner_spec(geometry, config) -> dict:
    """The geometry and planner config a planner worker rebuilds (dataclass fields)."""
    cfg = dataclasses.asdict(config)
    cfg["target_classes"] = list(cfg["target_classes"])
    return {"geometry": dataclasses.asdict(geometry), "config": cfg}


def _row(c: Candidate, result: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {
        "part": c.part,
        "engine": c.engine,
        "model": c.model,
        "setting": c.setting,
        "label": c.label,
        "backend": c.backend,
        "model_path": c.model_path,
        "providers": list(c.providers),
        "threads": c.threads,
    }
    row.update(result)
    if "total_mean_ms" in row and row["total_mean_ms"] > 0:
        row["hz"] = 1000.0 / row["total_mean_ms"]
    return row


def measure_all(
    candidates: Sequence[Candidate],
    cfg: MeasureConfig,
    planner: dict,
    progress: measure.Progress | None = None,
    cores: int = 0,
) -> list[dict[str, Any]]:
    """Measure every candidate, one fresh process each; one row each (``error`` on failure).

    Parameters
    ----------
    planner : dict
        :func:`planner_spec` of the profile's grid and planner settings.
    cores : int
        Cores of the machine (the thread count of the ``all cores`` setting).
    """
    progress = progress or measure.Progress()
    cores = cores or os.cpu_count() or 1
    rows = []
    with tempfile.TemporaryDirectory(prefix="saccade_deploy_") as tmp:
        frame_file = str(Path(tmp) / "frame.npy")
        np.save(frame_file, measure.camera_frame(cfg.frame))
        for i, c in enumerate(candidates, 1):
            spec = worker_spec(c, cfg, frame_file, planner)
            threads = str(c.threads or cores)
            env = dict(os.environ, OMP_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads)
            env.setdefault("PYTHONPATH", str(Path(__file__).resolve().parents[2]))
            cmd = [sys.executable, "-m", "saccade_ros.bench.deploy_measure", json.dumps(spec)]
            progress.show(i, len(candidates), c.label)
            result = measure.run_worker(
                cmd,
                env,
                timeout=cfg.timeout_s,
                on_progress=lambda done, total, i=i, c=c: progress.show(
                    i, len(candidates), c.label, done, total
                ),
            )
            row = _row(c, result)
            rows.append(row)
            if "error" in row:
                progress.end("FAILED: " + row["error"].strip().splitlines()[-1][:200])
            else:
                progress.end(
                    f"{row['total_ms']:.3g} ms (pre {row['pre_ms']:.2g}, inference"
                    f" {row['inference_ms']:.3g}, post {row['post_ms']:.2g}),"
                    f" {row['rss_mb']:.0f} MB"
                )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """The worker: ``python -m saccade_ros.bench.deploy_measure SPEC_JSON``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print("usage: python -m saccade_ros.bench.deploy_measure SPEC_JSON", file=sys.stderr)
        return 2
    print(json.dumps(worker(json.loads(args[0]))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
