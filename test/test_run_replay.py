"""saccade-replay publishes a bag into a running graph with the recorded timing (real DDS)."""

from __future__ import annotations

import subprocess
import sys
import time

from rosbags.typesys import Stores, get_typestore

from harness import REPO
from saccade_ros.run.bag import BagMessage, write_bag

TS = get_typestore(Stores.ROS2_JAZZY)
REPLAY = [sys.executable, "-m", "saccade_ros.nodes.replay"]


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
