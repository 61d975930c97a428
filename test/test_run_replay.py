"""saccade-replay publishes a bag into a running graph with the recorded timing (real DDS)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from harness import REPO
from saccade_ros.cameras.base import PanTiltState
from saccade_ros.cli.planner_replay import planner_replay
from saccade_ros.cli.playback import wait_for_subscribers
from saccade_ros.detections import Detections
from saccade_ros.run.bag import BagMessage, write_bag

TS = get_typestore(Stores.ROS2_JAZZY)
REPLAY = [sys.executable, "-m", "saccade_ros.cli.replay"]


def _bag(tmp_path, n: int = 12, period_s: float = 0.1):
    String = TS.types["std_msgs/msg/String"]
    msgs = [
        BagMessage(
            "/saccade/chatter",
            "std_msgs/msg/String",
            1_000_000_000 + int(i * period_s * 1e9),
            bytes(TS.serialize_cdr(String(data=f"m{i}"), "std_msgs/msg/String")),
        )
        for i in range(n)
    ]
    msgs.append(BagMessage("/rosout", "std_msgs/msg/String", 1_000_000_000, msgs[0].data))
    return write_bag(tmp_path / "bag", msgs)


def _replay(probe, node_env, bag, *args):
    from std_msgs.msg import String

    got: list[tuple[float, str]] = []
    probe.node.create_subscription(
        String, "chatter", lambda m: got.append((time.monotonic(), m.data)), 50
    )
    proc = subprocess.Popen(
        [*REPLAY, str(bag), *args],
        env=node_env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        probe.spin_until(lambda: proc.poll() is not None and len(got) >= 12, timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return got, err


def test_replay_keeps_order_and_scaled_timing(probe, node_env, tmp_path):
    got, err = _replay(probe, node_env, _bag(tmp_path), "--rate", "2")
    assert [d for _, d in got] == [f"m{i}" for i in range(12)], err
    span = got[-1][0] - got[0][0]
    assert 0.4 <= span <= 1.2, span  # 1.1 s recorded at rate 2 -> 0.55 s
    assert "published 12 messages" in err  # /rosout is excluded by default


def test_replay_fast_and_errors(probe, node_env, tmp_path):
    bag = _bag(tmp_path, period_s=1.0)  # 11 s recorded
    t0 = time.monotonic()
    got, _ = _replay(probe, node_env, bag, "--fast")
    assert len(got) == 12 and time.monotonic() - t0 < 10
    r = subprocess.run(
        [*REPLAY, str(bag), "--topics", "/nope"],
        env=node_env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "not in the bag" in r.stderr
    r = subprocess.run(
        [*REPLAY, str(tmp_path / "missing.mcap")],
        env=node_env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 2 and "no bag" in r.stderr
    for args, text in (
        (["--wait-for-subscribers", "-1"], "--wait-for-subscribers must be >= 0"),
        (["--wait-topics", "/saccade/nope"], "--wait-topics ['/saccade/nope'] are not replayed"),
    ):
        r = subprocess.run(
            [*REPLAY, str(bag), *args],
            env=node_env,
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert r.returncode == 2 and text in r.stderr, r.stderr


def test_replay_waits_for_a_subscriber_that_joins_late(probe, node_env, tmp_path):
    """A user starting the replay before the graph is up loses no first message."""
    from std_msgs.msg import String

    proc = subprocess.Popen(
        [*REPLAY, str(_bag(tmp_path)), "--rate", "4"],
        env=node_env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    got: list[str] = []
    try:
        probe.spin_for(4.0)  # the replay is up and waiting, nobody listens yet
        assert proc.poll() is None, proc.communicate()[1]
        probe.node.create_subscription(String, "chatter", lambda m: got.append(m.data), 50)
        probe.spin_until(lambda: proc.poll() is not None and len(got) >= 12, timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert got == [f"m{i}" for i in range(12)], err


class FakeGraph:
    """Subscription counts that change at given times of a fake clock."""

    def __init__(self, joins: dict[str, float]):
        self.t = 0.0
        self.joins = joins

    def clock(self) -> float:
        self.t += 0.05  # every look at the clock advances it: the wait loop is bounded
        return self.t

    def count(self, topic: str) -> int:
        return int(topic in self.joins and self.t >= self.joins[topic])


class FakeStop(threading.Event):
    def wait(self, timeout=None):  # no real sleeping in a core test
        return self.is_set()


@pytest.mark.parametrize(
    "joins, wait_topics, ready",
    [
        ({"/a": 2.0}, None, True),  # any topic: /a joins after 2 s
        ({"/a": 2.0}, ["/a", "/b"], False),  # /b never gets a subscriber
        ({"/a": 2.0, "/b": 4.0}, ["/a", "/b"], True),
        ({}, None, False),
    ],
)
def test_wait_for_subscribers_waits_for_the_wanted_topics(joins, wait_topics, ready):
    g = FakeGraph(joins)
    r = wait_for_subscribers(g.count, ["/a", "/b"], wait_topics, 10.0, FakeStop(), clock=g.clock)
    assert r.ready is ready
    if ready:  # started only once the last wanted subscriber had settled for 0.5 s
        assert max(joins.values()) + 0.5 <= r.waited_s <= max(joins.values()) + 1.0
        assert r.missing(wait_topics) == []
    else:
        assert 10.0 <= r.waited_s <= 10.2 and r.missing(wait_topics)


def test_wait_for_subscribers_zero_timeout_and_stop():
    g = FakeGraph({"/a": 5.0})
    assert not wait_for_subscribers(g.count, ["/a"], None, 0.0, FakeStop(), clock=g.clock).ready
    stop = FakeStop()
    stop.set()
    r = wait_for_subscribers(g.count, ["/a"], None, 10.0, stop, clock=g.clock)
    assert not r.ready and r.waited_s < 1.0


def _planner_bag(tmp_path, pose, box_x):
    """Camera still at ``pose`` for 1 s (50 Hz); one person detection stamped 0.9 s."""
    from rclpy.serialization import serialize_message

    from saccade_ros.ros import msgs

    out = []
    for i in range(50):
        t = 100.0 + i * 0.02
        js = msgs.joint_state_to_msg(PanTiltState(*pose, t))
        out.append(
            BagMessage("/saccade/joint_states", "sensor_msgs/msg/JointState", int(t * 1e9),
                       serialize_message(js))
        )  # fmt: skip
    det = Detections([[box_x - 0.03, 0.45, box_x + 0.03, 0.55]], [0.9], [0])
    cloud = msgs.detections_to_msg(det, msgs.make_header(100.9, "camera"))
    out.append(
        BagMessage("/saccade/detections", "sensor_msgs/msg/PointCloud2", int(100.95e9),
                   serialize_message(cloud))
    )  # fmt: skip
    out.sort(key=lambda m: m.timestamp_ns)
    return write_bag(tmp_path / "planner", out)


def test_planner_replay_observes_at_the_pose_of_capture(tmp_path):
    """Same decision as the node: a camera settled off the commanded angles is no excuse."""
    # 6 x 4 blocks of 1/3 x 1/4 rad, FOV 3 x 3; fixation 7 is commanded at (0.5, 0.375)
    params = dict(pan_min=-1.0, pan_max=1.0, tilt_min=0.0, tilt_max=1.0, hfov=1.0, vfov=0.75,
                  grid_k=6, grid_l=4, mode="track", dwell_time=0.1)  # fmt: skip
    settled_off = (0.5 + 0.4 / 3, 0.375)  # 0.4 block short of the commanded pan
    (d,) = planner_replay(_planner_bag(tmp_path, settled_off, 0.4), params)
    # the person at x = 0.4 is in block 6 at the pose of capture (block 7 at the commanded
    # angles): track mode turns to block 6
    assert (d.fixation, d.target) == (7, 6) and d.stamp == pytest.approx(100.9)
    assert (d.pan, d.tilt) == pytest.approx((5.0 / 6.0, 0.375))  # block 6 commanded
    assert np.isfinite([d.pan, d.tilt]).all()
