"""The numpy planner agrees with pymdp 1.0.4 on the same generative model (the reference)."""

import numpy as np
import pytest
from planning_reference import PymdpReference

from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.agent import Agent
from saccade_ros.planning.model import PlannerConfig, build_model

TOL = 1e-5


def scene_conf(geometry: GridGeometry, scene: dict[int, float], fixation: int) -> np.ndarray:
    """Per-cell detector confidence seen from ``fixation`` in a scene {block: confidence}."""
    table = geometry.fov_blocks()[fixation]
    return np.array([scene.get(int(b), 0.0) if b >= 0 else 0.0 for b in table])


def run_episode(geometry, config, scene, steps, start=0):
    ours = Agent(geometry, config, fixation=start)
    ref = PymdpReference(ours.model, fixation=start)
    fixation = start
    chosen = []
    for _ in range(steps):
        conf = scene_conf(geometry, scene, fixation)
        belief, neg_efe, ref_choice = ref.step(fixation, conf)
        our_choice = ours.step(fixation, conf)
        np.testing.assert_allclose(ours.belief, belief, atol=TOL, rtol=0)
        np.testing.assert_allclose(ours.neg_efe, neg_efe, atol=TOL, rtol=0)
        assert our_choice == ref_choice, f"step {len(chosen)}: ours {our_choice} pymdp {ref_choice}"
        chosen.append(our_choice)
        fixation = our_choice
    return ours, chosen


# 8x8 (65 factors) compiles for 6-16 s on 2 shared cores: marked slow (still runs in CI)
GRIDS = [(4, 4, 2, 2), (6, 4, 3, 3), pytest.param(8, 8, 3, 3, marks=pytest.mark.slow)]


@pytest.mark.parametrize("mode", ["search", "track"])
@pytest.mark.parametrize("K, L, W, H", GRIDS)
def test_agrees_with_pymdp_deterministic_A(K, L, W, H, mode):
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, K, L, W, H)
    target = (L // 2) * K + K - 2
    # a soft detection of the target and a weak false detection elsewhere
    scene = {target: 0.6, K + 1: 0.2}
    ours, chosen = run_episode(g, PlannerConfig(mode=mode), scene, steps=10)
    assert len(set(chosen)) > 1
    assert ours.seen[target] and ours.belief[target] > 0.999


@pytest.mark.parametrize("mode", ["search", "track"])
def test_agrees_with_pymdp_noisy_A_and_decay(mode):
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    cfg = PlannerConfig(mode=mode, hit_rate=0.85, false_alarm_rate=0.1, decay=0.05, preference=3.0)
    scene = {16: 0.9, 3: 0.3, 7: 0.1}
    ours, _ = run_episode(g, cfg, scene, steps=12, start=5)
    assert 0.0 < ours.belief.min() and ours.belief.max() < 1.0 - 1e-6  # calibrated evidence


def test_eps_clipping_makes_soft_detection_near_certain():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 4, 4, 2, 2)
    ours, _ = run_episode(g, PlannerConfig(), {5: 0.6}, steps=1, start=5)
    assert ours.belief[5] == pytest.approx(1.0 / (1.0 + np.exp(-0.2 * 36.04365)), abs=1e-6)
    noisy = build_model(g, PlannerConfig(hit_rate=0.9, false_alarm_rate=0.1))
    assert abs(noisy.llr_object) < 3.0
