"""End-to-end tests of the whole agent (saccade-agent, sim profile) over real DDS on loopback."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import psutil
import pytest

from harness import REPO, NodeProcess
from saccade_ros.run.supervisor import shm_files_of, stale_fastdds_shm

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

AGENT = [sys.executable, "-m", "saccade_ros.cli.agent"]
REPLAY = [sys.executable, "-m", "saccade_ros.cli.replay"]


def _wait_exit(proc: NodeProcess, timeout: float) -> int:
    try:
        return proc.proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        out = proc.output()
        proc.stop(timeout=10)
        raise AssertionError(f"agent did not finish within {timeout} s:\n{out[-3000:]}") from None


def _run_agent(node_env, tmp_path: Path, *args: str, timeout: float = 120.0):
    run_dir = tmp_path / "run"
    with NodeProcess(AGENT, ["--run-dir", str(run_dir), *args], env=node_env) as proc:
        rc = _wait_exit(proc, timeout)
        out = proc.output()
    assert rc == 0, out[-3000:]
    assert out.strip().splitlines()[-1] == str(run_dir.resolve()), out[-500:]
    return json.loads((run_dir / "metrics.json").read_text()), run_dir, out


def test_track_mode_finds_and_centres_the_static_person(node_env, tmp_path):
    m, run_dir, _ = _run_agent(
        node_env, tmp_path, "--profile", "sim", "--duration", "25",
        "--params", "camera_driver.scenario:=one_person", "aif_planner.mode:=track",
    )  # fmt: skip
    person = m["targets"]["person_0"]
    assert person["time_to_first_detection_s"] is not None, m
    assert person["centred_fraction_last_5s"] >= 0.6, m
    assert m["saccades"] >= 1
    assert (run_dir / "summary.png").stat().st_size > 0
    assert (run_dir / "video.mp4").exists() or (run_dir / "video.gif").exists()


def test_search_mode_on_the_empty_room_covers_every_block(node_env, tmp_path):
    m, _, _ = _run_agent(
        node_env, tmp_path, "--profile", "sim", "--duration", "25",
        "--params", "camera_driver.scenario:=empty_room", "aif_planner.mode:=search",
    )  # fmt: skip
    assert m["final_coverage"] == 1.0, m["coverage_over_time"]
    assert m["planner_mode"] == "search"


def test_killed_child_is_restarted_and_the_run_continues(node_env, tmp_path):
    run_dir = tmp_path / "run"
    args = ["--run-dir", str(run_dir), "--profile", "sim", "--duration", "30",
            "--status-interval", "1"]  # fmt: skip
    with NodeProcess(AGENT, args, env=node_env) as proc:
        assert proc.wait_for_output("camera_driver started, pid", timeout=20), proc.output()
        pid = int(re.search(r"camera_driver started, pid (\d+)", proc.output()).group(1))
        # let the pipeline run before killing the camera
        assert proc.wait_for_output("perception", timeout=30), proc.output()
        time.sleep(3)
        os.kill(pid, signal.SIGKILL)
        assert proc.wait_for_output("camera_driver restarted (#1)", timeout=15), proc.output()
        # perception (a rate over the last 5 s) is back once the window holds only frames of
        # the restarted camera
        time.sleep(6)
        mark = len(proc.output())
        deadline = time.monotonic() + 25
        while time.monotonic() < deadline:
            rates = re.findall(r"perception +([\d.]+)Hz", proc.output()[mark:])
            if rates and float(rates[-1]) > 1.0:
                break
            time.sleep(0.5)
        else:
            raise AssertionError(f"perception did not resume:\n{proc.output()[-2000:]}")
        rc = _wait_exit(proc, 90)
        out = proc.output()
    assert rc == 0, out[-3000:]
    m = json.loads((run_dir / "metrics.json").read_text())
    starts = [e for e in m["events"] if e.get("kind") == "started"]
    assert len(starts) == 1 and "camera_driver restarted (#1)" in starts[0]["message"], m["events"]
    assert any(e.get("kind") == "exited" and "-9" in e["message"] for e in m["events"])
    assert m["events"][-1]["restarts"] == {"camera_driver": 1, "yolo_detector": 0, "aif_planner": 0}
    killed_t = next(e["t"] for e in m["events"] if e.get("kind") == "exited")
    assert m["last_frame_s"] > killed_t + 10, (killed_t, m["last_frame_s"])


def test_ctrl_c_leaves_no_process_and_no_shared_memory_behind(node_env, tmp_path):
    run_dir = tmp_path / "run"
    with NodeProcess(AGENT, ["--run-dir", str(run_dir), "--profile", "sim"], env=node_env) as proc:
        assert proc.wait_for_output("aif_planner started", timeout=20), proc.output()
        root = psutil.Process(proc.proc.pid)
        deadline = time.monotonic() + 30
        tree: set[int] = set()
        while time.monotonic() < deadline:
            tree = {root.pid} | {p.pid for p in root.children(recursive=True)}
            if len(tree) >= 4 and shm_files_of(tree):
                break
            time.sleep(0.5)
        time.sleep(3)
        tree |= {p.pid for p in root.children(recursive=True)}
        shm = shm_files_of(tree)
        assert len(tree) >= 4, tree
        proc.proc.send_signal(signal.SIGINT)
        rc = _wait_exit(proc, 40)
        out = proc.output()
    assert rc == 0, out[-3000:]
    assert (run_dir / "metrics.json").exists()
    alive = [p for p in tree if psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"]
    assert alive == [], f"left behind: {alive}"
    # Every Fast DDS file our processes used is gone, or still held by another live process
    # (port segments are shared by all participants on the machine).
    left = shm & {p.name for p in stale_fastdds_shm()}
    assert left == set(), left


def test_recorded_run_replays_through_the_planner_identically(node_env, tmp_path):
    bag = tmp_path / "rec.mcap"
    m, _, _ = _run_agent(
        node_env,
        tmp_path,
        "--profile",
        "sim",
        "--duration",
        "20",
        "--record",
        str(bag),
        "--no-video",
        "--single-process",  # covers the in-process mode too
    )
    assert m["mode"] == "single-process" and m["rates_hz"]["camera"] > 5.0, m["rates_hz"]
    assert (tmp_path / "rec" / "rec.mcap").exists()
    from mcap_ros2.reader import read_ros2_messages

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        topics: dict[str, int] = {}
        commands: list[tuple[float, float]] = []
        for msg in read_ros2_messages(str(tmp_path / "rec" / "rec.mcap")):
            topics[msg.channel.topic] = topics.get(msg.channel.topic, 0) + 1
            if msg.channel.topic == "/saccade/joint_states":
                assert list(msg.ros_msg.name) == ["pan", "tilt"]
            if msg.channel.topic == "/saccade/pan_tilt_cmd":
                pan, tilt = msg.ros_msg.points[0].positions
                commands.append((round(pan, 6), round(tilt, 6)))
    for t in ("image_raw", "joint_states", "detections", "pan_tilt_cmd"):
        assert topics.get(f"/saccade/{t}", 0) > 0, topics
    assert topics.get("/diagnostics", 0) > 0, topics
    outs = []
    for _ in range(2):
        r = subprocess.run(
            [*REPLAY, str(bag), "--planner-only", "--profile", "sim"],
            env=node_env,
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
        outs.append(r.stdout)
    assert outs[0] == outs[1]
    assert len(outs[0].splitlines()) >= 3, outs[0]

    # the replay decides what the node decided: the same sequence of targets (the node's
    # first command may be the start fixation it settles on before any evidence)
    def distinct(xs):
        return [x for i, x in enumerate(xs) if i == 0 or xs[i - 1] != x]

    lines = [line.split() for line in outs[0].splitlines()]  # ... pan P tilt T
    decided = [(round(float(f[7]), 6), round(float(f[9]), 6)) for f in lines]
    node, replayed = distinct(commands), distinct(decided)
    assert replayed in (node, node[1:]), (node, replayed)


def test_nodes_against_someone_elses_camera_driver(node_env, tmp_path):
    """yolo_detector + aif_planner only, against a separate driver process with its own topic
    names, joint names and best-effort images (test/foreign_camera.py), on the user's domain."""
    camera = [sys.executable, str(REPO / "test" / "foreign_camera.py"), "--duration", "90"]
    with NodeProcess(camera, env=node_env) as driver:
        assert driver.wait_for_output("foreign camera: publishing", timeout=20), driver.output()
        m, run_dir, out = _run_agent(
            node_env, tmp_path, "--profile", "sim", "--duration", "20",
            "--nodes", "yolo_detector,aif_planner",
            "--remap", "image_raw:=/my_cam/image_raw", "joint_states:=/my_robot/joint_states",
            "pan_tilt_cmd:=/my_robot/head_cmd",
            "--params", "pan_joint:=head_pan", "tilt_joint:=head_tilt",
        )  # fmt: skip
        assert driver.stop() == 0
    said = driver.output()
    assert f"ROS_DOMAIN_ID={node_env['ROS_DOMAIN_ID']} (yours)" in out, out[-2000:]
    assert "nodes yolo_detector,aif_planner;" in out
    assert not (run_dir / "logs" / "camera_driver.log").exists()
    # the planner's commands reached the driver with its joint names, on its topic
    commands = int(re.search(r"foreign camera: (\d+) commands, (\d+) refused", said).group(1))
    assert commands >= 1 and " 0 refused" in said, said[-2000:]
    # the detector took the best-effort images; the monitor followed the remapped names
    assert m["rates_hz"]["camera"] > 1.0 and m["rates_hz"]["joint_states"] > 10.0, m["rates_hz"]
    assert m["detections_total"] > 0 and m["commands"] >= 1 and m["saccades"] >= 1, m
    assert m["targets"] == {}  # no ground truth from someone else's camera
    assert m["planner_mode"] == "hunt"  # the sim profile's mode


def test_video_has_the_size_of_frame_png_and_the_length_of_the_run(node_env, tmp_path):
    """Every video frame has frame.png's size (the belief panel is laid out from the grid
    before a belief arrives) and the video lasts as long as the run (frames on a clock);
    the detector publishes no boxes for frames captured while the camera moved."""
    import cv2

    m, run_dir, _ = _run_agent(node_env, tmp_path, "--profile", "sim", "--duration", "12")
    png = cv2.imread(str(run_dir / "frame.png"))
    assert png is not None and png.shape == (360, 480 + 810, 3), None if png is None else png.shape
    cap = cv2.VideoCapture(str(run_dir / "video.mp4"))
    fps = cap.get(cv2.CAP_PROP_FPS)
    frames = 0
    while frames < 10_000:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == png.shape, (frames, frame.shape, png.shape)
        frames += 1
    cap.release()
    assert fps == pytest.approx(m["report_config"]["video_fps"])
    assert abs(frames / fps - m["duration_s"]) <= 0.05 * m["duration_s"], (frames, fps, m)
    assert m["ghost_boxes"] == 0, m


def _view_url(proc: NodeProcess, who: str) -> str:
    assert proc.wait_for_output(f"{who}: live view at http://127.0.0.1:", timeout=30), (
        proc.output()[-3000:]
    )
    return re.search(rf"{who}: live view at (http://127\.0\.0\.1:\d+/)", proc.output()).group(1)


def _running(doc: dict) -> bool:
    """The status says the detector delivers and the planner has a mode."""
    return doc.get("perception_hz", 0) > 0 and bool(doc.get("mode"))


def _status_when(url: str, ready, timeout: float) -> dict:
    from mjpeg_client import get_json

    deadline = time.monotonic() + timeout
    doc = get_json(url)
    while not ready(doc) and time.monotonic() < deadline:
        time.sleep(0.5)
        doc = get_json(url)
    assert ready(doc), doc
    return doc


def test_live_view_of_the_agent_and_of_saccade_view_in_a_browser_client(node_env, tmp_path):
    """saccade-agent --view serves the run video's frames as MJPEG and the status as JSON on
    127.0.0.1; saccade-view shows the same graph from another process."""
    from mjpeg_client import get, mjpeg_frames

    run_dir = tmp_path / "run"
    args = ["--run-dir", str(run_dir), "--profile", "sim", "--view", "0"]
    with NodeProcess(AGENT, args, env=node_env) as agent:
        url = _view_url(agent, "saccade-agent")
        doc = _status_when(url, _running, 60)
        assert set(doc) >= {"line", "elapsed_s", "restarts", "fixation", "entropy_bits", "run_dir"}
        assert doc["line"].startswith("[") and doc["run_dir"] == str(run_dir.resolve())
        frames = mjpeg_frames(url, 2)
        status, kind, page = get(url, "/")
        assert status == 200 and b"stream.mjpg" in page, (status, kind)
        viewer_args = ["--port", "0", "--namespace", "/saccade", "--duration", "60"]
        with NodeProcess([sys.executable, "-m", "saccade_ros.cli.live_view", *viewer_args],
                         env=node_env) as viewer:  # fmt: skip
            view_url = _view_url(viewer, "saccade-view")
            seen = _status_when(view_url, _running, 30)
            viewed = mjpeg_frames(view_url, 2)
            assert viewer.stop() == 0, viewer.output()[-2000:]
        assert agent.stop(timeout=60) == 0, agent.output()[-3000:]
        out = agent.output()
    import cv2

    png = cv2.imread(str(run_dir / "frame.png"))
    for f in (*frames, *viewed):
        assert f.shape == png.shape, (f.shape, png.shape)  # the run video's frame, as JPEG
    assert seen["mode"] == doc["mode"] and seen["restarts"] == 0
    assert out.strip().splitlines()[-1] == str(run_dir.resolve())
    with pytest.raises(OSError):  # the agent stopped serving
        get(url, "/status.json", timeout=2)
