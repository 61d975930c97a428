"""The DDS test harness itself: a subprocess publisher reaches the probe on loopback."""

from __future__ import annotations

import sys
import textwrap

from std_msgs.msg import String

from harness import NodeProcess

TALKER = textwrap.dedent(
    """
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("talker", namespace="/saccade")
    pub = node.create_publisher(String, "chatter", 10)
    node.create_timer(0.05, lambda: pub.publish(String(data="hello")))
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    """
)


def test_probe_receives_from_subprocess_and_stop_is_clean(probe, node_env):
    assert node_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    received = probe.subscribe("chatter", String)
    with NodeProcess([sys.executable, "-c", TALKER], env=node_env) as talker:
        assert probe.spin_until(lambda: len(received) >= 3, timeout=15), talker.output()
        assert talker.stop() == 0
    assert received[0].data == "hello"


def test_other_domain_is_not_heard(probe, node_env):
    other = dict(node_env, ROS_DOMAIN_ID=str((probe.domain_id % 200) + 1))
    received = probe.subscribe("chatter", String)
    with NodeProcess([sys.executable, "-c", TALKER], env=other):
        probe.spin_for(2.0)
    assert received == []
