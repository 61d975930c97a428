"""SIGKILL of saccade-agent: its nodes die with it, the recording it was writing replays up to
its last chunk and recovers, and the next start removes the shared memory it left; a camera
that does not answer is waited for, not given up after a few seconds."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest
from rtsp_server import free_tcp_port

from harness import REPO, NodeProcess, free_domain_id, ros_env
from saccade_ros.run.supervisor import shm_files_of, stale_fastdds_shm

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]

AGENT = [sys.executable, "-m", "saccade_ros.cli.agent"]
REPLAY = [sys.executable, "-m", "saccade_ros.cli.replay"]
DECISIONS = re.compile(r"decisions\s+([0-9.]+)Hz")


def _alive(pids: set[int]) -> list[int]:
    out = []
    for pid in pids:
        with contextlib.suppress(psutil.NoSuchProcess):
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
    return out


@dataclass
class Killed:
    """What a SIGKILLed agent left: its children, how long they outlived it, its files."""

    children: set[int]
    alive_after: list[int]
    gone_after_s: float
    shm: set[str]
    bag: Path
    tmp: Path
    env: dict[str, str]
    output: str


@pytest.fixture(scope="module")
def killed_agent(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("killed")
    (tmp / "roslog").mkdir()
    env = ros_env(free_domain_id(), str(tmp / "roslog"))
    bag = tmp / "rec.mcap"
    args = ["--profile", "sim", "--no-video", "--run-dir", str(tmp / "run"), "--record", str(bag)]
    children: set[int] = set()
    try:
        with NodeProcess(AGENT, args, env=env) as proc:
            assert proc.wait_for_output("aif_planner started", timeout=60), proc.output()
            root = psutil.Process(proc.proc.pid)
            shm: set[str] = set()
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # until the planner has decided a few times
                children |= {p.pid for p in root.children(recursive=True)}
                shm |= shm_files_of({root.pid} | children)
                rates = [float(r) for r in DECISIONS.findall(proc.output())]
                if rates and rates[-1] > 0:
                    break
                time.sleep(0.5)
            time.sleep(3.0)  # a few seconds of recording
            children |= {p.pid for p in root.children(recursive=True)}
            shm |= shm_files_of({root.pid} | children)
            os.kill(root.pid, signal.SIGKILL)
            killed_at = time.monotonic()
            while _alive(children) and time.monotonic() - killed_at < 20:
                time.sleep(0.1)
            gone_after = time.monotonic() - killed_at
            alive_after = _alive(children)
            output = proc.output()
        yield Killed(children, alive_after, gone_after, shm, bag, tmp, env, output)
    finally:
        for pid in _alive(children):  # never leave a node behind, whatever failed
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGKILL)


def test_the_nodes_die_with_a_killed_agent(killed_agent):
    k = killed_agent
    assert len(k.children) >= 3, k.output[-2000:]
    assert k.alive_after == [], f"left running: {k.alive_after}"
    assert k.gone_after_s < 10.0, k.gone_after_s


def test_the_recording_of_a_killed_agent_replays_to_its_last_chunk_and_recovers(killed_agent):
    k = killed_agent
    assert not (k.tmp / "rec" / "metadata.yaml").exists()  # the agent never closed the bag

    def planner_only(bag: Path) -> subprocess.CompletedProcess:
        cmd = [*REPLAY, str(bag), "--planner-only", "--profile", "sim"]
        return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)

    cut = planner_only(k.bag)
    assert cut.returncode == 1, cut.stderr
    assert "Traceback" not in cut.stderr
    last = cut.stderr.strip().splitlines()[-1]
    assert "without its index and footer" in last and "--recover" in last, last
    assert len(cut.stdout.splitlines()) >= 1, cut.stderr  # the decisions recorded before

    rec = subprocess.run(
        [*REPLAY, str(k.bag), "--recover"], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert rec.returncode == 0, rec.stderr
    recovered = Path(rec.stdout.strip())
    assert (recovered / "metadata.yaml").exists()
    whole = planner_only(recovered)
    assert whole.returncode == 0 and whole.stderr.count("warning") == 0, whole.stderr
    assert whole.stdout == cut.stdout  # the same decisions, from a complete bag


def test_the_next_start_removes_the_shared_memory_a_killed_agent_left(killed_agent, tmp_path):
    k = killed_agent
    assert k.shm, "the killed agent used no Fast DDS files?"
    env = ros_env(free_domain_id(), str(k.tmp / "roslog"))
    args = ["--profile", "sim", "--no-video", "--duration", "2", "--run-dir", str(tmp_path)]
    with NodeProcess(AGENT, args, env=env) as proc:
        proc.proc.wait(timeout=120)
        out = proc.output()
    assert proc.proc.returncode == 0, out[-3000:]
    # every file the killed run used is gone, or held by a live process (port segments are
    # shared by every participant of a domain on the machine)
    left = k.shm & {p.name for p in stale_fastdds_shm()}
    assert left == set(), left
    # the killed participants' own segments (not shared with anyone) are gone altogether
    own = {f for f in k.shm if "port" not in f}
    assert own and not own & set(os.listdir("/dev/shm")), own & set(os.listdir("/dev/shm"))
    assert "Fast DDS files from /dev/shm that no process holds" in out, out[-3000:]


def test_a_camera_that_does_not_answer_is_waited_for_then_given_up(tmp_path):
    """camera_driver exits 3 (no device) at once every time: restarted for --camera-wait
    seconds, although --max-restarts alone would give it up after its second failure."""
    env = ros_env(free_domain_id(), str(tmp_path))
    port = free_tcp_port()  # nothing answers there
    args = [
        "--profile", "tapo", "--no-video", "--run-dir", str(tmp_path / "run"),
        "--params", "camera_driver.tapo.host:=127.0.0.1", f"camera_driver.tapo.rtsp_port:={port}",
        "--max-restarts", "1", "--camera-wait", "8", "--duration", "90",
    ]  # fmt: skip
    with NodeProcess(AGENT, args, env=env) as proc:
        gave_up = proc.wait_for_output("camera_driver found no device for", timeout=90)
        out = proc.output()
        proc.stop(timeout=40)
    assert gave_up, out[-3000:]
    waits = [line for line in out.splitlines() if "restarting camera_driver" in line]
    assert len(waits) >= 2 and all("no device yet; trying for up to 8 s" in w for w in waits)
    log = (tmp_path / "run" / "logs" / "camera_driver.log").read_text()
    assert "camera_driver cannot start: camera unreachable" in log
    assert "invalid configuration" not in log
