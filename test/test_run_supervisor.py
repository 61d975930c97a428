"""Tests for the child-process supervisor: backoff, give-up, clean stop, no orphans, shm tidy-up."""

from __future__ import annotations

import fcntl
import os
import sys
import time

import psutil
import pytest

from saccade_ros.run.supervisor import (
    ChildSpec,
    RestartPolicy,
    Supervisor,
    remove_stale_fastdds_shm,
    stale_fastdds_shm,
)

PY = sys.executable


def _poll_until(sup: Supervisor, pred, timeout: float = 10.0) -> list:
    events = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        events += sup.poll()
        if pred(events):
            return events
        time.sleep(0.02)
    raise AssertionError(f"timed out; events so far: {[e.message for e in events]}")


@pytest.mark.parametrize(
    ("n", "expected"), [(1, 0.5), (2, 1.0), (3, 2.0), (4, 4.0), (5, 8.0), (6, 10.0), (50, 10.0)]
)
def test_backoff_doubles_up_to_the_cap(n, expected):
    assert RestartPolicy().backoff(n) == pytest.approx(expected)


def test_decide_gives_up_only_after_too_many_failures_in_the_window():
    p = RestartPolicy(max_failures=2, window_s=10.0)
    assert p.decide([0.0, 1.0], 2, now=1.0) is not None
    assert p.decide([0.0, 1.0, 2.0], 3, now=2.0) is None
    # old failures fall out of the window
    assert p.decide([0.0, 1.0, 20.0], 1, now=20.0) is not None


def test_bad_policy_is_rejected_with_the_field_name():
    with pytest.raises(ValueError, match="factor"):
        RestartPolicy(factor=0.5)


def test_crashing_child_is_restarted_with_backoff_then_given_up(tmp_path):
    log = tmp_path / "crash.log"
    spec = ChildSpec("crasher", (PY, "-c", "print('boom'); raise SystemExit(3)"), log_path=log)
    policy = RestartPolicy(initial_backoff_s=0.05, factor=2.0, max_backoff_s=1.0, max_failures=3)
    sup = Supervisor([spec], policy)
    sup.start()
    events = _poll_until(sup, lambda ev: any(e.kind == "gave_up" for e in ev))
    sup.stop()
    restarts = [e for e in events if e.kind == "restarting"]
    assert [e.message.split(" in ")[1] for e in restarts] == ["0.05 s", "0.10 s", "0.20 s"]
    assert sup.restarts("crasher") == 3
    assert sup.given_up() == ["crasher"]
    gave_up = next(e for e in events if e.kind == "gave_up")
    assert "failed 4 times" in gave_up.message and "exit code 3" in gave_up.message
    assert str(log) in gave_up.message
    assert log.read_text().count("boom") == 4
    # nothing happens any more
    time.sleep(0.2)
    assert sup.poll() == []


def test_child_that_runs_is_left_alone_and_stops_on_sigint():
    code = (
        "import signal, sys, time\n"
        "signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n"
        "print('ready', flush=True)\n"
        "time.sleep(30)\n"
    )
    sup = Supervisor([ChildSpec("ok", (PY, "-c", code))], sigint_timeout_s=5.0)
    sup.start()
    time.sleep(0.5)
    assert sup.poll() == []
    pid = sup.pid("ok")
    assert pid is not None
    t0 = time.monotonic()
    codes = sup.stop()
    assert codes == {"ok": 0}
    assert time.monotonic() - t0 < 4.0
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_stubborn_child_and_its_grandchild_leave_no_orphans(tmp_path):
    pidfile = tmp_path / "grandchild.pid"
    code = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        f"g = subprocess.Popen([{PY!r}, '-c', 'import signal, time; "
        "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)'])\n"
        f"open({str(pidfile)!r}, 'w').write(str(g.pid))\n"
        "time.sleep(60)\n"
    )
    sup = Supervisor(
        [ChildSpec("stubborn", (PY, "-c", code))], sigint_timeout_s=0.3, sigterm_timeout_s=0.3
    )
    sup.start()
    deadline = time.monotonic() + 10
    while not (pidfile.exists() and pidfile.read_text()) and time.monotonic() < deadline:
        time.sleep(0.05)
    grandchild = int(pidfile.read_text())
    child = sup.pid("stubborn")
    codes = sup.stop()
    assert codes["stubborn"] == -9
    for pid in (child, grandchild):
        deadline = time.monotonic() + 5
        while psutil.pid_exists(pid) and time.monotonic() < deadline:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                break
            time.sleep(0.05)
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_duplicate_names_and_empty_commands_are_rejected():
    with pytest.raises(ValueError, match="unique"):
        Supervisor([ChildSpec("a", ("true",)), ChildSpec("a", ("true",))])
    with pytest.raises(ValueError, match="empty command"):
        Supervisor([ChildSpec("a", ())])


def test_stale_shm_files_are_found_and_held_ones_kept(tmp_path):
    names = [
        "fastrtps_0123abcd",
        "fastrtps_0123abcd_el",
        "fastrtps_port7411",
        "fastrtps_port7411_el",
        "sem.fastrtps_port7411_mutex",
        "fast_datasharing_01.0f.aa_0.1.2",
        "fastrtps_live",
        "fastrtps_live_el",
        "fastrtps_locked",
        "fastrtps_locked_el",
        "unrelated_file",
    ]
    for n in names:
        (tmp_path / n).write_bytes(b"x")
    held = open(tmp_path / "fastrtps_live")  # a live process (this one) still uses it
    lock_fd = os.open(tmp_path / "fastrtps_locked_el", os.O_RDONLY)
    # flock from another open file description, as Fast DDS does in the owning process
    fcntl.flock(lock_fd, fcntl.LOCK_EX)
    try:
        # _open_shm_paths would see our fd on fastrtps_locked_el; close nothing, but check
        # the live segment and unrelated files stay
        stale = {p.name for p in stale_fastdds_shm(tmp_path)}
        assert "unrelated_file" not in stale
        assert "fastrtps_live" not in stale and "fastrtps_live_el" not in stale
        assert "fastrtps_locked" not in stale
        assert stale == {
            "fastrtps_0123abcd",
            "fastrtps_0123abcd_el",
            "fastrtps_port7411",
            "fastrtps_port7411_el",
            "sem.fastrtps_port7411_mutex",
            "fast_datasharing_01.0f.aa_0.1.2",
        }
        assert stale_fastdds_shm(tmp_path, newer_than=time.time() + 60) == []
        # old files count again when our children were seen using them
        seen = stale_fastdds_shm(tmp_path, newer_than=time.time() + 60, names=["fastrtps_port7411"])
        assert [p.name for p in seen] == ["fastrtps_port7411"]
        removed = {p.name for p in remove_stale_fastdds_shm(tmp_path)}
        assert removed == stale
        assert (tmp_path / "fastrtps_live").exists() and (tmp_path / "unrelated_file").exists()
    finally:
        held.close()
        os.close(lock_fd)
