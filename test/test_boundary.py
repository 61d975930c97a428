"""The functional-core boundary: the ROS-free cores import without rclpy or any *_msgs."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

import saccade_ros

CORE_PACKAGES = (
    "saccade_ros.planning",
    "saccade_ros.perception",
    "saccade_ros.cameras",
    "saccade_ros.run",
    "saccade_ros.bench",
)


def _core_modules() -> list[str]:
    root = Path(saccade_ros.__file__).parent
    names = [
        "saccade_ros.detections",
        "saccade_ros.compressed_image",
        "saccade_ros.geometry",
        "saccade_ros.pinhole",
        "saccade_ros.kinematics",
        "saccade_ros.resources",
        "saccade_ros.profiles",
        "saccade_ros.params_spec",
        "saccade_ros.process_tuning",
    ]
    for info in pkgutil.walk_packages([str(root)], prefix="saccade_ros."):
        if info.name.startswith(CORE_PACKAGES):
            names.append(info.name)
    return [
        n
        for n in names
        if (root.parent / (n.replace(".", "/") + ".py")).exists()
        or (root.parent / n.replace(".", "/") / "__init__.py").exists()
    ]


def test_cores_do_not_load_rclpy_or_messages():
    modules = _core_modules()
    assert "saccade_ros.detections" in modules
    code = (
        "import sys, importlib\n"
        f"mods = {modules!r}\n"
        "for m in mods: importlib.import_module(m)\n"
        "bad = sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.')"
        " or k.split('.')[0].endswith('_msgs') or k.split('.')[0] == 'builtin_interfaces')\n"
        "print(' '.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"core modules loaded ROS: {out.stdout.strip()}"


def test_runtime_loads_no_jax_torch_or_ultralytics():
    """jax is an optional planner backend and torch/ultralytics export tooling: importing
    every module of the package (nodes included) must load none of them."""
    root = Path(saccade_ros.__file__).parent
    modules = [i.name for i in pkgutil.walk_packages([str(root)], prefix="saccade_ros.")]
    assert "saccade_ros.nodes.aif_planner" in modules
    code = (
        "import sys, importlib\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "print(' '.join(sorted(k for k in ('jax', 'torch', 'ultralytics') if k in sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"loaded at import: {out.stdout.strip()}"
