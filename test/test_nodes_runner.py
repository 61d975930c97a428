"""The shared node main(): Ctrl-C in every place it can land ends quietly with 0."""

from __future__ import annotations

import pytest
import rclpy

from saccade_ros.ros import runner


class _FakeNode:
    destroyed = False

    def destroy_node(self) -> None:
        self.destroyed = True


@pytest.fixture
def node(monkeypatch):
    monkeypatch.setattr(rclpy, "init", lambda args=None: None)
    monkeypatch.setattr(rclpy, "try_shutdown", lambda: None)
    return _FakeNode()


def test_ctrl_c_while_a_message_is_converted_exits_0(monkeypatch, node):
    """rclpy reports a KeyboardInterrupt raised during a message conversion as RuntimeError."""

    def spin(_node):
        monkeypatch.setattr(rclpy, "ok", lambda: False)  # the signal handler shut down
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    monkeypatch.setattr(rclpy, "spin", spin)
    assert runner.run_node(lambda: node, "fake") == 0
    assert node.destroyed


def test_ctrl_c_whose_shutdown_shows_a_little_later_exits_0(monkeypatch, node):
    """rclpy shuts the context down from its signal thread: ok() may still be True at first."""
    answers = iter([True, True, True])
    monkeypatch.setattr(rclpy, "ok", lambda: next(answers, False))

    def spin(_node):
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    monkeypatch.setattr(rclpy, "spin", spin)
    assert runner.run_node(lambda: node, "fake") == 0


def test_a_runtime_error_while_running_is_not_hidden(monkeypatch, node):
    def spin(_node):
        raise RuntimeError("a real failure")

    monkeypatch.setattr(rclpy, "ok", lambda: True)
    monkeypatch.setattr(runner, "SHUTDOWN_WAIT_S", 0.05)
    monkeypatch.setattr(rclpy, "spin", spin)
    with pytest.raises(RuntimeError, match="a real failure"):
        runner.run_node(lambda: node, "fake")
    assert node.destroyed


def test_bad_configuration_exits_2(monkeypatch, node):
    def make():
        raise ValueError("parameter rate: must be > 0")

    assert runner.run_node(make, "fake") == runner.CONFIG_ERROR_EXIT
