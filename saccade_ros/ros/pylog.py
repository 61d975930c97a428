"""Python ``logging`` of the ROS-free cores into a node's ROS logger (console, /rosout, log file).

The cores (``saccade_ros.cameras``, ...) log with the standard ``logging`` module, as a ROS-free
library should; without a handler those lines reach only a bare stderr, without the node's
name, severity format or ``/rosout``. :func:`forward_to_ros` hands them to the node's logger.
"""

from __future__ import annotations

import logging
from typing import Any


class RosLogHandler(logging.Handler):
    """A ``logging.Handler`` writing each record to an rclpy logger at the same severity."""

    def __init__(self, ros_logger: Any) -> None:
        super().__init__()
        self.ros_logger = ros_logger

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = self.format(record)
            # one call per severity: rclpy ties a call site to one severity
            if record.levelno >= logging.CRITICAL:
                self.ros_logger.fatal(text)
            elif record.levelno >= logging.ERROR:
                self.ros_logger.error(text)
            elif record.levelno >= logging.WARNING:
                self.ros_logger.warning(text)
            elif record.levelno >= logging.INFO:
                self.ros_logger.info(text)
            else:
                self.ros_logger.debug(text)
        except Exception:  # a log line must never break the caller
            self.handleError(record)


def forward_to_ros(logger_name: str, ros_logger: Any) -> RosLogHandler:
    """Send the records of Python logger ``logger_name`` (and its children) to ``ros_logger``
    instead of the root handlers; INFO and above unless the level was set. Undo it with
    :func:`stop_forwarding`."""
    log = logging.getLogger(logger_name)
    handler = RosLogHandler(ros_logger)
    log.addHandler(handler)
    if log.level == logging.NOTSET:
        log.setLevel(logging.INFO)
    log.propagate = False
    return handler


def stop_forwarding(logger_name: str, handler: RosLogHandler) -> None:
    """Undo :func:`forward_to_ros` (when the node is destroyed)."""
    log = logging.getLogger(logger_name)
    log.removeHandler(handler)
    if not any(isinstance(h, RosLogHandler) for h in log.handlers):
        log.propagate = True
