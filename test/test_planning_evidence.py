"""The per-message decision core shared by aif_planner and replay: clean -> timing -> decide."""

import numpy as np
import pytest

from saccade_ros.cameras.base import JointLimits, PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.evidence import (
    INVALID,
    REJECTED,
    EvidencePipeline,
    StallMonitor,
    clean_detections,
)
from saccade_ros.planning.model import PlannerConfig
from saccade_ros.planning.timing import MOVING, NO_JOINT_STATES, OUT_OF_ORDER, STALE, TimingConfig

G = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)  # blocks of 1/3 x 1/4 rad, FOV 3 x 3
LIMITS = JointLimits(-1.0, 1.0, 0.0, 1.0)
TIMING = TimingConfig(dwell_time=0.1, max_age=0.5, history_duration=2.0)


def box(x: float, y: float = 0.5, score: float = 0.9, cls: int = 0) -> Detections:
    return Detections(np.array([[x - 0.03, y - 0.05, x + 0.03, y + 0.05]]), [score], [cls])


def settled(pan: float, tilt: float, until: float = 1.0, mode: str = "track") -> EvidencePipeline:
    """A pipeline whose camera stood still at (pan, tilt) from t = 0 to ``until`` (50 Hz)."""
    core = EvidencePipeline(G, PlannerConfig(mode=mode), TIMING, LIMITS)
    for t in np.arange(0.0, until + 1e-9, 0.02):
        assert core.add_joint_state(PanTiltState(pan, tilt, float(t))) is None
    return core


def test_clean_up_drops_invalid_rows_and_clips_boxes_without_editing_input():
    xyxy = np.array(
        [[np.nan, 0.1, 0.2, 0.2], [0.5, 0.1, 0.4, 0.2], [-0.5, 0.2, 0.4, 1.3],
         [0.4, 0.4, 0.6, 0.6], [0.1, 0.1, 0.2, 0.2]],
        np.float32,
    )  # fmt: skip
    det = Detections(xyxy, [0.9, 0.9, 0.8, 0.7, 1.5], [0, 0, 0, 0, 0])
    c = clean_detections(det)
    assert (c.rejected, c.received, len(c.det), c.outside_image) == (3, 5, 2, True)
    assert c.reasons == "1 non-finite, 1 x2 < x1 or y2 < y1, 1 score outside [0, 1]"
    np.testing.assert_allclose(c.det.xyxy[0], [0.0, 0.2, 0.4, 1.0], atol=1e-7)
    assert c.det.score.tolist() == pytest.approx([0.8, 0.7])
    assert np.isnan(det.xyxy[0, 0]) and det.xyxy[2, 0] == -0.5  # the input is untouched
    # rounding noise at the border is clipped silently; clean input is passed through
    tiny = clean_detections(Detections([[-1e-4, 0.0, 0.5, 1.0 + 1e-4]], [0.5], [0]))
    assert not tiny.outside_image and tiny.rejected == 0 and tiny.reasons == ""
    assert tiny.det.xyxy.min() == 0.0 and tiny.det.xyxy.max() == 1.0
    ok = box(0.5)
    assert clean_detections(ok).det is ok and not clean_detections(Detections.empty()).rejected


def test_evidence_is_for_the_pose_of_capture_not_the_commanded_angles():
    # the camera settled 0.4 block left of fixation 7's commanded angles; a person at
    # x = 0.4 is then in block 6, although at the commanded angles it would be in block 7
    pan, tilt = G.fixation_angles(7)
    pose = (pan + 0.4 * G.block_pan, tilt)
    core = settled(*pose)
    out = core.process(box(0.4), stamp=0.9, now=0.95)
    assert out.decided and out.fixation == 7 and out.pose == pytest.approx(pose)
    assert out.target == 6  # track mode turns to where the person really is
    assert out.command == G.fixation_angles(6)
    reference = Agent(G, PlannerConfig(mode="track"))
    assert reference.observe_at(*pose, box(0.4)) == 6
    np.testing.assert_array_equal(core.agent.belief, reference.belief)
    assert Agent(G, PlannerConfig(mode="track")).observe(7, box(0.4)) == 7  # the old replay


def test_frames_the_timing_rule_rejects_leave_the_belief_alone():
    core = EvidencePipeline(G, PlannerConfig(), TIMING, LIMITS)
    out = core.process(box(0.5), stamp=0.5)
    assert out.kind == NO_JOINT_STATES and not out.decided and out.command is None
    assert core.start_target() is None
    for i in range(50):  # moving at 1 rad/s until t = 0.5, then still
        t = i * 0.02
        core.add_joint_state(PanTiltState(min(t, 0.5), 0.4, t, 1.0 if t < 0.5 else 0.0))
    assert core.start_target() == G.nearest_fixation(0.5, 0.4)
    before = core.agent.belief.copy()
    assert core.process(box(0.5), stamp=0.55, now=0.98).kind == MOVING
    assert core.process(box(0.5), stamp=0.2, now=0.98).kind == STALE
    assert core.process(box(0.5), stamp=0.9, now=0.98).decided
    assert core.process(box(0.5), stamp=0.85, now=0.98).kind == OUT_OF_ORDER
    assert core.agent.decisions == 1
    assert not np.array_equal(core.agent.belief, before)


@pytest.mark.parametrize("pose", [(1.45, -0.45), (-1.45, 1.45), (0.99, 0.01)])
def test_commands_stay_inside_the_joint_limits(pose):
    limits = JointLimits(-0.8, 0.8, 0.1, 0.9)  # tighter than the grid
    core = EvidencePipeline(G, PlannerConfig(mode="search"), TIMING, limits)
    for t in np.arange(0.0, 1.0, 0.02):
        core.add_joint_state(PanTiltState(*pose, float(t)))
    for i in range(5):
        out = core.process(box(0.5, cls=1), stamp=0.5 + 0.1 * i, now=0.99)
        assert out.decided
        pan, tilt = out.command
        assert -0.8 <= pan <= 0.8 and 0.1 <= tilt <= 0.9
        assert out.command == limits.clamp(*G.fixation_angles(out.target))


def test_an_observation_the_agent_refuses_is_an_outcome_not_a_crash(monkeypatch):
    core = settled(*G.fixation_angles(7))

    def refuse(*_):
        raise ValueError("cell_conf contains non-finite values")

    monkeypatch.setattr(core.agent, "observe_at", refuse)
    out = core.process(box(0.5), stamp=0.9, now=0.95)
    assert out.kind == REJECTED and "non-finite" in out.reason and out.command is None


def test_bad_joint_states_are_reported():
    core = settled(0.0, 0.5)
    assert "out of order" in core.add_joint_state(PanTiltState(0.0, 0.5, 0.5))
    assert "non-finite" in core.add_joint_state(PanTiltState(float("nan"), 0.5, 2.0))


def pixel_box() -> Detections:
    return Detections(np.array([[310.0, 200.0, 330.0, 260.0]]), [0.9], [0])


def invalid_messages() -> dict[str, Detections]:
    """One-box and mixed messages the clean-up must reject rows of."""
    nan_score = Detections(np.array([[0.45, 0.4, 0.55, 0.6]]), [np.nan], [0])
    half_pixel = Detections(np.array([[0.45, 0.4, 64.0, 0.6]]), [0.9], [0])
    mixed = Detections(
        np.array([[0.1, 0.4, 0.2, 0.6], [0.45, 0.4, 0.55, 0.6]]), [0.8, np.nan], [0, 0]
    )
    return {"nan score": nan_score, "pixels": pixel_box(), "x2 in pixels": half_pixel,
            "one valid, one NaN": mixed}  # fmt: skip


@pytest.mark.parametrize("name", list(invalid_messages()))
def test_a_message_with_rejected_rows_is_skipped_and_the_belief_does_not_move(name):
    core = settled(*G.fixation_angles(7), until=2.0, mode="search")
    first = core.process(box(0.5, score=1.0), stamp=1.8, now=1.99)
    assert first.decided
    confirmed = int(np.argmax(core.agent.belief))
    assert core.agent.belief[confirmed] > 0.999
    before, decisions = core.agent.belief.copy(), core.agent.decisions
    out = core.process(invalid_messages()[name], stamp=1.9, now=1.99)
    assert out.kind == INVALID and not out.decided and out.command is None
    assert "skipping the whole message" in out.reason and out.cleaned.rejected >= 1
    np.testing.assert_array_equal(core.agent.belief, before)
    assert core.agent.decisions == decisions
    # the skipped frame did not advance the out-of-order watermark
    assert core.process(box(0.5, score=1.0), stamp=1.85, now=1.99).decided


def test_rejected_rows_are_counted_by_reason():
    det = Detections(
        np.array([[0.1, 0.1, 0.2, 0.2], [np.nan, 0.1, 0.2, 0.2], [310, 200, 330, 260],
                  [0.2, 0.2, 90.0, 0.3], [0.5, 0.5, 0.4, 0.6], [1.2, 0.1, 1.4, 0.2]]),
        [0.5, 0.5, 0.5, 0.5, 0.5, 0.5],
        [0, 0, 0, 0, 0, 0],
    )  # fmt: skip
    c = clean_detections(det)
    assert (c.rejected, c.received, len(c.det)) == (5, 6, 1)
    assert c.reasons == (
        "1 non-finite, 1 x2 < x1 or y2 < y1, 2 not normalised (a coordinate more than 0.5 "
        "outside [0, 1]), 1 entirely outside the image"
    )


@pytest.mark.parametrize("pan", [1e308, -1e308, 100.0, 1.51])
def test_joint_states_far_outside_the_limits_are_rejected_not_rounded(pan):
    fresh = EvidencePipeline(G, PlannerConfig(), TIMING, LIMITS)
    problem = fresh.add_joint_state(PanTiltState(pan, 0.5, 1.0))
    assert "outside the joint limits [-1.0000, 1.0000] rad" in problem
    assert f"pan {pan:.6g} rad" in problem
    assert fresh.start_target() is None and len(fresh.history) == 0
    core = settled(*G.fixation_angles(7))
    assert "outside the joint limits" in core.add_joint_state(PanTiltState(pan, 0.5, 1.01))
    out = core.process(box(0.5), stamp=0.95, now=1.0)  # the running pipeline keeps deciding
    assert out.decided and out.command == LIMITS.clamp(*G.fixation_angles(out.target))
    # within the tolerance the camera overshoots the grid edge, and the state is kept
    assert core.add_joint_state(PanTiltState(1.4, 0.5, 1.02)) is None


def test_stall_monitor_names_why_decisions_stopped():
    mon = StallMonitor(stall_after=2.0)
    assert mon.stall(0.0) is None
    mon.detection(0.0, "accepted")
    for i in range(1, 31):  # 3 s of rejected frames at 10 Hz
        mon.detection(0.1 * i, STALE, f"detection stamp is {i} s old")
        if i % 3 == 0:
            mon.joint_state_rejected("joint state stamp 1.000 is not newer (out of order)")
    mon.detection(3.05, MOVING, "camera moving")
    text = mon.stall(3.1)
    assert text.startswith("no decision for 3.0 s while detections arrive: 31 detection")
    assert "(30 stale, 1 moving; last stale: detection stamp is 30 s old)" in text
    assert "10 joint state(s) rejected since the last decision (last: joint state" in text
    assert mon.stall(5.2) is None  # detections stopped arriving: not a stall of ours
    mon.detection(5.3, STALE, "old")  # a new run after the gap
    assert mon.stall(6.0) is None
    mon.detection(7.3, STALE, "old")
    assert mon.stall(7.4).startswith("no decision for 2.1 s while detections arrive: 2 ")
    mon.detection(7.5, "accepted")
    assert mon.stall(7.6) is None
    with pytest.raises(ValueError, match="stall_after"):
        StallMonitor(0.0)
