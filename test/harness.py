"""Multi-process DDS test harness: loopback-only ROS env, node subprocesses, a probe node."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def free_domain_id() -> int:
    """A random ROS domain id (1..200) so concurrent test runs do not see each other."""
    return random.SystemRandom().randint(1, 200)


def ros_env(domain_id: int, log_dir: str | None = None) -> dict[str, str]:
    """Environment for a ROS subprocess: loopback discovery, own domain, temp log dir."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_LOG_DIR"] = log_dir or tempfile.mkdtemp(prefix="saccade_roslog_")
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    prefix = env.get("AMENT_PREFIX_PATH", "")
    if sys.prefix not in prefix.split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (sys.prefix, prefix) if p)
    return env


class NodeProcess:
    """A node (or any command) in its own process, output captured to a file.

    ``target`` is a module name (run as ``python -m target``) or a full command list.
    Use as a context manager; teardown always kills what is left.
    """

    def __init__(
        self,
        target: str | Sequence[str],
        args: Sequence[str] = (),
        env: dict[str, str] | None = None,
        cwd: str | Path | None = None,
    ) -> None:
        if isinstance(target, str):
            cmd = [sys.executable, "-m", target]
        else:
            cmd = list(target)
        self.cmd = [*cmd, *args]
        self.env = env if env is not None else ros_env(free_domain_id())
        self.cwd = str(cwd or REPO)
        self._log = tempfile.NamedTemporaryFile(prefix="saccade_node_", suffix=".log", delete=False)
        self.proc: subprocess.Popen[bytes] | None = None
        self.returncode: int | None = None

    def start(self) -> NodeProcess:
        self.proc = subprocess.Popen(
            self.cmd,
            env=self.env,
            cwd=self.cwd,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        return self

    def output(self) -> str:
        """Everything the process printed so far (also after the context has exited)."""
        if not self._log.closed:
            self._log.flush()
        return Path(self._log.name).read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_for_output(self, text: str, timeout: float = 10.0) -> bool:
        """Wait (bounded) until ``text`` appears in the output."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return True
            if not self.alive():
                return text in self.output()
            time.sleep(0.05)
        return False

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait, then SIGKILL; return the exit code of the SIGINT stop."""
        if self.proc is None:
            raise RuntimeError("process was never started")
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self._kill_group()
                self.proc.wait(timeout=5)
        self.returncode = self.proc.returncode
        self._kill_group()
        return self.returncode

    def _kill_group(self) -> None:
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def __enter__(self) -> NodeProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.stop(timeout=5)
        self._kill_group()
        self._log.close()


class Probe:
    """A test-side rclpy node on its own Context and domain: publish, collect, spin bounded."""

    def __init__(self, domain_id: int, name: str = "probe", namespace: str = "/saccade") -> None:
        self.domain_id = domain_id
        self.name = name
        self.namespace = namespace

    def __enter__(self) -> Probe:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node(self.name, namespace=self.namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        return self

    def __exit__(self, *exc: object) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def publisher(self, topic: str, msg_type: type, qos: Any = 10) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def subscribe(self, topic: str, msg_type: type, qos: Any = 10, raw: bool = False) -> list:
        """Subscribe; the returned list fills with messages as the probe spins."""
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos, raw=raw)
        return received

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin until ``predicate()`` is true or ``timeout`` seconds pass; return its value."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def wait_for_subscribers(self, publisher: Any, count: int = 1, timeout: float = 10.0) -> bool:
        return self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout)

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 10.0) -> bool:
        full = topic if topic.startswith("/") else f"{self.namespace.rstrip('/')}/{topic}"
        return self.spin_until(lambda: self.node.count_publishers(full) >= count, timeout)
