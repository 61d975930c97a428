"""``saccade-replay``: publish a bag into a running ROS graph (:mod:`~saccade_ros.cli.playback`),
feed it to the planner core (:mod:`~saccade_ros.cli.planner_replay`), or copy what is readable
of a damaged or unfinished bag into a complete one (``--recover``)."""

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
from saccade_ros.run.bag import BagDamage, recover_bag

#: Exit code when the bag was damaged: what was readable was replayed, the rest skipped.
DAMAGED_EXIT = 1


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
    p.add_argument(
        "--recover",
        action="store_true",
        help="copy every readable message of a damaged or unfinished bag (the recorder was "
        "killed, the file is cut short) into a new, complete bag, print its path and exit",
    )
    p.add_argument(
        "--output",
        default=None,
        metavar="BAG",
        help="with --recover: the new bag (default: <bag folder>-recovered)",
    )
    add_profile_arguments(p, "for --planner-only")
    return p


def say(msg: str) -> None:
    """One line on stderr (stdout carries decisions and paths)."""
    print(f"saccade-replay: {msg}", file=sys.stderr, flush=True)


class DamageLog:
    """Collects what could not be read; says each skipped place at once, as a warning.

    A fatal place (the file ends early, records no longer line up) is kept for the last line,
    :meth:`summary`.
    """

    def __init__(self) -> None:
        self.items: list[BagDamage] = []

    def __call__(self, damage: BagDamage) -> None:
        self.items.append(damage)
        if not damage.fatal:
            say(f"warning: {damage.what}")

    def summary(self, bag: str, done: str) -> str:
        """The last line for a damaged bag: what went wrong, what was done, what to do."""
        fatal = next((d for d in self.items if d.fatal), None)
        if fatal is not None:
            return (
                f"{fatal.what}; {done}; `saccade-replay --recover {bag}` writes a complete "
                "copy of what is readable"
            )
        return f"{bag} is damaged ({len(self.items)} place(s) skipped, see above); {done}"


def _recover(args: argparse.Namespace) -> int:
    rec = recover_bag(args.bag, args.output)
    for d in rec.damage:
        say(d.what if d.fatal else f"warning: {d.what}")
    say(f"recovered {rec.messages} messages on {rec.topics} topics into {rec.bag_dir}")
    print(rec.bag_dir.resolve(), flush=True)
    return 0 if rec.messages else DAMAGED_EXIT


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
        if args.recover:
            return _recover(args)
        damage = DamageLog()
        if args.planner_only:
            _, _, params = load_profile(args)
            n = 0
            for d in planner_replay(args.bag, node_params(params, "aif_planner"), damage):
                print(d.line(), flush=True)
                n += 1
            if damage.items:
                say(damage.summary(args.bag, f"printed {n} decisions"))
                return DAMAGED_EXIT
            return 0
    except (ValueError, ProfileError, FileNotFoundError, FileExistsError) as exc:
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
            log=say,
            on_damage=damage,
        )
        if damage.items:
            say(damage.summary(args.bag, f"published {sent} messages"))
            return DAMAGED_EXIT
        say(f"published {sent} messages")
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
