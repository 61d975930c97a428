"""``saccade-replay``: publish a bag into a running ROS graph, or feed it to the planner core."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from saccade_ros.profiles import ProfileError, add_profile_arguments, load_profile, node_params
from saccade_ros.resources import with_shm_dds_profile
from saccade_ros.run.bag import BagMessage, bag_topics, read_bag

#: Topics never replayed by default: every node publishes its own.
DEFAULT_EXCLUDE = ("/rosout", "/parameter_events")


@dataclass(frozen=True)
class ReplayPlan:
    """Which messages to publish and when.

    Attributes
    ----------
    rate : float
        Playback speed factor (2.0 = twice as fast); ignored when ``fast``.
    fast : bool
        Publish as fast as possible, keeping only the order.
    """

    rate: float = 1.0
    fast: bool = False

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"--rate must be > 0, got {self.rate}")

    def offsets(self, timestamps_ns: Sequence[int]) -> list[float]:
        """Seconds after the start at which each message is published."""
        if not timestamps_ns:
            return []
        t0 = timestamps_ns[0]
        if self.fast:
            return [0.0] * len(timestamps_ns)
        return [(t - t0) * 1e-9 / self.rate for t in timestamps_ns]


def select_topics(
    available: Iterable[str], include: Sequence[str] | None, exclude: Sequence[str]
) -> list[str]:
    """The topics to replay: ``include`` (default all) minus ``exclude``, sorted.

    Raises
    ------
    ValueError
        When an included topic is not in the bag (lists the bag's topics).
    """
    available = sorted(available)
    if include:
        missing = [t for t in include if t not in available]
        if missing:
            raise ValueError(f"topics {missing} are not in the bag; it has {available}")
        chosen = list(include)
    else:
        chosen = available
    return sorted(t for t in chosen if t not in set(exclude))


def _message_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


#: Subscription counts must stay unchanged this long (s) before publishing starts, so that
#: every subscriber being discovered together (several nodes) is matched, not just the first.
SETTLE_S = 0.5


@dataclass(frozen=True)
class WaitResult:
    """Outcome of :func:`wait_for_subscribers`.

    Attributes
    ----------
    ready : bool
        The wanted subscribers were matched (and the counts settled) before the timeout.
    waited_s : float
        Seconds spent waiting.
    counts : dict
        Topic -> matched subscription count when the wait ended.
    """

    ready: bool
    waited_s: float
    counts: dict[str, int]

    def missing(self, wait_topics: Sequence[str] | None) -> list[str]:
        """The wanted topics still without a subscriber; without ``wait_topics``, all
        replayed topics when none has one, else none."""
        if wait_topics:
            return [t for t in wait_topics if not self.counts.get(t)]
        return [] if any(self.counts.values()) else sorted(self.counts)


def wait_for_subscribers(
    count: Callable[[str], int],
    topics: Sequence[str],
    wait_topics: Sequence[str] | None,
    timeout_s: float,
    stop: threading.Event,
    settle_s: float = SETTLE_S,
    clock: Callable[[], float] = time.monotonic,
) -> WaitResult:
    """Wait until the replay's publishers are matched, so that no first message is lost.

    A volatile subscriber only receives what is published after discovery matched it, and
    discovery between two processes can take a few seconds (one participant announcement
    period, about 3 s, when the first announcements are missed on a busy machine).

    Parameters
    ----------
    count : callable
        Topic -> matched subscription count of its publisher.
    topics : sequence of str
        The replayed topics.
    wait_topics : sequence of str, optional
        Each needs a subscriber; None or empty: any one replayed topic having one is enough.
    timeout_s : float
        Give up after this long (0 = do not wait).
    stop : threading.Event
        Set to abandon the wait (Ctrl-C).
    settle_s : float
        After the wanted subscribers are there, wait until no count changed for this long
        (bounded by ``timeout_s`` plus ``settle_s``).
    clock : callable
        Seconds, monotonic (a fake one in tests).
    """
    start = clock()
    deadline = start + timeout_s

    def counts() -> dict[str, int]:
        return {t: int(count(t)) for t in topics}

    def wanted(c: dict[str, int]) -> bool:
        if wait_topics:
            return all(c.get(t, 0) > 0 for t in wait_topics)
        return any(c.values())

    now_counts = counts()
    while not wanted(now_counts):
        if clock() >= deadline or stop.wait(0.05):
            return WaitResult(False, clock() - start, now_counts)
        now_counts = counts()
    stable_since, last = clock(), now_counts
    while clock() - stable_since < settle_s and clock() < deadline + settle_s:
        if stop.wait(0.05):
            break
        now_counts = counts()
        if now_counts != last:
            stable_since, last = clock(), now_counts
    return WaitResult(True, clock() - start, now_counts)


def publish_bag(
    path: str | Path,
    plan: ReplayPlan,
    topics: Sequence[str] | None = None,
    exclude: Sequence[str] = DEFAULT_EXCLUDE,
    wait_s: float = 10.0,
    wait_topics: Sequence[str] | None = None,
    stop: threading.Event | None = None,
    log: Callable[[str], None] = print,
) -> int:
    """Publish the bag's raw messages into the running ROS graph; return how many were sent.

    Each message goes out on its recorded topic (absolute name) with the recorded CDR bytes,
    so header stamps are the original ones. Publishers use reliable, keep-last 50 QoS.
    Before the first message, waits up to ``wait_s`` for subscribers
    (:func:`wait_for_subscribers`; on ``wait_topics`` each, else on any replayed topic) and
    warns, then publishes anyway, when none came. At the end, waits (bounded) until
    reliable subscribers acknowledged everything, so the last messages are not lost either.

    Raises
    ------
    ValueError
        Nothing to replay, or a ``wait_topics`` entry that is not replayed.
    """
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    stop = stop or threading.Event()
    types = bag_topics(path)
    chosen = select_topics(types, topics, exclude)
    if not chosen:
        raise ValueError(f"nothing to replay: bag topics {sorted(types)}, excluded {exclude}")
    unknown = [t for t in wait_topics or () if t not in chosen]
    if unknown:
        raise ValueError(f"--wait-topics {unknown} are not replayed; replayed topics: {chosen}")
    node = rclpy.create_node("saccade_replay")
    try:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {t: node.create_publisher(_message_class(types[t]), t, qos) for t in chosen}
        waited = wait_for_subscribers(
            lambda t: pubs[t].get_subscription_count(), chosen, wait_topics, wait_s, stop
        )
        if not waited.ready and wait_s > 0 and not stop.is_set():
            log(
                f"warning: no subscriber on {waited.missing(wait_topics)} after {wait_s:g} s "
                "(--wait-for-subscribers); publishing anyway, late subscribers miss the "
                "first messages"
            )
        msgs: list[BagMessage] = list(read_bag(path, chosen))
        offsets = plan.offsets([m.timestamp_ns for m in msgs])
        subs = sum(waited.counts.values())
        log(
            f"replaying {len(msgs)} messages on {len(chosen)} topics to {subs} subscription(s) "
            f"(matched after {waited.waited_s:.2f} s; "
            f"{'as fast as possible' if plan.fast else f'rate {plan.rate:g}'})"
        )
        start = time.monotonic()
        sent = 0
        for m, off in zip(msgs, offsets, strict=True):
            if stop.is_set():
                break
            delay = start + off - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
            pubs[m.topic].publish(m.data)
            sent += 1
        # reliable messages still in flight are lost when the publishers go: drain first
        deadline = time.monotonic() + 2.0
        for pub in pubs.values():
            left = max(0.0, deadline - time.monotonic())
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        return sent
    finally:
        node.destroy_node()


# --- planner-only replay -------------------------------------------------------------------
@dataclass(frozen=True)
class Decision:
    """One planner decision during a planner-only replay."""

    stamp: float
    fixation: int
    target: int
    pan: float
    tilt: float

    def line(self) -> str:
        """The printed form (stable, so two replays can be compared with ``diff``)."""
        return (
            f"{self.stamp:.6f} fixation {self.fixation:3d} -> target {self.target:3d} "
            f"pan {self.pan:+.6f} tilt {self.tilt:+.6f}"
        )


def find_topic(types: dict[str, str], suffix: str, msgtype: str) -> str:
    """The bag topic ending in ``/suffix`` with type ``msgtype`` (e.g. /saccade/detections)."""
    cands = [t for t, ty in types.items() if t.rsplit("/", 1)[-1] == suffix and ty == msgtype]
    if len(cands) != 1:
        raise ValueError(
            f"need exactly one {msgtype} topic named */{suffix} in the bag, found {cands}; "
            f"bag topics: {sorted(types)}"
        )
    return cands[0]


def planner_replay(path: str | Path, params: dict) -> list[Decision]:
    """Run the bag's detections and joint states through the planner core, deterministically.

    Each detection message goes through
    :meth:`EvidencePipeline.process <saccade_ros.planning.evidence.EvidencePipeline.process>`,
    the very core ``aif_planner``'s detection callback calls: clean-up, the timing rule, the
    agent's update at the pose of capture, the clamped command for the chosen block. Messages
    are taken in recorded order; "now" for the staleness test is the recorded receive time,
    so the result depends only on the bag and the parameters. Undecodable messages are
    skipped, as the node skips them.

    Parameters
    ----------
    path : path
        The bag.
    params : dict
        aif_planner parameter values (the profile's, plus overrides); missing ones take the
        node's defaults.
    """
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState, PointCloud2

    from saccade_ros.nodes import aif_planner
    from saccade_ros.planning.evidence import EvidencePipeline
    from saccade_ros.ros import msgs

    values = {name: default for name, (default, _) in aif_planner.PARAMETERS.items()}
    unknown = sorted(set(params) - set(values))
    if unknown:
        raise ValueError(f"unknown aif_planner parameters {unknown}")
    values.update(params)
    geometry, planner_cfg, timing, settings = aif_planner.configs_from_parameters(values)
    core = EvidencePipeline(geometry, planner_cfg, timing, settings.limits)

    types = bag_topics(path)
    det_topic = find_topic(types, "detections", "sensor_msgs/msg/PointCloud2")
    js_topic = find_topic(types, "joint_states", "sensor_msgs/msg/JointState")
    out: list[Decision] = []
    for m in read_bag(path, [det_topic, js_topic]):
        try:
            if m.topic == js_topic:
                core.add_joint_state(
                    msgs.pan_tilt_from_joint_state(deserialize_message(m.data, JointState))
                )
                continue
            msg = deserialize_message(m.data, PointCloud2)
            det = msgs.detections_from_msg(msg)
        except msgs.MessageError:
            continue
        stamp = msgs.stamp_to_sec(msg.header.stamp)
        result = core.process(det, stamp, m.timestamp_ns * 1e-9)
        if result.decided:
            out.append(Decision(stamp, result.fixation, result.target, *result.command))
    return out


# --- command line ----------------------------------------------------------------------------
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
