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


def run_episode(geometry, config, scene, steps, start=0, rtol=0.0):
    ours = Agent(geometry, config, fixation=start)
    ref = PymdpReference(ours.model, fixation=start)
    fixation = start
    chosen = []
    for i in range(steps):
        conf = scene_conf(geometry, scene, fixation)
        # steps without stamps are horizon apart: the tempered weight of every frame but
        # the first (1 with evidence_time 0, the paper)
        weight = 1.0 if i == 0 else ours.model.evidence_weight(None)
        belief, neg_efe, ref_choice = ref.step(fixation, conf, weight)
        our_choice = ours.step(fixation, conf)
        np.testing.assert_allclose(ours.belief, belief, atol=TOL, rtol=0)
        np.testing.assert_allclose(ours.neg_efe, neg_efe, atol=TOL, rtol=rtol)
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


# --- the job's model: B with time, partial visibility, tempered evidence -------------------
@pytest.mark.parametrize("mode", ["search", "track"])
def test_agrees_with_pymdp_relaxation_per_elapsed_time(mode):
    # B relaxes each block over the horizon: lambda = 1 - exp(-horizon / relax_time)
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    cfg = PlannerConfig(
        mode=mode, hit_rate=0.9, false_alarm_rate=0.05, relax_time=1.5, horizon=0.2,
        preference=3.0,
    )  # fmt: skip
    ours, chosen = run_episode(g, cfg, {16: 0.9, 3: 0.3}, steps=12, start=5)
    assert ours.model.relax_fraction(0.2) == pytest.approx(1.0 - np.exp(-0.2 / 1.5))
    assert len(set(chosen)) > 2  # relaxed blocks draw the camera back: no parking


@pytest.mark.parametrize("mode", ["search", "track"])
def test_agrees_with_pymdp_spreading_B_with_dependencies(mode):
    # the random-walk spread couples blocks: pymdp expresses it with B_dependencies (every
    # block's next state depends on all blocks, linearly), on a grid small enough for the
    # 2^N-entry tensors
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 4, 2, 2, 2)
    cfg = PlannerConfig(
        mode=mode, hit_rate=0.9, false_alarm_rate=0.05, relax_time=3.0, horizon=0.25,
        target_speed=1.0, target_speed_tilt=0.5, preference=2.0,
    )  # fmt: skip
    ours, _ = run_episode(g, cfg, {1: 0.95}, steps=10, start=6)
    assert ours.model.spreads


@pytest.mark.parametrize("mode", ["search", "track"])
def test_agrees_with_pymdp_partial_visibility_and_tempered_evidence(mode):
    # A: hit and false-alarm rates scaled by each cell's visible fraction at the fixation;
    # a tempered frame is pymdp's observation w [1-c, c, 0] + (1-w) [0, 0, 1]
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 6, 4, 3, 3)
    cfg = PlannerConfig(
        mode=mode, hit_rate=0.9, false_alarm_rate=0.05, partial_visibility=True,
        edge_margin=0.1, evidence_time=0.3, horizon=0.1, preference=3.0,
    )  # fmt: skip
    # pymdp runs in float32: neg EFE values near 9 carry ~1e-5 of rounding
    ours, _ = run_episode(g, cfg, {16: 0.9, 7: 0.4}, steps=10, start=5, rtol=5e-6)
    assert ours.model.cell_vis.min() < ours.model.cell_vis.max() == 1.0
    assert ours.model.evidence_weight(None) == pytest.approx(1.0 / 3.0)
