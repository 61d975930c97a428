"""The live view in a browser: ``saccade-agent --view`` and ``saccade-view``, which shows any
running graph (the camera with its detections, the belief heatmap, the status).

Both serve :class:`~saccade_ros.run.view.ViewServer` with the frames the run video draws
(:class:`~saccade_ros.cli.live_video.LiveVideo`) and the status line's figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from saccade_ros.profiles import ProfileError, add_profile_arguments, load_profile
from saccade_ros.run.samples import RunSamples
from saccade_ros.run.view import ViewServer, is_local

DEFAULT_PORT = 8080
#: s between the viewer's drops of the monitor's samples (it keeps no history).
FORGET_EVERY_S = 10.0


def add_view_arguments(p: argparse.ArgumentParser, flag: str, host_flag: str) -> None:
    """``flag [PORT]`` (optional, ``DEFAULT_PORT`` without a value) and ``host_flag``."""
    p.add_argument(
        flag,
        nargs="?",
        type=int,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"serve the live view on http://127.0.0.1:PORT/ (default {DEFAULT_PORT}; 0 = any "
        "free port)",
    )
    p.add_argument(
        host_flag,
        default="127.0.0.1",
        metavar="HOST",
        help="address the live view binds (default 127.0.0.1, this machine only); 0.0.0.0 "
        "shows the camera to every machine that reaches this one, without a password",
    )


def open_view(port: int, host: str, say: Callable[[str], None]) -> ViewServer:
    """Bind and start the view server and say where it is (warning when it is not local).

    Raises
    ------
    OSError
        The port is in use or the host cannot be bound.
    """
    if not 0 <= port <= 65535:
        raise OSError(f"port {port} is not in 0..65535")
    server = ViewServer(host=host, port=port).start()
    say(f"live view at {server.url}")
    if not is_local(host):
        say(
            f"warning: the live view on {host} is open to every machine that reaches it, "
            "without a password: anyone there sees the camera"
        )
    return server


def status_document(monitor: Any, elapsed: float, restarts: int, **extra: Any) -> dict:
    """The view's ``/status.json``: the status line and its figures."""
    s = monitor.live_status()
    return {
        "line": s.line(elapsed, restarts),
        "elapsed_s": elapsed,
        "restarts": restarts,
        **dataclasses.asdict(s),
        **extra,
    }


# --- saccade-view -----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``saccade-view`` command line."""
    p = argparse.ArgumentParser(
        prog="saccade-view",
        description="Serve a live view of a running saccade_ros graph to a browser: the camera "
        "image with the detections, the belief heatmap and the status. Uses the ROS "
        "environment as it finds it: export the agent's ROS_DOMAIN_ID.",
    )
    p.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT})"
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1, this machine only); 0.0.0.0 shows the "
        "camera to every machine that reaches this one, without a password",
    )
    p.add_argument("--namespace", default="/saccade", help="the agent's namespace")
    add_profile_arguments(p, "for the grid range of the belief panel")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    return p


def say(msg: str) -> None:
    """Tell the user something on stderr."""
    print(f"saccade-view: {msg}", file=sys.stderr, flush=True)


def run(argv: Sequence[str] | None = None) -> int:
    """Serve the view until Ctrl-C or ``--duration``; 0, or 2 for bad arguments."""
    args = build_parser().parse_args(argv)
    try:
        _, _, params = load_profile(args)
    except ProfileError as exc:
        say(str(exc))
        return 2
    if args.duration is not None and not args.duration > 0:
        say("--duration must be > 0 seconds")
        return 2
    try:
        server = open_view(args.port, args.host, say)
    except OSError as exc:
        say(f"cannot serve on {args.host}:{args.port}: {exc.strerror or exc}")
        return 2
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from saccade_ros.cli.agent import report_config_from_params
    from saccade_ros.cli.monitor import MonitorNode

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    monitor = None
    executor = SingleThreadedExecutor()
    spin_stop = threading.Event()
    spinner = threading.Thread(target=_spin, args=(executor, spin_stop), daemon=True)
    try:
        monitor = MonitorNode(
            report_config_from_params(params),
            Path.cwd(),  # nothing is written without the video
            args.namespace,
            video=False,
            image_reliability="best_effort",  # matches any camera's publisher
            view=server,
            name="saccade_view",
        )
        t0 = time.monotonic()
        server.status = lambda: status_document(
            monitor, time.monotonic() - t0, 0, namespace=args.namespace
        )
        executor.add_node(monitor)
        spinner.start()
        forget_at = t0 + FORGET_EVERY_S
        while not stop.wait(0.2):
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            if now >= forget_at:  # the viewer keeps no history, only the latest of each
                monitor.samples = RunSamples(t0=monitor.samples.t0)
                forget_at = now + FORGET_EVERY_S
    finally:
        for s, h in old.items():
            signal.signal(s, signal.SIG_IGN if h is None else h)
        server.close()
        spin_stop.set()
        if spinner.is_alive():
            spinner.join(timeout=5.0)
        executor.shutdown(timeout_sec=2.0)
        if monitor is not None:
            if monitor.video is not None:
                monitor.video.close()
            monitor.destroy_node()
        rclpy.try_shutdown()
    return 0


def _spin(executor: Any, stop: threading.Event) -> None:
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.1)


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point ``saccade-view``."""
    sys.exit(run(argv))


if __name__ == "__main__":
    main()
