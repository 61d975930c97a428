"""The per-message decision core shared by aif_planner and replay: clean -> timing -> decide."""

import numpy as np
import pytest

from saccade_ros.cameras.base import JointLimits, PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.evidence import REJECTED, EvidencePipeline, clean_detections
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
    assert (c.dropped, c.received, len(c.det), c.outside_image) == (3, 5, 2, True)
    np.testing.assert_allclose(c.det.xyxy[0], [0.0, 0.2, 0.4, 1.0], atol=1e-7)
    assert c.det.score.tolist() == pytest.approx([0.8, 0.7])
    assert np.isnan(det.xyxy[0, 0]) and det.xyxy[2, 0] == -0.5  # the input is untouched
    # rounding noise at the border is clipped silently; clean input is passed through
    tiny = clean_detections(Detections([[-1e-4, 0.0, 0.5, 1.0 + 1e-4]], [0.5], [0]))
    assert not tiny.outside_image and tiny.dropped == 0
    assert tiny.det.xyxy.min() == 0.0 and tiny.det.xyxy.max() == 1.0
    ok = box(0.5)
    assert clean_detections(ok).det is ok and not clean_detections(Detections.empty()).dropped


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


@pytest.mark.parametrize("pose", [(5.0, -3.0), (-5.0, 3.0), (0.99, 0.01)])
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
