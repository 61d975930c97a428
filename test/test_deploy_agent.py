"""The profile saccade-deploy writes, run by saccade-agent: the perception rate it predicted.

The prediction is min(camera frame rate, detector rate): the detector node always takes the
newest frame, so it runs at its own throughput when it is slower than the camera and at the
camera's rate when it is faster. Here the detector is a generated model that takes a
millisecond, so the sim camera's 15 Hz is the prediction; the agent is compared with it, and
with the camera rate measured in the same run (a camera slowed by a loaded machine slows
perception with it). It reports one person in the middle of every frame and the planner
tracks, so the camera holds still and no frame is lost to a saccade.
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


def _predict(node_env, folder: Path, model: Path) -> tuple[Path, dict]:
    """saccade-deploy on ``model`` alone: its parameter file and the chosen configuration."""
    params = folder / "deploy_params.yaml"
    cmd = [sys.executable, "-m", "saccade_ros.cli.deploy", "--model", str(model), "--settings"]
    cmd += ["1", "--planner-backends", "numpy", "--no-ssd", "--runs", "10"]
    cmd += ["--warmup", "3", "--planner-steps", "100", "--results-root", str(folder)]
    cmd += ["--out", str(params)]
    out = subprocess.run(cmd, env=node_env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    (doc,) = [json.loads(p.read_text()) for p in (folder / "benchmarks").glob("*/deploy.json")]
    (chosen,) = [r for r in doc["rows"] if r.get("chosen")]
    return params, chosen


def test_the_agent_reaches_the_predicted_perception_rate(node_env, tmp_path):
    centred = [[300, 280, 340, 360, 0.9, 0]]  # input pixels of the 640x640 letterbox
    model = end2end_model(tmp_path / "tiny.onnx", centred, input_hw=(640, 640))
    params, chosen = _predict(node_env, tmp_path, model)
    assert chosen["camera_fps"] == 15.0 and chosen["perception_hz"] > 2 * 15.0, chosen
    assert chosen["expected_hz"] == 15.0  # capped by the camera
    det = yaml.safe_load(params.read_text())["/**/yolo_detector"]["ros__parameters"]
    assert det == {"backend": "onnx", "model_path": str(model), "providers": ["cpu"], "threads": 1}

    run_dir = tmp_path / "run"
    args = ["--profile", "sim", "--params", str(params), "aif_planner.mode:=track"]
    args += ["--duration", "15", "--no-video", "--run-dir", str(run_dir)]
    with NodeProcess([sys.executable, "-m", "saccade_ros.cli.agent"], args, env=node_env) as proc:
        try:
            rc = proc.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the agent did not finish:\n{proc.output()[-3000:]}") from None
        out = proc.output()
    assert rc == 0, out[-3000:]
    log = (run_dir / "logs" / "yolo_detector.log").read_text()
    assert f"backend=onnx model={model}" in log, log[-2000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    rates = metrics["rates_hz"]
    assert metrics["saccades"] <= 3, metrics  # the camera held still
    assert rates["perception"] is not None and rates["camera"] is not None, rates
    assert abs(rates["perception"] - chosen["expected_hz"]) <= TOLERANCE * chosen["expected_hz"]
    # the same, against the camera rate this run really had
    expected = min(chosen["expected_hz"], rates["camera"])
    assert abs(rates["perception"] - expected) <= TOLERANCE * expected, rates
