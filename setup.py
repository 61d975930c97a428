"""ament_python packaging for saccade_ros (colcon build, pip install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "saccade_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    install_requires=["setuptools", "numpy", "pyyaml"],
    extras_require={"jax": ["jax"], "litert": ["ai-edge-litert"]},
    zip_safe=False,
    maintainer="saccade_ros maintainers",
    maintainer_email="maintainers@saccade-ros.invalid",
    description="Active-inference saccade agent for pan/tilt cameras on ROS 2",
    license="MIT",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "camera_driver = saccade_ros.nodes.camera_driver:main",
            "yolo_detector = saccade_ros.nodes.yolo_detector:main",
            "aif_planner = saccade_ros.nodes.aif_planner:main",
            "saccade-agent = saccade_ros.cli.agent:main",
            "saccade-replay = saccade_ros.cli.replay:main",
            "saccade-deploy = saccade_ros.cli.deploy:main",
            "saccade-view = saccade_ros.cli.live_view:main",
        ],
    },
)
