"""saccade-deploy: measure every engine here, compose configurations, choose one, write it.

Run once on the target device (docs/deploy.md): discover what can run (ONNX Runtime CPU /
CUDA / TensorRT, LiteRT, OpenCV dnn, the planner backends), measure each engine and setting
in a fresh process, compose perception x planner configurations (the paper's Table 1),
choose one under ``--max-memory-mb`` / ``--min-perception-hz`` / ``--objective``, and write
a parameter file for ``saccade-agent --params FILE``. Results go to
``benchmarks/<machine>/deploy.json`` with the plots beside it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from saccade_ros.bench import (
    deploy_choose,
    deploy_compose,
    deploy_discover,
    deploy_load,
    deploy_measure,
)
from saccade_ros.bench import measure as bench_measure
from saccade_ros.bench import results as bench_results
from saccade_ros.params_spec import defaults
from saccade_ros.profiles import (
    ProfileError,
    find_profile,
    load_params_file,
    merge_params,
    node_params,
)

PROG = "saccade-deploy"
#: Export venvs looked for in the checkout, LiteRT's first (it exports the ONNX files too).
VENVS = (".venv-litert", ".venv-export")
#: Shorter runs for a first look (and the tests): ``--quick``.
QUICK = {"runs": 10, "warmup": 2, "planner_steps": 100, "planner_warmup": 5}
RESULT_COLUMNS = [
    ("part", "part"),
    ("config", "config"),
    ("label", "engine / configuration"),
    ("planner", "planner"),
    ("pre_ms", "pre ms"),
    ("inference_ms", "inference ms"),
    ("post_ms", "post ms"),
    ("total_ms", "total ms"),
    ("total_p90_ms", "total p90 ms"),
    ("hz", "Hz"),
    ("expected_hz", "in agent Hz"),
    ("agent_hz", "agent reached Hz"),
    ("decision_hz", "decision Hz"),
    ("rss_mb", "peak RSS MB"),
    ("memory_mb", "memory MB"),
]


def say(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


def _checkout() -> Path | None:
    """The source checkout this package runs from, if it is one (it has benchmarks/)."""
    root = Path(__file__).resolve().parents[2]
    return (
        root
        if (root / bench_results.RESULTS_DIR).is_dir() and (root / "setup.py").is_file()
        else None
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Measure perception and planning on every engine of this device, compose "
        "the system configurations, choose one under your constraints and write a parameter "
        "file for saccade-agent --params.",
    )
    p.add_argument(
        "--profile",
        default="sim",
        help="the profile the agent will run (camera frame size and rate, grid); default sim",
    )
    p.add_argument(
        "--params",
        nargs="+",
        default=[],
        metavar="P",
        help="overrides the agent will run with, as saccade-agent --params takes them "
        "(camera_driver.frame_rate:=30, a YAML file): the camera frame and rate, the grid "
        "and the rest-of-the-agent run use them",
    )
    g = p.add_argument_group("models")
    g.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="FILE",
        help="a .onnx or .tflite detector to measure (repeatable; a name with 'int8' is the"
        " INT8 one); default: --models-dir and --name",
    )
    g.add_argument("--models-dir", default="models", help="folder of the models (default ./models)")
    g.add_argument(
        "--name",
        default="",
        help="model base name: <name>{.onnx,_int8.onnx,.tflite,_int8.tflite} (default yolov10n"
        " when the models folder has yolov10n.onnx, else yolov10n_random)",
    )
    g.add_argument(
        "--weights", default="", help="YOLOv10 .pt to export when the .onnx files are missing"
    )
    g.add_argument(
        "--export-python",
        default="",
        help="python of the export venv (default .venv-litert, else .venv-export, in the checkout)",
    )
    g.add_argument("--no-export", action="store_true", help="never export missing models")
    g.add_argument("--no-ssd", action="store_true", help="leave out the packaged SSD (OpenCV dnn)")
    m = p.add_argument_group("measurement")
    m.add_argument(
        "--settings",
        default="1,all,gpu",
        help="comma list of 1 (one core), all (all cores), gpu; default all three",
    )
    m.add_argument(
        "--planner-backends",
        default="numpy,jax,onnx",
        help="comma list of planner backends (default numpy,jax,onnx)",
    )
    m.add_argument(
        "--runs",
        type=int,
        default=100,
        help="timed frames per perception engine (default 100; the paper used 1000)",
    )
    m.add_argument("--warmup", type=int, default=10, help="untimed frames first (default 10)")
    m.add_argument(
        "--planner-steps",
        type=int,
        default=1000,
        help="timed decisions per planner backend (default 1000)",
    )
    m.add_argument(
        "--quick",
        action="store_true",
        help=f"a first look: {QUICK['runs']} frames, {QUICK['planner_steps']} decisions",
    )
    m.add_argument(
        "--frame",
        default="",
        help="camera frame WxH (default: the profile's camera width x height)",
    )
    m.add_argument(
        "--camera-fps",
        type=float,
        default=None,
        help="camera frame rate cap, Hz (default: the profile's camera frame_rate; 0 = no cap)",
    )
    m.add_argument(
        "--agent-seconds",
        type=float,
        default=16.0,
        help="run the rest of the agent (camera driver, planner, monitor) this long to measure "
        "the cores it keeps busy beside the detector (default 16; 0 = do not: the prediction "
        "then assumes the detector has its cores to itself)",
    )
    m.add_argument(
        "--verify-seconds",
        type=float,
        default=20.0,
        help="run the whole agent with the chosen file this long and measure the perception "
        "rate it reaches (default 20; 0 = do not)",
    )
    m.add_argument(
        "--timeout", type=float, default=600.0, help="seconds before one measurement is given up"
    )
    c = p.add_argument_group("choice")
    c.add_argument(
        "--max-memory-mb",
        type=float,
        default=0.0,
        help="perception + planner peak RSS at most this (default no limit)",
    )
    c.add_argument(
        "--min-perception-hz",
        type=float,
        default=0.0,
        help="expected perception rate at least this (default any)",
    )
    c.add_argument(
        "--objective",
        choices=deploy_choose.OBJECTIVES,
        default="latency",
        help="latency (fastest perception, default) or memory (least memory)",
    )
    c.add_argument(
        "--allow-random-weights",
        action="store_true",
        help="also choose a detector with random weights (<name>_random*: for timing only, it"
        " finds no one); default: measured, never chosen",
    )
    o = p.add_argument_group("output")
    o.add_argument(
        "--out",
        default="",
        help="the parameter file to write (default: deploy_params.yaml beside the results)",
    )
    o.add_argument(
        "--results-root",
        default="",
        help="write benchmarks/<machine>/deploy.json here (default: the checkout, else .)",
    )
    o.add_argument(
        "--no-results",
        action="store_true",
        help="write no result files or plots (the parameter file still)",
    )
    return p


def _csv(text: str, allowed: Sequence[str], flag: str) -> tuple[str, ...]:
    items = tuple(x.strip().lower() for x in text.split(",") if x.strip())
    bad = [x for x in items if x not in allowed]
    if bad:
        raise ValueError(f"{flag}: unknown {', '.join(bad)}; choose from {', '.join(allowed)}")
    return items


def profile_settings(
    profile: str, overrides: Sequence[str] = ()
) -> tuple[Path, dict[str, Any], dict[str, Any], dict]:
    """The profile's path, camera_driver and yolo_detector parameters (with ``overrides``),
    and the planner spec (the aif_planner node's own conversion of its parameters, defaults
    included)."""
    from saccade_ros.nodes.aif_planner import PARAMETERS, configs_from_parameters

    path = find_profile(profile)
    params = merge_params(load_params_file(path), list(overrides))
    planner = {**defaults(PARAMETERS), **node_params(params, "aif_planner")}
    geometry, config, _, _ = configs_from_parameters(planner)
    spec = deploy_measure.planner_spec(geometry, config)
    return path, node_params(params, "camera_driver"), node_params(params, "yolo_detector"), spec


def _export_python(given: str) -> tuple[str, bool]:
    """The export venv's python (given, else .venv-litert, else .venv-export in the checkout)
    and whether it has the LiteRT converter (litert-torch) too."""
    root = Path(__file__).resolve().parents[2]
    candidates = [given] if given else [str(root / v / "bin" / "python") for v in VENVS]
    for py in candidates:
        if Path(py).is_file():
            code = "import importlib.util as u, sys; sys.exit(u.find_spec('litert_torch') is None)"
            litert = subprocess.run([py, "-c", code], capture_output=True).returncode == 0
            return py, litert
    return "", False


def find_or_export_models(args) -> tuple[list, list]:
    """The models to measure, and a Skipped line for each that is not there."""
    if args.model:
        return deploy_discover.find_models("", "", args.model), []
    name = args.name or deploy_discover.default_model_name(args.models_dir)
    found = deploy_discover.find_models(args.models_dir, name)
    have = {(m.backend, m.label) for m in found}
    want = [("onnx", "fp32", ".onnx"), ("onnx", "int8", "_int8.onnx")]
    want += [("tflite", "fp32", ".tflite"), ("tflite", "int8", "_int8.tflite")]
    missing = [w for w in want if w[:2] not in have]
    onnx_missing = any(w[0] == "onnx" for w in missing)
    python, litert = _export_python(args.export_python)
    if (onnx_missing or (missing and litert)) and not args.no_export:
        pt = Path(args.models_dir) / f"{name}.pt"  # keep the weights of the files there
        why = deploy_discover.export_missing(
            args.models_dir,
            name,
            python,
            args.weights or (str(pt) if pt.is_file() else ""),
            litert=litert and any(w[0] == "tflite" for w in missing),
        )
        if why:
            say(f"models not exported: {why}")
        found = deploy_discover.find_models(args.models_dir, name)
        have = {(m.backend, m.label) for m in found}
        missing = [w for w in want if w[:2] not in have]
    skipped = [
        deploy_discover.Skipped(
            f"{backend} {label}", f"no {Path(args.models_dir) / (name + suffix)}"
        )
        for backend, label, suffix in missing
        if backend == "onnx"
    ]
    return found, skipped


def _result_notes(discovery, cfg, camera_fps: float, choice_line: str, rest) -> list[str]:
    if rest is None:
        agent = "the rest of the agent not measured (--agent-seconds 0): in agent Hz assumes"
        agent += " the detector has its cores to itself"
    else:
        agent = f"the rest of the agent (camera driver, planner, monitor) kept {rest.cores:.2f}"
        agent += f" cores busy ({rest.command}); in agent Hz divides by the CPU contention"
        agent += f" (detector cores at its rate + {rest.cores:.2f}) / {discovery.cores} cores"
    notes = [
        choice_line,
        f"each row a fresh process: {cfg.warmup} warm-up + {cfg.runs} frames of {cfg.frame}"
        f" per perception engine, {cfg.planner_warmup} + {cfg.planner_steps} decisions per"
        " planner backend; medians and p90; Hz = 1000 / mean total ms",
        f"in agent Hz = min(camera frame rate {camera_fps:g} Hz, perception Hz) / slowdown"
        if camera_fps
        else "no camera frame rate cap given",
        agent,
        "memory MB = perception peak RSS + planner peak RSS (each its measuring process)",
        f"1-min load average at the end {os.getloadavg()[0]:.1f} on {discovery.cores} cores",
    ]
    return notes + [s.line() for s in discovery.skipped]


def measure_config(args, camera: dict, detector: dict) -> deploy_measure.MeasureConfig:
    """How to measure, from the flags and the profile (camera frame, detector thresholds)."""
    frame = args.frame or f"{int(camera.get('width', 640))}x{int(camera.get('height', 480))}"
    steps = dict(QUICK) if args.quick else {
        "runs": args.runs, "warmup": args.warmup, "planner_steps": args.planner_steps,
    }  # fmt: skip
    return deploy_measure.MeasureConfig(
        **steps,
        frame=frame,
        score_threshold=float(detector.get("score_threshold", 0.5)),
        classes=tuple(str(x) for x in detector.get("classes", ["person"])),
        timeout_s=args.timeout,
    )


def verify(chosen: dict, out: Path, args) -> dict:
    """Run the whole agent with the written file for ``--verify-seconds``: ``chosen`` with
    ``agent_hz`` (the perception rate it reached) and ``agent_cores``."""
    say(f"the agent with {out} for {args.verify_seconds:g} s")
    try:
        run = deploy_load.measure_agent(args.profile, args.verify_seconds, [*args.params, str(out)])
    except RuntimeError as exc:
        say(f"  not verified: {exc}")
        return chosen
    hz = run.perception_hz
    chosen = {**chosen, "agent_hz": hz, "agent_cores": run.cores}
    if hz is None:
        say("  not verified: the run published no detections")
        return chosen
    ratio = hz / chosen["expected_hz"]
    say(f"  reached {hz:.1f} Hz ({ratio:.0%} of the prediction), {run.cores:.2f} cores busy")
    if ratio < 0.8:
        say(
            "  the detector is slower in the agent than alone: frames skipped during saccades,"
            " and the node's inference sharing caches and memory bandwidth with the camera"
            " and the monitor (docs/deploy.md)"
        )
    return chosen


def write_choice(chosen: dict, out: Path, args, cores: int, camera_fps: float) -> dict:
    """Write the parameter file of ``chosen`` (model path as the user would type it); with
    ``--verify-seconds``, run the agent with it and add what it reached."""
    d = chosen["detector"]
    chosen = {
        **chosen,
        "detector": {**d, "model_path": deploy_choose.portable_path(d["model_path"])},
    }
    cpu = bench_results.cpu_model()
    header = [
        f"saccade-deploy on {cpu} ({cores} cores), profile {args.profile}:"
        f" configuration {chosen['config']}, {chosen['perception']} + planner {chosen['planner']}",
        f"predicted: perception {chosen['expected_hz']:.1f} Hz (detector alone"
        f" {chosen['perception_hz']:.1f} Hz, camera {camera_fps:g} Hz, CPU contention"
        f" {chosen['slowdown']:.2f}x), decisions up to {chosen['decision_hz']:.0f} Hz,"
        f" {chosen['memory_mb']:.0f} MB",
        f"run: {deploy_choose.agent_command(out, args.profile, args.params)}",
    ]
    deploy_choose.write_params(out, chosen, header)
    print(header[1])
    print(f"wrote {out}")
    if args.verify_seconds > 0:
        chosen = verify(chosen, out, args)
        if chosen.get("agent_hz") is not None:
            header.insert(
                2,
                f"measured: saccade-agent with this file reached {chosen['agent_hz']:.1f} Hz"
                f" in {args.verify_seconds:g} s ({chosen['agent_cores']:.2f} cores busy)",
            )
            deploy_choose.write_params(out, chosen, header)
    return chosen


def write_show(rows, configs, chosen, root: Path, title: str, notes: list[str]) -> Path:
    """deploy.json (and the summary) plus the two plots beside it."""
    from saccade_ros.bench import deploy_plots

    machine = bench_results.machine_info()
    result = bench_results.Results(
        "deploy",
        "Deployment: engines, settings and system configurations",
        RESULT_COLUMNS,
        [*rows, *configs],
        notes,
    )
    path = bench_results.write_results(result, root, machine=machine)
    name = chosen["config"] if chosen else ""
    deploy_plots.plot_latency(rows, path.parent / "deploy_latency.png", title)
    deploy_plots.plot_memory(rows, configs, path.parent / "deploy_memory.png", title, name)
    print(f"wrote {path} and the plots deploy_latency.png, deploy_memory.png beside it")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        settings = _csv(args.settings, tuple(deploy_discover.SETTINGS), "--settings")
        backends = _csv(
            args.planner_backends, deploy_discover.PLANNER_BACKENDS, "--planner-backends"
        )
        constraints = deploy_choose.Constraints(
            args.max_memory_mb, args.min_perception_hz, args.objective, args.allow_random_weights
        )
        profile_path, camera, detector, planner = profile_settings(args.profile, args.params)
        fps = float(camera.get("frame_rate", 0.0)) if args.camera_fps is None else args.camera_fps
        cfg = measure_config(args, camera, detector)
        models, missing = find_or_export_models(args)
    except (ValueError, ProfileError) as exc:
        say(f"error: {exc}")
        return 2

    # 1. discover what can run here
    request = deploy_discover.Request(
        tuple(models), settings, backends, not args.no_ssd, tuple(missing)
    )
    found = deploy_discover.discover(request)
    providers = ", ".join(found.onnx_providers) or "-"
    say(f"{len(found.candidates)} measurements, {found.cores} cores, ORT providers: {providers}")
    for s in found.skipped:
        say(s.line())
    # 2. measure each in a fresh process; 3. compose; 4. choose
    rows = deploy_measure.measure_all(
        found.candidates, cfg, planner, bench_measure.Progress(), found.cores
    )
    rest = None
    if args.agent_seconds > 0:
        say(f"the rest of the agent (camera driver, planner, monitor) for {args.agent_seconds:g} s")
        try:
            rest = deploy_load.measure_agent(
                args.profile, args.agent_seconds, args.params, nodes=deploy_load.REST_NODES
            )
            say(f"  {rest.cores:.2f} cores busy beside the detector")
        except RuntimeError as exc:
            say(f"  not measured ({exc}); the prediction assumes the detector has the cores")
    cores = found.cores
    configs = deploy_compose.compose(rows, fps, None if rest is None else rest.cores, cores)
    chosen, why = deploy_choose.choose(configs, constraints)
    for c in configs:
        c["chosen"] = chosen is not None and c["config"] == chosen["config"]
    print(deploy_compose.format_table(configs, chosen["config"] if chosen else ""))
    print(f"\nchosen {why}" if chosen else f"\n{why}")
    root = Path(args.results_root) if args.results_root else (_checkout() or Path.cwd())
    folder = root / bench_results.RESULTS_DIR / bench_results.machine_info()["id"]
    out = Path(args.out or (Path.cwd() if args.no_results else folder) / "deploy_params.yaml")
    out = Path(deploy_choose.portable_path(str(out)))  # as the user would type it, from here
    if chosen:
        chosen = write_choice(dict(chosen), out, args, found.cores, fps)
        for c in configs:
            if c["chosen"]:
                c.update({k: chosen[k] for k in ("agent_hz", "agent_cores") if k in chosen})
    # 5. show: results as data, plots beside them
    if not args.no_results:
        title = f"saccade-deploy on {bench_results.cpu_model()}, {found.cores} cores,"
        title += f" profile {profile_path.stem}"
        notes = _result_notes(found, cfg, fps, f"chosen {why}" if chosen else why, rest)
        write_show(rows, configs, chosen, root, title, notes)
    if not chosen:
        return 1
    print(f"run it: {deploy_choose.agent_command(out, args.profile, args.params)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
