"""The timing rule: pose at capture from joint-state history; moving/stale/out-of-order frames."""

import math

import pytest

from saccade_ros.cameras.base import PanTiltState
from saccade_ros.planning.timing import JointHistory, TimingConfig


def history_with_move(move_start=1.0, move_end=1.5, rate=50):
    """Still at pan 0 until move_start, ramp to pan 0.5 by move_end, still afterwards."""
    h = JointHistory(TimingConfig(dwell_time=0.2, max_age=2.9, history_duration=3.0))
    for i in range(int(3.0 * rate)):
        t = i / rate
        frac = min(max((t - move_start) / (move_end - move_start), 0.0), 1.0)
        vel = 1.0 if move_start < t < move_end else 0.0
        h.add(PanTiltState(0.5 * frac, 0.1, t, vel, 0.0, vel > 0))
    return h


def test_pose_is_looked_up_at_the_stamp():
    h = history_with_move()
    v = h.evaluate(0.9)
    assert v.accepted and v.pan == pytest.approx(0.0) and v.tilt == pytest.approx(0.1)
    v = h.evaluate(2.0)
    assert v.accepted and v.pan == pytest.approx(0.5)


@pytest.mark.parametrize("stamp", [1.2, 1.45, 1.6])
def test_frames_while_moving_or_within_dwell_are_ignored(stamp):
    v = history_with_move().evaluate(stamp)
    assert v.kind == "moving" and "moving" in v.reason


def test_position_drift_without_velocity_counts_as_moving():
    h = JointHistory(TimingConfig(dwell_time=0.2))
    for i in range(100):
        h.add(PanTiltState(0.0 if i < 50 else 0.05, 0.0, i * 0.02))  # a jump at t=1.0
    assert h.evaluate(1.1).kind == "moving"
    assert h.evaluate(1.5).accepted


def test_stale_out_of_order_and_no_states():
    h = JointHistory()
    assert h.evaluate(1.0).kind == "no_joint_states"
    h = history_with_move()
    assert h.evaluate(0.5, now=4.0).kind == "stale"  # older than max_age
    assert h.evaluate(2.5).accepted
    v = h.evaluate(2.4)
    assert v.kind == "out_of_order" and "not newer" in v.reason
    assert h.evaluate(3.5).kind == "stale"  # joint states lag behind
    assert h.evaluate(math.nan).kind == "stale"


def test_stamp_older_than_history_is_stale():
    h = JointHistory(TimingConfig(max_age=10.0, history_duration=12.0))
    for i in range(10):
        h.add(PanTiltState(0.0, 0.0, 5.0 + i * 0.05))
    v = h.evaluate(4.0)
    assert v.kind == "stale" and "history" in v.reason


def test_bad_joint_states_are_rejected():
    h = JointHistory()
    assert h.add(PanTiltState(0.0, 0.0, 1.0)) is None
    assert "out of order" in h.add(PanTiltState(0.0, 0.0, 0.5))
    assert "non-finite" in h.add(PanTiltState(math.nan, 0.0, 2.0))
    assert len(h) == 1


def still(h, t0, t1, rate=50, pan=0.0):
    """Add a still camera at ``pan`` from t0 to t1; return the reasons of the rejected states."""
    reasons = []
    for i in range(round((t1 - t0) * rate)):
        problem = h.add(PanTiltState(pan, 0.1, t0 + i / rate))
        if problem:
            reasons.append(problem)
    return reasons


FUTURE = 2.0**31 - 1  # the largest builtin_interfaces/Time sec


def test_one_joint_state_from_the_future_is_dropped_without_stalling():
    h = JointHistory(TimingConfig(dwell_time=0.2))
    assert still(h, 0.0, 1.0) == []
    assert "held until a later stamp confirms it" in h.add(PanTiltState(9.0, 9.0, FUTURE))
    assert still(h, 1.0, 2.0) == []  # the next state continues the history: outlier dropped
    assert h.latest.stamp == pytest.approx(1.98) and h.resets == 0
    v = h.evaluate(1.9, now=1.95)
    assert v.accepted and v.pan == 0.0


def test_a_jump_ahead_confirmed_by_the_next_state_is_kept():
    h = JointHistory(TimingConfig(dwell_time=0.2, max_jump=1.0))
    still(h, 0.0, 1.0)
    assert "held" in h.add(PanTiltState(0.0, 0.1, 10.0))  # e.g. a driver that paused 9 s
    assert still(h, 10.02, 11.0) == []
    assert h.latest.stamp == pytest.approx(10.98) and h.evaluate(10.9).accepted


def test_a_first_joint_state_from_the_future_restarts_the_history_after_reset_after():
    h = JointHistory(TimingConfig(dwell_time=0.2, reset_after=10))
    assert h.add(PanTiltState(0.0, 0.1, FUTURE)) is None  # nothing to compare it with
    reasons = still(h, 0.0, 1.0)
    assert len(reasons) == 9 and all("out of order" in r for r in reasons)
    assert "9 in a row; the history restarts after 10" in reasons[-1]
    assert h.resets == 1 and "10 joint states in a row were older" in h.reset_reason
    assert "restarted at 0.180" in h.reset_reason
    assert h.latest.stamp == pytest.approx(0.98) and h.evaluate(0.9, now=0.95).accepted


def test_a_clock_step_back_restarts_the_history_and_the_detection_watermark():
    h = JointHistory(TimingConfig(dwell_time=0.2, max_age=2.0, reset_after=5))
    still(h, 100.0, 101.0)
    assert h.evaluate(100.9).accepted  # watermark at 100.9
    reasons = still(h, 97.0, 98.0)  # the robot's clock stepped back 3 s
    assert len(reasons) == 4 and h.resets == 1 and "stepped back" in h.reset_reason
    v = h.evaluate(97.9)  # older than the old watermark, yet accepted: it was reset
    assert v.accepted, v.reason


def test_duplicate_stamps_are_rejected_but_never_restart_the_history():
    h = JointHistory(TimingConfig(reset_after=3))
    still(h, 0.0, 1.0)
    for _ in range(10):
        assert "duplicate" in h.add(PanTiltState(0.0, 0.1, h.latest.stamp))
    assert h.resets == 0 and len(h) == 50


def test_history_is_bounded():
    h = JointHistory(TimingConfig(history_duration=2.0), capacity=1000)
    for i in range(500):
        h.add(PanTiltState(0.0, 0.0, i * 0.02))
    assert len(h) <= 2.0 / 0.02 + 3


def test_invalid_config():
    with pytest.raises(ValueError, match="history_duration"):
        TimingConfig(max_age=10.0, history_duration=5.0)
    with pytest.raises(ValueError, match="dwell_time"):
        TimingConfig(dwell_time=-1.0)
    with pytest.raises(ValueError, match="max_jump"):
        TimingConfig(max_jump=0.0)
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="reset_after"):
            TimingConfig(reset_after=bad)


def test_settled_at_is_the_settle_rule_without_age_order_or_watermark():
    h = history_with_move()
    assert h.settled_at(2.5).accepted
    assert h.settled_at(2.4).accepted  # no out-of-order watermark: the history is not changed
    assert h.evaluate(2.4).accepted
    assert h.settled_at(1.2).kind == "moving"
    assert h.settled_at(0.1).kind == "stale"  # the dwell window starts before the history
    assert h.settled_at(3.5).kind == "stale"  # joint states lag the stamp
    assert JointHistory().settled_at(1.0).kind == "no_joint_states"
