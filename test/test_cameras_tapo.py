"""Tapo pan/tilt logic and camera against an in-process double speaking pytapo's API."""

from __future__ import annotations

import itertools
import math
import time

import pytest
from tapo_double import FakeTapo, NetError, pytapo_error

from saccade_ros.cameras.base import JointLimits
from saccade_ros.cameras.tapo import TapoCamera, make_camera
from saccade_ros.cameras.tapo_config import TapoConfig
from saccade_ros.cameras.tapo_ptz import Calibrate, Connect, Move

DEG = math.radians(1.0)


class Clock:
    def __init__(self, t=1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def make(cfg_kw=None, fake=None, factory=None):
    base = dict(
        host="192.0.2.10",
        control_password="cloud-pw",
        rtsp_user="cam",
        rtsp_password="cam-pw",
        pan_speed=math.radians(30),
        tilt_speed=math.radians(20),
        move_latency=0.5,
        settle_time=0.2,
        min_step=2 * DEG,
        calibration_time=20.0,
    )
    base.update(cfg_kw or {})
    cfg = TapoConfig(**base)
    fake = fake or FakeTapo()
    clock = Clock()
    cam = TapoCamera(
        cfg,
        clock=clock,
        client_factory=factory or (lambda c: fake),
        threaded=False,
        start_reader=False,
    )
    return cam, fake, clock


def settle(cam, clock, seconds=60.0, dt=0.1):
    """Run the worker step by step on the fake clock until idle (bounded)."""
    for _ in range(int(seconds / dt)):
        cam.process()
        clock.t += dt
        if not cam.read_state(0).moving and not cam.ptz.has_work():
            return
    raise AssertionError("did not settle")


def test_startup_calibration_then_ready_at_home():
    cam, fake, clock = make()
    assert isinstance(cam.process(), Connect)
    assert isinstance(cam.process(), Calibrate)
    assert fake.calls == [("calibrateMotor",)]
    clock.t += 10.0
    assert cam.read_state(0).moving  # the 20 s sweep is running
    assert cam.diagnostics()["ptz_state"] == "calibrating"
    cam.command(0.3, 0.0, 0)
    assert cam.process() is None  # commands wait for the calibration
    clock.t += 10.1
    s = cam.read_state(0)
    assert not s.moving and (s.pan, s.tilt) == (0.0, 0.0)
    assert cam.diagnostics()["ptz_zeroed"] is True


def test_absolute_targets_become_relative_moves_with_design_signs():
    cam, fake, clock = make({"calibrate_on_start": False})
    cam.process()  # connect
    cam.command(30 * DEG, 10 * DEG, 0)  # turn left 30°, tilt down 10°
    action = cam.process()
    assert isinstance(action, Move)
    assert fake.calls[-1] == ("moveMotor", -30, -10)  # pytapo: x+ = right, y+ = up
    settle(cam, clock)
    cam.command(10 * DEG, 10 * DEG, 0)  # 20° back to the right, tilt unchanged
    cam.process()
    assert fake.calls[-1] == ("moveMotor", 20, 0)
    settle(cam, clock)
    s = cam.read_state(0)
    assert s.pan == pytest.approx(10 * DEG) and s.tilt == pytest.approx(10 * DEG)
    assert fake.true_pan_tilt() == pytest.approx((s.pan, s.tilt))


def test_inverted_mount_flips_axes():
    cam, fake, _ = make({"calibrate_on_start": False, "invert_pan": True, "invert_tilt": True})
    cam.process()
    cam.command(30 * DEG, 10 * DEG, 0)
    cam.process()
    assert fake.calls[-1] == ("moveMotor", 30, 10)


def test_move_time_model_reports_moving_and_interpolates():
    cam, _, clock = make({"calibrate_on_start": False})
    cam.process()
    t0 = clock.t
    cam.command(60 * DEG, 0.0, 0)  # 60° at 30°/s = 2 s, after 0.5 s latency, + 0.2 s settle
    cam.process()
    clock.t = t0 + 0.25
    s = cam.read_state(0)
    assert s.moving and s.pan == pytest.approx(0.0)  # not started yet (latency)
    clock.t = t0 + 1.5
    s = cam.read_state(0)
    assert s.moving and s.pan == pytest.approx(30 * DEG)  # half way
    assert s.pan_velocity == pytest.approx(math.radians(30))
    clock.t = t0 + 2.6
    s = cam.read_state(0)
    assert s.moving and s.pan == pytest.approx(60 * DEG)  # arrived, settling
    assert s.pan_velocity == 0.0
    clock.t = t0 + 2.75
    assert not cam.read_state(0).moving
    assert cam.diagnostics()["ptz_state"] == "ready"


def test_steps_below_the_minimum_are_not_sent():
    cam, fake, clock = make({"calibrate_on_start": False})
    cam.process()
    cam.command(1 * DEG, 0.0, 0)  # below the 2° minimum
    assert cam.process() is None and fake.calls == []
    cam.command(1 * DEG, 5 * DEG, 0)  # only tilt moves
    cam.process()
    assert fake.calls[-1] == ("moveMotor", 0, -5)
    settle(cam, clock)
    cam.command(3.4 * DEG, 5 * DEG, 0)  # rounded to whole degrees
    cam.process()
    assert fake.calls[-1] == ("moveMotor", -3, 0)
    settle(cam, clock)
    # The estimate follows what was sent (3°), so the residual is bounded by the rounding.
    assert cam.read_state(0).pan == pytest.approx(3 * DEG)


def test_targets_are_clamped_and_the_newest_wins_while_busy():
    limits = JointLimits(-math.radians(90), math.radians(90), -0.2, 0.2)
    cam, fake, clock = make({"calibrate_on_start": False, "limits": limits})
    cam.process()
    cam.command(20 * DEG, 0.0, 0)
    cam.process()
    cam.command(40 * DEG, 0.0, 0)  # superseded before it is sent
    cam.command(5.0, 1.0, 0)  # out of limits: clamped to pan 90°, tilt 0.2 rad
    assert cam.process() is None  # still moving
    settle(cam, clock)
    assert [c for c in fake.calls if c[0] == "moveMotor"] == [
        ("moveMotor", -20, 0),
        ("moveMotor", -70, -round(math.degrees(0.2))),
    ]


def test_target_beyond_the_mechanical_range_is_dropped_after_one_rezero():
    # Soft limits wider than the mechanics (±175° vs the camera's ±170°): a user mistake.
    lim = JointLimits(-math.radians(175), math.radians(175), -0.5, 0.5)
    cam, fake, clock = make({"calibrate_on_start": False, "limits": lim})
    cam.process()
    cam.command(math.radians(-175), 0.0, 0)  # x = +175 -> end stop at 170
    cam.process()
    assert cam.diagnostics()["ptz_end_stops"] == 1
    assert "end stop" in cam.diagnostics()["ptz_error"]
    assert cam.diagnostics()["ptz_zeroed"] is False
    assert isinstance(cam.process(), Calibrate)  # re-zero
    assert fake.x == 0.0
    settle(cam, clock)
    # The same target is retried once from home, hits the stop again, and is dropped with
    # advice; the camera is re-zeroed once more so that the estimate is right again.
    diag = cam.diagnostics()
    assert "outside the camera's mechanical range" in diag["ptz_error"]
    assert "pan_min/pan_max" in diag["ptz_error"]
    assert fake.calls.count(("calibrateMotor",)) == 2
    cam.command(math.radians(-90), 0.0, 0)  # a reachable target works again
    settle(cam, clock)
    assert fake.true_pan_tilt()[0] == pytest.approx(cam.read_state(0).pan)
    assert cam.read_state(0).pan == pytest.approx(math.radians(-90))


def test_end_stop_retry_succeeds_when_only_the_estimate_had_drifted():
    fake = FakeTapo(x_range=(-170, 170))
    cam, fake, clock = make({"calibrate_on_start": False}, fake=fake)
    cam.process()
    fake.x = 150.0  # truth: far right; the estimate still says 0
    cam.command(math.radians(-40), 0.0, 0)  # x = +40 -> hits the stop at 170
    settle(cam, clock)
    assert fake.calls[-3:] == [("moveMotor", 40, 0), ("calibrateMotor",), ("moveMotor", 40, 0)]
    assert cam.read_state(0).pan == pytest.approx(math.radians(-40))
    assert fake.true_pan_tilt()[0] == pytest.approx(math.radians(-40))
    assert cam.diagnostics()["ptz_error"] == ""


def test_wrong_credentials_stop_login_attempts_with_advice():
    calls = []

    def factory(cfg):
        calls.append(cfg)
        raise Exception("Invalid authentication data")

    cam, _, clock = make(factory=factory)
    cam.process()
    for _ in range(50):
        clock.t += 10.0
        cam.process()
    assert len(calls) == 1  # never hammer: the camera locks out repeated failed logins
    diag = cam.diagnostics()
    assert diag["ptz_state"] == "failing: credentials"
    assert "control_password" in diag["ptz_error"] and "Third-Party" in diag["ptz_error"]
    assert "cloud-pw" not in diag["ptz_error"]
    assert cam.read_state(0).moving is False  # frames + a still estimate keep flowing


def test_unreachable_camera_is_retried_with_backoff():
    calls = []

    def factory(cfg):
        calls.append(clock.t)
        raise NetError("HTTPSConnectionPool(host='192.0.2.10', port=443): Max retries exceeded")

    cam, _, clock = make({"retry_initial": 1.0, "retry_max": 4.0}, factory=factory)
    for _ in range(200):
        cam.process()
        clock.t += 0.1
    gaps = [round(b - a, 1) for a, b in itertools.pairwise(calls)]
    assert gaps[:4] == [1.0, 2.0, 4.0, 4.0]
    diag = cam.diagnostics()
    assert diag["ptz_state"] == "connecting"
    assert diag["ptz_error"].startswith("192.0.2.10 is unreachable")


def test_firmware_refusing_moves_keeps_the_driver_alive():
    cam, fake, clock = make({"calibrate_on_start": False})
    cam.process()
    fake.fail_next = [pytapo_error(-64324)]  # privacy mode on
    cam.command(20 * DEG, 0.0, 0)
    cam.process()
    assert "privacy mode" in cam.diagnostics()["ptz_error"]
    assert cam.read_state(0).pan == 0.0  # the failed move did not move the estimate
    clock.t += 1.0
    assert cam.process() is None  # waits before retrying
    clock.t += 5.0
    cam.process()  # privacy turned off: the same target goes through
    assert fake.calls[-1] == ("moveMotor", -20, 0)
    settle(cam, clock)
    assert cam.diagnostics()["ptz_error"] == ""
    fake.fail_next = [pytapo_error(-40999, msg="SOMETHING_NEW")]
    cam.command(0.0, 0.0, 0)
    cam.process()
    assert "refused" in cam.diagnostics()["ptz_error"]
    cam.command(10 * DEG, 0.0, 0)  # the next target is still tried (from 20°: 10° right)
    clock.t += 5.1
    cam.process()
    assert fake.calls[-1] == ("moveMotor", 10, 0)


def test_camera_without_motor_disables_pan_tilt_only():
    cam, fake, clock = make({"calibrate_on_start": False})
    cam.process()
    fake.fail_next = [pytapo_error(-40106)]
    cam.command(20 * DEG, 0.0, 0)
    cam.process()
    cam.command(30 * DEG, 0.0, 0)
    clock.t += 100
    assert cam.process() is None
    assert cam.diagnostics()["ptz_state"] == "failing: unsupported"


def test_threaded_worker_executes_commands_and_closes():
    fake = FakeTapo()
    cfg = TapoConfig(host="192.0.2.10", calibrate_on_start=False, move_latency=0.0,
                     settle_time=0.0, pan_speed=10.0)  # fmt: skip
    cam = TapoCamera(cfg, client_factory=lambda c: fake, start_reader=False)
    try:
        cam.command(10 * DEG, 0.0, 0)
        deadline = time.monotonic() + 2.0
        while not fake.calls and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fake.calls == [("moveMotor", -10, 0)]
        assert cam.read_frame(0) is None  # stream not started
    finally:
        cam.close()


def test_make_camera_fails_fast_when_nothing_answers():
    from rtsp_server import free_tcp_port

    port = free_tcp_port()
    with pytest.raises(OSError, match="camera unreachable"):
        make_camera({"tapo.host": "127.0.0.1", "tapo.rtsp_port": port})
