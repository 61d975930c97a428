"""The closed loop in simulated time, the comparison policies and the timed scenario format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from saccade_ros.cameras.sim import PinholeModel, Renderer
from saccade_ros.cameras.world import ScenarioError, World, load_scenario, parse_scenario
from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.baselines import (
    CentreConfig,
    CentreOnDetection,
    Evidence,
    Raster,
    RasterConfig,
    raster_order,
)
from saccade_ros.run.behaviour import behaviour_metrics
from saccade_ros.run.closed_loop import ClosedLoopConfig, LoopTiming, run_closed_loop
from saccade_ros.run.metrics import compute_metrics

GRID = GridGeometry.from_fov(-math.pi / 2, math.pi / 2, -math.pi / 6, math.pi / 6,
                             math.radians(60), math.radians(45))  # fmt: skip


def run(scenario: str, policy: str, duration: float, detector: str = "truth", **kw):
    cfg = ClosedLoopConfig(scenario=scenario, policy=policy, duration_s=duration,
                           detector=detector, **kw)  # fmt: skip
    r = run_closed_loop(cfg)
    return r, compute_metrics(r.samples, r.report_config)


# ----------------------------------------------------------------------------- the loop


def test_one_person_is_found_with_the_real_detector():
    r, m = run("one_person", "aif", 2.0, detector="model")
    assert m["time_to_first_target_detection_s"] is not None
    assert m["time_to_first_target_detection_s"] < 2.0
    assert r.stats["frames_detected"] > 0 and m["saccades"] >= 1


def test_the_loop_records_what_the_monitor_records_at_the_agents_rates():
    r, m = run("one_person", "aif", 6.0, params=("yolo_detector.skip_moving_frames:=false",))
    s = r.samples
    assert m["rates_hz"]["camera"] == pytest.approx(15.0)
    assert m["rates_hz"]["joint_states"] == pytest.approx(30.0)
    # the detector is slower than the camera (LoopTiming.detector_s): frames are dropped
    assert m["rates_hz"]["perception"] == pytest.approx(1 / LoopTiming().detector_s, rel=0.05)
    assert len(s.truth) == len(s.image_stamps) and s.planner and s.commands
    lat = m["latency"]["image_to_detection_ms"]
    assert lat["median"] >= 1e3 * (LoopTiming().detector_s + LoopTiming().image_delay_s) - 1
    assert all(c.stamp < c.arrival for c in s.commands)


def test_the_detector_publishes_no_frame_captured_while_moving():
    track = ("aif_planner.mode:=track",)
    r, m = run("walker", "aif", 10.0, params=track)  # skip_moving_frames: the default
    assert r.stats["skipped_moving"] > 0 and m["ghost_boxes"] == 0
    b = behaviour_metrics(r.samples, r.report_config, r.geometry)
    assert b["boxes_moving"] == 0
    still, _ = run(
        "walker", "aif", 10.0, params=(*track, "yolo_detector.skip_moving_frames:=false")
    )
    assert still.stats["skipped_moving"] == 0
    assert behaviour_metrics(still.samples, still.report_config, still.geometry)["boxes_moving"]


def test_a_run_is_deterministic():
    a, _ = run("two_people_walking", "aif", 5.0, seed=3)
    b, _ = run("two_people_walking", "aif", 5.0, seed=3)
    assert a.samples.commands == b.samples.commands
    assert a.samples.truth == b.samples.truth


def test_raster_covers_every_block():
    r, m = run("empty_room", "raster", 45.0)
    assert m["final_coverage"] == 1.0
    g = r.geometry
    visited = {g.nearest_fixation(c.pan, c.tilt) for c in r.samples.commands}
    assert visited == set(range(g.num_blocks))
    for c in r.samples.commands:  # every command is a fixation's own angles
        assert (c.pan, c.tilt) == pytest.approx(
            g.fixation_angles(g.nearest_fixation(c.pan, c.tilt))
        )
    assert behaviour_metrics(r.samples, r.report_config, r.geometry)["longest_hold_s"] < 2.0


def test_centre_on_detection_centres_a_static_person():
    _, m = run("one_person", "centre_on_detection", 30.0)
    person = m["targets"]["person_0"]
    assert person["centred_fraction_last_5s"] == 1.0
    assert person["centred_fraction"] > 0.3


def test_bad_loop_settings_are_refused():
    with pytest.raises(ValueError, match="policy must be one of"):
        ClosedLoopConfig(policy="greedy")
    with pytest.raises(ValueError, match="detector must be one of"):
        ClosedLoopConfig(detector="yolo")
    with pytest.raises(ValueError, match="detector_s"):
        LoopTiming(detector_s=-1.0)
    with pytest.raises(ValueError, match="unknown parameters"):
        run_closed_loop(ClosedLoopConfig(params=("aif_planner.no_such:=1",), duration_s=1.0))


# ----------------------------------------------------------------------------- policies


def ev(t: float, pan: float, tilt: float, boxes=(), score=0.9) -> Evidence:
    xyxy = np.array(boxes, np.float32).reshape(-1, 4)
    n = len(xyxy)
    return Evidence(t, pan, tilt, Detections(xyxy, np.full(n, score, np.float32),
                                             np.zeros(n, np.int64)))  # fmt: skip


def test_raster_order_is_a_serpentine_over_every_block():
    order = raster_order(GRID)
    assert sorted(order) == list(range(GRID.num_blocks))
    assert list(order[: GRID.K]) == list(range(GRID.K))
    assert list(order[GRID.K : 2 * GRID.K]) == list(range(2 * GRID.K - 1, GRID.K - 1, -1))


def test_raster_dwells_on_evidence_at_the_fixation_only():
    r = Raster(GRID, RasterConfig(dwell_s=0.5))
    first = r.target
    assert r.decide(ev(0.0, 0.0, 0.0)) == first  # not there yet: no dwell
    assert r.decide(ev(1.0, *first)) == first
    assert r.decide(ev(1.4, *first)) == first
    second = r.decide(ev(1.5, *first))
    assert second == GRID.fixation_angles(int(raster_order(GRID)[1]))


def test_centre_on_detection_points_at_the_box_then_holds_then_sweeps():
    p = CentreOnDetection(GRID, CentreConfig(hold_s=1.5, deadband=0.1))
    sweep = p.decide(ev(0.0, 0.0, 0.0))
    assert sweep == p.raster.target
    # a person right of centre and below: pan decreases, tilt increases
    pan, tilt = p.decide(ev(1.0, 0.2, 0.1, [(0.6, 0.5, 0.9, 0.9)]))
    assert pan == pytest.approx(0.2 - 0.25 * GRID.hfov)
    assert tilt == pytest.approx(0.1 + 0.2 * GRID.vfov)
    # centred within the deadband: hold the target
    assert p.decide(ev(2.0, pan, tilt, [(0.42, 0.4, 0.62, 0.62)])) == (pan, tilt)
    assert p.decide(ev(3.4, pan, tilt)) == (pan, tilt)  # 1.4 s without: still held
    assert p.decide(ev(3.6, pan, tilt)) == p.raster.target  # 1.6 s: back to the sweep


# ----------------------------------------------------------------------------- scenarios


def world(objects, **kw) -> World:
    return World(parse_scenario({"name": "t", "background": "plain", "objects": objects}),
                 px_per_deg=4.0, **kw)  # fmt: skip


def test_waypoints_interpolate_hold_and_loop():
    path = [[1.0, -10.0, 0.0], [3.0, 10.0, 4.0]]
    once = world([{"source": "camera", "motion": {"type": "waypoints", "waypoints": path}}])
    loop = world([{"source": "camera",
                   "motion": {"type": "waypoints", "waypoints": path, "loop": True}}])  # fmt: skip
    deg = [np.degrees(once.positions(t)[0]).round(6).tolist() for t in (0.0, 2.0, 3.0, 9.0)]
    assert deg == [[-10.0, 0.0], [0.0, 2.0], [10.0, 4.0], [10.0, 4.0]]
    assert np.degrees(loop.positions(4.0)[0]) == pytest.approx([0.0, 2.0])  # 1 s into lap 2
    assert np.degrees(loop.positions(5.0 - 1e-9)[0]) == pytest.approx([10.0, 4.0])


def test_objects_appear_and_disappear():
    w = world([{"id": "p", "source": "camera", "pan_deg": 0.0, "height_deg": 28.0,
                "appear_s": 2.0, "disappear_s": 5.0}])  # fmt: skip
    assert [bool(w.present(t)[0]) for t in (0.0, 1.99, 2.0, 4.99, 5.0)] == [
        False, False, True, True, False,
    ]  # fmt: skip
    r = Renderer(w, PinholeModel(160, 120))
    assert r.truth(0.0, 0.0, 1.0) == [] and r.truth(0.0, 0.0, 6.0) == []
    (tg,) = r.truth(0.0, 0.0, 3.0)
    assert tg.id == "p" and tg.in_view
    empty, shown = r.render(0.0, 0.0, 1.0), r.render(0.0, 0.0, 3.0)
    assert np.abs(shown.astype(int) - empty.astype(int)).mean() > 5  # drawn only when there


def test_late_arrival_is_absent_from_the_truth_until_it_arrives():
    r, _ = run("late_arrival", "raster", 24.0)
    listed = [s.stamp - r.samples.t0 for s in r.samples.truth if s.targets]
    assert min(listed) == pytest.approx(20.0, abs=0.07)


@pytest.mark.parametrize(
    ("motion", "extra", "message"),
    [
        ({"type": "waypoints"}, {}, "waypoints is required"),
        ({"type": "waypoints", "waypoints": [[0, 1, 2]]}, {}, "at least two"),
        ({"type": "waypoints", "waypoints": [[0, 1, 2], [0, 3, 4]]}, {}, "later than the point"),
        ({"type": "waypoints", "waypoints": [[0, 1], [1, 3, 4]]}, {}, "[t_s, pan_deg, tilt_deg]"),
        ({"type": "waypoints", "waypoints": [[0, 1, 2], [1, 300, 4]]}, {}, "pan_deg must be"),
        ({"type": "waypoints", "waypoints": [[-1, 1, 2], [1, 3, 4]]}, {}, "t_s must be"),
        ({"type": "waypoints", "waypoints": [[0, 1, 2], [1, 3, 4]], "loop": 1}, {}, "loop must"),
        ({"type": "waypoints", "waypoints": [[0, 1, 2], [1, 3, 4]], "speed_deg": 3}, {},
         "unknown key(s) ['speed_deg']"),
        ({"type": "crossing", "speed_deg": 3, "loop": True}, {}, "unknown key(s) ['loop']"),
        ({"type": "waypoints", "waypoints": [[0, 1, 2], [1, 3, 4]]}, {"pan_deg": 3},
         "cannot be given with motion type 'waypoints'"),
        (None, {"appear_s": -1}, "appear_s must be"),
        (None, {"appear_s": 5, "disappear_s": 5}, "must be later than appear_s"),
        (None, {"disappear_s": "soon"}, "disappear_s must be a number"),
    ],
)  # fmt: skip
def test_bad_timed_scenarios_get_clear_errors(motion, extra, message):
    obj = {"source": "camera", **extra}
    if motion is not None:
        obj["motion"] = motion
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"objects": [obj]}, "my.yaml")
    assert message in str(err.value) and "my.yaml" in str(err.value)


@pytest.mark.parametrize("name", ["far_corner", "walker", "late_arrival", "two_far_apart"])
def test_the_function_scenarios_load(name):
    sc = load_scenario(name)
    assert sc.name == name and sum(o.cls == "person" for o in sc.objects) >= 1
