"""``saccade-replay``: publish a bag into a running ROS graph, or feed it to the planner core."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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


def publish_bag(
    path: str | Path,
    plan: ReplayPlan,
    topics: Sequence[str] | None = None,
    exclude: Sequence[str] = DEFAULT_EXCLUDE,
    wait_subscribers_s: float = 3.0,
    stop: threading.Event | None = None,
    log=print,
) -> int:
    """Publish the bag's raw messages into the running ROS graph; return how many were sent.

    Each message goes out on its recorded topic (absolute name) with the recorded CDR bytes,
    so header stamps are the original ones. Publishers use reliable, keep-last 50 QoS.
    Waits up to ``wait_subscribers_s`` for a first subscriber before starting.
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    stop = stop or threading.Event()
    types = bag_topics(path)
    chosen = select_topics(types, topics, exclude)
    if not chosen:
        raise ValueError(f"nothing to replay: bag topics {sorted(types)}, excluded {exclude}")
    node = rclpy.create_node("saccade_replay")
    try:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {t: node.create_publisher(_message_class(types[t]), t, qos) for t in chosen}
        deadline = time.monotonic() + wait_subscribers_s
        while time.monotonic() < deadline and not stop.is_set():
            if any(p.get_subscription_count() for p in pubs.values()):
                time.sleep(2.0)  # let the match complete on both sides (and other subscribers)
                break
            time.sleep(0.05)
        msgs: list[BagMessage] = list(read_bag(path, chosen))
        offsets = plan.offsets([m.timestamp_ns for m in msgs])
        subs = sum(p.get_subscription_count() for p in pubs.values())
        log(
            f"replaying {len(msgs)} messages on {len(chosen)} topics to {subs} subscription(s) "
            f"({'as fast as possible' if plan.fast else f'rate {plan.rate:g}'})"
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
        time.sleep(0.2)  # let reliable messages drain before the publishers go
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

    The same cores and steps as ``aif_planner``'s detection callback: the timing rule
    (:class:`~saccade_ros.planning.timing.JointHistory`) decides whether a detection message
    is evidence and for which pose, the pose's nearest fixation and the detections go to
    :meth:`Agent.observe <saccade_ros.planning.agent.Agent.observe>`, and the chosen block
    becomes a clamped pan/tilt command. Messages are taken in recorded order; "now" for the
    staleness test is the recorded receive time, so the result depends only on the bag.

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

    from saccade_ros.nodes import aif_planner, msgs
    from saccade_ros.planning.agent import Agent
    from saccade_ros.planning.timing import JointHistory

    values = {name: default for name, (default, _) in aif_planner.PARAMETERS.items()}
    unknown = sorted(set(params) - set(values))
    if unknown:
        raise ValueError(f"unknown aif_planner parameters {unknown}")
    values.update(params)
    geometry, planner_cfg, timing, settings = aif_planner.configs_from_parameters(values)
    agent = Agent(geometry, planner_cfg)
    history = JointHistory(timing)

    types = bag_topics(path)
    det_topic = find_topic(types, "detections", "sensor_msgs/msg/PointCloud2")
    js_topic = find_topic(types, "joint_states", "sensor_msgs/msg/JointState")
    out: list[Decision] = []
    for m in read_bag(path, [det_topic, js_topic]):
        try:
            if m.topic == js_topic:
                history.add(msgs.pan_tilt_from_joint_state(deserialize_message(m.data, JointState)))
                continue
            msg = deserialize_message(m.data, PointCloud2)
            det = msgs.detections_from_msg(msg)
        except msgs.MessageError:
            continue
        det = det.select(det.valid_mask())
        det = type(det)(np.clip(det.xyxy, 0.0, 1.0), det.score, det.class_id)
        stamp = msgs.stamp_to_sec(msg.header.stamp)
        verdict = history.evaluate(stamp, m.timestamp_ns * 1e-9)
        if not verdict.accepted:
            continue
        fixation = geometry.nearest_fixation(verdict.pan, verdict.tilt)
        target = agent.observe(fixation, det)
        pan, tilt = settings.limits.clamp(*geometry.fixation_angles(target))
        out.append(Decision(stamp, fixation, target, pan, tilt))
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
        "--planner-only",
        action="store_true",
        help="no ROS graph: feed detections + joint states to the planner core and "
        "print its decisions",
    )
    p.add_argument("--profile", default="sim", help="profile for --planner-only (default sim)")
    p.add_argument(
        "--params",
        action="append",
        nargs="+",
        default=[],
        metavar="OVERRIDE",
        help="parameter overrides for --planner-only, as for saccade-agent",
    )
    return p


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    from saccade_ros.nodes.orchestrator import (
        ProfileError,
        find_profile,
        load_params_file,
        merge_params,
        node_params,
    )

    args = build_parser().parse_args(argv)
    try:
        plan = ReplayPlan(rate=args.rate, fast=args.fast)
        if not (Path(args.bag).exists() or Path(args.bag).with_suffix("").exists()):
            raise ValueError(f"no bag at {args.bag}")
        if args.planner_only:
            overrides = [x for g in args.params for x in g]
            params = merge_params(load_params_file(find_profile(args.profile)), overrides)
            for d in planner_replay(args.bag, node_params(params, "aif_planner")):
                print(d.line())
            return 0
    except (ValueError, ProfileError, FileNotFoundError) as exc:
        print(f"saccade-replay: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        sent = publish_bag(
            args.bag,
            plan,
            args.topics,
            args.exclude,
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
