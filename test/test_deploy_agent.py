"""The profile saccade-deploy writes, run by saccade-agent: the perception rate it predicted.

The prediction is min(camera frame rate, detector rate) divided by the CPU contention with
the rest of the agent: the detector node always takes the newest frame, so it runs at its
own throughput when it is slower than the camera and at the camera's rate when it is faster,
and on a machine with few cores it shares them with the camera driver, the planner and the
monitor (saccade-deploy measures what they keep busy in a short run without the detector).

Camera-bound: a generated model that takes a millisecond, so the sim camera's 15 Hz is the
prediction; it reports one person in the middle of every frame and the planner tracks, so
the camera holds still and no frame is lost to a saccade. Detector-bound: the packaged SSD
under a 30 fps camera; there the isolated measurement overestimates the agent (docs/deploy.md),
so saccade-deploy runs the agent with its file and writes the rate it reached, and a second
run of the agent must reach that again.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from perception_models import end2end_model

from harness import NodeProcess

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

#: Relative tolerance of the agent's perception rate against the prediction.
TOLERANCE = 0.2


def _predict(node_env, folder: Path, *extra: str) -> tuple[Path, dict]:
    """saccade-deploy (one core, the numpy planner): its parameter file and the chosen
    configuration."""
    params = folder / "deploy_params.yaml"
    cmd = [sys.executable, "-m", "saccade_ros.cli.deploy", "--settings", "1"]
    cmd += ["--planner-backends", "numpy", "--runs", "10", "--agent-seconds", "12"]
    cmd += ["--warmup", "3", "--planner-steps", "100", "--results-root", str(folder)]
    cmd += ["--out", str(params), *extra]
    out = subprocess.run(cmd, env=node_env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    (doc,) = [json.loads(p.read_text()) for p in (folder / "benchmarks").glob("*/deploy.json")]
    (chosen,) = [r for r in doc["rows"] if r.get("chosen")]
    return params, chosen


def _agent(node_env, run_dir: Path, params: list[str], seconds: float, video: bool) -> dict:
    """saccade-agent --profile sim with ``params`` for ``seconds``: its metrics.json."""
    args = ["--profile", "sim", "--params", *params, "--duration", f"{seconds:g}"]
    args += ["--run-dir", str(run_dir), *([] if video else ["--no-video"])]
    with NodeProcess([sys.executable, "-m", "saccade_ros.cli.agent"], args, env=node_env) as proc:
        try:
            rc = proc.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the agent did not finish:\n{proc.output()[-3000:]}") from None
        out = proc.output()
    assert rc == 0, out[-3000:]
    return json.loads((run_dir / "metrics.json").read_text())


def test_the_agent_reaches_the_predicted_perception_rate(node_env, tmp_path):
    centred = [[300, 280, 340, 360, 0.9, 0]]  # input pixels of the 640x640 letterbox
    model = end2end_model(tmp_path / "tiny.onnx", centred, input_hw=(640, 640))
    params, chosen = _predict(
        node_env, tmp_path, "--model", str(model), "--no-ssd", "--verify-seconds", "0"
    )
    assert chosen["camera_fps"] == 15.0 and chosen["perception_hz"] > 2 * 15.0, chosen
    assert chosen["expected_hz"] == 15.0  # capped by the camera
    det = yaml.safe_load(params.read_text())["/**/yolo_detector"]["ros__parameters"]
    assert det == {"backend": "onnx", "model_path": str(model), "providers": ["cpu"], "threads": 1}

    run_dir = tmp_path / "run"
    metrics = _agent(node_env, run_dir, [str(params), "aif_planner.mode:=track"], 15, video=False)
    log = (run_dir / "logs" / "yolo_detector.log").read_text()
    assert f"backend=onnx model={model}" in log, log[-2000:]
    rates = metrics["rates_hz"]
    assert metrics["saccades"] <= 3, metrics  # the camera held still
    assert rates["perception"] is not None and rates["camera"] is not None, rates
    assert abs(rates["perception"] - chosen["expected_hz"]) <= TOLERANCE * chosen["expected_hz"]
    # the same, against the camera rate this run really had
    expected = min(chosen["expected_hz"], rates["camera"])
    assert abs(rates["perception"] - expected) <= TOLERANCE * expected, rates


def test_a_detector_bound_agent_reaches_the_predicted_rate(node_env, tmp_path):
    empty = tmp_path / "no_models"
    empty.mkdir()
    fast_camera = "camera_driver.frame_rate:=30"
    params, chosen = _predict(
        node_env, tmp_path, "--models-dir", str(empty), "--no-export", "--params", fast_camera
    )
    assert chosen["perception"] == "opencv-dnn ssd, 1 core" and chosen["camera_fps"] == 30.0
    if chosen["perception_hz"] >= 30.0:
        pytest.skip(f"the SSD runs at {chosen['perception_hz']:.0f} Hz here: camera-bound")
    assert chosen["rest_cores"] is not None and chosen["rest_cores"] > 0.05, chosen
    # saccade-deploy ran the agent with the file: what it reached is in the file and the row
    assert chosen["agent_hz"] is not None and chosen["agent_hz"] > 1.0, chosen
    assert f"reached {chosen['agent_hz']:.1f} Hz" in params.read_text()
    # the agent as saccade-deploy printed it (video on, as verified) reaches that again
    run = [fast_camera, str(params)]
    metrics = _agent(node_env, tmp_path / "run", run, 20, video=True)
    rates = metrics["rates_hz"]
    assert rates["perception"] is not None, rates
    assert abs(rates["perception"] - chosen["agent_hz"]) <= TOLERANCE * chosen["agent_hz"], (
        rates,
        chosen,
    )
