"""Shared pytest fixtures (a fresh loopback-only ROS domain per test, a probe node on it,
scripts/export_yolo.py as a module) and the test tiers (core, nodes, agent, export)."""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

# Safe ROS defaults for anything a test starts in-process: never leave this machine.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="saccade_test_roslog_"))
# The package's cache (the SSD's text graph, TensorRT engines) goes to a throw-away folder,
# never the user's ~/.cache.
os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="saccade_test_cache_")

from harness import Probe, free_domain_id, ros_env


@pytest.fixture
def domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """A fresh ROS_DOMAIN_ID for this test, also set in os.environ."""
    did = free_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(did))
    return did


@pytest.fixture
def node_env(domain_id: int, tmp_path: Path) -> dict[str, str]:
    """Environment for node subprocesses of this test."""
    log_dir = tmp_path / "roslog"
    log_dir.mkdir()
    return ros_env(domain_id, str(log_dir))


@pytest.fixture
def probe(domain_id: int):
    """A Probe node on this test's domain."""
    with Probe(domain_id) as p:
        yield p


@pytest.fixture(scope="module")
def export_yolo():
    """scripts/export_yolo.py as a module (it is a script, not part of the package)."""
    path = Path(__file__).resolve().parents[1] / "scripts" / "export_yolo.py"
    spec = importlib.util.spec_from_file_location("export_yolo", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: Test tiers, one per test, selectable with ``-m``. The first rule that matches wins.
#: ``export``: the export tooling (torch, Ultralytics); ``agent``: the whole agent or the
#: installed package (saccade-agent end to end, colcon build); ``nodes``: node processes over
#: real DDS on loopback (any test on its own ROS domain); ``core``: everything else, the
#: ROS-free cores and the command-line plumbing (seconds).
EXPORT_MODULES = ("test_perception_export", "test_perception_export_head")
AGENT_MODULES = ("test_agent_e2e", "test_package_colcon", "test_deploy_agent", "test_faults_agent")
DDS_FIXTURES = frozenset({"domain_id", "node_env", "probe"})


def tier_of(item: pytest.Item) -> str:
    module = item.module.__name__.rsplit(".", 1)[-1] if getattr(item, "module", None) else ""
    fixtures = set(getattr(item, "fixturenames", ()))
    if module in EXPORT_MODULES or "export_yolo" in fixtures:
        return "export"
    if module in AGENT_MODULES:
        return "agent"
    if fixtures & DDS_FIXTURES:
        return "nodes"
    return "core"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        item.add_marker(getattr(pytest.mark, tier_of(item)))
