"""The `main()` every node shares: init, spin, clean up; a bad configuration exits with 2."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

CONFIG_ERROR_EXIT = 2


def run_node(
    make_node: Callable[[], Node],
    name: str,
    args: list[str] | None = None,
    start_errors: tuple[type[BaseException], ...] = (ValueError,),
) -> int:
    """Build the node, spin it until Ctrl-C or shutdown, and always clean up.

    Returns
    -------
    code : int
        0, or ``CONFIG_ERROR_EXIT`` when ``make_node`` raised one of ``start_errors`` (an
        invalid parameter, a missing device); the reason is logged as a fatal line that names
        the node.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except start_errors as exc:
        rclpy.logging.get_logger(name).fatal(f"{name} cannot start: invalid configuration: {exc}")
        code = CONFIG_ERROR_EXIT
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
