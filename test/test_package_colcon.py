"""colcon builds the package as `ros2 run` expects it, and the installed executable runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from harness import REPO, NodeProcess, ros_env
from saccade_ros.cameras.base import PanTiltState
from saccade_ros.ros import msgs, qos

COLCON = Path(sys.executable).with_name("colcon")


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not COLCON.exists():
        pytest.fail(f"colcon not found at {COLCON}: run scripts/setup_env.sh --test")
    ws = tmp_path_factory.mktemp("colcon_ws")
    out = subprocess.run(
        [
            str(COLCON),
            "--log-base", str(ws / "log"),
            "build",
            "--base-paths", str(REPO),
            "--build-base", str(ws / "build"),
            "--install-base", str(ws / "install"),
        ],
        cwd=ws, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    return ws / "install"


def test_install_has_executables_index_marker_and_configs(colcon_install):
    pkg = colcon_install / "saccade_ros"
    for exe in ("aif_planner", "yolo_detector", "camera_driver", "saccade-agent", "saccade-replay"):
        assert os.access(pkg / "lib" / "saccade_ros" / exe, os.X_OK), exe
    assert (pkg / "share/ament_index/resource_index/packages/saccade_ros").is_file()
    assert (pkg / "share/saccade_ros/package.xml").is_file()
    configs = {p.name for p in (pkg / "share/saccade_ros/config").glob("*.yaml")}
    assert {"sim.yaml", "tapo.yaml", "locobot.yaml"} <= configs
    assert (pkg / "share/saccade_ros/urdf/pan_tilt.urdf").is_file()  # for robot_state_publisher
    # pure Python: nothing to compile, at install or at first use
    assert not list(pkg.glob("lib/python*/site-packages/saccade_ros/**/*.c"))
    code = (
        "from ament_index_python.packages import get_package_share_directory as g;"
        "print(g('saccade_ros'))"
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=str(pkg))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == str(pkg / "share" / "saccade_ros"), out.stderr


def test_installed_aif_planner_runs_and_commands(colcon_install, probe, tmp_path):
    """What `ros2 run saccade_ros aif_planner` executes: joint states in -> a command out."""
    pkg = colcon_install / "saccade_ros"
    site = next((pkg / "lib").glob("python3*/site-packages"))
    env = ros_env(probe.domain_id, str(tmp_path))
    env["PYTHONPATH"] = str(site)  # the installed copy, not the source tree
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(pkg), env["AMENT_PREFIX_PATH"]])
    params = pkg / "share/saccade_ros/config/sim.yaml"
    cmds = probe.subscribe("pan_tilt_cmd", JointTrajectory, qos.COMMAND_QOS)
    js_pub = probe.publisher("joint_states", JointState, qos.STATE_QOS)
    exe = [str(pkg / "lib/saccade_ros/aif_planner")]
    with NodeProcess(exe, ["--ros-args", "--params-file", str(params)], env=env, cwd=tmp_path) as p:
        assert probe.wait_for_subscribers(js_pub, timeout=20), p.output()

        def publish_and_check() -> bool:
            js_pub.publish(msgs.joint_state_to_msg(PanTiltState(0.0, 0.0, _now(probe))))
            return len(cmds) > 0

        assert probe.spin_until(publish_and_check, timeout=20), p.output()
        assert p.stop() == 0, p.output()
    limits = yaml.safe_load(params.read_text())["/**/aif_planner"]["ros__parameters"]
    for cmd in cmds:
        pan, tilt = msgs.pan_tilt_from_cmd(cmd)
        assert limits["pan_min"] <= pan <= limits["pan_max"]
        assert limits["tilt_min"] <= tilt <= limits["tilt_max"]


def _now(probe) -> float:
    return probe.node.get_clock().now().nanoseconds * 1e-9
