"""The live view's HTTP server (run/view.py) with a fake frame source and a real client."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from mjpeg_client import get, get_json, mjpeg_frames

from saccade_ros.run.view import FrameBoard, ViewServer, is_local, json_safe


def frame(i: int) -> np.ndarray:
    """A 120x200 BGR frame whose left half shows ``i`` as a grey level."""
    f = np.zeros((120, 200, 3), np.uint8)
    f[:, :100] = (i * 40) % 256
    f[:, 100:] = (0, 0, 255)
    return f


class FakeSource:
    """Offers a new frame every 20 ms (at most 10 s) while the test reads."""

    def __init__(self, server: ViewServer) -> None:
        self.server, self.stop, self.count = server, threading.Event(), 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        deadline = time.monotonic() + 10.0
        while not self.stop.wait(0.02) and time.monotonic() < deadline:
            self.count += 1
            self.server.offer(frame(self.count))

    def __enter__(self) -> FakeSource:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


@pytest.fixture
def server():
    status = {"line": "[  1.0s] search", "entropy_bits": math.nan, "restarts": 0}
    with ViewServer(lambda: status, host="127.0.0.1", port=0, max_clients=2) as s:
        yield s


def test_the_stream_sends_the_offered_frames_as_jpeg_parts(server):
    assert server.url == f"http://127.0.0.1:{server.port}/" and server.port > 0
    with FakeSource(server):
        frames = mjpeg_frames(server.url, 3)
    for f in frames:
        assert f.shape == (120, 200, 3)
        assert abs(int(f[60, 150, 2]) - 255) < 10 and f[60, 150, 0] < 10  # the red half
    assert len({int(f[60, 50, 0]) // 20 for f in frames}) >= 2  # new frames, not one repeated


def test_status_page_and_snapshot(server):
    doc = get_json(server.url)
    assert doc == {"line": "[  1.0s] search", "entropy_bits": None, "restarts": 0}
    status, kind, page = get(server.url, "/")
    assert status == 200 and kind.startswith("text/html")
    assert b'src="stream.mjpg"' in page and b"status.json" in page
    assert get(server.url, "/frame.jpg", timeout=5)[0] == 503  # nothing offered yet
    server.offer(frame(1))
    status, kind, body = get(server.url, "/frame.jpg")
    assert status == 200 and kind == "image/jpeg" and body[:2] == b"\xff\xd8"
    assert get(server.url, "/nothing")[0] == 404


def test_a_failing_status_is_a_500_and_the_server_keeps_serving(server):
    server.status = lambda: 1 / 0
    status, _, body = get(server.url, "/status.json")
    assert status == 500 and b"ZeroDivisionError" in body
    server.status = lambda: {"ok": True}
    assert get_json(server.url) == {"ok": True}


def test_viewers_beyond_the_limit_are_refused_and_close_ends_the_streams():
    s = ViewServer(port=0, max_clients=1).start()
    ended: list[str] = []

    def watch() -> None:
        try:
            mjpeg_frames(s.url, 1000, 30)
        except AssertionError as exc:  # the stream ends when the server closes
            ended.append(str(exc))

    with FakeSource(s):
        reader = threading.Thread(target=watch, daemon=True)
        reader.start()
        deadline = time.monotonic() + 10
        while s.clients < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert s.clients == 1 and s.active
        assert get(s.url, "/stream.mjpg")[0] == 503
        t0 = time.monotonic()
        s.close()
        reader.join(timeout=5)
    assert not reader.is_alive() and time.monotonic() - t0 < 5
    assert len(ended) == 1 and "the stream ended" in ended[0], ended
    assert s.clients == 0


def test_frames_are_encoded_once_and_only_when_new():
    board = FrameBoard(quality=70)
    assert board.latest(0, timeout=0.01) is None
    board.offer(frame(1))
    seq, jpeg = board.latest(0)
    assert seq == 1 and board.latest(0)[1] is jpeg  # cached
    assert board.latest(seq, timeout=0.05) is None  # nothing newer
    board.offer(frame(2))
    assert board.latest(seq)[0] == 2
    with pytest.raises(ValueError, match="quality"):
        FrameBoard(quality=0)


def test_the_port_in_use_is_an_os_error():
    with ViewServer(port=0) as s, pytest.raises(OSError):
        ViewServer(port=s.port)


def test_json_safe_turns_non_finite_numbers_into_null():
    assert json_safe({"a": [1.0, math.inf, (math.nan,)], "b": "x"}) == {
        "a": [1.0, None, [None]],
        "b": "x",
    }


@pytest.mark.parametrize(
    ("host", "local"),
    [("127.0.0.1", True), ("127.0.0.2", True), ("::1", True), ("localhost", True),
     ("0.0.0.0", False), ("192.168.1.5", False), ("camera-pc", False)],
)  # fmt: skip
def test_only_loopback_binds_count_as_local(host, local):
    assert is_local(host) is local


def test_saccade_view_with_a_busy_port_exits_2_before_loading_ros(capsys):
    from saccade_ros.cli import live_view

    with ViewServer(port=0) as busy:
        assert live_view.run(["--port", str(busy.port)]) == 2
    err = capsys.readouterr().err
    assert f"saccade-view: cannot serve on 127.0.0.1:{busy.port}" in err, err


def test_the_agent_takes_view_with_or_without_a_port():
    from saccade_ros.cli.agent import build_parser

    p = build_parser()
    assert p.parse_args([]).view is None
    assert p.parse_args(["--view"]).view == 8080
    args = p.parse_args(["--view", "0", "--view-host", "::1"])
    assert (args.view, args.view_host) == (0, "::1")
    assert p.parse_args(["--view", "9000"]).view_host == "127.0.0.1"
