"""Damaged and unfinished bags: CRC-checked chunks, replay that skips what it cannot read and
says so in one line, exit 1 after the messages before the damage, and --recover."""

from __future__ import annotations

import struct
import subprocess
import sys
import textwrap

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from harness import REPO, NodeProcess
from saccade_ros.cameras.base import PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.ros import msgs
from saccade_ros.run import mcap_file
from saccade_ros.run.bag import BagMessage, bag_paths, read_bag, write_bag

REPLAY = [sys.executable, "-m", "saccade_ros.cli.replay"]
TS = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of 4 KB, so that a small bag has many and damage hits only one."""
    monkeypatch.setattr(mcap_file, "CHUNK_BYTES", 4096)


def planner_messages(detections: int = 19) -> list[BagMessage]:
    """10 s of a still camera (joint states at 50 Hz) and a person detection every 0.5 s:
    one planner decision per detection."""
    out = []
    for i in range(500):
        t = 100.0 + i * 0.02
        js = msgs.joint_state_to_msg(PanTiltState(0.0, 0.0, t))
        out.append(
            BagMessage("/saccade/joint_states", "sensor_msgs/msg/JointState", int(t * 1e9),
                       serialize_message(js))
        )  # fmt: skip
    for j in range(1, detections + 1):
        t = 100.0 + 0.5 * j
        det = Detections([[0.40, 0.45, 0.46, 0.55]], [0.9], [0])
        cloud = msgs.detections_to_msg(det, msgs.make_header(t - 0.05, "camera"))
        out.append(
            BagMessage("/saccade/detections", "sensor_msgs/msg/PointCloud2", int(t * 1e9),
                       serialize_message(cloud))
        )  # fmt: skip
    return sorted(out, key=lambda m: m.timestamp_ns)


def replay(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*REPLAY, *map(str, args)], cwd=REPO, capture_output=True, text=True, timeout=timeout
    )


def planner_only(bag) -> subprocess.CompletedProcess:
    return replay(bag, "--planner-only", "--profile", "sim")


def last_line(text: str) -> str:
    lines = text.strip().splitlines()
    return lines[-1] if lines else ""


def assert_clear_failure(r: subprocess.CompletedProcess, *words: str) -> None:
    """Exit 1, no traceback, and the last stderr line is one sentence naming ``words``."""
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    line = last_line(r.stderr)
    assert line.startswith("saccade-replay: "), r.stderr
    for w in words:
        assert w in line, (w, line)


def test_bags_are_written_with_chunk_crcs_that_other_readers_accept(tmp_path, small_chunks):
    bag = write_bag(tmp_path / "b.mcap", planner_messages())
    with open(bag / "b.mcap", "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) > 5 and all(c.uncompressed_crc != 0 for c in chunks)
    with open(bag / "b.mcap", "rb") as f:  # the mcap library checks every CRC
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 500
    with Reader(bag) as reader:  # as does rosbags, the reader ros2 bag users have
        assert reader.message_count == 519
        assert sum(1 for _ in reader.messages()) == 519


def test_a_truncated_bag_replays_up_to_the_damage_then_says_so(tmp_path, small_chunks):
    bag = write_bag(tmp_path / "full.mcap", planner_messages())
    full = planner_only(bag)
    assert full.returncode == 0, full.stderr
    data = (bag / "full.mcap").read_bytes()
    half = tmp_path / "half.mcap"
    half.write_bytes(data[: len(data) // 2])
    r = planner_only(half)
    assert_clear_failure(r, "ends in the middle of the record at byte", "--recover")
    printed = r.stdout.splitlines()
    # the decisions before the damage, exactly as from the whole bag
    assert 3 <= len(printed) < len(full.stdout.splitlines())
    assert printed == full.stdout.splitlines()[: len(printed)]


def _corrupt_cdr_length(data: bytes) -> bytes:
    """A PointCloud2 whose ``data`` sequence length says 2^31-1 bytes (only 24 follow)."""
    raw = bytearray(data)
    at = len(raw) - 1 - 24 - 4  # ... uint8[] data (length, 24 bytes), bool is_dense
    assert struct.unpack_from("<I", raw, at)[0] == 24
    struct.pack_into("<I", raw, at, 0x7FFFFFFF)
    return bytes(raw)


def test_a_message_with_a_corrupt_length_field_is_skipped_with_one_warning(tmp_path):
    messages = planner_messages()
    dets = [i for i, m in enumerate(messages) if m.topic.endswith("detections")]
    bad = dets[5]
    m = messages[bad]
    messages[bad] = BagMessage(m.topic, m.msgtype, m.timestamp_ns, _corrupt_cdr_length(m.data))
    bag = write_bag(tmp_path / "bad.mcap", messages)
    r = planner_only(bag)
    assert_clear_failure(r, "is damaged", "printed 18 decisions")
    (warning,) = [line for line in r.stderr.splitlines() if "warning:" in line]
    offset = next(x.offset for x in read_bag(bag, [m.topic]) if x.timestamp_ns == m.timestamp_ns)
    assert (
        f"undecodable sensor_msgs/msg/PointCloud2 message on /saccade/detections at byte {offset}"
        in warning
    )
    assert len(r.stdout.splitlines()) == 18  # every other detection still decided on


def test_a_broken_record_length_in_a_bag_without_crcs_skips_the_rest_of_its_chunk(tmp_path):
    """Bags written before the CRCs (rosbags' writer, CRC 0): a record length that no longer
    fits loses the rest of that chunk, with a warning, and the other chunks replay."""
    path = tmp_path / "old"
    messages = planner_messages()
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for m in messages:
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.msgtype, typestore=TS)
            w.write(conns[m.topic], m.timestamp_ns, m.data * 40)  # padded: several chunks
    file = path / "old.mcap"
    raw = bytearray(file.read_bytes())
    target = next(
        x for x in read_bag(path) if x.timestamp_ns > messages[len(messages) // 2].timestamp_ns
    )
    struct.pack_into("<Q", raw, target.offset + 1, 1 << 40)  # its record length
    file.write_bytes(bytes(raw))
    damage = []
    back = list(read_bag(path, on_damage=damage.append))
    assert len(damage) == 1 and not damage[0].fatal
    assert "has a broken length or type; the rest of it was skipped" in damage[0].what
    assert 0 < len(back) < len(messages)
    assert back[-1].timestamp_ns == messages[-1].timestamp_ns  # later chunks still read


def test_changed_payload_bytes_fail_the_chunk_crc_and_only_that_chunk_is_skipped(
    tmp_path, small_chunks
):
    bag = write_bag(tmp_path / "c.mcap", planner_messages())
    file = bag / "c.mcap"
    raw = bytearray(file.read_bytes())
    victim = [m for m in read_bag(bag) if m.topic.endswith("detections")][8]
    raw[victim.offset + 9 + 22 + 40] ^= 0x5A  # a byte inside a box coordinate
    file.write_bytes(bytes(raw))
    r = planner_only(bag)
    assert_clear_failure(r, "is damaged")
    (warning,) = [line for line in r.stderr.splitlines() if "warning:" in line]
    assert "fails its CRC" in warning and "/saccade/detections" in warning, warning
    assert "skipped its messages (" in warning
    assert 10 <= len(r.stdout.splitlines()) < 19  # the other chunks' decisions


CRASHING_RECORDER = """
import os, signal, time
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from saccade_ros.run import mcap_file
from saccade_ros.run.bag import BagWriter
mcap_file.CHUNK_SECONDS = 0.05
w = BagWriter({bag!r})
w.add_topic("/chatter", "std_msgs/msg/String")
for i in range(200):
    w.write("/chatter", 1_000_000_000 + i * 10_000_000, serialize_message(String(data=f"m{{i}}")))
    time.sleep(0.002)
os.kill(os.getpid(), signal.SIGKILL)  # as a killed recorder: no close, no footer
"""


def test_a_killed_recorder_leaves_a_bag_readable_up_to_its_last_chunk(tmp_path):
    bag = tmp_path / "crash.mcap"
    code = textwrap.dedent(CRASHING_RECORDER.format(bag=str(bag)))
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, timeout=60)
    assert proc.returncode == -9
    bag_dir, file = bag_paths(bag)
    assert file.exists() and not (bag_dir / "metadata.yaml").exists()
    damage = []
    back = list(read_bag(bag_dir, on_damage=damage.append))
    assert 150 <= len(back) <= 200, len(back)  # at most the last 50 ms are lost
    assert [m.data for m in back] == [m.data for m in sorted(back, key=lambda m: m.timestamp_ns)]
    assert len(damage) == 1 and damage[0].fatal and "without its index" in damage[0].what

    r = replay(bag, "--fast", "--wait-for-subscribers", "0", "--topics", "/nothing")
    assert r.returncode == 2 and "Traceback" not in r.stderr  # topics of an unfinished bag
    assert "/chatter" in r.stderr

    r = replay(bag, "--recover")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "crash-recovered"
    assert r.stdout.strip() == str(out.resolve())
    assert f"recovered {len(back)} messages on 1 topics into" in r.stderr
    with Reader(out) as reader:  # complete: metadata.yaml, index and footer
        assert reader.message_count == len(back)
    again = []
    assert [m.data for m in read_bag(out, on_damage=again.append)] == [m.data for m in back]
    assert again == []
    r = replay(bag, "--recover")
    assert r.returncode == 2 and "already exists" in r.stderr


def test_a_file_that_is_not_a_bag_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"definitely not MCAP" * 10)
    (tmp_path / "empty.mcap").write_bytes(b"")
    for name, words in (("junk.mcap", "is not an MCAP file"), ("empty.mcap", "is empty")):
        r = planner_only(tmp_path / name)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert words in last_line(r.stderr)
    r = replay(tmp_path / "junk.mcap", "--recover")
    assert r.returncode == 2 and "is not an MCAP file" in r.stderr


def test_replay_into_a_graph_skips_an_undecodable_message_and_publishes_the_rest(
    probe, node_env, tmp_path
):
    from std_msgs.msg import String

    good = [
        BagMessage("/saccade/chatter", "std_msgs/msg/String", 1_000_000_000 + i * 10_000_000,
                   bytes(TS.serialize_cdr(TS.types["std_msgs/msg/String"](data=f"m{i}"),
                                          "std_msgs/msg/String")))
        for i in range(10)
    ]  # fmt: skip
    raw = bytearray(good[4].data)
    struct.pack_into("<I", raw, 4, 1000)  # the string length: far past the message
    broken = BagMessage(good[4].topic, good[4].msgtype, good[4].timestamp_ns, bytes(raw))
    messages = [*good[:4], broken, *good[5:]]
    bag = write_bag(tmp_path / "pub.mcap", messages)
    got: list[str] = []
    probe.node.create_subscription(String, "chatter", lambda m: got.append(m.data), 50)
    with NodeProcess(REPLAY, [str(bag), "--fast"], env=node_env) as proc:
        probe.spin_until(lambda: not proc.alive() and len(got) >= 9, timeout=30)
        err = proc.output()
        code = proc.proc.wait(timeout=10)
    assert got == [f"m{i}" for i in range(10) if i != 4], (got, err)
    assert_clear_failure(
        subprocess.CompletedProcess([], code, "", err), "is damaged", "published 9"
    )
    assert "undecodable std_msgs/msg/String message on /saccade/chatter at byte" in err
