"""A small HTTP client for the live view's tests: MJPEG parts, JSON, plain GETs (loopback)."""

from __future__ import annotations

import http.client
import json
import time
from urllib.parse import urlsplit

import cv2
import numpy as np


def get(url: str, path: str, timeout: float = 10.0) -> tuple[int, str, bytes]:
    """GET ``path`` of the server at ``url``: (status, content type, body)."""
    u = urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=timeout)
    try:
        conn.request("GET", path)
        r = conn.getresponse()
        return r.status, r.getheader("Content-Type", ""), r.read()
    finally:
        conn.close()


def get_json(url: str, path: str = "/status.json", timeout: float = 10.0) -> dict:
    status, kind, body = get(url, path, timeout)
    assert status == 200 and kind == "application/json", (status, kind, body[:200])
    return json.loads(body)


def mjpeg_frames(url: str, count: int, timeout: float = 20.0) -> list[np.ndarray]:
    """Read ``count`` JPEG parts of ``/stream.mjpg`` and decode each with OpenCV."""
    u = urlsplit(url)
    deadline = time.monotonic() + timeout
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=timeout)
    frames: list[np.ndarray] = []
    try:
        conn.request("GET", "/stream.mjpg")
        r = conn.getresponse()
        kind = r.getheader("Content-Type", "")
        assert r.status == 200 and kind.startswith("multipart/x-mixed-replace"), (r.status, kind)
        boundary = kind.split("boundary=", 1)[1].strip()
        while len(frames) < count:
            assert time.monotonic() < deadline, f"only {len(frames)} of {count} parts"
            line = r.readline()
            assert line, f"the stream ended after {len(frames)} parts"
            if line.strip() != f"--{boundary}".encode():
                continue  # the CRLF after a part
            headers = {}
            while (h := r.readline().strip()) != b"":
                key, _, value = h.decode().partition(":")
                headers[key.strip().lower()] = value.strip()
            assert headers.get("content-type") == "image/jpeg", headers
            data = r.read(int(headers["content-length"]))
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            assert image is not None, f"part {len(frames)} is not a JPEG"
            frames.append(image)
    finally:
        conn.close()
    return frames
