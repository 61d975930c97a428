"""The job's model (docs/planner.md "The job's model"): B with time, partial visibility,
tempered evidence, persistent position, hunt mode, target choice, fine pointing, the twitch."""

import math

import numpy as np
import pytest

from saccade_ros.cameras.base import JointLimits, PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.evidence import EvidencePipeline
from saccade_ros.planning.inference import infer_states, predict_states, sigmoid
from saccade_ros.planning.model import PlannerConfig, build_model
from saccade_ros.planning.pointing import Pointer
from saccade_ros.planning.timing import TimingConfig
from saccade_ros.profiles import find_profile, load_params_file, node_params

DEG = math.pi / 180.0
# the sim profile's grid: 9 x 4 blocks of 20 x 15 deg, FOV 3 x 3 (hfov 60, vfov 45 deg)
SIM = GridGeometry.from_fov(-90 * DEG, 90 * DEG, -30 * DEG, 30 * DEG, 60 * DEG, 45 * DEG)
SIM_LIMITS = JointLimits(-90 * DEG, 90 * DEG, -30 * DEG, 30 * DEG)


def job_config(**overrides) -> PlannerConfig:
    """The planner of config/sim.yaml (the default profile) as the node builds it."""
    from saccade_ros.nodes.aif_planner import PARAMETERS, configs_from_parameters

    values = {p.name: p.default for p in PARAMETERS}
    values.update(node_params(load_params_file(find_profile("sim")), "aif_planner"))
    _, planner, _, _ = configs_from_parameters(values)
    return PlannerConfig(**{**planner.__dict__, **overrides})


def conf_at(g: GridGeometry, fixation: int, scene: dict[int, float]) -> np.ndarray:
    table = g.fov_blocks()[fixation]
    return np.array([scene.get(int(b), 0.0) if b >= 0 else 0.0 for b in table])


def test_the_default_profile_is_the_job():
    cfg = job_config()
    assert cfg.mode == "hunt" and cfg.fine_pointing and cfg.partial_visibility
    assert cfg.relax_time > 0 and cfg.target_speed > 0 and cfg.hit_rate < 1.0
    assert cfg.false_alarm_rate > 0 and cfg.persistent_position and cfg.evidence_time > 0
    # the paper's model is the dataclass default: nothing of the job is on
    paper = PlannerConfig()
    assert paper.mode == "search" and paper.relax_time == paper.target_speed == 0.0
    assert (paper.hit_rate, paper.false_alarm_rate) == (1.0, 0.0) and not paper.fine_pointing


# --- B with time -----------------------------------------------------------------------
def test_relaxation_is_per_elapsed_time_not_per_decision():
    m = build_model(SIM, PlannerConfig(relax_time=10.0))
    x = np.linspace(-30.0, 30.0, SIM.num_blocks)
    once = predict_states(m, x, 2.0)
    twice = predict_states(m, predict_states(m, x, 1.0), 1.0)
    np.testing.assert_allclose(once, twice, atol=1e-9)
    q = sigmoid(predict_states(m, x, 10.0))
    expected = 0.5 + (sigmoid(x) - 0.5) * math.exp(-1.0)  # toward prior_present
    np.testing.assert_allclose(q, expected, atol=1e-12)
    # the paper (no relax_time, no speed, no decay): B is the identity
    paper = build_model(SIM, PlannerConfig())
    np.testing.assert_array_equal(predict_states(paper, x, 5.0), x)


def test_spreading_moves_a_target_to_its_neighbours_at_its_speed():
    speed = 10 * DEG
    m = build_model(SIM, PlannerConfig(target_speed=speed, prior_present=0.01))
    M = m.spread_matrix(0.5)
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    np.testing.assert_allclose(M.sum(axis=0), 1.0, atol=1e-12)  # doubly stochastic
    np.testing.assert_allclose(m.spread_matrix(0.2) @ m.spread_matrix(0.3), M, atol=1e-12)
    block = 2 * SIM.K + 4  # (k 4, l 2): pan 0, tilt 7.5 deg
    x = np.full(SIM.num_blocks, -30.0)
    x[block] = 30.0
    q = sigmoid(predict_states(m, x, 0.1))
    rate = 0.5 * speed / SIM.block_pan  # to each neighbour along pan
    assert q[block - 1] == pytest.approx(rate * 0.1, rel=0.05)
    assert q[block + 1] == pytest.approx(rate * 0.1, rel=0.05)
    assert q[block - SIM.K] < 1e-9  # no tilt speed: nothing spreads up or down
    assert q.sum() == pytest.approx(sigmoid(x).sum(), rel=1e-9)  # mass is conserved


def test_unseen_blocks_draw_the_camera_back_instead_of_parking():
    # an empty room: the paper's search parks on block 0 once everything was seen; with
    # relaxation the camera keeps patrolling
    def fixations(cfg: PlannerConfig, steps: int = 120) -> list[int]:
        agent, fixation, out = Agent(SIM, cfg, fixation=22), 22, []
        for i in range(steps):
            for _ in range(6):  # a few frames per view, 15 Hz
                target = agent.step(fixation, np.zeros(SIM.num_cells), stamp=i + _ / 15)
            fixation = target
            out.append(fixation)
        return out

    paper = fixations(PlannerConfig())
    assert set(paper[-50:]) == {0}  # parked at the ceiling corner
    job = fixations(job_config())
    assert len(set(job[-50:])) >= 4 and 0 not in job[-50:]


# --- evidence -----------------------------------------------------------------------
def test_partial_visibility_weights_a_miss_by_the_visible_fraction():
    f = SIM.cell_visibility(*SIM.fixation_angles(22), margin=0.1).reshape(3, 3)
    np.testing.assert_allclose(f, [[0.49, 0.7, 0.49], [0.7, 1.0, 0.7], [0.49, 0.7, 0.49]])
    cfg = PlannerConfig(hit_rate=0.9, false_alarm_rate=0.02, partial_visibility=True)
    m = build_model(SIM, cfg)
    x0 = np.zeros(SIM.num_blocks)
    vis = np.full(SIM.num_cells, 0.5)
    vis[SIM.centre_cell] = 1.0
    miss = infer_states(m, x0, 22, np.zeros(SIM.num_cells), vis)
    centre, side = 22, 21  # fixation 22's centre and left cells
    assert miss[centre] == pytest.approx(math.log(0.1 / 0.98))
    assert miss[side] == pytest.approx(math.log(0.55 / 0.99))
    hit = infer_states(m, x0, 22, np.full(SIM.num_cells, 1.0), vis)
    assert hit[side] == pytest.approx(hit[centre]) == pytest.approx(math.log(0.9 / 0.02))


def test_close_frames_are_tempered_into_one_look():
    cfg = PlannerConfig(hit_rate=0.9, false_alarm_rate=0.02, evidence_time=0.3)
    agent = Agent(SIM, cfg, fixation=22)
    agent.step(22, np.zeros(9), stamp=0.0)  # the first frame is a full look
    assert agent.logit_post[22] == pytest.approx(math.log(0.1 / 0.98))
    before = agent.logit_post[22]
    agent.step(22, np.zeros(9), stamp=0.1)  # 0.1 s later: a third of a look
    assert agent.logit_post[22] - before == pytest.approx(math.log(0.1 / 0.98) / 3.0)
    assert agent.model.evidence_weight(1.0) == 1.0


def test_an_edge_glimpse_does_not_close_a_block():
    # the far corner block (k 8, l 3) seen again and again through fixation 25's corner
    # cell, as a patrol does: with persistent position its belief keeps the share that
    # the glimpse never showed, and a view that shows the corner becomes worth a look
    corner = 3 * SIM.K + 8
    results = {}
    for persistent in (False, True):
        cfg = job_config(persistent_position=persistent, target_speed=0.0, target_speed_tilt=0.0)
        agent, t = Agent(SIM, cfg, fixation=25), 0.0
        for _ in range(5):  # five patrol visits of half a second
            for _ in range(8):
                agent.step(25, np.zeros(9), stamp=t)
                t += 1 / 15
            t += 5.0
        results[persistent] = agent.belief[corner], agent.neg_efe[corner] - agent.neg_efe[25]
    assert results[False][0] < 0.02 and results[False][1] < 0  # closed: never looked at
    assert results[True][0] > 0.25 and results[True][1] > 5.0  # open: the corner view wins


# --- hunt ---------------------------------------------------------------------------
def test_hunt_searches_tracks_the_found_target_and_searches_again_when_lost():
    cfg = job_config(relax_time=0.0)
    agent, t, person = Agent(SIM, cfg, fixation=22), 0.0, 21
    agent.step(22, np.zeros(9), stamp=t)
    assert agent.submode == "search" and agent.held is None
    for _ in range(15):  # 1 s: the block was just seen empty, so it takes a few frames
        t += 1 / 15
        target = agent.step(22, conf_at(SIM, 22, {person: 0.9}), stamp=t)
        if agent.held is not None:
            break
    assert agent.submode == "track" and agent.held == person and target == person
    assert t < 0.5
    # one missed frame keeps it (hold_time); the person gone for good: lost, search again
    t += 1 / 15
    assert agent.step(person, np.zeros(9), stamp=t) == person and agent.held == person
    while t < 3.0 and agent.held is not None:
        t += 1 / 15
        agent.step(person, np.zeros(9), stamp=t)
    assert agent.held is None and agent.submode == "search"
    assert t - 1 / 15 * 4 >= cfg.hold_time


def test_a_held_target_that_walks_into_the_next_block_stays_held():
    agent, t = Agent(SIM, job_config(), fixation=22), 0.0
    for _ in range(4):
        agent.step(22, conf_at(SIM, 22, {22: 0.9}), stamp=t)
        t += 1 / 15
    assert agent.held == 22
    target = agent.step(22, conf_at(SIM, 22, {23: 0.9}), stamp=t)  # now one block right
    assert agent.held == 23 and target == 23


@pytest.mark.parametrize("rule, expected", [("first", 20), ("nearest", 24), ("most_confident", 24)])
def test_track_target_chooses_among_the_people_found(rule, expected):
    # person A at block 20 is found first; B at block 24 (nearer to fixation 25) later and
    # more often. Once A is lost from view the agent chooses by track_target; both stay
    # in the belief.
    cfg = job_config(
        track_target=rule, relax_time=0.0, target_speed=0.0, target_speed_tilt=0.0, hold_time=0.0
    )
    agent, t = Agent(SIM, cfg, fixation=20), 0.0
    for _ in range(3):
        agent.step(20, conf_at(SIM, 20, {20: 0.9}), stamp=t)
        t += 0.3
    for _ in range(6):
        agent.step(24, conf_at(SIM, 24, {24: 0.95}), stamp=t)
        t += 0.3
    assert set(agent.found_blocks()) == {20, 24}
    agent.held = None  # choose afresh, as after losing the held one
    agent.step(25, np.zeros(9), stamp=t)
    assert agent.held == expected
    assert set(agent.found_blocks()) == {20, 24}


# --- fine pointing --------------------------------------------------------------------
def person_angles(pan_deg: float, tilt_deg: float) -> np.ndarray:
    return np.array([[pan_deg * DEG, tilt_deg * DEG]])


def test_fine_pointing_points_at_the_box_with_a_deadband_and_hysteresis():
    cfg = PlannerConfig(mode="track", fine_pointing=True, pointing_deadband=0.08)
    p = Pointer(SIM, cfg, SIM_LIMITS)
    block = int(SIM.blocks_of_angles(person_angles(3.0, 0.2))[0])  # on the tilt boundary
    first = p.command(block, True, person_angles(3.0, 0.2))
    assert first == pytest.approx((3.0 * DEG, 0.2 * DEG))
    # the box jitters across the block boundary at tilt 0: the command does not move
    for tilt in (-0.8, 1.1, -1.5, 0.9, -0.4):
        b = int(SIM.blocks_of_angles(person_angles(3.5, tilt))[0])
        assert p.command(b, True, person_angles(3.5, tilt)) == first
    assert p.command(block, True, np.zeros((0, 2))) == first  # a missed frame: hold
    # drift past the deadband (4.8 deg of 60): re-pointed onto the target itself
    moved = p.command(block, True, person_angles(3.0 + 5.0, 0.2))
    assert moved == pytest.approx((8.0 * DEG, 0.2 * DEG))
    # searching, the block's own angles; the paper (fine_pointing off) always
    assert p.command(block, False, person_angles(8.0, 0.2)) == SIM.fixation_angles(block)
    paper = Pointer(SIM, PlannerConfig(mode="track"), SIM_LIMITS)
    assert paper.command(block, True, person_angles(8.0, 0.2)) == SIM.fixation_angles(block)


def test_fine_pointing_never_leaves_the_joint_limits():
    limits = JointLimits(-80 * DEG, 80 * DEG, -20 * DEG, 25 * DEG)
    p = Pointer(SIM, PlannerConfig(fine_pointing=True), limits)
    corner = int(SIM.blocks_of_angles(person_angles(-88.0, 28.0))[0])
    pan, tilt = p.command(corner, True, person_angles(-88.0, 28.0))
    assert (pan, tilt) == pytest.approx((-80 * DEG, 25 * DEG))


# --- the twitch ------------------------------------------------------------------------
def walk(pipeline: EvidencePipeline, misses: set[int], speed_deg: float = 10.0):
    """A person walking along pan at tilt 4 deg, the camera following the commands at once
    (after the settle time), 15 Hz frames, 30 Hz joint states; frames in ``misses`` have no
    detection. Yields (t, person pan, command) for every decision."""
    cam = [0.0, 7.5 * DEG]
    goal, moving_until, t, frame = list(cam), 0.0, 0.0, 0
    while t < 8.0:
        person = (-10.0 + speed_deg * t) * DEG
        if t >= moving_until:
            cam = list(goal)
        still = t >= moving_until
        pipeline.add_joint_state(PanTiltState(cam[0], cam[1], t, 0.0 if still else 1.0, 0.0))
        if frame % 2 == 0:
            x = 0.5 + (cam[0] - person) / SIM.hfov
            y = 0.5 + (4.0 * DEG - cam[1]) / SIM.vfov
            det = Detections.empty()
            if 0.1 < x < 0.9 and frame // 2 not in misses:
                det = Detections([[x - 0.2, y - 0.3, x + 0.2, y + 0.3]], [0.95], [0])
            det = Detections(np.clip(det.xyxy, 0, 1), det.score, det.class_id)
            out = pipeline.process(det, t, t + 0.07)
            if out.decided:
                if out.command != tuple(goal):
                    goal, moving_until = list(out.command), t + 0.25
                yield t, person, out.command
        frame += 1
        t += 1 / 30


def test_a_walker_across_block_boundaries_never_sends_the_camera_elsewhere():
    # The twitch: with the paper's deterministic sensor, the first frame of a person in
    # the next block cannot undo that block's "certainly empty" (eps clipping: c = 0.95
    # gives 0.9 * 36 nats against -36), and the held block's one miss makes it certainly
    # empty too, so for one decision every seen block is empty and the argmax jumps to
    # the best unseen fixation (in the runs block 4 on the ceiling row, pan 0,
    # tilt -22.5 deg) until a frame brings it back. The job's model keeps the person held
    # through block changes and single missed frames, and points at the box (glances at
    # never-seen space, a deliberate choice of hunt, are switched off here).
    timing = TimingConfig(dwell_time=0.1, max_age=1.0, history_duration=3.0)
    paper = EvidencePipeline(SIM, PlannerConfig(mode="track"), timing, SIM_LIMITS)
    paper_cmds = list(walk(paper, misses=set()))
    first_far = next(t for t, p, c in paper_cmds if abs(c[0] - p) > 40 * DEG)
    assert 1.0 < first_far < 3.0, "the paper's model no longer twitches: update the comment"
    job = EvidencePipeline(SIM, job_config(track_preference=24.0), timing, SIM_LIMITS)
    commands = [(t, p, c) for t, p, c in walk(job, misses={10, 11, 30, 47}) if t > 0.5]
    assert commands and all(abs(c[0] - p) < 0.25 * SIM.hfov for _, p, c in commands)
    assert all(abs(c[1] - 4.0 * DEG) < 2.0 * DEG for _, _, c in commands)  # no tilt hops
    assert job.agent.held is not None


def hold_still_person(pipeline: EvidencePipeline, person_pan_deg: float, seconds: float):
    """A person standing at ``person_pan_deg``, tilt 4 deg, the camera starting on them and
    following the commands (after the settle time), 15 Hz frames and joint states; yields
    the command of every decision."""
    cam = [person_pan_deg * DEG, 4.0 * DEG]
    goal, moving_until, t = list(cam), 0.0, 0.0
    while t < seconds:
        if t >= moving_until:
            cam = list(goal)
        still = t >= moving_until
        pipeline.add_joint_state(PanTiltState(cam[0], cam[1], t, 0.0 if still else 1.0, 0.0))
        x = 0.5 + (cam[0] - person_pan_deg * DEG) / SIM.hfov
        y = 0.5 + (4.0 * DEG - cam[1]) / SIM.vfov
        det = Detections.empty()
        if 0.1 < x < 0.9 and abs(y - 0.5) < 0.4:
            det = Detections(np.clip([[x - 0.1, y - 0.3, x + 0.1, y + 0.3]], 0, 1), [0.95], [0])
        out = pipeline.process(det, t, t + 0.07)
        if out.decided:
            if out.command != tuple(goal):
                goal, moving_until = list(out.command), t + 1.2
            yield out.command
        t += 1 / 15


def test_holding_a_person_the_camera_still_glances_at_space_never_seen():
    # Held with fine pointing, the camera looks from where the person is, off its block's
    # centre (pan 75 deg: the view reaches past the grid's edge). Staying is worth what
    # that view can still tell, not what a view from the block's centre would: a view
    # of the same blocks seen again and again promises nothing, so a never-seen side
    # (pan -90..-30 deg, where a second person may stand) wins a glance.
    timing = TimingConfig(dwell_time=0.1, max_age=1.0, history_duration=3.0)
    job = EvidencePipeline(SIM, job_config(), timing, SIM_LIMITS)
    commands = list(hold_still_person(job, 75.0, seconds=6.0))
    assert job.agent.held is not None  # the person stays held
    assert any(pan < -20 * DEG for pan, _ in commands), "never glanced at the unseen side"
    assert abs(commands[-1][0] - 75 * DEG) < 0.1 * SIM.hfov  # and came back
