"""RTSP reader against a real RTSP stream on 127.0.0.1 (FFmpeg testsrc -> RTP -> test server)."""

from __future__ import annotations

import itertools
import logging
import os
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from rtsp_server import RtpSource, RtspTestServer, ffmpeg_available, free_tcp_port

from saccade_ros.cameras.rtsp import (
    CONNECTED,
    FAILED,
    FAILING,
    RECONNECTING,
    RtspConfig,
    RtspReader,
    diagnose,
    open_opencv_capture,
    status_fields,
    tapo_path,
)

needs_ffmpeg = pytest.mark.skipif(
    not ffmpeg_available(),
    reason="ffmpeg is not installed (Debian: apt-get install -y ffmpeg); it generates the stream",
)

USER, PASSWORD = "cam", "p@ss:w/rd%"  # characters that must be escaped in the URL


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    """Poll ``predicate`` every 20 ms for at most ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def fast_config(port: int, password: str = PASSWORD, **kw) -> RtspConfig:
    base = dict(
        host="127.0.0.1",
        port=port,
        user=USER,
        password=password,
        open_timeout=4.0,
        read_timeout=2.0,
        backoff_initial=0.1,
        backoff_max=0.4,
        failing_after=2,
    )
    base.update(kw)
    return RtspConfig(**base)


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Iterator[RtpSource]:
    if not ffmpeg_available():
        pytest.skip("ffmpeg is not installed (Debian: apt-get install -y ffmpeg)")
    src = RtpSource(tmp_path_factory.mktemp("rtp"))
    src.sdp()
    yield src
    src.close()


@pytest.fixture
def server(source: RtpSource) -> Iterator[RtspTestServer]:
    srv = RtspTestServer(source, free_tcp_port(), USER, PASSWORD, path="stream1")
    srv.start()
    yield srv
    srv.close()


# -- config (no stream) ----------------------------------------------------------------------


def test_url_escapes_credentials_and_redacts_password():
    cfg = RtspConfig(host="192.168.1.20", user="me", password=PASSWORD, path="/stream2")
    assert cfg.url() == "rtsp://me:p%40ss%3Aw%2Frd%25@192.168.1.20:554/stream2"
    assert cfg.redacted_url() == "rtsp://me:***@192.168.1.20:554/stream2"
    assert PASSWORD not in repr(cfg)
    assert RtspConfig(host="cam.local").url() == "rtsp://cam.local:554/stream1"


def test_tapo_stream_paths():
    assert tapo_path("hd") == "stream1"
    assert tapo_path("sd") == "stream2"
    with pytest.raises(ValueError, match="'hd' or 'sd'"):
        tapo_path("4k")


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"host": "rtsp://1.2.3.4"}, "bare IP"),
        ({"host": "1.2.3.4", "port": 0}, "port"),
        ({"host": "1.2.3.4", "transport": "http"}, "transport"),
        ({"host": "1.2.3.4", "read_timeout": 0}, "read_timeout"),
        ({"host": "1.2.3.4", "backoff_initial": 2, "backoff_max": 1}, "backoff_max"),
    ],
)
def test_bad_config_is_rejected_with_the_field_name(kw, match):
    with pytest.raises(ValueError, match=match):
        RtspConfig(**kw)


class _DeadCapture:
    def isOpened(self) -> bool:
        return False

    def release(self) -> None:
        pass


def test_failed_opens_back_off_exponentially_then_report_failing():
    attempts: list[float] = []

    def open_capture(cfg):
        attempts.append(time.monotonic())
        return _DeadCapture()

    cfg = RtspConfig(host="10.0.0.9", backoff_initial=0.05, backoff_max=0.2, failing_after=3)
    reader = RtspReader(cfg, open_capture=open_capture, diagnose_fn=lambda c: "nothing there")
    reader.start()
    try:
        assert wait_for(lambda: len(attempts) >= 6, 3.0)
        st = reader.status()
    finally:
        reader.close()
    gaps = np.diff(attempts[:6])
    # 0.05, 0.1, 0.2, 0.2, 0.2 s: doubling, then capped at backoff_max.
    assert gaps[1] > 1.5 * gaps[0] * 0.8
    assert gaps[2] > gaps[1] * 1.3
    assert np.all(gaps[2:] < 0.2 + 0.15)
    assert st.state == FAILING
    assert "nothing there" in st.reason and "retrying" in st.reason
    assert reader.status().state == "stopped"


class _EmptyCapture:
    """Opens, then delivers nothing (a camera at its RTSP client limit hangs up at once)."""

    def isOpened(self) -> bool:
        return True

    def grab(self) -> bool:
        return False

    def release(self) -> None:
        pass


def test_streams_that_open_but_give_no_frame_back_off_too():
    attempts: list[float] = []

    def open_capture(cfg):
        attempts.append(time.monotonic())
        return _EmptyCapture()

    cfg = RtspConfig(host="10.0.0.9", backoff_initial=0.05, backoff_max=0.2)
    reader = RtspReader(cfg, open_capture=open_capture, diagnose_fn=lambda c: "unused")
    reader.start()
    try:
        time.sleep(0.6)
        st = reader.status()
    finally:
        reader.close()
    # 0.05 + 0.1 + 0.2 + 0.2: about 5 attempts in 0.6 s, not thousands
    assert 2 <= len(attempts) <= 8, len(attempts)
    assert st.state == RECONNECTING and "dropped" in st.reason


# -- the real stream -----------------------------------------------------------------------


@needs_ffmpeg
def test_reads_live_frames_stamped_at_arrival(server):
    with RtspReader(fast_config(server.port)) as reader:
        assert wait_for(lambda: reader.status().state == CONNECTED, 8.0), reader.status()
        frames = []
        deadline = time.monotonic() + 3.0
        while len(frames) < 5 and time.monotonic() < deadline:
            f = reader.latest()
            if f is not None:
                frames.append((f, time.time()))
            time.sleep(0.01)
    assert len(frames) == 5
    for f, got_at in frames:
        assert f.image.shape == (120, 160, 3) and f.image.dtype == np.uint8
        assert f.encoding == "bgr8"
        assert 0.0 <= got_at - f.stamp < 0.5  # stamped when it arrived, not later
    stamps = [f.stamp for f, _ in frames]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert frames[-1][0].image.std() > 10  # a real picture (testsrc colour bars), not blank
    # Digest authentication with the escaped password worked, on the stream1 path.
    assert any(r.startswith("PLAY") for r in server.requests)


@needs_ffmpeg
def test_keeps_only_the_newest_frame(server):
    with RtspReader(fast_config(server.port)) as reader:
        assert wait_for(lambda: reader.latest() is not None, 8.0)
        time.sleep(0.6)  # ~9 frames arrive at 15 fps while nobody reads
        newest = reader.latest()
        again = reader.latest()
        frames_seen = reader.status().frames
    assert newest is not None
    assert time.time() - newest.stamp < 0.35  # the newest one, not the oldest queued
    assert again is None or again.stamp > newest.stamp  # never the same frame twice
    assert frames_seen >= 5


@needs_ffmpeg
def test_reconnects_when_the_stream_stops_and_comes_back(server):
    with RtspReader(fast_config(server.port)) as reader:
        assert wait_for(lambda: reader.status().state == CONNECTED, 8.0), reader.status()
        server.stop()
        stopped_at = time.time()
        assert wait_for(lambda: reader.status().state in (RECONNECTING, FAILING), 4.0)
        down = reader.status()
        time.sleep(0.5)  # a few failed attempts while the camera is away
        assert reader.status().state != CONNECTED
        server.start()
        back = wait_for(lambda: reader.status().state == CONNECTED, 10.0)
        st = reader.status()
        reader.latest()
        fresh = wait_for(lambda: (f := reader.latest()) is not None and f.stamp > stopped_at, 3.0)
    assert "dropped" in down.reason or "unreachable" in down.reason, down.reason
    assert back, st
    assert fresh
    assert st.reconnects == 1
    assert st.reason == ""


@needs_ffmpeg
def test_a_stalled_stream_times_out_and_reconnects(server):
    with RtspReader(fast_config(server.port, read_timeout=1.0, open_timeout=2.0)) as reader:
        assert wait_for(lambda: reader.status().state == CONNECTED, 8.0), reader.status()
        server.stalled.set()  # TCP stays up, video stops
        assert wait_for(lambda: reader.status().state != CONNECTED, 4.0)
        stalled = reader.status()
        server.stalled.clear()
        back = wait_for(lambda: reader.status().state == CONNECTED, 10.0)
        st = reader.status()
    assert "no frame" in stalled.reason and "within 1.0 s" in stalled.reason, stalled.reason
    assert back, st
    assert st.reconnects >= 1


@needs_ffmpeg
def test_wrong_password_says_so_and_never_shows_it(server, caplog):
    wrong = "Secr3t-Wrong"
    caplog.set_level(logging.DEBUG, logger="saccade_ros.cameras.rtsp")
    with RtspReader(fast_config(server.port, password=wrong)) as reader:
        assert wait_for(lambda: reader.status().state == FAILED, 8.0), reader.status()
        st = reader.status()
    assert "wrong RTSP credentials" in st.reason and "Camera account" in st.reason
    assert wrong not in st.reason
    assert wrong not in caplog.text and PASSWORD not in caplog.text
    assert "***" in caplog.text  # the redacted URL is what gets logged


@needs_ffmpeg
def test_diagnose_names_wrong_path_and_missing_credentials(server):
    wrong_path = diagnose(fast_config(server.port, path="stream9"))
    assert "/stream9 not found" in wrong_path and "/stream2" in wrong_path
    no_user = diagnose(fast_config(server.port, user=""))
    assert "needs credentials" in no_user
    basic = RtspTestServer(server.source, free_tcp_port(), USER, PASSWORD, auth="basic")
    basic.start()
    try:
        right = diagnose(fast_config(basic.port))
        wrong = diagnose(fast_config(basic.port, password="nope"))
    finally:
        basic.close()
    assert "answers DESCRIBE" in right  # credentials accepted (Basic)
    assert "wrong RTSP credentials" in wrong


def test_unreachable_camera_is_reported_as_such():
    port = free_tcp_port()  # nothing listens there
    reason = diagnose(RtspConfig(host="127.0.0.1", port=port), timeout=0.5)
    assert reason.startswith("camera unreachable") and "IP address" in reason
    fields = status_fields(RtspReader(RtspConfig(host="127.0.0.1", port=port)).status(), 0.0)
    assert fields["stream_state"] == "stopped" and fields["stream_last_frame_age_s"] == -1.0


def test_ffmpeg_options_apply_to_the_stream_open_only(monkeypatch):
    """The low-latency FFmpeg options reach OpenCV for the RTSP open and are gone after it,
    so a video file opened later in the same process keeps FFmpeg's defaults."""
    import cv2

    seen: list[str | None] = []

    def fake_capture(*args):
        seen.append(os.environ.get("OPENCV_FFMPEG_CAPTURE_OPTIONS"))
        return object()

    monkeypatch.delenv("OPENCV_FFMPEG_CAPTURE_OPTIONS", raising=False)
    monkeypatch.setattr(cv2, "VideoCapture", fake_capture)
    cfg = RtspConfig(host="127.0.0.1", user="u", password="p", transport="udp")
    open_opencv_capture(cfg)
    assert seen == ["rtsp_transport;udp|fflags;nobuffer|analyzeduration;1000000"]
    assert "OPENCV_FFMPEG_CAPTURE_OPTIONS" not in os.environ
    monkeypatch.setenv("OPENCV_FFMPEG_CAPTURE_OPTIONS", "rtsp_transport;tcp")  # the user's own
    open_opencv_capture(cfg)
    assert seen[-1] == "rtsp_transport;tcp"
    assert os.environ["OPENCV_FFMPEG_CAPTURE_OPTIONS"] == "rtsp_transport;tcp"
