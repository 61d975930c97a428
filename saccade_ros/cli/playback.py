"""Publishing a recorded bag into a running ROS graph: which messages, when, and waiting for
the subscribers first (``saccade-replay`` without ``--planner-only``).

Only :func:`publish_bag` needs ROS; it loads rclpy when called.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from saccade_ros.run.bag import BagDamage, BagMessage, bag_topics, read_bag, undecodable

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


def load_messages(
    path: str | Path, topics: Sequence[str], on_damage: Callable[[BagDamage], None]
) -> list[BagMessage]:
    """The bag's messages on ``topics`` in time order, without those that do not decode.

    A message whose bytes are not its type would make every subscriber's deserialisation
    fail: it is left out and reported to ``on_damage``, as is every damaged place of the
    file (:func:`~saccade_ros.run.bag.read_bag`).
    """
    out = []
    for m in read_bag(path, topics, on_damage):
        problem = undecodable(m)
        if problem is None:
            out.append(m)
        else:
            on_damage(problem)
    return out


def publish_bag(
    path: str | Path,
    plan: ReplayPlan,
    topics: Sequence[str] | None = None,
    exclude: Sequence[str] = DEFAULT_EXCLUDE,
    wait_s: float = 10.0,
    wait_topics: Sequence[str] | None = None,
    stop: threading.Event | None = None,
    log: Callable[[str], None] = print,
    on_damage: Callable[[BagDamage], None] = lambda d: None,
) -> int:
    """Publish the bag's raw messages into the running ROS graph; return how many were sent.

    Each message goes out on its recorded topic (absolute name) with the recorded CDR bytes,
    so header stamps are the original ones. Publishers use reliable, keep-last 50 QoS.
    Before the first message, waits up to ``wait_s`` for subscribers
    (:func:`wait_for_subscribers`; on ``wait_topics`` each, else on any replayed topic) and
    warns, then publishes anyway, when none came. At the end, waits (bounded) until
    reliable subscribers acknowledged everything, so the last messages are not lost either.
    Damaged parts of the bag and undecodable messages are skipped and passed to
    ``on_damage`` (:func:`load_messages`); everything readable is published.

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
        msgs = load_messages(path, chosen, on_damage)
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
