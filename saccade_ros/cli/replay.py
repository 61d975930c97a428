"""``saccade-replay``: publish a bag into a running ROS graph (:mod:`~saccade_ros.cli.playback`),
or feed it to the planner core (:mod:`~saccade_ros.cli.planner_replay`)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from saccade_ros.cli.planner_replay import planner_replay
from saccade_ros.cli.playback import DEFAULT_EXCLUDE, ReplayPlan, publish_bag
from saccade_ros.profiles import ProfileError, add_profile_arguments, load_profile, node_params
from saccade_ros.resources import with_shm_dds_profile


def build_parser() -> argparse.ArgumentParser:
    """The ``saccade-replay`` command line."""
    p = argparse.ArgumentParser(
        prog="saccade-replay",
        description="Publish a recorded bag into a running ROS graph with its original timing, "
        "or (--planner-only) run its detections and joint states through the planner core.",
    )
    p.add_argument("bag", help="bag folder or .mcap file (as written by saccade-agent --record)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--fast", action="store_true", help="publish as fast as possible")
    p.add_argument("--topics", nargs="+", default=None, help="only these topics")
    p.add_argument(
        "--exclude",
        nargs="+",
        default=list(DEFAULT_EXCLUDE),
        help=f"topics not to publish (default {' '.join(DEFAULT_EXCLUDE)})",
    )
    p.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="before publishing, wait up to this long for subscribers (see --wait-topics), "
        "so the first messages are not lost to subscribers still being discovered; "
        "0 = start at once (default 10)",
    )
    p.add_argument(
        "--wait-topics",
        nargs="+",
        default=None,
        metavar="TOPIC",
        help="replayed topics that must each have a subscriber before publishing starts "
        "(default: any replayed topic)",
    )
    p.add_argument(
        "--planner-only",
        action="store_true",
        help="no ROS graph: feed detections + joint states to the planner core and "
        "print its decisions",
    )
    add_profile_arguments(p, "for --planner-only")
    return p


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    args = build_parser().parse_args(argv)
    try:
        plan = ReplayPlan(rate=args.rate, fast=args.fast)
        if not args.wait_for_subscribers >= 0:  # also rejects NaN
            raise ValueError(
                f"--wait-for-subscribers must be >= 0 seconds, got {args.wait_for_subscribers}"
            )
        if not (Path(args.bag).exists() or Path(args.bag).with_suffix("").exists()):
            raise ValueError(f"no bag at {args.bag}")
        if args.planner_only:
            _, _, params = load_profile(args)
            for d in planner_replay(args.bag, node_params(params, "aif_planner")):
                print(d.line())
            return 0
    except (ValueError, ProfileError, FileNotFoundError) as exc:
        print(f"saccade-replay: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # replay publishes the recorded images: give it the shared-memory transport profile
    # (unless the user chose a Fast DDS profile), as the orchestrator does for camera_driver
    os.environ.update(with_shm_dds_profile(dict(os.environ)))
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        sent = publish_bag(
            args.bag,
            plan,
            args.topics,
            args.exclude,
            wait_s=args.wait_for_subscribers,
            wait_topics=args.wait_topics,
            stop=stop,
            log=lambda m: print(f"saccade-replay: {m}", file=sys.stderr),
        )
        print(f"saccade-replay: published {sent} messages", file=sys.stderr)
        return 0
    except ValueError as exc:
        print(f"saccade-replay: {exc}", file=sys.stderr)
        return 2
    finally:
        rclpy.try_shutdown()
        for s, h in old.items():
            with contextlib.suppress(ValueError):
                signal.signal(s, h)


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point ``saccade-replay``."""
    sys.exit(run(argv))


if __name__ == "__main__":
    main()
