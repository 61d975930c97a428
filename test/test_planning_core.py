"""Planner core behaviour: backends agree, search covers the grid, track centres a target."""

import math

import numpy as np
import pytest

from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.backends import NumpyBackend, StepOptions, export_onnx
from saccade_ros.planning.control import select_action
from saccade_ros.planning.model import PlannerConfig, build_model


def conf_from_scene(g, scene, fixation):
    table = g.fov_blocks()[fixation]
    return np.array([scene.get(int(b), 0.0) if b >= 0 else 0.0 for b in table])


@pytest.mark.parametrize(
    "cfg",
    [
        PlannerConfig(),
        PlannerConfig(mode="track", hit_rate=0.9, false_alarm_rate=0.05, decay=0.1),
        PlannerConfig(saccade_cost=0.3, preference=2.0),
        # the job's model: hunt, B with time, partial visibility, persistent position
        PlannerConfig(
            mode="hunt",
            hit_rate=0.9,
            false_alarm_rate=0.02,
            relax_time=30.0,
            target_speed=0.3,
            target_speed_tilt=0.1,
            partial_visibility=True,
            edge_margin=0.1,
            persistent_position=True,
            evidence_time=0.25,
            track_preference=2.0,
            hold_speed=0.2,
            fine_pointing=True,
        ),
    ],
)
def test_backends_agree(cfg):
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 10, 6, 3, 3)
    scene = {24: 0.8, 40: 0.4, 3: 0.15}
    agents = {
        b: Agent(g, PlannerConfig(**{**cfg.__dict__, "backend": b}))
        for b in ("numpy", "jax", "onnx")
    }
    fixation = 0
    for _ in range(15):
        conf = conf_from_scene(g, scene, fixation)
        choices = {name: a.step(fixation, conf) for name, a in agents.items()}
        ref = agents["numpy"]
        for name in ("jax", "onnx"):
            np.testing.assert_allclose(
                agents[name].logit_post, ref.logit_post, atol=1e-5, rtol=1e-9
            )
            np.testing.assert_allclose(agents[name].neg_efe, ref.neg_efe, atol=1e-5, rtol=0)
        assert len(set(choices.values())) == 1
        fixation = choices["numpy"]


def test_onnx_step_is_a_standalone_graph(tmp_path):
    import onnx
    import onnxruntime as ort

    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    cfg = PlannerConfig(
        mode="track", hit_rate=0.9, false_alarm_rate=0.05, decay=0.1, saccade_cost=0.2,
        relax_time=5.0, target_speed=0.5, partial_visibility=True, edge_margin=0.1,
    )  # fmt: skip
    model = build_model(g, cfg)
    path = tmp_path / "planning_step.onnx"
    onnx.save(export_onnx(model), path)
    assert {"Gather", "ReduceSum", "MatMul"} <= {n.op_type for n in onnx.load(path).graph.node}
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    for fixation in (0, 9, 23):
        logit_prior, conf = rng.normal(scale=3.0, size=24), rng.uniform(size=9)
        vis, util, extra = rng.uniform(size=9), rng.uniform(size=9) * 10, rng.uniform(size=24)
        w, plan = rng.uniform(), rng.uniform(size=(24, 9))
        feed = {"logit_prior": logit_prior, "fixation": np.array([fixation]), "cell_conf": conf}
        feed |= {"cell_vis": vis, "cell_utility": util, "fixation_utility": extra}
        feed |= {"evidence_weight": np.array([w]), "plan_vis": plan}
        got = sess.run(None, feed)
        options = StepOptions(vis, util, extra, w, plan)
        expected = NumpyBackend(model).step(logit_prior, fixation, conf, options)
        for name, a, b in zip(("logit_post", "logit_pred", "neg_efe"), got, expected, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-5, rtol=0, err_msg=name)


@pytest.mark.parametrize(
    "K, L, W, H",
    [
        (4, 4, 2, 2),
        (6, 4, 3, 3),
        (8, 8, 3, 3),
        (10, 10, 3, 3),
        (16, 12, 5, 3),
        (17, 3, 3, 3),
        (7, 5, 3, 2),
    ],
)
def test_search_covers_grid_without_revisits(K, L, W, H):
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, K, L, W, H)
    agent = Agent(g, PlannerConfig(mode="search"), fixation=0)
    budget = math.ceil(K / W) * math.ceil(L / H) + 1
    fixation, visited = agent.target, []
    # the first observation is taken where the camera starts; count it as a fixation
    for _ in range(budget):
        visited.append(fixation)
        fixation = agent.step(fixation, np.zeros(g.num_cells))
        if agent.seen.all():
            break
    assert agent.seen.all(), f"{int((~agent.seen).sum())} blocks unseen after {budget} fixations"
    assert len(visited) == len(set(visited)), f"revisit before full coverage: {visited}"


@pytest.mark.parametrize("K, L, W, H", [(8, 6, 3, 3), (16, 12, 5, 3)])
@pytest.mark.parametrize("noisy", [False, True])
def test_track_centres_and_holds_static_target(K, L, W, H, noisy):
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, K, L, W, H)
    target = (L - 2) * K + K - 3
    sensor = dict(hit_rate=0.9, false_alarm_rate=0.05) if noisy else {}
    agent = Agent(g, PlannerConfig(mode="track", **sensor))
    fixation, history = 0, []
    for _ in range(40):
        conf = conf_from_scene(g, {target: 0.9}, fixation)
        fixation = agent.step(fixation, conf)
        history.append(fixation)
    first = history.index(target)
    assert first < 25
    assert all(f == target for f in history[first:]), history
    assert agent.belief[target] > 0.99


def test_track_turns_to_a_target_seen_in_the_periphery():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    agent = Agent(g, PlannerConfig(mode="track"))
    conf = np.zeros(9)
    conf[0] = 0.9  # target in the top-left cell of fixation 7 = block 0
    assert agent.step(7, conf) == 0


def test_detections_enter_through_cells():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    agent = Agent(g, PlannerConfig(mode="track", target_classes=(0, 2)))
    det = Detections(np.array([[0.8, 0.8, 0.95, 0.95]]), np.array([0.9]), np.array([2]))
    assert agent.observe(7, det) == 14
    assert agent.belief[14] > 0.999
    # the same image stamped with the pose at capture (the node's path)
    at_pose = Agent(g, PlannerConfig(mode="track", target_classes=(0, 2)))
    assert at_pose.observe_at(*g.fixation_angles(7), det) == 14
    np.testing.assert_array_equal(at_pose.logit_post, agent.logit_post)


def test_decay_relaxes_unobserved_blocks_toward_prior():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    agent = Agent(g, PlannerConfig(decay=0.2))
    agent.step(7, np.zeros(9))
    seen_low = agent.belief[7]
    for _ in range(10):
        agent.step(10, np.zeros(9))  # block 7 is not seen from 10
    assert agent.belief[7] > 0.4 > seen_low


def test_saccade_cost_prefers_short_saccades():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 12, 3, 3, 3)
    free = Agent(g, PlannerConfig())
    costly = Agent(g, PlannerConfig(saccade_cost=1.0))
    # after a look from block 17 (k=5, l=1, sees k=4..6) the 3x3 views centred on
    # k = 1, 2, 8, 9, 10 in the middle row are all unseen: without a cost the tie goes to
    # the lowest id, block 13 (4 blocks away); with it to the nearest, block 14 (3 away)
    assert free.step(17, np.zeros(9)) == 13
    assert costly.step(17, np.zeros(9)) == 14
    assert free.neg_efe[13] == free.neg_efe[14]
    assert costly.neg_efe[14] - costly.neg_efe[13] == pytest.approx(1.0)


def test_action_selection_ties_and_sampling():
    cfg = PlannerConfig()
    assert select_action(np.array([1.0, 3.0, 3.0, 2.0]), cfg) == 1
    assert select_action(np.array([1.0, 3.0 - 1e-9, 3.0]), cfg) == 1
    stoch = PlannerConfig(action_selection="stochastic", gamma=1.0)
    rng1, rng2 = np.random.default_rng(3), np.random.default_rng(3)
    v = np.array([0.0, 1.0, 2.0])
    draws1 = [select_action(v, stoch, rng1) for _ in range(200)]
    draws2 = [select_action(v, stoch, rng2) for _ in range(200)]
    assert draws1 == draws2
    counts = np.bincount(draws1, minlength=3) / 200
    np.testing.assert_allclose(counts, np.exp(v) / np.exp(v).sum(), atol=0.1)
    with pytest.raises(ValueError, match="rng"):
        select_action(v, stoch)


def test_stochastic_agent_is_reproducible_from_its_seed():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)

    def choices(seed: int) -> list[int]:
        cfg = PlannerConfig(action_selection="stochastic", gamma=0.5, seed=seed)
        agent, fixation, out = Agent(g, cfg), 0, []
        for _ in range(12):
            fixation = agent.step(fixation, np.zeros(9))
            out.append(fixation)
        return out

    assert choices(1) == choices(1)
    assert choices(1) != choices(2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mode="patrol"), "mode"),
        (dict(relax_time=-1.0), "relax_time"),
        (dict(target_speed=math.inf), "target_speed"),
        (dict(horizon=0.0), "horizon"),
        (dict(edge_margin=0.5), "edge_margin"),
        (dict(found_threshold=0.4, lost_threshold=0.5), "lost_threshold"),
        (dict(track_target="loudest"), "track_target"),
        (dict(pointing_deadband=0.6), "pointing_deadband"),
        (dict(backend="torch"), "backend"),
        (dict(hit_rate=0.1, false_alarm_rate=0.2), "hit_rate"),
        (dict(decay=1.0), "decay"),
        (dict(prior_present=0.0), "prior_present"),
        (dict(target_classes=()), "target_classes"),
        (dict(seed=-1), "seed"),
        (dict(gamma=0.0), "gamma"),
        (dict(saccade_cost=-0.1), "saccade_cost"),
    ],
)
def test_invalid_config_says_what_is_wrong(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlannerConfig(**kwargs)


def test_agent_rejects_bad_observation():
    agent = Agent(GridGeometry(-1.0, 1.0, 0.0, 1.0, 4, 4, 2, 2))
    with pytest.raises(ValueError, match="shape"):
        agent.step(0, np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        agent.step(0, np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="fixation"):
        agent.step(99, np.zeros(4))
