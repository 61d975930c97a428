"""The `main()` every node shares: init, spin, clean up; a bad configuration exits with 2,
a device that is not there with 3; a supervised node dies with its supervisor."""

from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from saccade_ros.run.supervisor import die_with_parent

CONFIG_ERROR_EXIT = 2
#: The device is not there (yet): a camera unreachable at start-up. A supervisor may retry
#: this for longer than a crash (``RestartPolicy.wait_exit_codes``).
DEVICE_UNAVAILABLE_EXIT = 3
#: How long an error in spin waits for a signal's shutdown to show (rclpy.ok() False).
SHUTDOWN_WAIT_S = 1.0


def _shutting_down(timeout: float) -> bool:
    """Whether the default context is shut down now or within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def run_node(
    make_node: Callable[[], Node],
    name: str,
    args: list[str] | None = None,
    start_errors: tuple[type[BaseException], ...] = (ValueError,),
    unavailable_errors: tuple[type[BaseException], ...] = (),
) -> int:
    """Build the node, spin it until Ctrl-C or shutdown, and always clean up.

    Started by :class:`~saccade_ros.run.supervisor.Supervisor` (``saccade-agent``), the
    process first arms SIGTERM for when the supervisor dies
    (:func:`~saccade_ros.run.supervisor.die_with_parent`), so no node outlives it.

    Returns
    -------
    code : int
        0; ``CONFIG_ERROR_EXIT`` when ``make_node`` raised one of ``start_errors`` (an
        invalid parameter), logged as "<name> cannot start: invalid configuration: ...";
        ``DEVICE_UNAVAILABLE_EXIT`` for one of ``unavailable_errors`` (a camera that does
        not answer), logged as "<name> cannot start: <reason>".
    """
    die_with_parent()
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # A Ctrl-C that lands while rclpy converts a message for a subscription raises its
        # KeyboardInterrupt inside pybind11, which reports it as "Unable to convert call
        # argument '0' to Python object". rclpy's signal handler shuts the context down from
        # its own thread, so the shutdown shows shortly after: then it was Ctrl-C (quiet, 0).
        if not _shutting_down(SHUTDOWN_WAIT_S):
            raise
    except start_errors as exc:
        rclpy.logging.get_logger(name).fatal(f"{name} cannot start: invalid configuration: {exc}")
        code = CONFIG_ERROR_EXIT
    except unavailable_errors as exc:
        rclpy.logging.get_logger(name).fatal(f"{name} cannot start: {exc}")
        code = DEVICE_UNAVAILABLE_EXIT
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
